"""Whether the programs always admit a schedule: finished units out of the others' way.

A sufficient condition for a collision-free schedule, checked with FCL on the planned joints:
running the units one after the other in robot order (unit r runs while the later units wait
at their first step and the earlier ones have finished) is free when

- the final (parked) pose of every unit is clear of every step of every other unit's program,
- the first pose of every unit is clear of every step of the programs of the units before it.

Then the optimal schedule exists too (the solver finds it; it is usually much shorter).
Steps are checked every ``stride`` steps with a ``clearance_m`` margin (above the collision
matrices' clearance, so that the skipped steps are covered at the units' speeds).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ClearanceConflict(NamedTuple):
    """Unit ``held`` at its ``where`` pose ("final" or "first") is hit by unit ``moving`` at
    its step ``step``: link ``link_moving`` of the moving unit touches ``link_held``."""

    held: str
    where: str
    moving: str
    step: int
    link_moving: str
    link_held: str

    def sentence(self) -> str:
        return (f"{self.held} at its {self.where} pose is hit by {self.moving} at its step "
                f"{self.step} ({self.link_moving} against {self.link_held})")


def _posed_bodies(unit, q: np.ndarray):
    """The unit's collision meshes at joints ``q (7,)``, as world-frame bodies."""
    from robots.kinematics import fk_links
    from robots.model import MeshBody

    T = fk_links(unit, q)
    out = []
    for link, T_link in zip(unit.collision_links, T, strict=True):
        v = link.vertices @ T_link[:3, :3].T + T_link[:3, 3]
        out.append(MeshBody(f"{unit.name}:{link.name}", v, link.faces))
    return tuple(out)


def clearance_conflicts(cell_model, programs, clearance_m: float = 0.02,
                        stride: int = 5) -> tuple[ClearanceConflict, ...]:
    """Every violation of the condition in the module docstring (empty: a schedule exists)."""
    from .collide import first_collision

    units = cell_model.units
    out = []
    for h, held in enumerate(units):
        for where, index in (("final", -1), ("first", 0)):
            bodies = _posed_bodies(held, programs[h].q[index])
            for m, moving in enumerate(units):
                if m == h or (where == "first" and m > h):
                    continue
                q = programs[m].q
                steps = np.unique(np.r_[np.arange(0, len(q), stride), len(q) - 1])
                hit = first_collision(moving, q, bodies, steps=steps,
                                      contact=np.zeros(len(q), dtype=bool),
                                      clearance_m=clearance_m, self_check=False)
                if hit is not None:
                    out.append(ClearanceConflict(held.name, where, moving.name, hit.step,
                                                 hit.mesh_a, hit.mesh_b.split(":", 1)[1]))
    return tuple(out)


def first_poses_touch(unit_a, q_a: np.ndarray, unit_b, q_b: np.ndarray,
                      clearance_m: float) -> bool:
    """Whether ``unit_a`` at joints ``q_a (7,)`` and ``unit_b`` at ``q_b (7,)`` come within
    ``clearance_m`` of each other (FCL, every collision mesh of both)."""
    from .collide import first_collision

    hit = first_collision(unit_b, q_b[None], _posed_bodies(unit_a, q_a),
                          steps=np.zeros(1, dtype=np.int64), contact=np.zeros(1, dtype=bool),
                          clearance_m=clearance_m, self_check=False)
    return hit is not None
