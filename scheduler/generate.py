"""Collision-matrix generators: the source's small random matrices and large real-like ones.

Both return ``bool (n1, n2)`` (True = collision) that always admit a collision-free schedule,
and are deterministic functions of the ``numpy.random.Generator`` handed in.
"""

from __future__ import annotations

import math

import numpy as np

from .dp import _cost_to_go_2d_kernel
from .errors import ScheduleInputError

# The source's clusters have 7 collision points; its text does not give their shape. We use the
# 3 x 3 block around the centre without its anti-diagonal corners: a compact blob that lies
# along the diagonal (where the fastest schedules run) and stays inside the matrix because
# the source draws the centres one cell away from every border.
CLUSTER_OFFSETS = np.array(
    [(0, 0), (-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, 1)], dtype=np.int64
)


def _as_rng(rng: np.random.Generator | int) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _feasible(collision: np.ndarray) -> bool:
    ones0 = np.ones(collision.shape[0], dtype=np.bool_)
    ones1 = np.ones(collision.shape[1], dtype=np.bool_)
    return bool(_cost_to_go_2d_kernel(collision, ones0, ones1)[0, 0] >= 0)


def source_random_matrix(
    rng: np.random.Generator | int,
    n1: int | None = None,
    n2: int | None = None,
    *,
    n_min: int = 30,
    n_max: int = 40,
    max_tries: int = 10_000,
) -> np.ndarray:
    """The source's random collision matrix ``bool (n1, n2)``, always with a free schedule.

    ``n1``, ``n2`` (steps of robots 0 and 1) are drawn uniformly from ``[n_min, n_max]`` when
    None. ``ceil((n1 + n2) / 5)`` clusters of 7 points (``CLUSTER_OFFSETS``) are centred at
    integers drawn uniformly from ``[n_max - n_k + 1, n_max - 2]`` per axis in the source's
    padded coordinates (the matrix zero-padded at top and left to ``n_max x n_max``), i.e.
    ``[1, n_k - 2]`` in matrix coordinates. Draws that leave no collision-free schedule (start
    or goal covered, or every path blocked) are rejected and redrawn, as the source requires.
    """
    gen = _as_rng(rng)
    if n1 is None:
        n1 = int(gen.integers(n_min, n_max + 1))
    if n2 is None:
        n2 = int(gen.integers(n_min, n_max + 1))
    n1, n2 = int(n1), int(n2)
    if n1 < 3 or n2 < 3:
        raise ScheduleInputError(f"source_random_matrix: n1, n2 must be >= 3, got {n1}, {n2}")
    n_pad = max(n_max, n1, n2)
    n_clusters = math.ceil((n1 + n2) / 5)
    for _ in range(max_tries):
        # centres in padded coordinates, then shifted back into the matrix
        ci = gen.integers(n_pad - n1 + 1, n_pad - 2 + 1, size=n_clusters) - (n_pad - n1)
        cj = gen.integers(n_pad - n2 + 1, n_pad - 2 + 1, size=n_clusters) - (n_pad - n2)
        collision = np.zeros((n1, n2), dtype=np.bool_)
        collision[
            (ci[:, None] + CLUSTER_OFFSETS[None, :, 0]).ravel(),
            (cj[:, None] + CLUSTER_OFFSETS[None, :, 1]).ravel(),
        ] = True
        if _feasible(collision):
            return collision
    raise ScheduleInputError(  # pragma: no cover - practically unreachable
        f"source_random_matrix: no feasible draw in {max_tries} tries for {n1} x {n2}"
    )


def _monotone_polyline(gen: np.random.Generator, n1: int, n2: int, n_waypoints: int) -> np.ndarray:
    """Cells (int64 (P, 2)) of a random monotone polyline from (0, 0) to (n1-1, n2-1)."""
    wi = np.sort(gen.integers(0, n1, size=n_waypoints))
    wj = np.sort(gen.integers(0, n2, size=n_waypoints))
    pts = np.concatenate([[[0, 0]], np.stack([wi, wj], axis=1), [[n1 - 1, n2 - 1]]])
    cells = []
    for (i0, j0), (i1, j1) in zip(pts[:-1], pts[1:], strict=True):
        m = int(max(i1 - i0, j1 - j0)) + 1
        t = np.linspace(0.0, 1.0, m)
        cells.append(np.stack([np.rint(i0 + t * (i1 - i0)), np.rint(j0 + t * (j1 - j0))], 1))
    return np.concatenate(cells).astype(np.int64)


def reallike_matrix(
    rng: np.random.Generator | int,
    n1: int,
    n2: int,
    collision_fraction: float = 0.4,
    *,
    blob_scale: float = 0.12,
    corridor_halfwidth: int | None = None,
    n_waypoints: int = 4,
) -> np.ndarray:
    """A large "real-like" collision matrix ``bool (n1, n2)``: blobs and a guaranteed schedule.

    Like the source's 1761 x 1649 VNCK matrix: collisions come in large elliptical blobs
    (random centre, radii up to ``blob_scale`` times the matrix side, random orientation) added
    until ``collision_fraction`` of the cells collide (0.3-0.5 is typical of real cells), then
    a corridor of half-width ``corridor_halfwidth`` cells (default: 0.2 % of the side, at least
    1) is cleared along a random monotone polyline from start to goal, so a free schedule
    exists but usually needs waiting. Memory: only the output plus one blob's bounding box.
    """
    gen = _as_rng(rng)
    n1, n2 = int(n1), int(n2)
    if n1 < 2 or n2 < 2:
        raise ScheduleInputError(f"reallike_matrix: n1, n2 must be >= 2, got {n1}, {n2}")
    if not 0.0 <= collision_fraction < 0.95:
        raise ScheduleInputError(
            f"reallike_matrix: collision_fraction must be in [0, 0.95), got {collision_fraction}"
        )
    side = min(n1, n2)
    if corridor_halfwidth is None:
        corridor_halfwidth = max(1, round(0.002 * side))
    collision = np.zeros((n1, n2), dtype=np.bool_)
    target = int(collision_fraction * n1 * n2)
    covered = 0
    while covered < target:
        ci, cj = gen.uniform(0, n1), gen.uniform(0, n2)
        ra = gen.uniform(0.15, 1.0) * blob_scale * side
        rb = gen.uniform(0.3, 1.0) * ra
        theta = gen.uniform(0, np.pi)
        reach = ra + 1.0
        i0, i1 = max(0, int(ci - reach)), min(n1, int(ci + reach) + 1)
        j0, j1 = max(0, int(cj - reach)), min(n2, int(cj + reach) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        di = (np.arange(i0, i1, dtype=np.float32) - np.float32(ci))[:, None]
        dj = (np.arange(j0, j1, dtype=np.float32) - np.float32(cj))[None, :]
        c, s = np.float32(np.cos(theta)), np.float32(np.sin(theta))
        u = (di * c + dj * s) / np.float32(ra)
        v = (dj * c - di * s) / np.float32(rb)
        inside = u * u + v * v <= 1.0
        box = collision[i0:i1, j0:j1]
        before = int(np.count_nonzero(box))
        box |= inside
        covered += int(np.count_nonzero(box)) - before
    cells = _monotone_polyline(gen, n1, n2, n_waypoints)
    w = int(corridor_halfwidth)
    for di in range(-w, w + 1):
        for dj in range(-w, w + 1):
            ii = np.clip(cells[:, 0] + di, 0, n1 - 1)
            jj = np.clip(cells[:, 1] + dj, 0, n2 - 1)
            collision[ii, jj] = False
    return collision
