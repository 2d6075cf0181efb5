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


def _monotone_polyline(gen: np.random.Generator, counts: tuple[int, ...], n_waypoints: int,
                       detour: float) -> np.ndarray:
    """Cells (int64 (P, k)) of a random monotone polyline from the origin to the goal whose
    waypoints stay within ``detour`` x min(counts) cells of the straight start-goal line.
    Consecutive cells differ by 0 or 1 per axis: a valid schedule once its cells are free."""
    counts_arr = np.array(counts, dtype=np.float64)
    k = len(counts)
    t = np.sort(gen.uniform(0.0, 1.0, size=n_waypoints))
    off = gen.uniform(-detour, detour, size=(n_waypoints, k)) * counts_arr.min()
    off -= off.mean(axis=1, keepdims=True)  # push some robots ahead, hold others back
    way = np.clip(np.rint(t[:, None] * (counts_arr - 1) + off), 0, counts_arr - 1)
    way = np.maximum.accumulate(way, axis=0)
    pts = np.concatenate([np.zeros((1, k)), way, (counts_arr - 1)[None, :]])
    cells = []
    for p0, p1 in zip(pts[:-1], pts[1:], strict=True):
        m = int((p1 - p0).max()) + 1
        u = np.linspace(0.0, 1.0, m)[:, None]
        cells.append(np.rint(p0 + u * (p1 - p0)))
    return np.concatenate(cells).astype(np.int64)


def _blobs(gen: np.random.Generator, n1: int, n2: int, collision_fraction: float,
           blob_scale: float) -> np.ndarray:
    """Elliptical blobs added until ``collision_fraction`` of the cells collide."""
    side = min(n1, n2)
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
    return collision


def _clear(collision: np.ndarray, ii: np.ndarray, jj: np.ndarray, halfwidth: int) -> None:
    n1, n2 = collision.shape
    for di in range(-halfwidth, halfwidth + 1):
        for dj in range(-halfwidth, halfwidth + 1):
            collision[np.clip(ii + di, 0, n1 - 1), np.clip(jj + dj, 0, n2 - 1)] = False


def _check_fraction(fraction: float) -> None:
    if not 0.0 <= fraction < 0.95:
        raise ScheduleInputError(
            f"reallike: collision_fraction must be in [0, 0.95), got {fraction}"
        )


def reallike_matrix(
    rng: np.random.Generator | int,
    n1: int,
    n2: int,
    collision_fraction: float = 0.4,
    *,
    blob_scale: float = 0.12,
    corridor_halfwidth: int | None = None,
    n_waypoints: int = 6,
    detour: float = 0.04,
) -> np.ndarray:
    """A large "real-like" collision matrix ``bool (n1, n2)``: blobs and a guaranteed schedule.

    Like the source's 1761 x 1649 VNCK matrix: collisions come in large elliptical blobs
    (random centre, radii up to ``blob_scale`` times the matrix side, random orientation) added
    until ``collision_fraction`` of the cells collide (0.3-0.5 is typical of real cells), then
    a corridor of half-width ``corridor_halfwidth`` cells (default: 0.2 % of the side, at least
    1) is cleared along a random monotone polyline from start to goal whose waypoints stay
    within ``detour`` x the side of the diagonal, so a free schedule exists near the diagonal
    (as in real cells, where waiting resolves the conflicts) but usually needs waiting.
    Memory: only the output plus one blob's bounding box.
    """
    gen = _as_rng(rng)
    n1, n2 = int(n1), int(n2)
    if n1 < 2 or n2 < 2:
        raise ScheduleInputError(f"reallike_matrix: n1, n2 must be >= 2, got {n1}, {n2}")
    _check_fraction(collision_fraction)
    if corridor_halfwidth is None:
        corridor_halfwidth = max(1, round(0.002 * min(n1, n2)))
    collision = _blobs(gen, n1, n2, collision_fraction, blob_scale)
    cells = _monotone_polyline(gen, (n1, n2), n_waypoints, detour)
    _clear(collision, cells[:, 0], cells[:, 1], int(corridor_halfwidth))
    return collision


def reallike_pairs(
    rng: np.random.Generator | int,
    step_counts: tuple[int, ...],
    collision_fractions: dict[tuple[int, int], float],
    *,
    blob_scale: float = 0.12,
    corridor_halfwidth: int | None = None,
    n_waypoints: int = 6,
    detour: float = 0.04,
) -> dict[tuple[int, int], np.ndarray]:
    """Real-like pairwise matrices of k robots with a guaranteed joint schedule.

    Each pair (a, b) in ``collision_fractions`` gets blobs as in ``reallike_matrix``; then one
    random monotone k-D polyline (the joint schedule) is cleared in every pair's projection,
    so the coordination space as a whole (not only each pair) admits a schedule.
    """
    gen = _as_rng(rng)
    counts = tuple(int(n) for n in step_counts)
    if len(counts) < 2 or min(counts) < 2:
        raise ScheduleInputError(f"reallike_pairs: need >= 2 robots of >= 2 steps, got {counts}")
    if corridor_halfwidth is None:
        corridor_halfwidth = max(1, round(0.002 * min(counts)))
    pairs = {}
    for (a, b), fraction in sorted(collision_fractions.items()):
        _check_fraction(fraction)
        pairs[(a, b)] = _blobs(gen, counts[a], counts[b], fraction, blob_scale)
    cells = _monotone_polyline(gen, counts, n_waypoints, detour)
    for (a, b), m in pairs.items():
        _clear(m, cells[:, a], cells[:, b], int(corridor_halfwidth))
    return pairs
