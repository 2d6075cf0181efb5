"""Pair matrices as bit-packed tiles, and their exact 2-D cost-to-go kept as checkpoints.

The n-robot A* (:mod:`scheduler.astar_nd`) needs, for every pair (a, b) of robots, whether
the pair collides at (i, j) and the pair's exact remaining makespan ``D_ab(i, j)`` (the 2-D
cost-to-go, ``scheduler.dp.cost_to_go_2d``). Held densely, two 40 000-step robots need
1.6 GB for the matrix and 6.4 GB for ``D_ab``; so neither is held densely here:

- the matrix is bit-packed in ``tile x tile`` tiles (the :class:`scheduler.TiledMatrix`
  layout; a dense matrix is packed into it, a tiled one is read as it is, a tile that is not
  stored is True in every cell): 1 bit per cell, 200 MB for 40 000 x 40 000;
- ``D_ab`` is computed once by the exact backward pass over the whole matrix (one row at a
  time, two rows of memory), which keeps only the rows ``i % T == 0`` and the columns
  ``j % T == 0`` (``T = CTG_TILE``): ``2 n_a n_b / T`` int32 values (50 MB for 40 000 x
  40 000 at T = 256). Any ``T x T`` block of ``D_ab`` is then recomputed from the row below
  it and the column right of it by the same recurrence (so it holds exactly the values of
  the full pass), on demand, into a pool of cached blocks (evicted first in, first out).

The A* visits a thin band of states around its path, so it recomputes a few hundred blocks
per pair; memory is independent of the product of step counts. Plain arrays only.
"""

from __future__ import annotations

import numba
import numpy as np

from .tiled import TiledMatrix

INF = np.int32(1 << 30)
CTG_TILE = 256  # rows and columns of one recomputed block of the cost-to-go
BIT_TILE = 512  # tile of the bit-packed copy of a dense pair matrix
POOL_BYTES = 128 << 20  # cached cost-to-go blocks, all pairs together

# columns of the per-pair metadata table ``meta int64 (P, N_META)``
(M_PA, M_PB, M_N1, M_N2, M_TILE, M_GCOLS, M_OBASE, M_BBASE, M_RBASE, M_CBASE, M_TSBASE,
 M_TGCOLS) = range(12)
N_META = 12


class PairTables:
    """The colliding pairs of a space, packed for the compiled kernels.

    Only pairs with at least one True cell are kept (a pair without one never collides and
    its cost-to-go is the larger remaining step count, which the A* knows anyway).
    ``meta int64 (P, N_META)``; ``offs int64`` / ``bits uint8``: every pair's tile offsets
    and packed bits, concatenated. With ``cost_to_go``: ``rows`` / ``cols`` int32 (the
    checkpoints), ``tslot int32`` (cached block of each block of each pair, -1: none),
    ``pool int32 (S, T*T)``, ``owner int64 (S,)``, ``stats int64 (2,)`` (next slot to
    evict, blocks recomputed). Mutable caches, so not a frozen dataclass.
    """

    def __init__(self, step_counts, pair_matrices, waits, cost_to_go: bool = True,
                 pool_bytes: int = POOL_BYTES):
        counts = [int(n) for n in step_counts]
        keep = [(key, m) for key, m in sorted(pair_matrices.items()) if m.any()]
        self.n_pairs = len(keep)
        meta = np.zeros((max(len(keep), 1), N_META), dtype=np.int64)
        offs, bits = [], []
        o_len = b_len = r_len = c_len = t_len = 0
        T = CTG_TILE
        for p, ((a, b), m) in enumerate(keep):
            tm = m if isinstance(m, TiledMatrix) else TiledMatrix.from_dense(
                np.asarray(m, dtype=bool), BIT_TILE)
            n1, n2 = counts[a], counts[b]
            gr, gc = -(-n1 // T), -(-n2 // T)
            meta[p] = (a, b, n1, n2, tm.tile, tm.offsets.shape[1], o_len, b_len,
                       r_len, c_len, t_len, gc)
            offs.append(tm.offsets.reshape(-1))
            bits.append(tm.bits)
            o_len += tm.offsets.size
            b_len += tm.bits.size
            r_len += gr * n2
            c_len += gc * n1
            t_len += gr * gc
        self.meta = meta
        self.offs = np.concatenate(offs) if offs else np.zeros(1, dtype=np.int64)
        self.bits = np.concatenate(bits) if bits else np.zeros(1, dtype=np.uint8)
        self.wait_off = np.zeros(len(counts) + 1, dtype=np.int64)
        self.wait_off[1:] = np.cumsum(counts)
        self.waits = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
        self.n_steps = counts
        self.pool_bytes = int(pool_bytes)
        self.has_ctg = False
        self.rows = self.cols = np.zeros(1, dtype=np.int32)
        self.tslot = np.full(1, -1, dtype=np.int32)
        self.pool = np.zeros((1, 1), dtype=np.int32)
        self.owner = np.full(1, -1, dtype=np.int64)
        self.stats = np.zeros(2, dtype=np.int64)
        self._lens = (r_len, c_len, t_len)
        if cost_to_go:
            self.compute_cost_to_go()

    def compute_cost_to_go(self, waits=None) -> None:
        """The checkpoints of every pair's cost-to-go (with ``waits``, default the masks
        given); empties the block cache."""
        if waits is not None:
            self.waits = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
        if not self.n_pairs:
            return
        T = CTG_TILE
        r_len, c_len, t_len = self._lens
        self.rows = np.empty(r_len, dtype=np.int32)
        self.cols = np.empty(c_len, dtype=np.int32)
        self.tslot = np.full(t_len, -1, dtype=np.int32)
        slots = int(min(max(64, self.pool_bytes // (4 * T * T)), max(t_len, 1)))
        self.pool = np.empty((slots, T * T), dtype=np.int32)
        self.owner = np.full(slots, -1, dtype=np.int64)
        self.stats = np.zeros(2, dtype=np.int64)
        for p in range(self.n_pairs):
            _checkpoint_pass(self.meta, self.offs, self.bits, self.waits, self.wait_off, p, T,
                             self.rows, self.cols)
        self.has_ctg = True

    def busy_steps(self) -> list[np.ndarray]:
        """``bool (n_r,)`` per robot: True at the steps where the robot collides with some
        other robot at some step (a row or column of a pair matrix with a True cell)."""
        busy = np.zeros(int(self.wait_off[-1]), dtype=np.bool_)
        for p in range(self.n_pairs):
            _mark_busy(self.meta, self.offs, self.bits, self.wait_off, p, busy)
        return [busy[self.wait_off[r]:self.wait_off[r + 1]] for r in range(len(self.n_steps))]

    @property
    def nbytes(self) -> int:
        return int(sum(x.nbytes for x in (self.meta, self.offs, self.bits, self.rows,
                                           self.cols, self.tslot, self.pool, self.owner)))

    def args(self):
        """The arrays, in the order the kernels take them."""
        return (self.meta, self.offs, self.bits, self.waits, self.wait_off, self.rows,
                self.cols, self.tslot, self.pool, self.owner, self.stats)

    def value(self, p: int, i: int, j: int) -> int:
        """``D`` of pair ``p`` at (i, j) (-1: collides or cannot reach the goal)."""
        return int(ctg_at(*self.args(), p, i, j))

    def hit(self, p: int, i: int, j: int) -> bool:
        return bool(pair_hit(self.meta, self.offs, self.bits, p, i, j))


@numba.njit(cache=True, nogil=True, inline="always")
def pair_hit(meta, offs, bits, p, i, j):  # pragma: no cover - compiled
    """Pair ``p`` collides with its first robot at step i and its second at step j."""
    t = meta[p, M_TILE]
    r = i // t
    c = j // t
    off = offs[meta[p, M_OBASE] + r * meta[p, M_GCOLS] + c]
    if off < 0:
        return True
    w = min(t, meta[p, M_N2] - c * t)
    idx = (i - r * t) * w + (j - c * t)
    return (bits[meta[p, M_BBASE] + off + (idx >> 3)] >> (7 - (idx & 7))) & 1 == 1


@numba.njit(cache=True, nogil=True)
def _mark_busy(meta, offs, bits, wait_off, p, busy):  # pragma: no cover - compiled
    """Marks in ``busy`` the rows (first robot) and columns (second robot) of pair ``p``
    that hold a True cell; a tile that is not stored is True in every cell."""
    n1 = meta[p, M_N1]
    n2 = meta[p, M_N2]
    t = meta[p, M_TILE]
    gcols = meta[p, M_GCOLS]
    a0 = wait_off[meta[p, M_PA]]
    b0 = wait_off[meta[p, M_PB]]
    for r in range((n1 + t - 1) // t):
        for c in range(gcols):
            i0 = r * t
            j0 = c * t
            h = min(t, n1 - i0)
            w = min(t, n2 - j0)
            off = offs[meta[p, M_OBASE] + r * gcols + c]
            if off < 0:
                for i in range(i0, i0 + h):
                    busy[a0 + i] = True
                for j in range(j0, j0 + w):
                    busy[b0 + j] = True
                continue
            base = meta[p, M_BBASE] + off
            for q in range((h * w + 7) >> 3):
                byte = bits[base + q]
                if byte == 0:
                    continue
                for bit in range(8):
                    if (byte >> (7 - bit)) & 1:
                        idx = q * 8 + bit
                        busy[a0 + i0 + idx // w] = True
                        busy[b0 + j0 + idx % w] = True


@numba.njit(cache=True, nogil=True, inline="always")
def _step(d_diag, d_down, d_right, wa_i, wb_j):  # pragma: no cover - compiled
    """One cell of the backward recurrence (``scheduler.dp._cost_to_go_2d_kernel``)."""
    best = INF
    if d_diag >= 0:
        best = d_diag
    if wb_j and d_down >= 0 and d_down < best:  # robot a runs, robot b waits at j
        best = d_down
    if wa_i and d_right >= 0 and d_right < best:  # robot b runs, robot a waits at i
        best = d_right
    return np.int32(best + 1) if best < INF else np.int32(-1)


@numba.njit(cache=True, nogil=True)
def _checkpoint_pass(meta, offs, bits, waits, wait_off, p, T, rows, cols):  # pragma: no cover
    """The exact backward pass over pair ``p``'s whole matrix, keeping rows ``i % T == 0``
    and columns ``j % T == 0`` of the cost-to-go."""
    n1 = meta[p, M_N1]
    n2 = meta[p, M_N2]
    wa0 = wait_off[meta[p, M_PA]]
    wb0 = wait_off[meta[p, M_PB]]
    rb = meta[p, M_RBASE]
    cb = meta[p, M_CBASE]
    t = meta[p, M_TILE]
    gcols = meta[p, M_GCOLS]
    obase = meta[p, M_OBASE]
    bbase = meta[p, M_BBASE]
    nxt = np.full(n2 + 1, -1, dtype=np.int32)
    cur = np.full(n2 + 1, -1, dtype=np.int32)
    for i in range(n1 - 1, -1, -1):
        wa_i = waits[wa0 + i]
        r = i // t
        ri = i - r * t
        for c in range((n2 - 1) // t, -1, -1):
            off = offs[obase + r * gcols + c]
            j0 = c * t
            j1 = min(j0 + t, n2)
            w = j1 - j0
            for j in range(j1 - 1, j0 - 1, -1):
                if off < 0:
                    cur[j] = -1
                    continue
                idx = ri * w + (j - j0)
                if (bits[bbase + off + (idx >> 3)] >> (7 - (idx & 7))) & 1:
                    cur[j] = -1
                elif i == n1 - 1 and j == n2 - 1:
                    cur[j] = 0
                else:
                    cur[j] = _step(nxt[j + 1], nxt[j], cur[j + 1], wa_i, waits[wb0 + j])
        if i % T == 0:
            base = rb + (i // T) * n2
            for j in range(n2):
                rows[base + j] = cur[j]
        for q in range((n2 - 1) // T + 1):
            cols[cb + q * n1 + i] = cur[q * T]
        nxt, cur = cur, nxt


@numba.njit(cache=True, nogil=True)
def _fill_block(meta, offs, bits, waits, wait_off, rows, cols, p, br, bc,
                out):  # pragma: no cover - compiled
    """Block (br, bc) of pair ``p``'s cost-to-go into ``out (T*T,)`` from the checkpoints:
    the same recurrence as :func:`_checkpoint_pass`, so the same values."""
    T = CTG_TILE
    n1 = meta[p, M_N1]
    n2 = meta[p, M_N2]
    wa0 = wait_off[meta[p, M_PA]]
    wb0 = wait_off[meta[p, M_PB]]
    rb = meta[p, M_RBASE]
    cb = meta[p, M_CBASE]
    i0 = br * T
    i1 = min(i0 + T, n1)
    j0 = bc * T
    j1 = min(j0 + T, n2)
    for i in range(i1 - 1, i0 - 1, -1):
        wa_i = waits[wa0 + i]
        for j in range(j1 - 1, j0 - 1, -1):
            if pair_hit(meta, offs, bits, p, i, j):
                v = np.int32(-1)
            elif i == n1 - 1 and j == n2 - 1:
                v = np.int32(0)
            else:
                # below (row i + 1) and right (column j + 1), inside or outside the block
                if i + 1 >= n1:
                    d_down = np.int32(-1)
                    d_diag = np.int32(-1)
                elif i + 1 == i1:
                    d_down = rows[rb + (i1 // T) * n2 + j]
                    d_diag = rows[rb + (i1 // T) * n2 + j + 1] if j + 1 < n2 else np.int32(-1)
                else:
                    d_down = out[(i + 1 - i0) * T + (j - j0)]
                    if j + 1 >= n2:
                        d_diag = np.int32(-1)
                    elif j + 1 == j1:
                        d_diag = cols[cb + (j1 // T) * n1 + i + 1]
                    else:
                        d_diag = out[(i + 1 - i0) * T + (j + 1 - j0)]
                if j + 1 >= n2:
                    d_right = np.int32(-1)
                elif j + 1 == j1:
                    d_right = cols[cb + (j1 // T) * n1 + i]
                else:
                    d_right = out[(i - i0) * T + (j + 1 - j0)]
                v = _step(d_diag, d_down, d_right, wa_i, waits[wb0 + j])
            out[(i - i0) * T + (j - j0)] = v


@numba.njit(cache=True, nogil=True, inline="always")
def ctg_at(meta, offs, bits, waits, wait_off, rows, cols, tslot, pool, owner, stats, p, i,
           j):  # pragma: no cover - compiled
    """Pair ``p``'s exact cost-to-go at (i, j); -1 where it collides or cannot reach the
    goal. Recomputes the block holding (i, j) when it is not cached."""
    T = CTG_TILE
    br = i // T
    bc = j // T
    ti = meta[p, M_TSBASE] + br * meta[p, M_TGCOLS] + bc
    s = tslot[ti]
    if s < 0:
        s = stats[0]
        stats[0] = (s + 1) % pool.shape[0]
        stats[1] += 1
        old = owner[s]
        if old >= 0:
            tslot[old] = -1
        _fill_block(meta, offs, bits, waits, wait_off, rows, cols, p, br, bc, pool[s])
        owner[s] = ti
        tslot[ti] = s
    return pool[s, (i - br * T) * T + (j - bc * T)]
