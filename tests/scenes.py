"""Test scenes: bare UR10 arms (example-robot-data, no rail, no head) on sampled motions.

Two or three arms on bases a metre or two apart, moving along smooth random joint paths, so
that their collision matrices have free regions, collision blobs and thin boundaries.
Deterministic in the seed. Each arm is a placed, self-contained URDF read by the one URDF
model of ``robots`` (:func:`robots.read_chain_model`) and posed by its FK
(:func:`robots.fk_chain_links`); the data comes from :func:`robots.sources.example_robot_data_dir`.
The collision meshes are ``robots.MeshBody`` in their mesh frames, as for a built cell's units.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots import ChainModel, MeshBody, fk_chain_links, read_chain_model
from robots.errors import RobotModelError
from robots.sources import example_robot_data_dir

ARM_CHAIN = ("base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
             "wrist_2_link", "wrist_3_link")
_PLACED = Path(tempfile.mkdtemp(prefix="fibresim_test_arms_"))


@dataclass(frozen=True, eq=False)
class Arm:
    """A bare UR10 placed at ``T_world_base (4, 4)``: 6 joints, 7 collision meshes."""

    name: str
    T_world_base: np.ndarray
    urdf_path: Path
    model: ChainModel

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.model.joint_names

    @property
    def lower(self) -> np.ndarray:
        return np.maximum(self.model.lower, -np.pi)

    @property
    def upper(self) -> np.ndarray:
        return np.minimum(self.model.upper, np.pi)

    @property
    def collision_links(self) -> tuple[MeshBody, ...]:
        return self.model.collision_links


def ur10_urdf_path() -> Path:
    """The stock UR10 URDF (mesh paths are ``package://`` URIs)."""
    return example_robot_data_dir() / "ur_description" / "urdf" / "ur10_robot.urdf"


def placed_urdf_text(T_world_base: np.ndarray) -> str:
    """The UR10 URDF with absolute mesh paths and its base placed at ``T_world_base``; the
    stock ``ee_link`` placeholder box (not one of the arm's 7 meshes) is dropped."""
    from scipy.spatial.transform import Rotation

    text = ur10_urdf_path().read_text()
    start = text.index('<link name="ee_link">')
    col0, col1 = text.index("<collision>", start), text.index("</collision>", start)
    text = text[:col0] + text[col1 + len("</collision>"):]
    text = text.replace("package://example-robot-data/robots/", f"{example_robot_data_dir()}/")
    xyz = " ".join(f"{v:.12g}" for v in T_world_base[:3, 3])
    rpy = " ".join(f"{v:.12g}" for v in Rotation.from_matrix(T_world_base[:3, :3])
                   .as_euler("xyz"))
    joint = ('<joint name="world_joint" type="fixed">\n    <parent link="world"/>\n'
             '    <child link="base_link"/>\n')
    head, sep, tail = text.partition(joint)
    if not sep:
        raise RobotModelError(f"{ur10_urdf_path()}: no world_joint to place the base with")
    tail = tail.replace('<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.0"/>',
                        f'<origin rpy="{rpy}" xyz="{xyz}"/>', 1)
    return head + sep + tail


def make_arm(name: str, T_world_base: np.ndarray) -> Arm:
    """A bare UR10 with its base at ``T_world_base``."""
    T = np.asarray(T_world_base, dtype=float)
    path = _PLACED / f"{name}_{hashlib.sha256(T.tobytes()).hexdigest()[:16]}.urdf"
    path.write_text(placed_urdf_text(T))
    model = read_chain_model(path, tcp_link="tool0", n_joints=6)
    assert tuple(b.link for b in model.collision_links) == ARM_CHAIN, model.collision_links
    return Arm(name, T, path, model)


def arm_fk(arm: Arm, q: np.ndarray) -> np.ndarray:
    """World pose of every collision mesh: ``q (T, 6)`` rad -> ``T_world_link (T, 7, 4, 4)``."""
    return fk_chain_links(arm.model.chain, q)


def write_placed_urdf(arm: Arm, path: str | Path) -> Path:
    """Write ``arm``'s self-contained URDF to ``path`` (loads in PyBullet, base fixed)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(arm.urdf_path.read_text())
    return path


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
    """A base placement on the floor: translation (x, y, 0) m and a yaw about z [rad]."""
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = (x, y)
    return T


def demo_pair(n_a: int, n_b: int, distance_m: float = 0.9, seed: int = 3, n_knots: int = 4):
    """Two UR10s facing each other ``distance_m`` apart on smooth random paths:
    ``(arm_a, q_a (n_a, 6), T_a (n_a, 7, 4, 4), arm_b, q_b, T_b)``."""
    rng = np.random.default_rng(seed)
    arm_a = make_arm("a", base_pose(0.0))
    arm_b = make_arm("b", base_pose(distance_m, yaw=np.pi))
    q_a = smooth_joint_path(rng, n_a, n_knots=n_knots)
    q_b = smooth_joint_path(rng, n_b, n_knots=n_knots)
    return arm_a, q_a, arm_fk(arm_a, q_a), arm_b, q_b, arm_fk(arm_b, q_b)
