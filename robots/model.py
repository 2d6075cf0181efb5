"""The built cell as plain arrays: meshes, units (kinematic chain + collision meshes), cell."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .config import CellConfig, UnitConfig


def _frozen(a, dtype) -> np.ndarray:
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MeshBody:
    """A rigid triangle mesh: ``vertices (V, 3) float64`` [m] in its frame, ``faces (F, 3)``.

    For a unit's collision link the frame is the mesh frame whose world pose
    :func:`robots.fk_links` returns; for a static body it is the world frame. ``link`` names
    the URDF link a collision mesh belongs to ("" for static bodies).
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    link: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", _frozen(self.vertices, np.float64))
        object.__setattr__(self, "faces", _frozen(self.faces, np.int64))
        if self.vertices.ndim != 2 or self.vertices.shape[1] != 3:
            raise ValueError(f"mesh {self.name!r}: vertices must be (V, 3), got "
                             f"{self.vertices.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"mesh {self.name!r}: faces must be (F, 3), got {self.faces.shape}")
        if self.faces.size and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices)):
            raise ValueError(f"mesh {self.name!r}: face indices out of range")

    def transformed(self, T: np.ndarray, name: str | None = None) -> MeshBody:
        """This mesh with vertices mapped by the pose ``T (4, 4)``."""
        v = self.vertices @ T[:3, :3].T + T[:3, 3]
        return MeshBody(self.name if name is None else name, v, self.faces, self.link)


class KinematicChain(NamedTuple):
    """A serial chain of 7 actuated joints, read from the composed URDF.

    Frame ``k`` (0..6) is the child frame of actuated joint ``k``; frame -1 is the world.
    ``F_k = F_{k-1} @ T_prev_joint[k] @ motion_k(q_k)``. Collision mesh ``m`` sits at
    ``F_{mesh_frame[m]} @ T_frame_mesh[m]``, the TCP at ``F_{tcp_frame} @ T_frame_tcp``.
    """

    T_prev_joint: np.ndarray  # (7, 4, 4)
    axis: np.ndarray  # (7, 3) unit vectors in the joint frame
    is_prismatic: np.ndarray  # (7,) bool
    mesh_frame: np.ndarray  # (L,) int, -1..6
    T_frame_mesh: np.ndarray  # (L, 4, 4)
    tcp_frame: int
    T_frame_tcp: np.ndarray  # (4, 4)


@dataclass(frozen=True, eq=False)
class UnitModel:
    """One layup unit, placed in the world: its composed URDF and its kinematics as arrays.

    ``joint_names`` are ``[rail, j1..j6]``; ``lower, upper`` [m | rad], ``vel_limit``
    [m/s | rad/s], ``acc_limit`` [m/s^2 | rad/s^2] and ``home_q`` are ``(7,)``.
    ``collision_links`` are the unit's collision meshes in the order of
    :func:`robots.fk_links`.
    """

    name: str
    urdf_path: Path
    joint_names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    vel_limit: np.ndarray
    acc_limit: np.ndarray
    collision_links: tuple[MeshBody, ...]
    home_q: np.ndarray
    chain: KinematicChain
    config: UnitConfig
    rail_name: str
    tcp_link: str = "tcp"

    def __post_init__(self) -> None:
        for key in ("lower", "upper", "vel_limit", "acc_limit", "home_q"):
            object.__setattr__(self, key, _frozen(getattr(self, key), np.float64))

    @property
    def dof(self) -> int:
        """Number of joints (7)."""
        return len(self.joint_names)

    @property
    def collision_frames(self) -> np.ndarray:
        """``(L,)`` index of the actuated joint each collision mesh moves with (-1: world)."""
        return self.chain.mesh_frame


@dataclass(frozen=True, eq=False)
class CellModel:
    """The built cell: units in robot order and the static bodies (world frame)."""

    config: CellConfig
    units: tuple[UnitModel, ...]
    static_bodies: tuple[MeshBody, ...]
    workdir: Path

    def unit(self, name: str) -> UnitModel:
        """The unit called ``name``."""
        for u in self.units:
            if u.name == name:
                return u
        raise KeyError(f"no unit {name!r}; units: {[u.name for u in self.units]}")
