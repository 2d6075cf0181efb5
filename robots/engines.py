"""Thin adapters that load a unit's composed URDF into each engine (one function per engine).

- :func:`load_pybullet`: a DIRECT PyBullet client with the unit (visual shapes ignored).
- :func:`load_yourdfpy`: a ``yourdfpy.URDF`` with its scene graph (no meshes loaded).
- :func:`load_rerun_tree`: ``rerun.urdf.UrdfTree`` (Rerun's own URDF importer).
All read the same file, ``unit.urdf_path``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import RobotModelError
from .model import UnitModel


class PyBulletUnit(NamedTuple):
    """A unit loaded in a PyBullet client: the client id, body id, joint and link indices."""

    client: int
    body: int
    joint_index: tuple[int, ...]  # PyBullet joint index of each of the unit's 7 joints
    tcp_index: int  # PyBullet link index of the TCP link

    def set_q(self, q) -> None:
        """Set the 7 joint positions (no physics step)."""
        import pybullet as pb

        for j, v in zip(self.joint_index, np.asarray(q, dtype=float)):
            pb.resetJointState(self.body, j, float(v), physicsClientId=self.client)

    def link_pose(self, link_index: int) -> np.ndarray:
        """World pose (4, 4) of a PyBullet link frame (the URDF link frame)."""
        import pybullet as pb

        state = pb.getLinkState(self.body, link_index, computeForwardKinematics=True,
                                physicsClientId=self.client)
        T = np.eye(4)
        T[:3, :3] = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        T[:3, 3] = state[4]
        return T

    def link_indices(self) -> dict[str, int]:
        """URDF link name -> PyBullet link index (the root is -1)."""
        import pybullet as pb

        out = {}
        for j in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, j, physicsClientId=self.client)
            out[info[12].decode()] = j
        return out


def load_pybullet(unit: UnitModel, client: int | None = None) -> PyBulletUnit:
    """Load ``unit`` into PyBullet (a new DIRECT client unless ``client`` is given)."""
    import pybullet as pb

    if client is None:
        client = pb.connect(pb.DIRECT)
    flags = pb.URDF_IGNORE_VISUAL_SHAPES
    try:
        body = pb.loadURDF(str(unit.urdf_path), useFixedBase=True, flags=flags,
                           physicsClientId=client)
    except pb.error as exc:
        raise RobotModelError(f"unit {unit.name!r}: PyBullet cannot load {unit.urdf_path} "
                              f"({exc})") from None
    by_name, links = {}, {}
    for j in range(pb.getNumJoints(body, physicsClientId=client)):
        info = pb.getJointInfo(body, j, physicsClientId=client)
        by_name[info[1].decode()] = j
        links[info[12].decode()] = j
    missing = [n for n in unit.joint_names if n not in by_name]
    if missing or unit.tcp_link not in links:
        raise RobotModelError(f"unit {unit.name!r}: PyBullet model of {unit.urdf_path} lacks "
                              f"joints {missing} or link {unit.tcp_link!r}")
    return PyBulletUnit(client, body, tuple(by_name[n] for n in unit.joint_names),
                        links[unit.tcp_link])


def load_yourdfpy(unit: UnitModel):
    """``yourdfpy.URDF`` of the unit with a scene graph (meshes not loaded)."""
    import yourdfpy

    try:
        return yourdfpy.URDF.load(str(unit.urdf_path), build_scene_graph=True,
                                  load_meshes=False, build_collision_scene_graph=False)
    except (ValueError, OSError) as exc:
        raise RobotModelError(f"unit {unit.name!r}: yourdfpy cannot load {unit.urdf_path} "
                              f"({exc})") from None


def load_rerun_tree(unit: UnitModel, entity_path_prefix: str | None = None):
    """``rerun.urdf.UrdfTree`` of the unit (Rerun's URDF importer)."""
    import rerun as rr

    try:
        return rr.urdf.UrdfTree.from_file_path(unit.urdf_path,
                                               entity_path_prefix=entity_path_prefix)
    except Exception as exc:  # noqa: BLE001 - rerun raises plain exceptions from Rust
        raise RobotModelError(f"unit {unit.name!r}: Rerun cannot load {unit.urdf_path} "
                              f"({exc})") from None
