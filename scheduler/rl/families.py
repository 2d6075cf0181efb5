"""Matrix families: what the 40 x 40 agent trains on, and held-out families it never sees.

A policy that learned the source's one 7-cell stencil has not learned collision control, so
``dqn`` trains on a *family* of generators (:class:`TrainingFamilies`) that varies

* cluster shapes: random connected shapes of 3-15 cells, ellipses, bars along either axis;
* density: from the source's level (``7 ceil((n1+n2)/5) / (n1 n2)``) up to 50 % of the cells
  (a quarter of the matrices near the source's level, up to twice it: open matrices where
  the schedules run long between a few obstacles and every step counts);
* sizes: n1, n2 uniform in [30, 40];
* whether the diagonal (pure parallel) schedule is blocked (half of the matrices each way),

and is scored on held-out families (:data:`HELDOUT_FAMILIES`, fixed seeds) made by other
generators:

* ``random-walk-7``: the source's count of 7-cell clusters at the source's centres, each a
  random walk (the source says only that clusters have 7 points, not their shape);
* ``geometry-windows``: 30-40 windows cut from true geometry collision matrices (FCL, from
  ``sim generate`` runs), OR-pooled by a random factor first (a block collides when any of its
  cells does, so a schedule of the pooled matrix is one of the original);
* ``detour-walls``: long walls across 55-90 % of a side with one gap at alternating ends
  (serpentine detours far longer than any training bar), plus a few small clusters.

Every generator returns ``bool (n1, n2)`` (True = collision) with a collision-free schedule
and is a deterministic function of the ``numpy.random.Generator`` handed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.files import load_npz

from .errors import MatrixDatasetError

#: seed of every held-out family (stream ``[HELDOUT_SEED, k]`` for the k-th family)
HELDOUT_SEED = 20261215
#: true geometry collision matrices (``sim generate`` runs, bit-packed), the source of
#: ``geometry-windows`` and of the ``dqn-local`` held-out set
GEOMETRY_FILE = Path(__file__).resolve().parent / "data" / "geometry_matrices.npz"
_NEIGHBOURS = np.array([(1, 0), (-1, 0), (0, 1), (0, -1)], dtype=np.int64)
SHAPES = ("random", "ellipse", "bar0", "bar1")


def feasible(collision: np.ndarray) -> bool:
    """True when a monotone collision-free schedule exists (exact DP)."""
    from scheduler.generate import _feasible

    return _feasible(np.ascontiguousarray(collision, dtype=np.bool_))


def diagonal_cells(n1: int, n2: int) -> tuple[np.ndarray, np.ndarray]:
    """Cells of the pure parallel schedule (both robots run; the shorter one then waits)."""
    t = np.arange(max(n1, n2))
    return np.minimum(t, n1 - 1), np.minimum(t, n2 - 1)


def diagonal_blocked(collision: np.ndarray) -> bool:
    ii, jj = diagonal_cells(*collision.shape)
    return bool(collision[ii, jj].any())


def source_density(n1: int, n2: int) -> float:
    """The source's nominal collision share: ``ceil((n1+n2)/5)`` clusters of 7 cells."""
    return 7 * math.ceil((n1 + n2) / 5) / (n1 * n2)


def random_connected_shape(rng: np.random.Generator, size: int) -> np.ndarray:
    """``int64 (size, 2)`` offsets of a random 4-connected shape grown from (0, 0)."""
    cells = [(0, 0)]
    seen = {(0, 0)}
    while len(cells) < size:
        i, j = cells[int(rng.integers(len(cells)))]
        di, dj = _NEIGHBOURS[int(rng.integers(4))]
        c = (i + int(di), j + int(dj))
        if c not in seen:
            seen.add(c)
            cells.append(c)
    return np.array(cells, dtype=np.int64)


def random_walk_shape(rng: np.random.Generator, size: int = 7) -> np.ndarray:
    """``int64 (size, 2)``: the distinct cells of a 4-neighbour random walk from (0, 0)."""
    pos = (0, 0)
    cells = [pos]
    seen = {pos}
    while len(cells) < size:
        di, dj = _NEIGHBOURS[int(rng.integers(4))]
        pos = (pos[0] + int(di), pos[1] + int(dj))
        if pos not in seen:
            seen.add(pos)
            cells.append(pos)
    return np.array(cells, dtype=np.int64)


def ellipse_shape(rng: np.random.Generator) -> np.ndarray:
    """Offsets of a random rotated ellipse (semi-axes 1-6 cells)."""
    ra = rng.uniform(1.0, 6.0)
    rb = rng.uniform(0.6, 1.0) * ra if rng.random() < 0.5 else rng.uniform(0.5, ra)
    th = rng.uniform(0.0, math.pi)
    r = int(math.ceil(ra))
    di, dj = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
    u = (di * math.cos(th) + dj * math.sin(th)) / ra
    v = (dj * math.cos(th) - di * math.sin(th)) / rb
    inside = u * u + v * v <= 1.0
    return np.stack([di[inside], dj[inside]], axis=1).astype(np.int64)


def bar_shape(rng: np.random.Generator, axis: int, length: tuple[int, int] = (3, 15)) -> np.ndarray:
    """Offsets of a straight bar along ``axis`` (length 3-15 cells, 1-2 cells thick)."""
    n = int(rng.integers(length[0], length[1] + 1))
    w = int(rng.integers(1, 3))
    a, b = np.meshgrid(np.arange(n) - n // 2, np.arange(w), indexing="ij")
    cells = np.stack([a.ravel(), b.ravel()], axis=1)
    return (cells if axis == 0 else cells[:, ::-1]).astype(np.int64)


def _stamp(shape: tuple[int, int], centre: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    cells = centre[None, :] + offsets
    keep = (cells[:, 0] >= 0) & (cells[:, 0] < shape[0]) & (cells[:, 1] >= 0) & (
        cells[:, 1] < shape[1])
    mask = np.zeros(shape, dtype=np.bool_)
    mask[cells[keep, 0], cells[keep, 1]] = True
    return mask


@dataclass(frozen=True)
class TrainingFamilies:
    """The training generator family (module docstring): shapes x density x size x diagonal.

    Clusters are added one at a time at uniform centres and kept only while a schedule still
    exists (so feasibility holds by construction, even at 50 % density), until the drawn density
    is reached or ``max_tries`` clusters were tried. The density is drawn uniformly between the
    source's level and ``density_max``, or with probability ``sparse_share`` between the
    source's level and twice it. With ``blocked_share`` of the matrices the
    diagonal schedule must be blocked (clusters are then centred on it until it is), otherwise no
    cluster may touch it.
    """

    n_min: int = 30
    n_max: int = 40
    density_max: float = 0.5
    blocked_share: float = 0.5
    sparse_share: float = 0.25
    shapes: tuple[str, ...] = SHAPES
    max_tries: int = 600

    def cluster(self, rng: np.random.Generator, kind: str) -> np.ndarray:
        if kind == "random":
            return random_connected_shape(rng, int(rng.integers(3, 16)))
        if kind == "ellipse":
            return ellipse_shape(rng)
        if kind in ("bar0", "bar1"):
            return bar_shape(rng, int(kind[-1]))
        raise MatrixDatasetError(f"TrainingFamilies: unknown cluster shape {kind!r} "
                                 f"(choose from {SHAPES})")

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        n1 = int(rng.integers(self.n_min, self.n_max + 1))
        n2 = int(rng.integers(self.n_min, self.n_max + 1))
        lo = min(source_density(n1, n2), self.density_max)
        hi = min(2 * lo, self.density_max) if rng.random() < self.sparse_share \
            else self.density_max
        target = rng.uniform(lo, hi)
        blocked = rng.random() < self.blocked_share
        # a per-matrix shape mix, so some matrices are all bars, some all blobs, most mixed
        weights = rng.dirichlet(np.full(len(self.shapes), 0.7))
        diag = np.zeros((n1, n2), dtype=np.bool_)
        di, dj = diagonal_cells(n1, n2)
        diag[di, dj] = True
        collision = np.zeros((n1, n2), dtype=np.bool_)
        goal_cells = np.zeros_like(collision)
        goal_cells[0, 0] = goal_cells[-1, -1] = True
        count = 0
        for _ in range(self.max_tries):
            need_block = blocked and not (collision & diag).any()
            if count >= target * n1 * n2 and not need_block:
                break
            kind = self.shapes[int(rng.choice(len(self.shapes), p=weights))]
            if need_block and rng.random() < 0.5:
                k = int(rng.integers(1, len(di) - 1))
                centre = np.array([di[k], dj[k]])
            else:
                centre = np.array([rng.integers(n1), rng.integers(n2)])
            mask = _stamp((n1, n2), centre, self.cluster(rng, kind))
            if (mask & goal_cells).any() or (not blocked and (mask & diag).any()):
                continue
            new = collision | mask
            if feasible(new):
                collision = new
                count = int(collision.sum())
        if blocked and not diagonal_blocked(collision):  # pragma: no cover - rare: redraw
            return self.draw(rng)
        return collision


def random_walk_clusters(rng: np.random.Generator, n_min: int = 30, n_max: int = 40,
                         cluster_size: int = 7, max_tries: int = 10_000) -> np.ndarray:
    """Held-out ``random-walk-7``: the source's generator with random-walk cluster shapes.

    n1, n2 uniform in ``[n_min, n_max]``, ``ceil((n1+n2)/5)`` clusters of ``cluster_size`` cells
    centred uniformly in ``[1, n_k - 2]`` per axis (the source's centres), each the distinct
    cells of a random walk (clipped to the matrix); infeasible draws are redrawn.
    """
    n1 = int(rng.integers(n_min, n_max + 1))
    n2 = int(rng.integers(n_min, n_max + 1))
    k = math.ceil((n1 + n2) / 5)
    for _ in range(max_tries):
        collision = np.zeros((n1, n2), dtype=np.bool_)
        for _ in range(k):
            centre = np.array([rng.integers(1, n1 - 1), rng.integers(1, n2 - 1)])
            collision |= _stamp((n1, n2), centre, random_walk_shape(rng, cluster_size))
        if not collision[0, 0] and not collision[-1, -1] and feasible(collision):
            return collision
    raise MatrixDatasetError("random_walk_clusters: no feasible draw")  # pragma: no cover


def detour_walls(rng: np.random.Generator, n_min: int = 30, n_max: int = 40,
                 max_tries: int = 10_000) -> np.ndarray:
    """Held-out ``detour-walls``: 2-4 long walls with one gap each at alternating ends.

    Each wall runs along one axis (drawn per matrix) over 55-90 % of the other side from one
    border, 1-2 cells thick, at evenly spaced positions; consecutive walls leave their gap at
    opposite ends, so the schedule must zig-zag. A few 3-9-cell random clusters are added;
    infeasible draws are redrawn.
    """
    n1 = int(rng.integers(n_min, n_max + 1))
    n2 = int(rng.integers(n_min, n_max + 1))
    for _ in range(max_tries):
        collision = np.zeros((n1, n2), dtype=np.bool_)
        axis = int(rng.integers(2))  # walls are rows (axis 0 fixed) or columns
        walls = int(rng.integers(2, 5))
        along, across = (n1, n2) if axis == 0 else (n2, n1)
        at = np.linspace(0, along, walls + 2)[1:-1] + rng.uniform(-2, 2, size=walls)
        side = int(rng.integers(2))
        for w, pos in enumerate(at):
            p0 = int(np.clip(round(pos), 2, along - 3))
            thick = int(rng.integers(1, 3))
            length = int(rng.uniform(0.55, 0.9) * across)
            lo, hi = (0, length) if (side + w) % 2 == 0 else (across - length, across)
            if axis == 0:
                collision[p0:p0 + thick, lo:hi] = True
            else:
                collision[lo:hi, p0:p0 + thick] = True
        for _ in range(int(rng.integers(2, 7))):
            centre = np.array([rng.integers(n1), rng.integers(n2)])
            shape = random_connected_shape(rng, int(rng.integers(3, 10)))
            collision |= _stamp((n1, n2), centre, shape)
        collision[0, 0] = collision[-1, -1] = False
        if feasible(collision):
            return collision
    raise MatrixDatasetError("detour_walls: no feasible draw")  # pragma: no cover


def or_pool(collision: np.ndarray, factor: int) -> np.ndarray:
    """``bool (ceil(n1/f), ceil(n2/f))``: a block collides when any of its cells collides."""
    f = int(factor)
    if f <= 1:
        return np.asarray(collision, dtype=np.bool_)
    n1, n2 = collision.shape
    p1, p2 = -n1 % f, -n2 % f
    c = np.pad(np.asarray(collision, dtype=np.bool_), ((0, p1), (0, p2)), mode="edge")
    return c.reshape(c.shape[0] // f, f, c.shape[1] // f, f).any(axis=(1, 3))


def geometry_window(rng: np.random.Generator, sources: Sequence[np.ndarray], n_min: int = 30,
                    n_max: int = 40, min_fraction: float = 0.04, max_tries: int = 2000
                    ) -> np.ndarray:
    """Held-out ``geometry-windows``: a 30-40 window of an OR-pooled true geometry matrix.

    A source matrix is drawn uniformly, OR-pooled by a factor log-uniform in
    ``[1, min(side) / 40]``, and a window of n1 x n2 (uniform in ``[n_min, n_max]``) is placed
    uniformly; it is kept when it has a schedule of its own, at least ``min_fraction`` collision
    cells and a blocked diagonal (windows the pure parallel schedule crosses are trivial).
    """
    for _ in range(max_tries):
        src = sources[int(rng.integers(len(sources)))]
        f_max = max(1.0, min(src.shape) / n_max)
        f = max(1, int(round(math.exp(rng.uniform(0.0, math.log(f_max))))))
        p1, p2 = -(-src.shape[0] // f), -(-src.shape[1] // f)  # pooled shape
        n1 = int(rng.integers(n_min, n_max + 1))
        n2 = int(rng.integers(n_min, n_max + 1))
        if p1 < n1 or p2 < n2:
            continue
        a = int(rng.integers(p1 - n1 + 1))
        b = int(rng.integers(p2 - n2 + 1))
        # pool only the window's region (a block collides when any of its cells does)
        w = np.zeros((n1, n2), dtype=np.bool_)
        region = or_pool(src[a * f:(a + n1) * f, b * f:(b + n2) * f], f)
        w[: region.shape[0], : region.shape[1]] = region
        if w[0, 0] or w[-1, -1] or w.mean() < min_fraction or not diagonal_blocked(w):
            continue
        if feasible(w):
            return w
    raise MatrixDatasetError("geometry_window: no usable window in the source matrices; "
                             "they hold too few collisions")


def load_geometry_matrices(path: str | Path = GEOMETRY_FILE) -> dict[str, np.ndarray]:
    """The shipped true geometry matrices ``{name: bool (n1, n2)}`` (bit-packed on disk)."""
    arrays = load_npz(path)
    out = {}
    for key in sorted(k for k in arrays if k.endswith("__bits")):
        name = key[: -len("__bits")]
        shape = tuple(int(v) for v in arrays[name + "__shape"])
        if len(shape) != 2:
            raise MatrixDatasetError(f"{path}:{name}: shape {shape} is not 2-D")
        bits = np.unpackbits(arrays[key], count=shape[0] * shape[1])
        out[name] = bits.reshape(shape).astype(np.bool_)
    if not out:
        raise MatrixDatasetError(f"{path}: holds no matrices")
    return out


def pack_geometry_matrices(matrices: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Arrays for :func:`robots.files.atomic_save_npz` (the inverse of the loader)."""
    out = {}
    for name, matrix in matrices.items():
        m = np.asarray(matrix, dtype=np.bool_)
        out[name + "__bits"] = np.packbits(m.ravel())
        out[name + "__shape"] = np.array(m.shape, dtype=np.int64)
    return out


@dataclass(frozen=True)
class HeldOutFamily:
    """A held-out family: ``name``, a draw function and its seed stream index."""

    name: str
    index: int
    description: str

    def matrices(self, count: int, seed: int = HELDOUT_SEED) -> list[np.ndarray]:
        """The first ``count`` matrices of the family's fixed stream ``[seed, index]``."""
        rng = np.random.default_rng([seed, self.index])
        if self.name == "random-walk-7":
            return [random_walk_clusters(rng) for _ in range(count)]
        if self.name == "detour-walls":
            return [detour_walls(rng) for _ in range(count)]
        if self.name == "geometry-windows":
            sources = list(load_geometry_matrices().values())
            return [geometry_window(rng, sources) for _ in range(count)]
        raise MatrixDatasetError(f"unknown held-out family {self.name!r}")  # pragma: no cover


HELDOUT_FAMILIES: tuple[HeldOutFamily, ...] = (
    HeldOutFamily("random-walk-7", 1, "source count of 7-cell random-walk clusters"),
    HeldOutFamily("geometry-windows", 2, "30-40 windows of OR-pooled FCL geometry matrices"),
    HeldOutFamily("detour-walls", 3, "long walls with alternating gaps (serpentine detours)"),
)


def heldout_family(name: str) -> HeldOutFamily:
    for fam in HELDOUT_FAMILIES:
        if fam.name == name:
            return fam
    raise MatrixDatasetError(f"unknown held-out family {name!r}; choose from "
                             f"{[f.name for f in HELDOUT_FAMILIES]}")


def geometry_large_matrices(count: int, seed: int = HELDOUT_SEED, sizes: tuple[int, int] = (
        1000, 5000)) -> list[np.ndarray]:
    """Held-out ``dqn-local`` set: true geometry matrices and windows of them, sides in ``sizes``.

    Each is a window (sides uniform in ``sizes``, clipped to the matrix) of a shipped geometry
    matrix between two cells of its optimal schedule, so it has a schedule; whole matrices
    within ``sizes`` come first.
    """
    from scheduler import cost_to_go_2d
    from scheduler.rl.expert import greedy_expert_path
    from scheduler.rl.rewards import optimal_action_mask

    rng = np.random.default_rng([seed, 9])
    sources = list(load_geometry_matrices().values())
    out = [m for m in sources if sizes[0] <= min(m.shape) and max(m.shape) <= sizes[1]]
    paths = [greedy_expert_path(c, optimal_action_mask(c)) for c in map(cost_to_go_2d, sources)]
    while len(out) < count:
        k = int(rng.integers(len(sources)))
        m, path = sources[k], paths[k]
        if min(m.shape) < sizes[0]:
            continue
        side = int(rng.integers(sizes[0], min(sizes[1], max(m.shape)) + 1))
        a = int(rng.integers(len(path)))
        # the farthest later path cell still inside a side x side window
        rel = path[a:] - path[a]
        inside = np.flatnonzero((rel < side).all(axis=1))
        b = a + int(inside[-1])
        (i0, j0), (i1, j1) = path[a], path[b]
        if min(i1 - i0, j1 - j0) + 1 < sizes[0]:
            continue
        w = np.ascontiguousarray(m[i0:i1 + 1, j0:j1 + 1])
        if w.mean() < 0.02:
            continue
        out.append(w)
    return out[:count]


def matrix_windows(source: np.ndarray, count: int, seed: int = HELDOUT_SEED,
                   sizes: tuple[int, int] = (1000, 5000), min_fraction: float = 0.02,
                   max_tries: int = 2000) -> list[np.ndarray]:
    """Held-out windows of a large true matrix (e.g. a whole ply's, read with
    ``np.load(..., mmap_mode="r")``): sides uniform in ``sizes``, placed uniformly over the
    ``bool (n1, n2)`` source's collision zone (the bounding box of its collision cells, widened
    by the largest side), kept when at least ``min_fraction`` of the cells collide, and the
    window has a schedule of its own. Fixed stream ``[seed, 10]``.
    """
    from scheduler import cost_to_go_2d

    rng = np.random.default_rng([seed, 10])
    n1, n2 = source.shape
    # the collision zone from 256-row bands (a whole ply's matrix is 1.4 G cells)
    band = 256
    rows = np.array([bool(np.asarray(source[r:r + band]).any()) for r in range(0, n1, band)])
    if not rows.any():
        raise MatrixDatasetError("matrix_windows: the source matrix has no collision cell")
    r_lo, r_hi = band * int(np.argmax(rows)), min(n1, band * (len(rows) - int(np.argmax(
        rows[::-1]))))
    cols = np.asarray(source[r_lo:r_hi]).any(axis=0)
    c_lo, c_hi = int(np.argmax(cols)), n2 - int(np.argmax(cols[::-1]))
    out: list[np.ndarray] = []
    for _ in range(max_tries):
        if len(out) == count:
            break
        s1, s2 = (int(v) for v in rng.integers(sizes[0], sizes[1] + 1, size=2))
        s1, s2 = min(s1, n1), min(s2, n2)
        i0 = int(rng.integers(max(0, r_lo - s1), max(1, min(n1 - s1, r_hi) + 1)))
        j0 = int(rng.integers(max(0, c_lo - s2), max(1, min(n2 - s2, c_hi) + 1)))
        w = np.ascontiguousarray(source[i0:i0 + s1, j0:j0 + s2], dtype=np.bool_)
        if w.mean() < min_fraction or w[0, 0] or w[-1, -1] or cost_to_go_2d(w)[0, 0] < 0:
            continue
        out.append(w)
    if len(out) < count:
        raise MatrixDatasetError(f"matrix_windows: only {len(out)} of {count} windows with "
                                 f">= {min_fraction:.0%} collisions and a schedule in "
                                 f"{max_tries} tries")
    return out


def tiled_block(matrix, i0: int, i1: int, j0: int, j1: int) -> np.ndarray:
    """``bool (i1 - i0, j1 - j0)``: the cells ``[i0, i1) x [j0, j1)`` of a
    :class:`scheduler.TiledMatrix`, assembled tile by tile (cells of tiles not stored read
    True, the tiled matrix's rule); never densifies the whole matrix."""
    t = matrix.tile
    out = np.ones((i1 - i0, j1 - j0), dtype=bool)
    for r in range(i0 // t, (i1 - 1) // t + 1):
        for c in range(j0 // t, (j1 - 1) // t + 1):
            cells = matrix.tile_bool(r, c)
            if cells is None:
                continue
            a0, a1 = max(i0, r * t), min(i1, r * t + cells.shape[0])
            b0, b1 = max(j0, c * t), min(j1, c * t + cells.shape[1])
            out[a0 - i0:a1 - i0, b0 - j0:b1 - j0] = cells[a0 - r * t:a1 - r * t,
                                                          b0 - c * t:b1 - c * t]
    return out


def tile_true_counts(matrix) -> np.ndarray:
    """``int64 (R, C)``: the True cells of each stored tile of a tiled matrix (0 where not
    stored)."""
    t = matrix.tile
    counts = np.zeros(matrix.offsets.shape, dtype=np.int64)
    for r, c in np.argwhere(matrix.stored):
        h = min(t, matrix.shape[0] - r * t)
        w = min(t, matrix.shape[1] - c * t)
        off = int(matrix.offsets[r, c])
        counts[r, c] = int(np.bitwise_count(matrix.bits[off:off + (h * w + 7) // 8]).sum())
    return counts


def production_windows(matrix, count: int, start: tuple[int, int], seed: int = HELDOUT_SEED,
                       sizes: tuple[int, int] = (1000, 5000), min_fraction: float = 0.02,
                       max_tries: int = 4000, counts: np.ndarray | None = None,
                       return_boxes: bool = False):
    """Held-out windows of a production run's tiled pair matrix (a whole part, its pair stored
    as a :class:`scheduler.TiledMatrix`), beyond ``start = (row, column)`` (e.g. where each
    unit's second ply begins, so the windows are geometry a first-ply set never showed).

    Sides uniform in ``sizes``; the corner ``(i0, j0)`` uniform over the rows
    ``[start[0], n1 - side1]`` and, for that band, the columns ``>= start[1]`` where the whole
    window lies in stored tiles (geometry only: no cell True by the tiled matrix's rule). Kept
    with :func:`matrix_windows`' rules (at least ``min_fraction`` of the cells collide, free
    corners, a schedule of its own) plus a blocked diagonal (the pure parallel schedule
    collides: no window is solved by running both robots at once). Fixed stream
    ``[seed, 11]``; ``counts`` (:func:`tile_true_counts`) only skips windows that cannot reach
    ``min_fraction``, it does not change the result. ``return_boxes``: also the windows'
    ``(i0, j0, rows, columns)`` in the matrix.
    """
    from scheduler import cost_to_go_2d

    rng = np.random.default_rng([seed, 11])
    n1, n2 = matrix.shape
    t = matrix.tile
    stored = matrix.stored
    if counts is None:
        counts = tile_true_counts(matrix)
    out: list[np.ndarray] = []
    boxes: list[tuple[int, int, int, int]] = []
    for _ in range(max_tries):
        if len(out) == count:
            break
        s1, s2 = (int(v) for v in rng.integers(sizes[0], sizes[1] + 1, size=2))
        s1, s2 = min(s1, n1 - start[0]), min(s2, n2 - start[1])
        if s1 < sizes[0] or s2 < sizes[0]:
            raise MatrixDatasetError(f"production_windows: no {sizes[0]}-step window fits "
                                     f"beyond {start} in a {n1} x {n2} matrix")
        i0 = int(rng.integers(start[0], n1 - s1 + 1))
        band = stored[i0 // t:(i0 + s1 - 1) // t + 1].all(axis=0)  # tile columns stored
        # corners j0 >= start[1] whose window's tile columns are all stored in the band
        cand = np.arange(start[1], n2 - s2 + 1)
        first, last = cand // t, (cand + s2 - 1) // t
        prefix = np.concatenate([[0], np.cumsum(band)])
        cand = cand[prefix[last + 1] - prefix[first] == last - first + 1]
        if not len(cand):
            continue
        j0 = int(cand[int(rng.integers(len(cand)))])
        r0, r1, c0, c1 = i0 // t, (i0 + s1 - 1) // t + 1, j0 // t, (j0 + s2 - 1) // t + 1
        if counts[r0:r1, c0:c1].sum() < min_fraction * s1 * s2:
            continue  # even every True cell of the tiles it touches is too few
        w = tiled_block(matrix, i0, i0 + s1, j0, j0 + s2)
        if w.mean() < min_fraction or w[0, 0] or w[-1, -1] or not diagonal_blocked(w) \
                or cost_to_go_2d(w)[0, 0] < 0:
            continue
        out.append(w)
        boxes.append((i0, j0, s1, s2))
    if len(out) < count:
        raise MatrixDatasetError(f"production_windows: only {len(out)} of {count} windows with "
                                 f">= {min_fraction:.0%} collisions, a blocked diagonal and a "
                                 f"schedule in {max_tries} tries")
    return (out, boxes) if return_boxes else out
