"""The automated-fibre-placement (AFP) head: real geometry built with trimesh.

All parts are given in the head frame, which is the arm's flange frame (``tool0``: ``z`` out of
the flange). With the default :class:`~robots.config.HeadConfig` (sized for a UR10):

- ``afp_head``: head body 0.14 x 0.12 x 0.20 m on the flange axis plus a 0.08 x 0.09 x 0.06 m
  nose that carries the roller (z from 0 to 0.26 m);
- ``afp_creel``: creel / feed housing, a drum of 0.12 m diameter and 0.14 m width (axis along
  ``y``) on the ``-x`` side, upstream of the layup direction;
- ``afp_roller``: compaction roller, 0.035 m radius, 0.08 m wide, axis along ``y``, centred at
  the nose tip;
- the TCP at the roller's contact line, 0.295 m along ``z``: ``z`` is the compaction direction
  (into the part), ``x`` the layup direction, ``y`` the roller axis.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import trimesh

from .config import HeadConfig


class HeadPart(NamedTuple):
    """One rigid part of the head: its name, mesh (head frame) and display colour (RGBA)."""

    name: str
    mesh: trimesh.Trimesh
    rgba: tuple[float, float, float, float]


def _box(size, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=size, transform=trimesh.transformations.translation_matrix(
        centre))


def _cylinder_along_y(radius: float, length: float, centre, sections: int = 32) -> trimesh.Trimesh:
    T = trimesh.transformations.rotation_matrix(np.pi / 2, [1.0, 0.0, 0.0])
    T[:3, 3] = centre
    return trimesh.creation.cylinder(radius=radius, height=length, sections=sections, transform=T)


def head_parts(head: HeadConfig) -> tuple[HeadPart, ...]:
    """The head's rigid parts as watertight meshes in the flange frame [m]."""
    bx, _, bz = head.body_size_m
    _, _, nz = head.nose_size_m
    body = trimesh.boolean.union([_box(head.body_size_m, (0.0, 0.0, bz / 2)),
                                  _box(head.nose_size_m, (0.0, 0.0, bz + nz / 2))],
                                 engine="manifold")
    cx, cy, cz = head.creel_size_m
    creel = _cylinder_along_y(min(cx, cz) / 2, cy, (-bx / 2 - cx / 2, 0.0, bz / 2))
    roller = _cylinder_along_y(head.roller_radius_m, head.roller_width_m, (0.0, 0.0, bz + nz))
    return (
        HeadPart("afp_head", body, (0.85, 0.55, 0.10, 1.0)),
        HeadPart("afp_creel", creel, (0.25, 0.25, 0.28, 1.0)),
        HeadPart("afp_roller", roller, (0.75, 0.75, 0.75, 1.0)),
    )


def T_flange_tcp(head: HeadConfig) -> np.ndarray:
    """TCP pose (4, 4) in the flange frame: on the roller contact line, same axes."""
    T = np.eye(4)
    T[2, 3] = head.length_m
    return T
