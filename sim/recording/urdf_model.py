"""The kinematics and collision geometry of one placed robot, read from its URDF.

The recording shows each robot with Rerun's URDF loader; the clearance along the executed
schedule must be measured on exactly that model, so this module reads the same file
(``robots/robot{k}.urdf`` of the run directory: self-contained, absolute mesh paths, placed in
the world) and offers vectorised forward kinematics of every collision shape.

Parsing is safe for untrusted files: lxml without entity expansion, DTD loading or network.
Supported joints: fixed, revolute, continuous, prismatic (with ``<mimic>``); collision shapes:
mesh (any format trimesh reads), box, cylinder, sphere.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np

from robots.errors import RobotModelError

_MOVING_TYPES = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class CollisionShape:
    """One collision element of a link.

    ``kind`` is ``mesh`` (``vertices (V, 3)`` m and ``faces (F, 3)`` in the shape frame, scale
    applied), ``box`` (``size_m`` = full extents (3,)), ``cylinder`` (``size_m`` = (radius,
    length)) or ``sphere`` (``size_m`` = (radius,)). ``T_link_shape (4, 4)`` places it in its
    link; ``radius_m`` bounds the distance of any of its points from the shape origin.
    """

    link: str
    kind: str
    vertices: np.ndarray
    faces: np.ndarray
    size_m: np.ndarray
    T_link_shape: np.ndarray
    radius_m: float


@dataclass(frozen=True)
class _Joint:
    name: str
    kind: str
    parent: str
    child: str
    T_parent_origin: np.ndarray  # (4, 4)
    axis: np.ndarray  # (3,) unit
    mimic: tuple[str, float, float] | None  # (driver, multiplier, offset)


@dataclass(frozen=True)
class UrdfModel:
    """A parsed URDF: ``joint_names`` (the actuated joints, root to tip), the joints in
    topological order, and the collision shapes of the links that move."""

    name: str
    path: Path
    root_link: str
    joint_names: tuple[str, ...]
    joints: tuple[_Joint, ...]
    shapes: tuple[CollisionShape, ...]

    def link_poses(self, q: np.ndarray, joint_names: tuple[str, ...] | list[str]) -> \
            dict[str, np.ndarray]:
        """World pose ``(T, 4, 4)`` of every link for joint values ``q (T, J)`` [rad | m]
        whose columns are named by ``joint_names``."""
        q = np.asarray(q, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != len(joint_names):
            raise RobotModelError(
                f"{self.path}: q must have shape (T, {len(joint_names)}), got {q.shape}")
        column = {name: i for i, name in enumerate(joint_names)}
        missing = [n for n in self.joint_names if n not in column]
        if missing:
            raise RobotModelError(
                f"{self.path}: the program does not drive joint(s) {missing} of this URDF; "
                f"program joints are {list(joint_names)}")
        n_frames = q.shape[0]
        poses = {self.root_link: np.broadcast_to(np.eye(4), (n_frames, 4, 4))}
        for joint in self.joints:
            T = poses[joint.parent] @ joint.T_parent_origin
            if joint.kind in _MOVING_TYPES:
                if joint.mimic is None:
                    value = q[:, column[joint.name]]
                else:
                    driver, multiplier, offset = joint.mimic
                    value = multiplier * q[:, column[driver]] + offset
                T = T @ _joint_motion(joint.kind, joint.axis, value)
            poses[joint.child] = T
        return poses

    def shape_poses(self, q: np.ndarray, joint_names: tuple[str, ...] | list[str]) -> \
            np.ndarray:
        """World pose of every collision shape: ``T_world_shape (T, S, 4, 4)``."""
        poses = self.link_poses(q, joint_names)
        if not self.shapes:
            return np.zeros((np.asarray(q).shape[0], 0, 4, 4))
        return np.stack([poses[s.link] @ s.T_link_shape for s in self.shapes], axis=1)


def _rpy_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def _joint_motion(kind: str, axis: np.ndarray, value: np.ndarray) -> np.ndarray:
    """``(T, 4, 4)`` motion of a joint about/along its unit ``axis`` (Rodrigues)."""
    n = value.shape[0]
    M = np.zeros((n, 4, 4))
    M[:, 3, 3] = 1.0
    if kind == "prismatic":
        M[:, :3, :3] = np.eye(3)
        M[:, :3, 3] = value[:, None] * axis[None, :]
        return M
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(value)[:, None, None], np.cos(value)[:, None, None]
    M[:, :3, :3] = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    return M


def _floats(text: str | None, count: int, default: float, where: str) -> np.ndarray:
    if text is None:
        return np.full(count, default)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise RobotModelError(f"{where}: expected {count} numbers, got {text!r}") from None
    if values.size == 1 and count == 3:
        values = np.repeat(values, 3)
    if values.size != count or not np.all(np.isfinite(values)):
        raise RobotModelError(f"{where}: expected {count} finite numbers, got {text!r}")
    return values


def _origin(element, where: str) -> np.ndarray:
    T = np.eye(4)
    origin = element.find("origin")
    if origin is not None:
        T[:3, :3] = _rpy_matrix(_floats(origin.get("rpy"), 3, 0.0, f"{where} origin rpy"))
        T[:3, 3] = _floats(origin.get("xyz"), 3, 0.0, f"{where} origin xyz")
    return T


def _mesh_path(filename: str, urdf_path: Path, where: str) -> Path:
    if filename.startswith("package://"):
        raise RobotModelError(
            f"{where}: mesh {filename!r} uses a package:// URI; the run directory's URDFs must "
            "be self-contained (absolute mesh paths); regenerate the run with `sim generate`")
    if filename.startswith("file://"):
        filename = unquote(urlparse(filename).path)
    path = Path(filename)
    if not path.is_absolute():
        path = urdf_path.parent / path
    if not path.is_file():
        raise RobotModelError(f"{where}: mesh file {path} not found")
    return path


def _load_mesh(path: Path, scale: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on bad files
        raise RobotModelError(f"{where}: cannot read mesh {path} ({exc})") from None
    vertices = np.asarray(mesh.vertices, dtype=np.float64) * scale[None, :]
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if vertices.size == 0 or faces.size == 0:
        raise RobotModelError(f"{where}: mesh {path} has no triangles")
    return vertices, faces


def load_urdf_model(path: str | Path) -> UrdfModel:
    """Parse a placed robot's URDF (safe parser) into an :class:`UrdfModel`.

    Raises :class:`RobotModelError` naming the file, link or joint when it cannot be used.
    """
    from robots.urdf_io import parse_urdf_xml

    path = Path(path)
    root = parse_urdf_xml(path)

    links = {link.get("name"): link for link in root.findall("link")}
    joints_by_child: dict[str, _Joint] = {}
    for element in root.findall("joint"):
        name, kind = element.get("name"), element.get("type")
        where = f"{path}: joint {name!r}"
        if kind not in (*_MOVING_TYPES, "fixed"):
            raise RobotModelError(f"{where}: joint type {kind!r} is not supported")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise RobotModelError(f"{where}: missing <parent> or <child>")
        axis = _floats(element.find("axis").get("xyz") if element.find("axis") is not None
                       else None, 3, 0.0, f"{where} axis")
        if not axis.any():
            axis = np.array([1.0, 0.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        mimic_el = element.find("mimic")
        mimic = None
        if mimic_el is not None:
            mimic = (mimic_el.get("joint"), float(mimic_el.get("multiplier", 1.0)),
                     float(mimic_el.get("offset", 0.0)))
        joint = _Joint(name, kind, parent.get("link"), child.get("link"),
                       _origin(element, where), axis, mimic)
        if joint.child in joints_by_child:
            raise RobotModelError(f"{where}: link {joint.child!r} has two parent joints")
        joints_by_child[joint.child] = joint

    roots = [name for name in links if name not in joints_by_child]
    if len(roots) != 1:
        raise RobotModelError(f"{path}: expected one root link, found {roots}")
    root_link = roots[0]

    # Topological order (parents before children) and which links move with a joint.
    ordered: list[_Joint] = []
    moving = {root_link: False}
    frontier = [root_link]
    children: dict[str, list[_Joint]] = {}
    for joint in joints_by_child.values():
        children.setdefault(joint.parent, []).append(joint)
    while frontier:
        link = frontier.pop(0)
        for joint in children.get(link, []):
            ordered.append(joint)
            moving[joint.child] = moving[link] or joint.kind in _MOVING_TYPES
            frontier.append(joint.child)
    if len(ordered) != len(joints_by_child):
        raise RobotModelError(f"{path}: joints do not form one tree rooted at {root_link!r}")

    shapes: list[CollisionShape] = []
    for link_name, link in links.items():
        if not moving.get(link_name, False):
            continue  # rails, pedestals: part of the static cell, not of the robot's motion
        for index, collision in enumerate(link.findall("collision")):
            where = f"{path}: link {link_name!r} collision {index}"
            geometry = collision.find("geometry")
            if geometry is None or len(geometry) == 0:
                raise RobotModelError(f"{where}: missing <geometry>")
            shape = geometry[0]
            empty_v, empty_f = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
            if shape.tag == "mesh":
                mesh_path = _mesh_path(shape.get("filename", ""), path, where)
                scale = _floats(shape.get("scale"), 3, 1.0, f"{where} scale")
                vertices, faces = _load_mesh(mesh_path, scale, where)
                shapes.append(CollisionShape(link_name, "mesh", vertices, faces, np.zeros(0),
                                             _origin(collision, where),
                                             float(np.linalg.norm(vertices, axis=1).max())))
            elif shape.tag == "box":
                size = _floats(shape.get("size"), 3, 0.0, f"{where} box size")
                shapes.append(CollisionShape(link_name, "box", empty_v, empty_f, size,
                                             _origin(collision, where),
                                             float(np.linalg.norm(size) / 2)))
            elif shape.tag == "cylinder":
                size = np.array([float(shape.get("radius", 0)), float(shape.get("length", 0))])
                shapes.append(CollisionShape(link_name, "cylinder", empty_v, empty_f, size,
                                             _origin(collision, where),
                                             float(np.hypot(size[0], size[1] / 2))))
            elif shape.tag == "sphere":
                size = np.array([float(shape.get("radius", 0))])
                shapes.append(CollisionShape(link_name, "sphere", empty_v, empty_f, size,
                                             _origin(collision, where), float(size[0])))
            else:
                raise RobotModelError(f"{where}: geometry <{shape.tag}> is not supported")
    actuated = tuple(j.name for j in ordered if j.kind in _MOVING_TYPES and j.mimic is None)
    return UrdfModel(root.get("name", path.stem), path, root_link, actuated,
                     tuple(ordered), tuple(shapes))
