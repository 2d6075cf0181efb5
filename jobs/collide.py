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

import math
import weakref
from typing import NamedTuple

import numba
import numpy as np

from robots.kinematics import fk_links
from robots.model import MeshBody, UnitModel


class Hit(NamedTuple):
    """First collision found: program ``step``, the two mesh names."""

    step: int
    mesh_a: str
    mesh_b: str


def _local_boxes(unit: UnitModel) -> tuple[np.ndarray, np.ndarray]:
    """Centres and half extents ``(L, 3)`` of the unit's meshes' local bounding boxes."""
    centre = np.empty((len(unit.collision_links), 3))
    half = np.empty_like(centre)
    for k, body in enumerate(unit.collision_links):
        box = _local_box(body)
        centre[k] = 0.5 * (box[0] + box[1])
        half[k] = 0.5 * (box[1] - box[0])
    return centre, half


@numba.njit(cache=True)
def _world_boxes(T, centre, half, out):
    """``out (S, L, 2, 3)``: world AABBs of local boxes ``centre, half (L, 3)`` posed by
    ``T (S, L, 4, 4)``."""
    for s in range(T.shape[0]):
        for m in range(T.shape[1]):
            for i in range(3):
                c = T[s, m, i, 3]
                h = 0.0
                for j in range(3):
                    c += T[s, m, i, j] * centre[m, j]
                    h += abs(T[s, m, i, j]) * half[m, j]
                out[s, m, 0, i] = c - h
                out[s, m, 1, i] = c + h


@numba.njit(cache=True)
def _gap(a, b):
    """Euclidean gap between AABBs ``a, b (2, 3)`` (0 where they overlap)."""
    g2 = 0.0
    for i in range(3):
        d = max(0.0, a[0, i] - b[1, i], b[0, i] - a[1, i])
        g2 += d * d
    return math.sqrt(g2)


@numba.njit(cache=True)
def obb_apart(Ca, Ra, ha, Cb, Rb, hb, margin):
    """Whether oriented boxes (centres ``C (3,)``, axes the columns of ``R (3, 3)``, half
    extents ``h (3,)``) are more than ``margin`` apart along one of the 15 separating axes
    of the SAT (a sufficient condition for a distance above ``margin``; 1 nm slack against
    rounding)."""
    d0, d1, d2 = Cb[0] - Ca[0], Cb[1] - Ca[1], Cb[2] - Ca[2]
    for k in range(15):
        if k < 3:
            l0, l1, l2 = Ra[0, k], Ra[1, k], Ra[2, k]
        elif k < 6:
            l0, l1, l2 = Rb[0, k - 3], Rb[1, k - 3], Rb[2, k - 3]
        else:
            i, j = (k - 6) // 3, (k - 6) % 3
            a0, a1, a2 = Ra[0, i], Ra[1, i], Ra[2, i]
            b0, b1, b2 = Rb[0, j], Rb[1, j], Rb[2, j]
            l0, l1, l2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        norm = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        if norm < 1e-6:
            continue  # (nearly) parallel edges: covered by the face axes
        r = 0.0
        for m in range(3):
            r += ha[m] * abs(Ra[0, m] * l0 + Ra[1, m] * l1 + Ra[2, m] * l2)
            r += hb[m] * abs(Rb[0, m] * l0 + Rb[1, m] * l1 + Rb[2, m] * l2)
        if abs(d0 * l0 + d1 * l1 + d2 * l2) - r > (margin + 1e-9) * norm:
            return True
    return False


@numba.njit(cache=True)
def _rotation(T, s, m, R):
    """``R (3, 3) = T[s, m, :3, :3]`` (a C-contiguous copy)."""
    for i in range(3):
        for j in range(3):
            R[i, j] = T[s, m, i, j]


@numba.njit(cache=True)
def _grown(out):
    """``out (N, 4)`` copied into the first rows of a ``(2 N, 4)`` array."""
    bigger = np.empty((2 * out.shape[0], out.shape[1]), dtype=out.dtype)
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            bigger[i, j] = out[i, j]
    return bigger


@numba.njit(cache=True)
def _candidates(boxes, T, centre, half, static_boxes, rule, contact, clearance_m, ii, jj):
    """The (step index, kind, i, j) rows, in that sort order, that FCL must decide: kind 0
    mesh ``i`` within ``clearance_m`` of static body ``j`` (``rule (L, B)``: 0 checked, 1
    never, 2 only at steps where ``contact`` is False), kind 1 self pair ``(ii[p], jj[p])``
    in contact; both by world box gap (``boxes (S, L, 2, 3)``), then by the oriented local
    boxes (``centre, half (L, 3)`` posed by ``T (S, L, 4, 4)``), conservatively."""
    n_steps, n_links = boxes.shape[0], boxes.shape[1]
    # Scalar loops and C-contiguous scratch arrays only (no slices, array expressions or
    # np.concatenate): one specialisation of obb_apart, and a short compile on a fresh cache.
    n = 0
    out = np.empty((64, 4), dtype=np.int64)
    eye = np.zeros((3, 3))
    for k in range(3):
        eye[k, k] = 1.0
    ca = np.empty(3)
    cb = np.empty(3)
    hb = np.empty(3)
    Ra = np.empty((3, 3))
    Rb = np.empty((3, 3))
    for s in range(n_steps):
        for li in range(n_links):
            for bi in range(static_boxes.shape[0]):
                r = rule[li, bi]
                if r == 1 or (r == 2 and contact[s]):
                    continue
                if _gap(boxes[s, li], static_boxes[bi]) > clearance_m:
                    continue
                for k in range(3):
                    ca[k] = T[s, li, k, 3] + (T[s, li, k, 0] * centre[li, 0]
                                              + T[s, li, k, 1] * centre[li, 1]
                                              + T[s, li, k, 2] * centre[li, 2])
                    cb[k] = 0.5 * (static_boxes[bi, 0, k] + static_boxes[bi, 1, k])
                    hb[k] = 0.5 * (static_boxes[bi, 1, k] - static_boxes[bi, 0, k])
                _rotation(T, s, li, Ra)
                if obb_apart(ca, Ra, half[li], cb, eye, hb, clearance_m):
                    continue
                if n == out.shape[0]:
                    out = _grown(out)
                out[n, 0], out[n, 1], out[n, 2], out[n, 3] = s, 0, li, bi
                n += 1
        for p in range(ii.shape[0]):
            a, b = ii[p], jj[p]
            if _gap(boxes[s, a], boxes[s, b]) > 0.0:
                continue
            for k in range(3):
                ca[k] = T[s, a, k, 3] + (T[s, a, k, 0] * centre[a, 0]
                                         + T[s, a, k, 1] * centre[a, 1]
                                         + T[s, a, k, 2] * centre[a, 2])
                cb[k] = T[s, b, k, 3] + (T[s, b, k, 0] * centre[b, 0]
                                         + T[s, b, k, 1] * centre[b, 1]
                                         + T[s, b, k, 2] * centre[b, 2])
            _rotation(T, s, a, Ra)
            _rotation(T, s, b, Rb)
            if obb_apart(ca, Ra, half[a], cb, Rb, half[b], 0.0):
                continue
            if n == out.shape[0]:
                out = _grown(out)
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = s, 1, a, b
            n += 1
    return out[:n]


def _local_box(body: MeshBody) -> np.ndarray:
    """AABB ``(2, 3)`` of a body's vertices in its own frame (cached per body)."""
    box = _BOXES.get(body)
    if box is None:
        box = _BOXES[body] = np.stack([body.vertices.min(axis=0), body.vertices.max(axis=0)])
    return box


_BOXES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def collide_kernels() -> tuple:
    """The numba dispatchers that :func:`compile_collide_kernels` compiles."""
    return (_world_boxes, _candidates)


def compile_collide_kernels(unit: UnitModel) -> None:
    """Compile (or load from numba's disk cache) this module's kernels for exactly the
    argument types :func:`first_collision` passes for ``unit``, on zero steps."""
    centre, half = _local_boxes(unit)
    n_links = len(unit.collision_links)
    T_links = np.empty((0, n_links, 4, 4))
    boxes = np.empty((0, n_links, 2, 3))
    _world_boxes(T_links, centre, half, boxes)
    no_pairs = np.zeros(0, dtype=np.int64)
    _candidates(boxes, T_links, centre, half, np.zeros((1, 2, 3)),
                np.zeros((n_links, 1), dtype=np.int64), np.zeros(0, dtype=np.bool_), 0.0,
                no_pairs, no_pairs)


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
    from robots.collision import allowed_self_pairs, meshes_closer_than

    steps = np.asarray(steps, dtype=np.int64)
    if len(steps) == 0:
        return None
    links = unit.collision_links
    T_links = np.ascontiguousarray(fk_links(unit, q[steps]), dtype=np.float64)
    centre, half = _local_boxes(unit)
    boxes = np.empty((*T_links.shape[:2], 2, 3))  # (S, L, 2, 3)
    _world_boxes(T_links, centre, half, boxes)
    eye = np.eye(4)
    rule = np.ones((len(links), len(bodies)), dtype=np.int64)
    for bi, body in enumerate(bodies):
        for li, link in enumerate(links):
            if body.name == unit.rail_name and unit.chain.mesh_frame[li] == 0:
                rule[li, bi] = 1
            elif link.name in contact_links and body.name in contact_bodies:
                rule[li, bi] = 2
            else:
                rule[li, bi] = 0
    pairs = []
    if self_check:
        allowed = allowed_self_pairs(unit)
        pairs = [(i, j) for i in range(len(links)) for j in range(i + 1, len(links))
                 if (i, j) not in allowed]
    ii = np.array([p[0] for p in pairs], dtype=np.int64)
    jj = np.array([p[1] for p in pairs], dtype=np.int64)
    static_boxes = (np.stack([_local_box(b) for b in bodies]) if bodies
                    else np.zeros((0, 2, 3)))
    candidates = _candidates(boxes, T_links, centre, half, static_boxes, rule,
                             np.ascontiguousarray(contact[steps], dtype=np.bool_),
                             float(clearance_m), ii, jj)
    for s, kind, i, j in candidates.tolist():
        if kind == 0:
            if meshes_closer_than(links[i], T_links[s, i], bodies[j], eye, clearance_m):
                return Hit(int(steps[s]), links[i].name, bodies[j].name)
        elif meshes_closer_than(links[i], T_links[s, i], links[j], T_links[s, j], 0.0):
            return Hit(int(steps[s]), links[i].name, links[j].name)
    return None
