"""Block-wise exact ``dp``: a plan's makespan from its piece-pair blocks, without composing its
collision matrix.

The composed problem of a plan is a grid of rectangles: rows cut at every piece boundary and
wherever unit 0's wait mask changes, columns likewise for unit 1. A rectangle either lies in
a stored block (some of its cells may collide) or in a free one (no cell collides), and in it
each unit's wait mask is constant. The dp's cost ``D(i, j)`` (fewest 4 ms steps from the
start to cell (i, j); the moves of :func:`scheduler.dp.dp_2d_kernel`: both run, unit 0 runs
while unit 1 waits at column j if ``wait1[j]``, unit 1 runs while unit 0 waits at row i if
``wait0[i]``) is carried from rectangle to rectangle on their boundaries only: each rectangle
reads ``D`` on the row above it and the column left of it and writes ``D`` on its own last
row and last column.

- A stored rectangle is swept cell by cell, reading the packed bits in place.
- A free rectangle of height H and width W is passed in O(H + W). Inside it the fewest steps
  from an entry cell at offset (di, dj) are ``max(di, dj)``. That offset is allowed only
  when ``di <= dj`` if unit 1 may not wait there (no robot-0-alone moves), and only when
  ``dj <= di`` if unit 0 may not wait there. The far row's values are then a sliding-window
  minimum plus a running minimum over the near row, and suffix / prefix minima over the side
  column.

The result equals ``dp`` on the composed matrix exactly (``tests/test_planning.py`` checks it
against the dense solve); only the makespan comes out (the reported plan's schedule is then
solved densely, once). The cost is O(boundaries + stored cells) instead of O(n0 x n1).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np

from .evaluate import Plan, plan_keys

INF = np.int64(1 << 40)


# ------------------------------------------------------------------ free rectangles, O(H + W)
@numba.njit(cache=True, nogil=True)
def _from_near(near, dist, along_ok, side_ok, out, window):  # pragma: no cover - compiled
    """Far side of a free rectangle from the boundary line facing it.

    ``near (W + 1,)``: ``D`` on the line before the rectangle, its corner first (index t = 0
    is the corner, t = x + 1 faces far cell x); ``dist``: rectangle depth (H >= 1) across;
    ``along_ok``: a unit may cross alone (the other one waits); ``side_ok``: a unit may move
    sideways alone. Writes ``out (W,)`` = min over t of ``near[t] + max(dist, x + 1 - t)``
    over the allowed offsets; ``window``: int64 scratch of at least W + 1.
    """
    w = out.shape[0]
    window[0] = 0  # the corner
    head = 0
    tail = 1
    run = INF  # min over t <= x - dist of near[t] - t
    for x in range(w):
        best = INF
        hi = x + 1
        lo = hi - dist
        if along_ok:
            # sliding minimum of near over t in [max(0, lo), hi]
            while tail > head and near[window[tail - 1]] >= near[hi]:
                tail -= 1
            window[tail] = hi
            tail += 1
            while window[head] < lo:
                head += 1
            v = near[window[head]] + dist
            best = min(best, v)
        elif lo >= 0:
            v = near[lo] + dist
            best = min(best, v)
        if side_ok:
            t = lo - 1  # offsets dj = x + 1 - t > dist
            if t >= 0:
                v = near[t] - t
                run = min(run, v)
            if run < INF:
                v = run + x + 1
                best = min(best, v)
        out[x] = best if best < INF else INF


@numba.njit(cache=True, nogil=True)
def _from_side(side, n_out, along_ok, side_ok, out, suffix, prefix):  # pragma: no cover
    """Far side of a free rectangle from the boundary line at its side.

    ``side (H,)``: ``D`` on the line beside the rectangle (no corner), index y, so the far
    side lies at ``di = H - 1 - y`` along and ``dj = x + 1`` across from entry y. Writes
    ``out (n_out,)`` = min over y of ``side[y] + max(di, dj)`` over the allowed offsets:
    ``di > dj`` needs ``along_ok``, ``di < dj`` needs ``side_ok``. ``suffix``, ``prefix``:
    int64 scratch of at least H.
    """
    h = side.shape[0]
    # m[d] = side[h - 1 - d]; suffix[d] = min_{e >= d} m[e] + e; prefix[d] = min_{e <= d} m[e]
    acc = INF
    for d in range(h - 1, -1, -1):
        v = side[h - 1 - d] + d
        acc = min(acc, v)
        suffix[d] = acc
    acc = INF
    for d in range(h):
        v = side[h - 1 - d]
        acc = min(acc, v)
        prefix[d] = acc
    for x in range(n_out):
        dj = x + 1
        best = INF
        if dj <= h - 1:
            if along_ok:
                v = suffix[dj]
            else:
                v = side[h - 1 - dj] + dj
            best = min(best, v)
        if side_ok:
            e = min(dj, h) - 1
            v = prefix[e] + dj
            best = min(best, v)
        out[x] = best if best < INF else INF


# ------------------------------------------------------------------ the pass over rectangles
FREE_BLOCK = -1  # block_off code: no cell of the piece pair collides
UNKNOWN_BLOCK = -2  # block_off code: not computed yet (and not proven free)


@numba.njit(cache=True, nogil=True)
def blockwise_kernel(r_start, r_len, r_wait, r_piece, r_local,
                     c_start, c_len, c_wait, c_piece, c_local,
                     block_off, block_stride, bits, wait0, wait1,
                     bound, unknown_blocked, entered, blocked):  # pragma: no cover
    """Minimum makespan [steps] over the rectangle grid (``>= INF``: none within ``bound``).

    Row segments ``r_*`` (start row, length, constant wait of unit 0, piece index, first row
    inside the piece's block rows), column segments ``c_*`` likewise for unit 1;
    ``block_off (S0, S1)``: byte offset of the stored block of piece pair (a, b) in ``bits``,
    :data:`FREE_BLOCK` or :data:`UNKNOWN_BLOCK`; ``block_stride (S1,)``: bytes per block row
    for column piece b (bits as ``np.packbits(axis=1)``); ``wait0 (n0,)``, ``wait1 (n1,)``:
    per-step wait masks.

    ``bound``: cells whose cost plus the consistent lower bound ``max(n0-1-i, n1-1-j)`` on
    their remaining makespan exceed it are dropped, as in ``dp_2d_kernel`` (exact whenever
    the goal is reached: no cell of a schedule within the bound is dropped). Since cost plus
    that bound never decreases along a path, dropping only on rectangle boundaries drops
    the same schedules. Unknown blocks are passed as free (``unknown_blocked`` False: the
    result is a lower bound, and ``entered[a, b]`` is set where a schedule within the bound
    leaves such a block: only those blocks can change the result) or as colliding in every
    cell (True: an upper bound). ``blocked (B, 4)``: rectangles ``[r_lo, r_hi) x [c_lo,
    c_hi)`` of cells that collide whatever the blocks say (ply barriers); the segments are
    cut at their edges, so a rectangle of the grid lies wholly inside or outside each.
    """
    n0 = wait0.shape[0]
    n1 = wait1.shape[0]
    big = 1
    for s in range(r_len.shape[0]):
        big = max(big, r_len[s])
    for s in range(c_len.shape[0]):
        big = max(big, c_len[s])
    below = np.full(n1 + 1, INF, dtype=np.int64)  # below[j + 1] = D(last row done, j)
    left = np.full(n0, INF, dtype=np.int64)  # D(i, last column done) of the current rows
    near = np.empty(big + 1, dtype=np.int64)
    side = np.empty(big + 1, dtype=np.int64)
    out = np.empty(big, dtype=np.int64)
    out2 = np.empty(big, dtype=np.int64)
    s1 = np.empty(big + 1, dtype=np.int64)
    s2 = np.empty(big + 1, dtype=np.int64)
    win = np.empty(big + 2, dtype=np.int64)
    prev = np.empty(big + 1, dtype=np.int64)
    cur = np.empty(big + 1, dtype=np.int64)
    for rs in range(r_start.shape[0]):
        r0 = r_start[rs]
        h = r_len[rs]
        a_ok = r_wait[rs]
        for y in range(h):
            left[r0 + y] = INF
        corner = np.int64(-1) if r0 == 0 else INF  # D(r0 - 1, -1): the virtual start (-1, -1)
        any_finite = False
        last_row = r0 + h - 1
        for cs in range(c_start.shape[0]):
            c0 = c_start[cs]
            w = c_len[cs]
            b_ok = c_wait[cs]
            last_col = c0 + w - 1
            next_corner = below[c0 + w]
            # near row: D(r0 - 1, c0 - 1 .. c0 + w - 1)
            near[0] = corner
            live = corner < INF
            for x in range(w):
                v = below[c0 + 1 + x]
                near[x + 1] = v
                if v < INF:
                    live = True
            for y in range(h):
                if left[r0 + y] < INF:
                    live = True
            corner = next_corner
            off = block_off[r_piece[rs], c_piece[cs]]
            barred = False
            for q in range(blocked.shape[0]):
                if (blocked[q, 0] <= r0 and r0 + h <= blocked[q, 1] and blocked[q, 2] <= c0
                        and c0 + w <= blocked[q, 3]):
                    barred = True
                    break
            if not live or barred or (off == UNKNOWN_BLOCK and unknown_blocked):
                for x in range(w):
                    below[c0 + 1 + x] = INF
                for y in range(h):
                    left[r0 + y] = INF
                continue
            if off < 0:
                # free: far row from the near row and the side column, likewise the far column
                for y in range(h):
                    side[y] = left[r0 + y]
                _from_near(near[:w + 1], h, b_ok, a_ok, out[:w], win)
                _from_side(side[:h], w, b_ok, a_ok, out2[:w], s1, s2)
                leaves = False
                for x in range(w):
                    v = min(out[x], out2[x])
                    if v + max(n0 - 1 - last_row, n1 - 1 - (c0 + x)) > bound:
                        v = INF
                    below[c0 + 1 + x] = v
                    if v < INF:
                        any_finite = True
                        leaves = True
                # far column: transpose (rows <-> columns, the two units' wait roles swap)
                side[0] = near[0]
                for y in range(h):
                    side[y + 1] = left[r0 + y]
                _from_near(side[:h + 1], w, a_ok, b_ok, out[:h], win)
                _from_side(near[1:w + 1], h, a_ok, b_ok, out2[:h], s1, s2)
                for y in range(h):
                    v = min(out[y], out2[y])
                    if v + max(n0 - 1 - (r0 + y), n1 - 1 - last_col) > bound:
                        v = INF
                    left[r0 + y] = v
                    if v < INF:
                        leaves = True
                if off == UNKNOWN_BLOCK and leaves:
                    entered[r_piece[rs], c_piece[cs]] = 1
            else:
                stride = block_stride[c_piece[cs]]
                lr0 = r_local[rs]
                lc0 = c_local[cs]
                for x in range(w + 1):
                    prev[x] = near[x]
                for y in range(h):
                    i = r0 + y
                    w0 = wait0[i]
                    row = off + (lr0 + y) * stride
                    cur[0] = left[i]
                    for x in range(w):
                        col = lc0 + x
                        if (bits[row + (col >> 3)] >> (7 - (col & 7))) & 1:
                            cur[x + 1] = INF
                            continue
                        best = prev[x]
                        if wait1[c0 + x] and prev[x + 1] < best:
                            best = prev[x + 1]
                        if w0 and cur[x] < best:
                            best = cur[x]
                        if best < INF and best + 1 + max(n0 - 1 - i, n1 - 1 - c0 - x) <= bound:
                            cur[x + 1] = best + 1
                        else:
                            cur[x + 1] = INF
                    left[i] = cur[w]
                    for x in range(w + 1):
                        prev[x] = cur[x]
                for x in range(w):
                    v = prev[x + 1]
                    below[c0 + 1 + x] = v
                    if v < INF:
                        any_finite = True
        if not any_finite:
            return INF
    return below[n1]


# ------------------------------------------------------------------ the evaluator
def _runs(mask: np.ndarray) -> list[tuple[int, int, bool]]:
    """``[(start, length, value)]`` of the constant runs of a bool array."""
    cuts = np.flatnonzero(mask[1:] != mask[:-1]) + 1
    edges = np.concatenate([[0], cuts, [len(mask)]])
    return [(int(a), int(b - a), bool(mask[a])) for a, b in zip(edges[:-1], edges[1:],
                                                                     strict=True)]


class Bounds(NamedTuple):
    """A plan's makespan [steps] from the blocks known so far, without new geometry:
    ``lower`` (unknown blocks free; -1: no schedule even so) and ``upper`` (unknown blocks
    colliding everywhere; -1: none found so); equal when every block the plan needs is
    known."""

    lower: int
    upper: int


class BlockwiseEvaluator:
    """Exact makespans of plans over a store's blocks (:func:`blockwise_kernel`).

    ``store``: a :class:`~sim.planning.store.PieceStore` (or anything with its ``piece``,
    ``status``, ``ensure`` and ``block`` methods). :meth:`makespan` computes only the blocks
    that a schedule within a bound can leave (see there); :meth:`bounds` computes no block.
    The packed blocks are copied once into one flat buffer; each evaluation builds the
    segment arrays (O(pieces)) and runs the kernel.
    """

    def __init__(self, store):
        self.store = store
        self._offsets: dict[tuple[str, str], int] = {}
        self._buffer = np.zeros(1 << 20, dtype=np.uint8)
        self._used = 0
        self._wait: list[dict[str, np.ndarray]] = [{}, {}]
        self.blocks_computed = 0

    def _offset(self, a: str, b: str) -> int:
        key = (a, b)
        if key not in self._offsets:
            status = self.store.status(a, b)
            if status == UNKNOWN_BLOCK:
                return UNKNOWN_BLOCK  # not cached: it may be computed later
            bits = self.store.block(a, b) if status else None
            if bits is None:
                self._offsets[key] = FREE_BLOCK
            else:
                flat = np.ascontiguousarray(bits, dtype=np.uint8).reshape(-1)
                need = self._used + flat.size
                if need > self._buffer.size:
                    grown = np.zeros(max(need, 2 * self._buffer.size), dtype=np.uint8)
                    grown[:self._used] = self._buffer[:self._used]
                    self._buffer = grown
                self._buffer[self._used:need] = flat
                self._offsets[key] = self._used
                self._used = need
        return self._offsets[key]

    def _piece_wait(self, k: int, key: str) -> np.ndarray:
        from jobs.phases import LAYUP

        if key not in self._wait[k]:
            self._wait[k][key] = np.asarray(self.store.piece(k, key).phase != LAYUP)
        return self._wait[k][key]

    def _segments(self, k: int, keys: list[str], cuts=()):
        """Segment arrays of unit k's composed program and its wait mask, also cut before
        each step in ``cuts``."""
        starts, lengths, waits, pieces, locals_ = [], [], [], [], []
        masks = []
        row = 0
        for s, key in enumerate(keys):
            skip = 0 if s == 0 else 1
            mask = self._piece_wait(k, key)[skip:]
            if s == len(keys) - 1:
                mask = mask.copy()
                mask[-1] = True  # a finished unit may always wait (scheduler.wait_masks)
            masks.append(mask)
            here = sorted({c - row for c in cuts if row < c < row + len(mask)})
            for a, n, v in _runs(mask):
                edges = [a] + [c for c in here if a < c < a + n] + [a + n]
                for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                    starts.append(row + lo)
                    lengths.append(hi - lo)
                    waits.append(v)
                    pieces.append(s)
                    locals_.append(skip + lo)
            row += len(mask)
        as64 = lambda x: np.asarray(x, dtype=np.int64)  # noqa: E731
        return (as64(starts), as64(lengths), np.asarray(waits, dtype=np.bool_), as64(pieces),
                as64(locals_), np.concatenate(masks))

    def _problem(self, plan: Plan):
        from .evaluate import plan_barriers

        keys = plan_keys(self.store, plan)
        rects = []
        for bar in plan_barriers(self.store, plan):
            # cells (s_waiting > wait_step) & (s_passing < pass_step), as scheduler.with_barriers
            waiting = (bar.wait_step + 1, 1 << 62)
            passing = (0, bar.pass_step)
            rects.append((*waiting, *passing) if bar.waiting == 0 else (*passing, *waiting))
        blocked = np.array(rects, dtype=np.int64).reshape(-1, 4)
        rows = self._segments(0, keys[0], {int(v) for r in rects for v in r[:2]})
        cols = self._segments(1, keys[1], {int(v) for r in rects for v in r[2:]})
        stride = np.array([(self.store.piece(1, b).n_steps + 7) // 8 for b in keys[1]],
                          dtype=np.int64)
        return keys, rows, cols, stride, blocked

    def _offsets_of(self, keys) -> np.ndarray:
        return np.array([[self._offset(a, b) for b in keys[1]] for a in keys[0]],
                        dtype=np.int64)

    def _pass(self, rows, cols, off, stride, blocked, bound, unknown_blocked):
        entered = np.zeros(off.shape, dtype=np.uint8)
        cost = int(blockwise_kernel(*rows[:5], *cols[:5], off, stride,
                                    self._buffer[:max(self._used, 1)], rows[5], cols[5],
                                    int(bound), bool(unknown_blocked), entered, blocked))
        return (-1 if cost >= int(INF) else cost), entered

    def bounds(self, plan: Plan) -> Bounds:
        """Lower and upper makespan bounds of ``plan`` from the known blocks only (its
        pieces are planned, no block is computed)."""
        keys, rows, cols, stride, blocked = self._problem(plan)
        off = self._offsets_of(keys)
        lower, _ = self._pass(rows, cols, off, stride, blocked, INF, False)
        if not (off == UNKNOWN_BLOCK).any():
            return Bounds(lower, lower)
        upper, _ = self._pass(rows, cols, off, stride, blocked, INF, True)
        return Bounds(lower, upper)

    def upper(self, plan: Plan) -> tuple[int, bool]:
        """``(makespan, exact)`` of ``plan`` from the known blocks in one pass (no block
        computed): exact when it needs no unknown block, else the upper bound with every
        unknown block colliding (-1: none found so)."""
        keys, rows, cols, stride, blocked = self._problem(plan)
        off = self._offsets_of(keys)
        unknown = bool((off == UNKNOWN_BLOCK).any())
        value, _ = self._pass(rows, cols, off, stride, blocked, INF, unknown)
        return value, not unknown

    def makespan(self, plan: Plan) -> int:
        """Exact minimum makespan [steps] of ``plan`` (-1 when no schedule exists); equal to
        ``scheduler.solve(compose(store, plan).matrix, "dp")``. Computes the blocks it
        needs.

        Deepening on the lower bound: the bound B starts at the optimistic makespan (every
        unknown block free), a lower bound on the optimum. At bound B the optimistic pass is
        repeated, computing the blocks it marks, until it marks none: it is then the exact
        pass bounded by B, which is the optimum when it reaches the goal. Else the optimum
        exceeds B, and so does the new optimistic makespan (a schedule within B through an
        unknown block would have marked it), which becomes the next B. Blocks that only
        schedules longer than the optimum could reach are never computed."""
        keys, rows, cols, stride, blocked = self._problem(plan)
        while True:
            off = self._offsets_of(keys)
            bound, _ = self._pass(rows, cols, off, stride, blocked, INF, False)
            if bound < 0:
                return -1  # no schedule even with every unknown block free
            while True:
                cost, entered = self._pass(rows, cols, off, stride, blocked, bound, False)
                todo = [(keys[0][a], keys[1][b]) for a, b in zip(*np.nonzero(entered),
                                                                 strict=True)]
                if not todo:
                    break
                self.store.ensure(todo)
                self.blocks_computed += len(todo)
                off = self._offsets_of(keys)
            if cost >= 0:
                return cost
