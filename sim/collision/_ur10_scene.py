"""Demonstration geometry: real UR10 collision meshes (example-robot-data) on sampled motions.

Used by the tests and the benchmark until (and beside) the full cell of ``robots/``: two or
three UR10 arms on bases a metre or two apart, moving along smooth random joint paths, so that
their collision matrices have free regions, collision blobs and thin boundaries. Everything is
deterministic in the seed. Forward kinematics is a plain vectorised chain of URDF joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

_EXAMPLE_ROBOT_DATA = "example-robot-data"


def _erd_root() -> Path:
    """The ``share/example-robot-data`` folder of the installed package."""
    import sys

    for base in sys.path:
        root = Path(base) / "cmeel.prefix" / "share" / _EXAMPLE_ROBOT_DATA
        if root.is_dir():
            return root
    from robots.errors import RobotModelError

    raise RobotModelError("example-robot-data is not installed (pip install example-robot-data)")


def ur10_urdf_path() -> Path:
    """Path of the stock UR10 URDF (mesh paths are ``package://`` URIs)."""
    return _erd_root() / "robots" / "ur_description" / "urdf" / "ur10_robot.urdf"


@dataclass(frozen=True)
class DemoLink:
    """One collision mesh: ``vertices (V, 3)`` m in the link frame, ``faces (F, 3)`` int."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray


@dataclass(frozen=True)
class DemoArm:
    """A UR10 placed at ``T_world_base (4, 4)``; its 6 joints and 7 collision links."""

    name: str
    T_world_base: np.ndarray
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    collision_links: tuple[DemoLink, ...]
    # per joint: parent-to-joint origin (4, 4) and axis (3,); link k hangs below joint k-1
    _origins: np.ndarray
    _axes: np.ndarray


def _resolve(uri: str) -> Path:
    prefix = f"package://{_EXAMPLE_ROBOT_DATA}/"
    if uri.startswith(prefix):
        return _erd_root() / uri[len(prefix):]
    return Path(uri)


def make_arm(name: str, T_world_base: np.ndarray) -> DemoArm:
    """Load the UR10 chain (6 revolute joints, 7 meshes) and place its base in the world."""
    import trimesh
    import yourdfpy

    urdf = yourdfpy.URDF.load(str(ur10_urdf_path()), load_meshes=False,
                              build_scene_graph=False, load_collision_meshes=False)
    chain = ["base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
             "wrist_2_link", "wrist_3_link"]
    joints = []
    for parent, child in zip(chain[:-1], chain[1:], strict=True):
        joints.append(next(j for j in urdf.robot.joints if j.parent == parent and j.child == child))
    links = []
    for link_name in chain:
        link = urdf.link_map[link_name]
        col = link.collisions[0]
        mesh = trimesh.load(str(_resolve(col.geometry.mesh.filename)), force="mesh")
        origin = np.eye(4) if col.origin is None else np.asarray(col.origin, float)
        vertices = (np.asarray(mesh.vertices) @ origin[:3, :3].T) + origin[:3, 3]
        links.append(DemoLink(link_name, vertices.astype(np.float64),
                              np.asarray(mesh.faces, dtype=np.int64)))
    return DemoArm(
        name=name,
        T_world_base=np.asarray(T_world_base, float),
        joint_names=tuple(j.name for j in joints),
        lower=np.array([max(j.limit.lower, -np.pi) for j in joints]),
        upper=np.array([min(j.limit.upper, np.pi) for j in joints]),
        collision_links=tuple(links),
        _origins=np.stack([np.asarray(j.origin, float) for j in joints]),
        _axes=np.stack([np.asarray(j.axis, float) for j in joints]),
    )


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(T,) angles about a unit axis -> (T, 4, 4) rotations (Rodrigues)."""
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    out = np.zeros((len(angle), 4, 4))
    out[:, :3, :3] = np.eye(3) + s * k + (1 - c) * (k @ k)
    out[:, 3, 3] = 1.0
    return out


def arm_fk(arm: DemoArm, q: np.ndarray) -> np.ndarray:
    """World pose of every collision link: ``q (T, 6)`` rad -> ``T_world_link (T, 7, 4, 4)``."""
    q = np.asarray(q, float)
    out = np.empty((len(q), 7, 4, 4))
    current = np.broadcast_to(arm.T_world_base, (len(q), 4, 4)).copy()
    out[:, 0] = current
    for k in range(6):
        current = current @ arm._origins[k] @ _axis_angle(arm._axes[k], q[:, k])
        out[:, k + 1] = current
    return out


def smooth_joint_path(rng: np.random.Generator, n_steps: int, n_knots: int = 6,
                      lower: float = -2.6, upper: float = 2.6) -> np.ndarray:
    """A smooth random path ``q (n_steps, 6)`` rad through random knots (cosine blends)."""
    knots = rng.uniform(lower, upper, size=(n_knots, 6))
    knots[:, 1] = rng.uniform(-2.4, -0.6, size=n_knots)  # shoulder mostly above the base
    s = np.linspace(0.0, n_knots - 1, n_steps)
    k = np.minimum(np.floor(s).astype(int), n_knots - 2)
    u = s - k
    w = 0.5 - 0.5 * np.cos(np.pi * u)
    return knots[k] * (1 - w)[:, None] + knots[k + 1] * w[:, None]


def base_pose(x: float, y: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """A base placement on the floor: translation (x, y, 0) m and a yaw rad."""
    T = np.eye(4)
    T[:3, :3] = _axis_angle(np.array([0.0, 0.0, 1.0]), np.array([yaw]))[0, :3, :3]
    T[:2, 3] = (x, y)
    return T


def write_placed_urdf(arm: DemoArm, path: str | Path) -> Path:
    """Write a self-contained URDF of ``arm``: absolute mesh paths and its ``world_joint``
    at the base placement, so it loads in PyBullet with no search path and the base fixed."""
    from scipy.spatial.transform import Rotation

    text = ur10_urdf_path().read_text()
    # the stock ee_link carries a 1 cm placeholder box that is not one of the 7 meshes we check
    start = text.index('<link name="ee_link">')
    col0, col1 = text.index("<collision>", start), text.index("</collision>", start)
    text = text[:col0] + text[col1 + len("</collision>"):]
    text = text.replace(f"package://{_EXAMPLE_ROBOT_DATA}/", str(_erd_root()) + "/")
    xyz = " ".join(f"{v:.12g}" for v in arm.T_world_base[:3, 3])
    rpy = " ".join(f"{v:.12g}" for v in Rotation.from_matrix(arm.T_world_base[:3, :3])
                   .as_euler("xyz"))
    joint = ('<joint name="world_joint" type="fixed">\n    <parent link="world"/>\n'
             '    <child link="base_link"/>\n')
    head, sep, tail = text.partition(joint)
    if not sep:
        from robots.errors import RobotModelError

        raise RobotModelError(f"{ur10_urdf_path()}: no world_joint to place the base with")
    tail = tail.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.0"/>',
                        f'<origin rpy="{rpy}" xyz="{xyz}"/>', 1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(head + sep + tail)
    return path


def demo_pair(n_a: int, n_b: int, distance_m: float = 0.9, seed: int = 3, n_knots: int = 4):
    """Two UR10s facing each other ``distance_m`` apart on smooth random paths:
    ``(arm_a, q_a (n_a, 6), T_a (n_a, 7, 4, 4), arm_b, q_b, T_b)``."""
    rng = np.random.default_rng(seed)
    arm_a = make_arm("a", base_pose(0.0))
    arm_b = make_arm("b", base_pose(distance_m, yaw=np.pi))
    q_a = smooth_joint_path(rng, n_a, n_knots=n_knots)
    q_b = smooth_joint_path(rng, n_b, n_knots=n_knots)
    return arm_a, q_a, arm_fk(arm_a, q_a), arm_b, q_b, arm_fk(arm_b, q_b)
