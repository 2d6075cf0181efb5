"""Program-level collision screening of one unit: self and against the static cell + part.

A thin wrapper over :mod:`robots.collision` (its box gaps and FCL predicate) for whole
trajectories: world boxes of every collision mesh at every checked step are computed at
once (numpy), and FCL's exact narrow phase runs only on the
(step, mesh, body) triples whose boxes come within the clearance. The rules of contact are
those of :mod:`robots.collision` (meshes on the same or neighbouring joints may touch; a
carriage may touch its own rail), plus the intended roller contact: during the steps flagged
``contact`` the head meshes named in ``contact_links`` may touch the bodies named in
``contact_bodies`` (the part and the mould it lies on).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from robots.kinematics import fk_links
from robots.model import MeshBody, UnitModel


class Hit(NamedTuple):
    """First collision found: program ``step``, the two mesh names."""

    step: int
    mesh_a: str
    mesh_b: str


def _link_boxes(unit: UnitModel, T_links: np.ndarray) -> np.ndarray:
    """World AABBs ``(S, L, 2, 3)`` of the unit's meshes posed by ``T_links (S, L, 4, 4)``."""
    from robots.collision import local_corners

    corners = np.stack([local_corners(b) for b in unit.collision_links])  # (L, 8, 3)
    world = np.einsum("slij,lkj->slki", T_links[:, :, :3, :3], corners)
    world += T_links[:, :, None, :3, 3]
    return np.stack([world.min(axis=2), world.max(axis=2)], axis=2)


def first_collision(
    unit: UnitModel,
    q: np.ndarray,
    bodies: tuple[MeshBody, ...],
    *,
    steps: np.ndarray,
    contact: np.ndarray,
    contact_links: frozenset[str] = frozenset(),
    contact_bodies: frozenset[str] = frozenset(),
    clearance_m: float = 0.0,
    self_check: bool = True,
) -> Hit | None:
    """First step among ``steps`` where the unit at ``q (T, 7)`` collides, or None.

    ``bodies`` are static meshes in the world frame; ``contact (T,)`` flags the steps where
    the roller contact is intended. Self pairs are checked at contact (clearance 0).
    """
    from robots.collision import allowed_self_pairs, box_gaps, meshes_closer_than

    steps = np.asarray(steps, dtype=np.int64)
    if len(steps) == 0:
        return None
    links = unit.collision_links
    T_links = fk_links(unit, q[steps])
    boxes = _link_boxes(unit, T_links)  # (S, L, 2, 3)
    eye = np.eye(4)
    candidates: list[tuple[int, int, int, int]] = []  # (step index, kind, i, j)
    if bodies:
        static_boxes = np.stack([
            np.stack([b.vertices.min(axis=0), b.vertices.max(axis=0)]) for b in bodies
        ])  # (B, 2, 3)
        gaps = box_gaps(boxes[:, :, None], static_boxes[None, None])  # (S, L, B)
        near = gaps <= clearance_m
        for bi, body in enumerate(bodies):
            for li, link in enumerate(links):
                if body.name == unit.rail_name and unit.chain.mesh_frame[li] == 0:
                    near[:, li, bi] = False
                elif link.name in contact_links and body.name in contact_bodies:
                    near[:, li, bi] &= ~contact[steps]
        for s, li, bi in zip(*np.nonzero(near), strict=True):
            candidates.append((int(s), 0, int(li), int(bi)))
    if self_check:
        allowed = allowed_self_pairs(unit)
        pairs = [(i, j) for i in range(len(links)) for j in range(i + 1, len(links))
                 if (i, j) not in allowed]
        if pairs:
            ii = np.array([p[0] for p in pairs])
            jj = np.array([p[1] for p in pairs])
            overl = box_gaps(boxes[:, ii], boxes[:, jj]) <= 0.0  # (S, P)
            for s, p in zip(*np.nonzero(overl), strict=True):
                candidates.append((int(s), 1, int(ii[p]), int(jj[p])))
    candidates.sort()
    for s, kind, i, j in candidates:
        if kind == 0:
            if meshes_closer_than(links[i], T_links[s, i], bodies[j], eye, clearance_m):
                return Hit(int(steps[s]), links[i].name, bodies[j].name)
        elif meshes_closer_than(links[i], T_links[s, i], links[j], T_links[s, j], 0.0):
            return Hit(int(steps[s]), links[i].name, links[j].name)
    return None
