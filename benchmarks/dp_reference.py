"""``scheduler.dp.dp_2d`` as it was at the start of this round (main ce615b4), kept as the
before-reference of ``bench_scheduler.py --detours-only``: the windowed uint16 rows with byte
flags for the robot-1 improvements, sliced row loops, the 4 x 4 block-grid bound. Same
makespan and path as ``dp_2d`` now (the benchmark asserts it). Not imported by the package.
"""
from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from scheduler.dp import _dp_2d_backpointers

# The 2-D dp proper: rows of g = (moves so far) - i as uint16, computed a row at a time with
# vectorised loops, each row kept only over its window of reachable cells.
#
# g counts the moves in which robot 0 waited (robot 1 ran alone): the diagonal and the
# robot-0-only moves leave it unchanged, a robot-1-only move adds one, so a row is
# ``min(diagonal, robot-0 move)`` taken from the row above (one vectorised min over the row),
# then a left-to-right pass for the robot-1 moves. That pass is sequential, but it changes a
# cell only where its left neighbour plus one beats what came from above, which is rare (the
# cells under the lower edge of a collision region): a vectorised pass marks those columns
# and only the chains they start are followed. g <= j < 2^16 - 1, so the rows are uint16 and
# 0xFFFF is "unreachable". The values are kept (2 bytes per cell of the windows), and the path
# is traced from them with the moves' order of preference (both run, then robot 0 alone, then
# robot 1 alone): the path of the back-pointer pass, bit for bit.
G_INF = np.uint16(0xFFFF)
G_MAX_STEPS = 0xFFFE  # robot 1's step count up to which g fits uint16
_UNBOUNDED = 1 << 62
_SMALL_CELLS = 1 << 24  # up to this size one unbounded pass (about 1 ms per 3 M cells)
_FIRST_SLACK = 64  # larger matrices: bounded passes, slack 64, 256, 1024, ... then unbounded
WINDOW_CELLS_LIMIT = 1 << 29  # 1 GiB of uint16 values; beyond, the back-pointer pass
_SLACK_GROWTH = 4  # the last pass at most 4x the slack needed, all passes 4/3 of it


@numba.njit(cache=False, nogil=True)
def _from_above(prev, cur, row, m1, s, e):  # pragma: no cover - compiled
    """Columns [s, e) of a row from the row above: both run, or robot 0 runs alone (robot 1
    waits at j: ``m1[j]`` 0 where it may, 0xFFFF where not); a colliding cell is 0xFFFF.
    ``prev[j + 1]`` / ``cur[j + 1]`` hold column j."""
    # views from 0: numba's wraparound check on a possibly negative index would keep the
    # loop from vectorising
    diag = prev[s:e]
    up = prev[s + 1:e + 1]
    mask = m1[s:e]
    cells = row[s:e]
    out = cur[s + 1:e + 1]
    for q in range(e - s):
        out[q] = min(diag[q], up[q] | mask[q]) | (np.uint16(0) - cells[q])


@numba.njit(cache=False, nogil=True)
def _mark_improvements(cur, row, flags, s, e):  # pragma: no cover - compiled
    """``flags[j] = 1`` for j in [s + 1, e) where column j is free and its left neighbour
    plus one robot-1 move beats it (the chains of robot-1 moves start there)."""
    if e <= s + 1:
        return
    lefts = cur[s + 1:e]
    heres = cur[s + 2:e + 1]
    cells = row[s + 1:e]
    out = flags[s + 1:e]
    for q in range(e - s - 1):  # no reduction in the loop: it would halve its speed
        out[q] = (np.int32(lefts[q]) + np.int32(1) < np.int32(heres[q])) & (cells[q] == 0)


@numba.njit(cache=False, nogil=True)
def _follow_chains(cur, row, flags, s, e):  # pragma: no cover - compiled
    """The robot-1 moves inside [s, e): from each marked column, while they improve (the
    marks are read eight at a time and cleared)."""
    words = flags.view(np.uint64)
    w = (s + 1) >> 3
    last = (e - 1) >> 3
    q = s + 1
    while w <= last:
        if words[w] == 0:
            w += 1
            continue
        q = max(w << 3, q)
        qe = min((w << 3) + 8, e)
        while q < qe:
            if flags[q]:
                v = np.int64(cur[q]) + 1
                while q < e and row[q] == 0 and v < cur[q + 1]:
                    cur[q + 1] = np.uint16(v)
                    v += 1
                    q += 1
            else:
                q += 1
        words[w] = 0
        w += 1
        while w < (q >> 3):  # words a chain ran over
            words[w] = 0
            w += 1


@numba.njit(cache=False, nogil=True)
def _extend(cur, row, e, n1, n2, i, bound):  # pragma: no cover - compiled
    """Robot-1 moves past the window, from column e - 1 while free and within ``bound``
    (along them g grows by one per column and the lower bound on the remaining makespan
    falls by at most one, so past the first cell over the bound all are); returns the new
    end."""
    v = np.int64(cur[e]) + 1
    j = e
    while j < n2 and v < 0xFFFF and row[j] == 0 and \
            v + i + max(n1 - 1 - i, n2 - 1 - j) <= bound:
        cur[j + 1] = np.uint16(v)
        v += 1
        j += 1
    return j


@numba.njit(cache=False, nogil=True)
def _copy(src, dst):  # pragma: no cover - compiled
    """dst[:] = src[:] as one vectorised loop (numba's slice assignment is several times
    slower)."""
    for q in range(src.shape[0]):
        dst[q] = src[q]


@numba.njit(cache=False, nogil=True)
def dp_2d_windows_kernel(collision, wait0, wait1, bound, capacity, limit):  # pragma: no cover
    """Forward pass: ``(rows, lo (n1,), hi (n1,), off (n1 + 1,), buf uint16)``.

    Row i's g values for columns ``lo[i]..hi[i]`` are ``buf[off[i]:off[i + 1]]`` (0xFFFF:
    unreachable or colliding); ``rows < n1`` when row ``rows`` has no reachable cell. A row's
    window is trimmed at both ends to the cells whose cost plus the lower bound
    ``max(n1-1-i, n2-1-j)`` on their remaining makespan is at most ``bound``; every cell of a
    schedule of makespan <= bound passes, so when the goal's cost is <= bound it and the
    traced path are those of the unbounded pass. ``capacity``: first size of ``buf`` (it
    grows by doubling); ``rows = -1`` when the windows would need more than ``limit``
    cells. Needs ``n2 <= G_MAX_STEPS``.
    """
    n1, n2 = collision.shape
    cells = collision.view(np.uint8)
    inf = G_INF
    m1 = np.empty(n2, dtype=np.uint16)
    for j in range(n2):
        m1[j] = 0 if wait1[j] else inf
    prev = np.full(n2 + 2, inf, dtype=np.uint16)  # prev[j + 1] holds column j
    cur = np.full(n2 + 2, inf, dtype=np.uint16)
    flags = np.zeros(((n2 + 16) >> 3) << 3, dtype=np.uint8)
    lo = np.zeros(n1, dtype=np.int64)
    hi = np.full(n1, -1, dtype=np.int64)
    off = np.zeros(n1 + 1, dtype=np.int64)
    buf = np.empty(max(min(capacity, limit), 16), dtype=np.uint16)
    plo = 0
    phi = -1
    for i in range(n1):
        row = cells[i]
        if i == 0:
            s = 0
            e = 1
            cur[0] = inf
            cur[1] = inf if row[0] else 0
        else:
            s = plo
            e = min(phi + 2, n2)
            cur[s] = inf  # column s - 1
            _from_above(prev, cur, row, m1, s, e)
        end = e
        if wait0[i]:
            _mark_improvements(cur, row, flags, s, e)
            _follow_chains(cur, row, flags, s, e)
            end = _extend(cur, row, e, n1, n2, i, bound)
        a = s
        b = end - 1
        while a <= b:
            g = cur[a + 1]
            if g != inf and np.int64(g) + i + max(n1 - 1 - i, n2 - 1 - a) <= bound:
                break
            a += 1
        while b >= a:
            g = cur[b + 1]
            if g != inf and np.int64(g) + i + max(n1 - 1 - i, n2 - 1 - b) <= bound:
                break
            b -= 1
        if a > b:
            return i, lo, hi, off, buf
        need = off[i] + b - a + 1
        if need > buf.shape[0]:
            if need > limit:
                return -1, lo, hi, off, buf
            grown = np.empty(min(max(need, 2 * buf.shape[0]), limit), dtype=np.uint16)
            _copy(buf[:off[i]], grown[:off[i]])
            buf = grown
        _copy(cur[a + 1:b + 2], buf[off[i]:need])
        lo[i] = a
        hi[i] = b
        off[i + 1] = need
        cur[a] = inf  # the next row reads columns a - 1 .. b + 1 of this one
        cur[b + 2] = inf
        prev, cur = cur, prev
        plo = a
        phi = b
    return n1, lo, hi, off, buf


@numba.njit(cache=False, nogil=True, inline="always")
def _g_at(lo, hi, off, buf, i, j):  # pragma: no cover - compiled
    if j < lo[i] or j > hi[i]:
        return np.int64(0xFFFF)
    return np.int64(buf[off[i] + j - lo[i]])


@numba.njit(cache=False, nogil=True)
def trace_windows_2d(lo, hi, off, buf, wait1, n1, n2, length):  # pragma: no cover
    """The path (int64 (length, 2)) back from the goal: at each cell the first of (both ran,
    robot 0 ran, robot 1 ran) whose predecessor's cost is one less (same g for the first
    two), the order in which the back-pointer pass breaks ties."""
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        g = _g_at(lo, hi, off, buf, i, j)
        if i > 0 and j > 0 and _g_at(lo, hi, off, buf, i - 1, j - 1) == g:
            i -= 1
            j -= 1
        elif i > 0 and wait1[j] and _g_at(lo, hi, off, buf, i - 1, j) == g:
            i -= 1
        else:
            j -= 1
    return path


def _goal_cost(rows: int, lo, hi, off, buf, n1: int, n2: int) -> int:
    """The goal's makespan from a windowed pass, or -1 when it was not reached."""
    if rows < n1 or hi[n1 - 1] != n2 - 1:
        return -1
    g = int(buf[off[n1] - 1])
    return -1 if g == int(G_INF) else g + n1 - 1


def _farthest_windows(rows: int, lo, hi) -> tuple[int, int] | None:
    """Reachable cell with the largest i + j (the first such row) of an unbounded pass, whose
    windows end at a reachable cell."""
    if rows == 0:
        return None
    score = np.arange(rows) + hi[:rows]
    i = int(np.argmax(score))
    return i, int(hi[i])


def _pure_parallel_free(collision: np.ndarray) -> bool:
    """Both robots run from the start until one has finished: every cell of it is free (a
    finished robot may always wait)."""
    n1, n2 = collision.shape
    k = min(n1, n2)
    idx = np.arange(k)
    if collision[idx, idx].any():
        return False
    return not (collision[k - 1:, n2 - 1].any() if n1 >= n2 else collision[n1 - 1, k - 1:].any())


_COARSE = 4  # block side of the grid whose makespan bounds the fine pass (small matrices)
_COARSE_MIN_SIDE = 64


def block_waits(wait0: np.ndarray, wait1: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """The wait masks of the ``f x f`` block grid: a robot may wait in a block only where it
    may wait at every step of it."""
    out = []
    for w in (wait0, wait1):
        m = -(-len(w) // f)
        padded = np.ones(m * f, dtype=np.bool_)
        padded[:len(w)] = w
        out.append(padded.reshape(m, f).all(axis=1))
    return out[0], out[1]


@numba.njit(cache=False, nogil=True)
def _block_grid_4(collision):  # pragma: no cover - compiled
    """``bool (ceil(n1/4), ceil(n2/4))``: a block collides when any of its 4 x 4 cells does
    (four rows OR-ed, then four columns read as one 32-bit word; views from 0 vectorise)."""
    n1, n2 = collision.shape
    cells = collision.view(np.uint8)
    m1 = (n1 + 3) // 4
    m2 = (n2 + 3) // 4
    acc = np.zeros(4 * m2, dtype=np.uint8)
    words = acc.view(np.uint32)
    out = np.empty((m1, m2), dtype=np.bool_)
    for b in range(m1):
        acc[:] = 0
        dst = acc[:n2]
        for i in range(4 * b, min(4 * b + 4, n1)):
            src = cells[i]
            for q in range(n2):
                dst[q] |= src[q]
        row = out[b]
        for q in range(m2):
            row[q] = words[q] != 0
    return out


def coarse_upper_bound(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray
                       ) -> int | None:
    """An upper bound on the optimal makespan from the conservative ``4 x 4`` block grid (a
    block collides when any of its cells does; waits as in :func:`block_waits`): a schedule
    through it maps to a free fine one of at most 4 times its makespan plus 8. None when
    that grid has no schedule (narrow corridors)."""
    f = _COARSE
    blocks = _block_grid_4(collision)
    w0, w1 = block_waits(wait0, wait1, f)
    m1, m2 = blocks.shape
    rows, lo, hi, off, buf = dp_2d_windows_kernel(blocks, w0, w1, _UNBOUNDED, m1 * m2,
                                                  m1 * m2)
    cost = _goal_cost(rows, lo, hi, off, buf, m1, m2)  # the makespan alone: no trace
    return None if cost < 0 else f * cost + 2 * f


def dp_2d_bounds(collision: np.ndarray, wait0: np.ndarray | None = None,
                 wait1: np.ndarray | None = None) -> list[int]:
    """The bounds of the windowed passes of :func:`dp_2d`, tightest first (the last one,
    unbounded, always reaches the goal when a schedule exists; a bound that is known to
    be at least the optimum ends the list). The lower bound when the pure-parallel schedule
    is free; up to ``_SMALL_CELLS`` cells the block grid's makespan (with the masks); above,
    the lower bound plus a growing slack (the block grid would read the whole matrix)."""
    n1, n2 = collision.shape
    low = max(n1, n2) - 1
    if _pure_parallel_free(collision):
        # a schedule of the lower bound exists: the tightest band holds it (unbounded after
        # it only for masks that forbid a finished robot to wait, which wait_masks never gives)
        return [low, _UNBOUNDED]
    if n1 * n2 <= _SMALL_CELLS:
        if min(n1, n2) < _COARSE_MIN_SIDE or wait0 is None or wait1 is None:
            return [_UNBOUNDED]
        guess = coarse_upper_bound(collision, wait0, wait1)
        return [_UNBOUNDED] if guess is None or guess >= n1 + n2 else [guess, _UNBOUNDED]
    out = []
    slack = _FIRST_SLACK
    while slack < n1 + n2:
        out.append(low + slack)
        slack *= _SLACK_GROWTH
    return [*out, _UNBOUNDED]


def dp_2d_windows(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray,
                  bounds: Sequence[int]):
    """:func:`dp_2d` by windowed passes bounded by each of ``bounds`` in turn, until one
    reaches the goal; the last should be unbounded (``1 << 62``) so that infeasibility is
    proven and the farthest state found."""
    n1, n2 = collision.shape
    low = max(n1, n2) - 1
    rows, lo, hi = 0, None, None
    for bound in bounds:
        width = n2 if bound >= n1 + n2 else min(n2, 2 * (bound - low) + abs(n1 - n2) + 64)
        rows, lo, hi, off, buf = dp_2d_windows_kernel(collision, wait0, wait1, int(bound),
                                                      n1 * width, WINDOW_CELLS_LIMIT)
        if rows < 0:  # the windows would outgrow the limit: 2 bits per cell instead
            return _dp_2d_backpointers(collision, wait0, wait1)
        cost = _goal_cost(rows, lo, hi, off, buf, n1, n2)
        if 0 <= cost <= bound:
            return trace_windows_2d(lo, hi, off, buf, wait1, n1, n2, cost + 1), cost, (
                n1 - 1, n2 - 1)
        del buf
    if bounds and bounds[-1] >= _UNBOUNDED:
        return None, -1, _farthest_windows(rows, lo, hi)
    return None, -1, None


def dp_2d_before(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray):
    """Optimal 2-D schedule: ``(path int64 (S, 2) or None, makespan or -1, farthest (i, j))``.

    Inputs must already be checked (``as_collision_matrix``, ``wait_masks``). Windowed passes
    bounded by :func:`dp_2d_bounds` (each exact whenever it reaches the goal), then
    unbounded. Memory: 2 bytes per cell of the
    windows. Ties prefer the move in which most robots run, as in the back-pointer pass.
    """
    if collision.shape[1] > G_MAX_STEPS:
        return _dp_2d_backpointers(collision, wait0, wait1)
    return dp_2d_windows(collision, wait0, wait1, dp_2d_bounds(collision, wait0, wait1))

