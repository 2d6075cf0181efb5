"""A collision matrix stored as bit-packed tiles, some of them not stored at all.

A whole part (every ply, 2 units: 149 063 x 128 085 steps) has a 19 G-cell pair matrix, but
the ply barriers (:func:`scheduler.with_barriers`) block every cell where one unit is inside
ply m and the other still inside an earlier ply: only a staircase of ply-by-ply blocks can
ever be visited. :class:`TiledMatrix` keeps the matrix as a grid of ``tile x tile`` tiles;
a stored tile holds its cells bit-packed, a tile that is not stored (``offsets == -1``) is
True in every cell *by rule* (each of its cells is blocked by an ordering constraint, not
by geometry). Memory is one bit per stored cell.

:func:`dp_tiled` is ``scheduler.dp``'s exact 2-D pass over such a matrix (same moves, same
tie order: the diagonal, then robot 0 alone, then robot 1 alone; so the same path as
``dp_2d`` on the dense matrix): first windowed passes bounded by an admissible lower bound
read off the stored tiles (which sees the ply barriers) plus a growing slack, 2 bits of
back-pointers per window cell; then, if none reaches the goal, the unbounded pass with
back-pointers per stored tile. :func:`tiled_interlock_requirements` reads the interlocks'
requirements tile by tile. Plain arrays only: the scheduler knows nothing of where tiles
come from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .dp import G_INF, _copy, _follow_chains, _from_above, _mark_improvements
from .errors import ScheduleInputError, SpaceTooLargeError

INF = np.int32(1 << 30)
DENSE_MAX_CELLS = 2 << 30  # dense() refuses above this (1 byte per cell)


def tile_shape(shape: tuple[int, int], tile: int, r: int, c: int) -> tuple[int, int]:
    """Rows and columns of tile ``(r, c)`` of a ``shape`` matrix cut into ``tile`` squares."""
    return (min(tile, shape[0] - r * tile), min(tile, shape[1] - c * tile))


def tile_grid_shape(shape: tuple[int, int], tile: int) -> tuple[int, int]:
    return (-(-int(shape[0]) // tile), -(-int(shape[1]) // tile))


def tile_cells(shape: tuple[int, int], tile: int) -> np.ndarray:
    """``int64 (R, C)``: the cells of each tile of a ``shape`` matrix cut into ``tile``
    squares (the last row and column of tiles may be short)."""
    grid = tile_grid_shape(shape, tile)
    rows = np.minimum(tile, int(shape[0]) - np.arange(grid[0], dtype=np.int64) * tile)
    cols = np.minimum(tile, int(shape[1]) - np.arange(grid[1], dtype=np.int64) * tile)
    return rows[:, None] * cols[None, :]


def _offsets_of(nbytes: np.ndarray, stored: np.ndarray) -> tuple[np.ndarray, int]:
    """Row-major byte offsets of the stored tiles (-1 elsewhere) for ``nbytes (R, C)`` bytes
    per stored tile, and the total byte count."""
    flat = (nbytes * stored).reshape(-1).astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(flat)[:-1]]).reshape(stored.shape)
    return np.where(stored, starts, -1).astype(np.int64), int(flat.sum())


@dataclass(frozen=True)
class TiledMatrix:
    """A bool ``shape (n1, n2)`` matrix as a grid of ``tile x tile`` tiles.

    ``offsets int64 (R, C)``: where tile ``(r, c)``'s bits start in ``bits`` (bytes), or -1:
    tile not stored, every cell True by rule. ``bits uint8 (B,)``: each stored tile is
    ``np.packbits`` of its row-major bool cells (the collision checkpoints' tile format),
    tiles in row-major grid order. Checked on construction.
    """

    shape: tuple[int, int]
    tile: int
    offsets: np.ndarray
    bits: np.ndarray

    def __post_init__(self) -> None:
        shape = (int(self.shape[0]), int(self.shape[1]))
        tile = int(self.tile)
        if shape[0] < 1 or shape[1] < 1 or tile < 1:
            raise ScheduleInputError(f"tiled matrix: bad shape {shape} or tile {tile}")
        offsets = np.ascontiguousarray(self.offsets, dtype=np.int64)
        bits = np.ascontiguousarray(self.bits, dtype=np.uint8).reshape(-1)
        grid = tile_grid_shape(shape, tile)
        if offsets.shape != grid:
            raise ScheduleInputError(f"tiled matrix {shape}, tile {tile}: offsets must be "
                                     f"{grid}, got {offsets.shape}")
        expect = stored_offsets(shape, tile, offsets >= 0)
        if not np.array_equal(expect[0], offsets) or expect[1] != bits.size:
            raise ScheduleInputError(f"tiled matrix {shape}, tile {tile}: offsets and bits "
                                     f"({bits.size} bytes) do not describe the stored tiles "
                                     "in row-major order")
        object.__setattr__(self, "shape", shape)
        object.__setattr__(self, "tile", tile)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "bits", bits)

    # ------------------------------------------------------------------ building
    @classmethod
    def from_tiles(cls, shape: tuple[int, int], tile: int, stored: np.ndarray,
                   tile_bits) -> TiledMatrix:
        """From ``stored bool (R, C)`` and ``tile_bits(r, c) -> packed uint8`` per stored tile."""
        offsets, total = stored_offsets(shape, tile, np.asarray(stored, bool))
        bits = np.zeros(total, dtype=np.uint8)
        for r, c in np.argwhere(offsets >= 0):
            h, w = tile_shape(shape, tile, r, c)
            n = (h * w + 7) // 8
            packed = np.asarray(tile_bits(int(r), int(c)), dtype=np.uint8).reshape(-1)
            if packed.size != n:
                raise ScheduleInputError(f"tile ({r}, {c}): {packed.size} bytes, expected {n}")
            bits[offsets[r, c]:offsets[r, c] + n] = packed
        return cls(shape, tile, offsets, bits)

    @classmethod
    def from_dense(cls, matrix: np.ndarray, tile: int,
                   stored: np.ndarray | None = None) -> TiledMatrix:
        """The tiles of a dense bool matrix (``stored``: which tiles to keep; default all)."""
        m = np.ascontiguousarray(matrix, dtype=bool)
        grid = tile_grid_shape(m.shape, tile)
        keep = np.ones(grid, bool) if stored is None else np.asarray(stored, bool)
        return cls.from_tiles(m.shape, tile, keep, lambda r, c: np.packbits(
            m[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile].ravel()))

    # ------------------------------------------------------------------ reading
    @property
    def dtype(self):
        return np.dtype(np.bool_)

    @property
    def ndim(self) -> int:
        return 2

    @property
    def stored(self) -> np.ndarray:
        """``bool (R, C)``: which tiles are stored."""
        return self.offsets >= 0

    def stored_cells(self) -> int:
        """Cells in stored tiles (the cells that were computed)."""
        return int(_stored_cells(self.shape, self.tile, self.stored))

    def true_stored_cells(self) -> int:
        """True cells among the stored ones (the padding bits of each tile are zero)."""
        return int(_popcount(self.bits))

    def tile_bool(self, r: int, c: int) -> np.ndarray | None:
        """Tile ``(r, c)`` as bool ``(h, w)``, None when not stored."""
        off = int(self.offsets[r, c])
        if off < 0:
            return None
        h, w = tile_shape(self.shape, self.tile, r, c)
        return np.unpackbits(self.bits[off:off + (h * w + 7) // 8],
                             count=h * w).reshape(h, w).view(bool)

    def computed_mask(self, max_cells: int = DENSE_MAX_CELLS) -> np.ndarray:
        """``bool (n1, n2)``: True on the cells of stored tiles."""
        self._check_dense(max_cells)
        t = self.tile
        return np.repeat(np.repeat(self.stored, t, axis=0), t, axis=1)[
            :self.shape[0], :self.shape[1]].copy()

    def dense(self, max_cells: int = DENSE_MAX_CELLS) -> np.ndarray:
        """The full bool matrix (cells of tiles not stored are True); refused above
        ``max_cells`` cells with :class:`SpaceTooLargeError`."""
        self._check_dense(max_cells)
        out = np.ones(self.shape, dtype=bool)
        t = self.tile
        for r, c in np.argwhere(self.stored):
            out[r * t:(r + 1) * t, c * t:(c + 1) * t] = self.tile_bool(r, c)
        return out

    def _check_dense(self, max_cells: int) -> None:
        cells = self.shape[0] * self.shape[1]
        if cells > max_cells:
            raise SpaceTooLargeError(
                f"a dense {self.shape[0]} x {self.shape[1]} matrix needs {cells / 2**30:.1f} "
                f"GiB (limit {max_cells / 2**30:.1f} GiB); read it as tiles (TiledMatrix)")

    def __array__(self, dtype=None, copy=None):
        out = self.dense()
        return out if dtype is None else out.astype(dtype)

    def cells(self, i, j) -> np.ndarray:
        """Cells at index arrays ``i``, ``j`` (broadcast; negative indices from the end)."""
        i, j = np.broadcast_arrays(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
        n1, n2 = self.shape
        i = np.where(i < 0, i + n1, i)
        j = np.where(j < 0, j + n2, j)
        if i.size and (i.min() < 0 or i.max() >= n1 or j.min() < 0 or j.max() >= n2):
            raise IndexError(f"index out of bounds for a {n1} x {n2} matrix")
        out = _lookup(self.offsets, self.bits, self.tile, n1, n2, i.reshape(-1), j.reshape(-1))
        return out.reshape(i.shape)

    def __getitem__(self, key):
        if not (isinstance(key, tuple) and len(key) == 2):
            raise TypeError("TiledMatrix: index with [i, j] (ints, int arrays or slices)")
        ki, kj = key
        si, sj = isinstance(ki, slice), isinstance(kj, slice)
        i = np.arange(self.shape[0])[ki] if si else ki
        j = np.arange(self.shape[1])[kj] if sj else kj
        if si and sj:
            i, j = np.ix_(i, j)
        out = self.cells(i, j)
        return bool(out) if out.ndim == 0 else out

    def any(self) -> bool:
        return bool((~self.stored).any() or self.bits.any())

    def with_rectangles(self, rects) -> TiledMatrix:
        """A copy with every cell of the rectangles ``(i0, i1, j0, j1)`` (half-open) True."""
        bits = self.bits.copy()
        t = self.tile
        for rect in rects:
            i0, j0 = max(int(rect[0]), 0), max(int(rect[2]), 0)
            i1, j1 = min(int(rect[1]), self.shape[0]), min(int(rect[3]), self.shape[1])
            if i0 >= i1 or j0 >= j1:
                continue
            for r in range(i0 // t, (i1 - 1) // t + 1):
                for c in range(j0 // t, (j1 - 1) // t + 1):
                    off = int(self.offsets[r, c])
                    if off < 0:
                        continue
                    h, w = tile_shape(self.shape, t, r, c)
                    n = (h * w + 7) // 8
                    cells = np.unpackbits(bits[off:off + n], count=h * w).reshape(h, w)
                    cells[max(i0 - r * t, 0):i1 - r * t, max(j0 - c * t, 0):j1 - c * t] = 1
                    bits[off:off + n] = np.packbits(cells.ravel())
        return TiledMatrix(self.shape, t, self.offsets, bits)


def _stored_cells(shape, tile, stored) -> int:
    return int((tile_cells(shape, tile) * stored).sum())


def stored_offsets(shape, tile, stored) -> tuple[np.ndarray, int]:
    """The layout of :class:`TiledMatrix` for the tiles ``stored bool (R, C)``: row-major
    byte offsets of the stored tiles (-1 elsewhere) and the total byte count."""
    stored = np.asarray(stored, dtype=bool)
    return _offsets_of((tile_cells(shape, tile) + 7) // 8, stored)


@numba.njit(cache=True, nogil=True)
def _popcount(bits):  # pragma: no cover - compiled
    total = 0
    for k in range(bits.shape[0]):
        b = bits[k]
        while b:
            b &= b - np.uint8(1)
            total += 1
    return total


@numba.njit(cache=True, nogil=True)
def _lookup(offsets, bits, tile, n1, n2, i, j):  # pragma: no cover - compiled
    out = np.empty(i.shape[0], dtype=np.bool_)
    for k in range(i.shape[0]):
        out[k] = _cell(offsets, bits, tile, n1, n2, i[k], j[k])
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _cell(offsets, bits, tile, n1, n2, i, j):  # pragma: no cover - compiled
    r = i // tile
    c = j // tile
    off = offsets[r, c]
    if off < 0:
        return True
    w = min(tile, n2 - c * tile)
    idx = (i - r * tile) * w + (j - c * tile)
    return (bits[off + (idx >> 3)] >> (7 - (idx & 7))) & 1 == 1


@numba.njit(cache=True, nogil=True, inline="always")
def _back_slot(boff, tile, n2, i, j):  # pragma: no cover - compiled
    """(byte, shift) of cell (i, j)'s 2-bit back-pointer; byte < 0 when not stored."""
    r = i // tile
    c = j // tile
    off = boff[r, c]
    if off < 0:
        return -1, 0
    w = min(tile, n2 - c * tile)
    idx = (i - r * tile) * w + (j - c * tile)
    return off + (idx >> 2), 2 * (idx & 3)


@numba.njit(cache=True, nogil=True)
def _dp_tiled_kernel(offsets, bits, tile, n1, n2, wait0, wait1, boff, back,
                     bound):  # pragma: no cover - compiled
    """``scheduler.dp.dp_2d_blocks_kernel`` (f = 1) on a tiled matrix: the same comparisons
    in the same order, the same ``bound`` (cells whose cost plus ``max(n1-1-i, n2-1-j)``
    exceeds it are dropped), so the same costs and back-pointers; each row sweeps
    only its reachable window (and the chain of robot-1-only moves past it), tile column by
    tile column (a tile not stored is blocked: its cells are skipped at once). Row 0 has
    no predecessor above; each stored tile's collision bits are read a byte at a time and
    its back-pointers written four cells (one byte) at a time."""
    prev = np.full(n2, INF, dtype=np.int32)
    cur = np.full(n2, INF, dtype=np.int32)
    bounded = bound < INF  # unbounded: no cell's cost plus its lower bound reaches INF
    plo = 0
    phi = n2 - 1
    for i in range(n1):
        w0 = wait0[i]
        up = i > 0
        r = i // tile
        local_i = i - r * tile
        start = plo
        stop = n2
        if up:
            stop = min(n2, phi + 2)
        if start > 0:
            cur[start - 1] = INF
        left = INF
        j = start
        while j < stop:
            c = j // tile
            seg_end = min(stop, (c + 1) * tile)
            off = offsets[r, c]
            if off < 0:  # a tile not stored: every cell blocked
                for q in range(j, seg_end):
                    cur[q] = INF
                left = INF
                j = seg_end
                continue
            w = min(tile, n2 - c * tile)
            row0 = local_i * w - c * tile  # + j: the cell's index inside its tile
            boff_t = boff[r, c]
            idx = row0 + j
            byte = bits[off + (idx >> 3)]
            acc = np.uint8(0)  # back-pointer codes of the cells of the current back byte
            for q in range(j, seg_end):
                bit = idx & 7
                if bit == 0:
                    byte = bits[off + (idx >> 3)]
                val = INF
                code = 0
                if not (byte >> (7 - bit)) & 1:
                    if up:
                        best = INF
                        if q > 0:
                            d = prev[q - 1]
                            if d < best:
                                best = d
                                code = 3
                        if wait1[q]:
                            d = prev[q]
                            if d < best:
                                best = d
                                code = 1
                        if q > 0 and w0:
                            if left < best:
                                best = left
                                code = 2
                        if best < INF:
                            val = best + 1
                            if bounded and val + max(n1 - 1 - i, n2 - 1 - q) > bound:
                                val = INF
                                code = 0
                    elif q == 0:
                        val = 0
                    elif w0 and left < INF:
                        val = left + 1
                        code = 2
                        if bounded and val + max(n1 - 1, n2 - 1 - q) > bound:
                            val = INF
                            code = 0
                cur[q] = val
                left = val
                acc |= np.uint8(code << (2 * (idx & 3)))
                if (idx & 3) == 3:
                    if acc:
                        back[boff_t + (idx >> 2)] |= acc
                    acc = np.uint8(0)
                idx += 1
            if acc:  # the last, partial byte of the segment
                back[boff_t + ((idx - 1) >> 2)] |= acc
            j = seg_end
        end = stop
        if left < INF and w0:  # the chain of robot-1-only moves past the window
            while end < n2 and not _cell(offsets, bits, tile, n1, n2, i, end):
                left += 1
                if left + max(n1 - 1 - i, n2 - 1 - end) > bound:
                    break
                cur[end] = left
                slot, shift = _back_slot(boff, tile, n2, i, end)
                back[slot] |= np.uint8(2 << shift)
                end += 1
        cur[end:] = INF
        hi = -1
        for q in range(end - 1, start - 1, -1):
            if cur[q] < INF:
                hi = q
                break
        if hi < 0:
            return INF, i - 1
        lo = hi
        for q in range(start, hi + 1):
            if cur[q] < INF:
                lo = q
                break
        prev, cur = cur, prev
        plo = lo
        phi = hi
    return prev[n2 - 1], n1 - 1


@numba.njit(cache=True, nogil=True)
def _trace_tiled(boff, back, tile, n1, n2, length):  # pragma: no cover - compiled
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        byte, shift = _back_slot(boff, tile, n2, i, j)
        code = (back[byte] >> shift) & 3
        if code & 1:
            i -= 1
        if code & 2:
            j -= 1
    return path


@numba.njit(cache=True, nogil=True)
def _farthest_tiled(offsets, bits, boff, back, tile, n1, n2, last_row):  # pragma: no cover
    """Reachable cell with the largest i + j among rows <= ``last_row`` (reachable: has a
    back-pointer, or is the free origin)."""
    bi = -1
    bj = -1
    best = -1
    if not _cell(offsets, bits, tile, n1, n2, 0, 0):
        bi, bj, best = 0, 0, 0
    for i in range(min(last_row, n1 - 1) + 1):
        for j in range(n2 - 1, -1, -1):
            if i + j <= best:
                break
            byte, shift = _back_slot(boff, tile, n2, i, j)
            if byte >= 0 and ((back[byte] >> shift) & 3) != 0:
                best = i + j
                bi = i
                bj = j
                break
    return bi, bj


def back_offsets(matrix: TiledMatrix) -> tuple[np.ndarray, int]:
    """Byte offsets of each stored tile's 2-bit back-pointers and their total size."""
    return _offsets_of((tile_cells(matrix.shape, matrix.tile) + 3) // 4, matrix.stored)


FIRST_SLACK = 64  # the bounded passes: slack 64, 128, 256, ... over the lower bound
SLACK_GROWTH = 2
_G_LIMIT = 0xFFFE  # g = moves - i of a kept cell stays below 0xFFFF: bound - (n1 - 1) < this


def tiled_lower_bound(matrix: TiledMatrix) -> int:
    """An admissible lower bound on the optimal makespan from the stored tiles alone
    (:func:`_remaining_lower_bound` at the start): with ply barriers, what each robot's
    longer plies cost the other."""
    n1, n2 = matrix.shape
    s0, s1 = tile_lower_bound_terms(matrix.stored, matrix.tile, n1, n2)
    return int(max(n1 - 1, n2 - 1, n1 - 1 + s0[0], n2 - 1 + s1[0]))


def dp_tiled(matrix: TiledMatrix, wait0: np.ndarray, wait1: np.ndarray,
             bounds: list[int] | None = None, passes: list | None = None):
    """Optimal 2-D schedule on a tiled matrix: ``(path int64 (S, 2) or None, makespan or -1,
    farthest (i, j) or None)``, as :func:`scheduler.dp.dp_2d` gives on ``matrix.dense()``
    (the same path: the same tie order).

    First windowed passes, each exact when it reaches the goal (2 bits per cell of its
    windows), bounded by :func:`tiled_lower_bound` plus a slack of 64, 128, 256, ... (a
    pass that fails mostly stops early, at the ply barrier whose crossing costs more than
    its slack; the one that succeeds costs in proportion to its slack) while g fits uint16,
    up to the longest possible schedule. Then, when none reached the goal, one unbounded
    back-pointer pass over every stored cell (2 bits per stored cell), which also proves
    infeasibility and finds the farthest state. ``bounds``: these bounds instead (tests
    and benchmarks; ``[]``: the unbounded pass alone; a bound below the optimum only costs
    time). ``passes``: a list that gets ``(bound, window cells, makespan or -1, rows
    swept)`` per windowed pass.
    """
    n1, n2 = matrix.shape
    w0 = np.ascontiguousarray(wait0, dtype=np.bool_)
    w1 = np.ascontiguousarray(wait1, dtype=np.bool_)
    if w0.shape != (n1,) or w1.shape != (n2,):
        raise ScheduleInputError(f"dp_tiled: wait masks {w0.shape}, {w1.shape} do not match "
                                 f"the matrix {matrix.shape}")
    s0, s1 = tile_lower_bound_terms(matrix.stored, matrix.tile, n1, n2)
    if bounds is None:
        low = int(max(n1 - 1, n2 - 1, n1 - 1 + s0[0], n2 - 1 + s1[0]))
        bounds, slack = [], FIRST_SLACK
        while not bounds or bounds[-1] < n1 + n2 - 2:  # no schedule is longer
            bound = min(low + slack, n1 + n2 - 2)
            if bound - (n1 - 1) >= _G_LIMIT:
                break
            bounds.append(bound)
            slack *= SLACK_GROWTH
    elif any(int(b) - (n1 - 1) >= _G_LIMIT for b in bounds):
        raise ScheduleInputError(f"dp_tiled: a bound of {list(bounds)} is {_G_LIMIT} or more "
                                 f"above robot 0's {n1 - 1} steps (g would overflow)")
    back = np.empty(max(1024, 16 * n1), dtype=np.uint8)
    for bound in bounds:
        cost, rows, lo, hi, base, back = dp_tiled_windows_kernel(
            matrix.offsets, matrix.bits, matrix.tile, n1, n2, w0, w1, s0, s1, int(bound), back)
        if passes is not None:
            passes.append((int(bound), int(np.clip(hi[:rows] - lo[:rows] + 1, 0, None).sum()),
                           int(cost), int(rows)))
        if 0 <= cost <= bound:
            path = trace_windows_tiled(lo, hi, base, back, n1, n2, int(cost) + 1)
            return path, int(cost), (n1 - 1, n2 - 1)
    del back
    return _dp_tiled_backpointers(matrix, w0, w1)


def _dp_tiled_backpointers(matrix: TiledMatrix, w0: np.ndarray, w1: np.ndarray):
    """:func:`dp_tiled`'s unbounded pass: back-pointers (2 bits) for every stored cell."""
    n1, n2 = matrix.shape
    boff, nback = back_offsets(matrix)
    back = np.zeros(nback, dtype=np.uint8)
    cost, last_row = _dp_tiled_kernel(matrix.offsets, matrix.bits, matrix.tile, n1, n2,
                                      w0, w1, boff, back, int(INF))
    if cost >= int(INF):
        fi, fj = _farthest_tiled(matrix.offsets, matrix.bits, boff, back, matrix.tile, n1, n2,
                                 int(last_row))
        return None, -1, (None if fi < 0 else (int(fi), int(fj)))
    path = _trace_tiled(boff, back, matrix.tile, n1, n2, int(cost) + 1)
    return path, int(cost), (n1 - 1, n2 - 1)


# --------------------------------------------------------------------------------------------
# The bounded windowed pass (dp_2d's uint16 rows over the stored tiles)
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def tile_lower_bound_terms(stored, tile, n1, n2):  # pragma: no cover - compiled
    """``(s0 int64 (n1,), s1 int64 (n2,))`` of :func:`_remaining_lower_bound` from the stored
    tiles alone. ``lo[i]``: the first column of a stored tile in row i (robot 1 must have
    reached it whenever robot 0 is at step i: every cell left of it is blocked by rule);
    ``s0[i] = max over i' > i of lo[i'] - i'``. ``s1`` the same for the columns (the first
    stored tile row of column j)."""
    R, C = stored.shape
    neg = -(np.int64(1) << 40)
    s0 = np.full(n1, neg, dtype=np.int64)
    s1 = np.full(n2, neg, dtype=np.int64)
    lo_r = np.full(R, np.int64(n2) + n1, dtype=np.int64)  # no stored tile: row unreachable
    lo_c = np.full(C, np.int64(n1) + n2, dtype=np.int64)
    for r in range(R):
        for c in range(C):
            if stored[r, c]:
                lo_r[r] = min(lo_r[r], c * tile)
                lo_c[c] = min(lo_c[c], r * tile)
    best = neg
    for i in range(n1 - 1, -1, -1):
        s0[i] = best
        best = max(best, lo_r[i // tile] - i)
    best = neg
    for j in range(n2 - 1, -1, -1):
        s1[j] = best
        best = max(best, lo_c[j // tile] - j)
    return s0, s1


@numba.njit(cache=True, nogil=True, inline="always")
def _remaining_lower_bound(s0, s1, n1, n2, i, j):  # pragma: no cover - compiled
    """An admissible lower bound on the makespan left from cell (i, j): each robot's steps
    left, and for every later row i' robot 1 must first reach ``lo[i']`` (then robot 0 still
    has ``n1 - 1 - i'`` steps), and the same for the columns (:func:`tile_lower_bound_terms`).
    With ply barriers this is what a lagging robot costs at the next ply's barrier."""
    return max(n1 - 1 - i, n2 - 1 - j, n1 - 1 - j + s0[i], n2 - 1 - i + s1[j])


@numba.njit(cache=True, nogil=True)
def _bit_spread():  # pragma: no cover - compiled
    """``uint64 (256,)``: byte b's eight bits, most significant first, as eight 0/1 bytes in
    memory order (little-endian words)."""
    out = np.zeros(256, dtype=np.uint64)
    for b in range(256):
        w = np.uint64(0)
        for t in range(8):
            if (b >> (7 - t)) & 1:
                w |= np.uint64(1) << np.uint64(8 * t)
        out[b] = w
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _fill_row(offsets, bits, tile, n2, r, local_i, s, e, row, row64, spread
              ):  # pragma: no cover - compiled
    """``row[q]`` for q in [s, e): 1 where cell (r * tile + local_i, q) is blocked (a tile
    not stored: 1), 0 where free; where a tile row starts on a byte (``tile`` a multiple of
    8), each byte of its bits becomes eight cells at once (``row64``: ``row`` as uint64,
    ``spread`` from :func:`_bit_spread`); cells of the row past e may be written too."""
    j = s
    while j < e:
        c = j // tile
        seg_end = min(e, (c + 1) * tile)
        off = offsets[r, c]
        if off < 0:
            for q in range(j, seg_end):
                row[q] = 1
            j = seg_end
            continue
        w = min(tile, n2 - c * tile)
        base = local_i * w - c * tile  # + q: the cell's bit inside its tile
        q = j
        while q < seg_end and ((base + q) & 7) != 0:
            idx = base + q
            row[q] = (bits[off + (idx >> 3)] >> (7 - (idx & 7))) & 1
            q += 1
        if (q & 7) == 0:  # cell q starts both a byte of bits and a word of the row
            bo = off + ((base + q) >> 3)
            wq = q >> 3
            for k in range(seg_end - q >> 3):
                row64[wq + k] = spread[bits[bo + k]]
            q += (seg_end - q) & ~7
        while q < seg_end:
            idx = base + q
            row[q] = (bits[off + (idx >> 3)] >> (7 - (idx & 7))) & 1
            q += 1
        j = seg_end


@numba.njit(cache=True, nogil=True, inline="always")
def _pack_codes(rows, po, co, m1, codes, words, back, at, a, b):  # pragma: no cover
    """The 2-bit back-pointers of columns [a, b] of the row at ``rows[co + j]`` (the row
    above at ``rows[po + j]``), four to a byte from ``back[at]``: 3 where the diagonal gives
    the cell's g, else 1 where robot 0 alone does (robot 1 may wait), else 2 (robot 1 ran
    alone), 0 where unreachable: the order in which the back-pointer pass breaks ties.
    ``codes`` (uint8, a multiple of 4 long, ``words`` it as uint32) holds them one a byte
    first (a branch-free loop), then four bytes are folded into one."""
    inf = G_INF
    n = b - a + 1
    c = np.uint64(co + a)
    p = np.uint64(po + a)
    m = np.uint64(a)
    one = np.uint64(1)
    for q in range(np.uint64(0), np.uint64(n)):
        v = rows[c + q]
        diag = np.uint8(rows[p + q - one] == v)
        up = np.uint8((rows[p + q] | m1[m + q]) == v)
        codes[q] = (np.uint8(2) + diag - (up & (np.uint8(1) - diag))) * np.uint8(v != inf)
    nbytes = (n + 3) >> 2
    for q in range(n, nbytes * 4):
        codes[q] = 0
    o = np.uint64(at)
    for k in range(np.uint64(0), np.uint64(nbytes)):
        w = words[k]
        back[o + k] = np.uint8((w & 3) | ((w >> 6) & 0xC) | ((w >> 12) & 0x30)
                               | ((w >> 18) & 0xC0))


@numba.njit(cache=True, nogil=True)
def dp_tiled_windows_kernel(offsets, bits, tile, n1, n2, wait0, wait1, s0, s1, bound,
                             back):  # pragma: no cover - compiled
    """``scheduler.dp.dp_2d_windows_kernel`` on a tiled matrix: the same uint16 rows of
    ``g = moves - i`` over each row's window (each row's cells unpacked from its tiles as
    it is swept; two rolling rows), trimmed by cost plus :func:`_remaining_lower_bound`
    ``<= bound``: an admissible bound, so every cell of a schedule of makespan <= bound,
    and every cheapest predecessor of one, stays; when the goal is reached, its cost and
    the traced path are those of the unbounded pass. Each row's window ``[lo, hi]`` keeps
    2-bit back-pointers (:func:`_pack_codes`) from byte ``base[i]`` of ``back`` (grown by
    doubling). Returns ``(cost or -1, rows, lo, hi, base, back)``: ``rows < n1`` when row
    ``rows`` has no cell within the bound. Needs ``bound - (n1 - 1) < 0xFFFE`` (then g <
    0xFFFE in every kept cell)."""
    inf = G_INF
    m1 = np.empty(n2, dtype=np.uint16)
    for j in range(n2):
        m1[j] = 0 if wait1[j] else inf
    row = np.ones(n2 + 16, dtype=np.uint8)
    row64 = row[:(n2 + 16) >> 3 << 3].view(np.uint64)
    spread = _bit_spread()
    codes = np.zeros(((n2 + 8) >> 2) << 2, dtype=np.uint8)
    cwords = codes.view(np.uint32)
    marks = np.zeros(((n2 + 16) >> 2) << 2, dtype=np.uint16)
    words = marks.view(np.uint64)
    rows = np.full(2 * (n2 + 2), inf, dtype=np.uint16)  # two rows of columns -1 .. n2
    po = n2 + 3
    co = 1
    lo = np.zeros(n1, dtype=np.int64)
    hi = np.full(n1, -1, dtype=np.int64)
    base = np.zeros(n1, dtype=np.int64)
    pos = 0
    plo = 0
    phi = -1
    for i in range(n1):
        r = i // tile
        local_i = i - r * tile
        if i == 0:
            s = 0
            e = 1
        else:
            s = plo
            e = min(phi + 2, n2)
        _fill_row(offsets, bits, tile, n2, r, local_i, s, e, row, row64, spread)
        rows[co + s - 1] = inf
        if i == 0:
            rows[co] = inf if row[0] else 0
        else:
            _from_above(rows, po, co, row, m1, s, e)
        end = e
        if wait0[i]:
            _mark_improvements(rows, co, row, marks, s, e)
            _follow_chains(rows, co, row, marks, words, s, e)
            # robot-1 moves past the window while free and within the bound (a cell of a
            # schedule within the bound is reached by its chain's cells, all within it)
            v = np.int64(rows[co + e - 1]) + 1
            while end < n2 and v < 0xFFFF and not _cell(offsets, bits, tile, n1, n2, i, end) \
                    and v + i + _remaining_lower_bound(s0, s1, n1, n2, i, end) <= bound:
                rows[co + end] = np.uint16(v)
                v += 1
                end += 1
        a = s
        b = end - 1
        while a <= b:
            g = rows[co + a]
            if g != inf and np.int64(g) + i + _remaining_lower_bound(s0, s1, n1, n2, i, a) \
                    <= bound:
                break
            a += 1
        while b >= a:
            g = rows[co + b]
            if g != inf and np.int64(g) + i + _remaining_lower_bound(s0, s1, n1, n2, i, b) \
                    <= bound:
                break
            b -= 1
        if a > b:
            return -1, i, lo, hi, base, back
        need = pos + ((b - a + 4) >> 2)
        if need > back.shape[0]:
            grown = np.empty(max(need, 2 * back.shape[0]), dtype=np.uint8)
            _copy(back[:pos], grown[:pos])
            back = grown
        for q in range(e, b + 1):  # the chain's cells past e have no cell above them
            rows[po + q] = inf
        _pack_codes(rows, po, co, m1, codes, cwords, back, pos, a, b)
        lo[i] = a
        hi[i] = b
        base[i] = pos
        pos = need
        rows[co + a - 1] = inf
        rows[co + b + 1] = inf
        po, co = co, po
        plo = a
        phi = b
    if phi != n2 - 1:
        return -1, n1, lo, hi, base, back
    return np.int64(rows[po + n2 - 1]) + n1 - 1, n1, lo, hi, base, back


@numba.njit(cache=True, nogil=True)
def trace_windows_tiled(lo, hi, base, back, n1, n2, length):  # pragma: no cover - compiled
    """The path (int64 (length, 2)) back from the goal along the windows' back-pointers."""
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        k = j - lo[i]
        code = (back[base[i] + (k >> 2)] >> (2 * (k & 3))) & 3
        if code & 1:
            i -= 1
        if code & 2:
            j -= 1
    return path


# --------------------------------------------------------------------------------------------
# Interlock requirements (scheduler.interlocks) over the stored tiles
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _requirements_tiled(offsets, bits, tile, n1, n2, first_b, first_a):  # pragma: no cover
    """``scheduler.interlocks.interlock_requirements`` on a tiled matrix: the True cells of
    each stored tile (its bits a byte at a time, zero bytes skipped), and each tile not
    stored (every cell True by rule: a ply barrier) in closed form, per row and column."""
    req_a = np.full(n1, -1, dtype=np.int64)
    req_b = np.full(n2, -1, dtype=np.int64)
    R, C = offsets.shape
    for r in range(R):
        r0 = r * tile
        r1 = min(n1, r0 + tile)
        for c in range(C):
            c0 = c * tile
            c1 = min(n2, c0 + tile)
            off = offsets[r, c]
            if off < 0:
                for i in range(r0, r1):
                    top = min(c1, first_b[i]) - 1  # the largest column j < first_b(i)
                    if top >= c0 and top > req_a[i]:
                        req_a[i] = top
                for j in range(c0, c1):
                    top = min(r1, first_a[j]) - 1
                    if top >= r0 and top > req_b[j]:
                        req_b[j] = top
                continue
            w = c1 - c0
            for k in range(((r1 - r0) * w + 7) >> 3):
                byte = bits[off + k]
                if byte == 0:
                    continue
                for t in range(8):
                    if (byte >> (7 - t)) & 1:
                        idx = 8 * k + t
                        i = r0 + idx // w
                        j = c0 + idx % w
                        if j < first_b[i] and j > req_a[i]:
                            req_a[i] = j
                        if i < first_a[j] and i > req_b[j]:
                            req_b[j] = i
    return req_a, req_b


def tiled_interlock_requirements(matrix: TiledMatrix, first_b: np.ndarray,
                                 first_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`scheduler.interlocks.interlock_requirements` of a tiled matrix, read tile by
    tile (never dense): ``req_a int64 (n1,)``, ``req_b int64 (n2,)``. The cells of tiles
    not stored count as collisions, so the ply barriers become interlocks too."""
    n1, n2 = matrix.shape
    fb = np.ascontiguousarray(first_b, dtype=np.int64)
    fa = np.ascontiguousarray(first_a, dtype=np.int64)
    if fb.shape != (n1,) or fa.shape != (n2,):
        raise ScheduleInputError(f"interlock requirements: first steps {fb.shape}, {fa.shape} "
                                 f"do not match the matrix {matrix.shape}")
    return _requirements_tiled(matrix.offsets, matrix.bits, matrix.tile, n1, n2, fb, fa)
