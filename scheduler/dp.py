"""Exact dynamic programming over the monotone coordination DAG (numba).

Cells are visited in lexicographic order, so every predecessor of a cell is final when the cell
is reached: one pass gives the exact minimum makespan (every move lasts one 4 ms step).

2-D (``dp_2d``): vectorised rows of uint16 values over each row's window of reachable cells
(2 bytes per cell of the windows; see ``dp_2d_windows_kernel``), the path traced from the
values; large matrices first by passes bounded near the lower bound. The back-pointer pass (2
bits per cell, one cell at a time) remains for robot-1 step counts above 65534. n-D: two
rolling cost slabs and k bits of back-pointers per cell. Ties prefer the move in which most
robots run.

Move codes: bit r set = robot r advances one step. In 2-D: 1 = robot 0 runs (robot 1 waits),
2 = robot 1 runs (robot 0 waits), 3 = both run (the diagonal).
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from ._checks import as_collision_matrix, wait_masks
from .errors import ScheduleInputError, SpaceTooLargeError

INF = np.int32(1 << 30)


# --------------------------------------------------------------------------------------------
# 2-D
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _cost_to_go_2d_kernel(collision, wait0, wait1):  # pragma: no cover - compiled
    n1, n2 = collision.shape
    out = np.full((n1, n2), -1, dtype=np.int32)
    if collision[n1 - 1, n2 - 1]:
        return out
    out[n1 - 1, n2 - 1] = 0
    for i in range(n1 - 1, -1, -1):
        for j in range(n2 - 1, -1, -1):
            if collision[i, j] or (i == n1 - 1 and j == n2 - 1):
                continue
            best = INF
            if i + 1 < n1 and j + 1 < n2:
                d = out[i + 1, j + 1]
                if d >= 0 and d < best:
                    best = d
            if i + 1 < n1 and wait1[j]:
                d = out[i + 1, j]
                if d >= 0 and d < best:
                    best = d
            if j + 1 < n2 and wait0[i]:
                d = out[i, j + 1]
                if d >= 0 and d < best:
                    best = d
            if best < INF:
                out[i, j] = best + 1
    return out


def cost_to_go_2d(collision: np.ndarray, can_wait: Sequence[object] | None = None) -> np.ndarray:
    """Exact remaining makespan ``int32 (n1, n2)`` from every cell to the goal (steps of 4 ms).

    ``collision``: ``bool (n1, n2)``, True = robot 0 at step i and robot 1 at step j collide.
    Moves from (i, j): (i+1, j) robot 0 runs (robot 1 waits at j), (i, j+1) robot 1 runs,
    (i+1, j+1) both run. ``can_wait``: optional ``(mask0 (n1,), mask1 (n2,))``. The result is
    -1 where the cell collides or the goal cannot be reached from it. The optimal actions of a
    free cell are the moves to a neighbour whose value is one less: the labels for RL.
    """
    c = as_collision_matrix(collision)
    w0, w1 = wait_masks(can_wait, c.shape)
    return _cost_to_go_2d_kernel(c, w0, w1)


@numba.njit(cache=True, nogil=True, inline="always")
def _blocked(collision, i, j, f):  # pragma: no cover - compiled
    """Cell (i, j) of the grid of ``f x f`` blocks collides: any of its cells does."""
    if f == 1:
        return collision[i, j]
    n1, n2 = collision.shape
    for a in range(i * f, min(i * f + f, n1)):
        for b in range(j * f, min(j * f + f, n2)):
            if collision[a, b]:
                return True
    return False


@numba.njit(cache=True, nogil=True)
def dp_2d_kernel(collision, wait0, wait1, back, bound):  # pragma: no cover - compiled
    """Forward pass; fills ``back`` (uint8 (n1, ceil(n2/4)), 2 bits/cell, zeroed by the
    caller); returns the goal's cost (>= INF when unreachable). See
    :func:`dp_2d_blocks_kernel` (blocks of 1 x 1)."""
    return dp_2d_blocks_kernel(collision, wait0, wait1, back, bound, 1)


@numba.njit(cache=True, nogil=True)
def dp_2d_blocks_kernel(collision, wait0, wait1, back, bound, f):  # pragma: no cover
    """Forward pass over the grid of ``f x f`` blocks of ``collision`` (a block collides when
    any of its cells does; ``f = 1``: the cells themselves, read as they are swept, so a
    bounded pass reads only its band of the matrix). ``wait0`` / ``wait1`` are the blocks'
    wait masks; fills ``back`` (uint8 (m1, ceil(m2/4)), 2 bits/block, zeroed by the
    caller); returns the goal's cost (>= INF when unreachable).

    Only the reachable window of each row is swept: row i cannot reach left of the first
    reachable column of row i-1, and right of its last one only through a chain of
    right-moves (robot 1 running alone), which is followed separately.

    ``bound``: cells whose cost plus the admissible, consistent lower bound
    ``max(n1-1-i, n2-1-j)`` on their remaining makespan exceeds it are dropped (left
    unreachable), which narrows each row's window to a band around the diagonal. No cell of
    an optimal schedule of makespan <= bound is dropped, nor any cheapest predecessor of one,
    so when the goal is reached its cost and the traced path are those of the unbounded pass.
    """
    n1 = -(-collision.shape[0] // f)
    n2 = -(-collision.shape[1] // f)
    prev = np.full(n2, INF, dtype=np.int32)
    cur = np.full(n2, INF, dtype=np.int32)
    plo = 0
    phi = n2 - 1
    for i in range(n1):
        w0 = wait0[i]
        start = plo & ~3
        stop = n2
        if i > 0:
            stop = min(n2, ((phi + 1) | 3) + 1)
        if start > 0:
            cur[start - 1] = INF
        packed = 0
        left = INF
        for j in range(start, stop):
            code = 0
            val = INF
            if not _blocked(collision, i, j, f):
                if i == 0 and j == 0:
                    val = 0
                else:
                    best = INF
                    if i > 0:
                        if j > 0:
                            d = prev[j - 1]
                            if d < best:
                                best = d
                                code = 3
                        if wait1[j]:
                            d = prev[j]
                            if d < best:
                                best = d
                                code = 1
                    if j > 0 and w0:
                        if left < best:
                            best = left
                            code = 2
                    if best < INF:
                        val = best + 1
                        if val + max(n1 - 1 - i, n2 - 1 - j) > bound:
                            val = INF
                            code = 0
            cur[j] = val
            left = val
            packed |= code << (2 * (j & 3))
            if (j & 3) == 3:
                back[i, j >> 2] = packed
                packed = 0
        if (stop & 3) != 0:
            back[i, (stop - 1) >> 2] = packed
        end = stop
        if left < INF and w0:  # the chain of robot-1-only moves past the window
            while end < n2 and not _blocked(collision, i, end, f):
                left += 1
                if left + max(n1 - 1 - i, n2 - 1 - end) > bound:
                    break
                cur[end] = left
                back[i, end >> 2] |= 2 << (2 * (end & 3))
                end += 1
        cur[end:] = INF
        hi = -1
        for q in range(end - 1, start - 1, -1):
            if cur[q] < INF:
                hi = q
                break
        if hi < 0:
            return INF
        lo = hi
        for q in range(start, hi + 1):
            if cur[q] < INF:
                lo = q
                break
        prev, cur = cur, prev
        plo = lo
        phi = hi
    return prev[n2 - 1]


@numba.njit(cache=True, nogil=True)
def trace_2d(back, n1, n2, length):  # pragma: no cover - compiled
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        code = (back[i, j >> 2] >> (2 * (j & 3))) & 3
        if code & 1:
            i -= 1
        if code & 2:
            j -= 1
    return path


@numba.njit(cache=True, nogil=True)
def farthest_2d(collision, back):  # pragma: no cover - compiled
    """Reachable cell with the largest i + j (a cell is reachable iff it has a back-pointer)."""
    n1, n2 = collision.shape
    bi = -1
    bj = -1
    best = -1
    for i in range(n1):
        for j in range(n2):
            reach = (i == 0 and j == 0 and not collision[0, 0]) or (
                ((back[i, j >> 2] >> (2 * (j & 3))) & 3) != 0
            )
            if reach and i + j > best:
                best = i + j
                bi = i
                bj = j
    return bi, bj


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


# The row loops index the whole arrays with unsigned (uint64) indices: numba's wraparound
# check on a possibly negative signed index keeps a loop from vectorising, and slicing views
# from 0 instead costs about as much per call as a window of a hundred cells takes. Each row
# is computed in place in the values buffer: column j of row i is ``buf[base[i] + j]``, with
# a 0xFFFF guard on either side of the row's window (the row below reads one column past
# each end), so no row is copied.
_U1 = np.uint64(1)


@numba.njit(cache=True, nogil=True, inline="always")
def _from_above(buf, po, co, row, m1, s, e):  # pragma: no cover - compiled
    """Columns [s, e) of a row (at ``buf[co + j]``) from the row above (at ``buf[po + j]``,
    guards at s - 1 and e - 1 included): both run, or robot 0 runs alone (robot 1 waits at
    j: ``m1[j]`` 0 where it may, 0xFFFF where not); a colliding cell is 0xFFFF."""
    pd = np.uint64(po - 1)
    pu = np.uint64(po)
    c = np.uint64(co)
    for q in range(np.uint64(s), np.uint64(e)):
        buf[c + q] = min(buf[pd + q], buf[pu + q] | m1[q]) | (np.uint16(0) - row[q])


@numba.njit(cache=True, nogil=True, inline="always")
def _mark_improvements(buf, co, row, marks, s, e):  # pragma: no cover - compiled
    """``marks[j]`` nonzero for j in [s + 1, e) where column j is free and its left
    neighbour plus one robot-1 move beats it (the chains of robot-1 moves start there).

    The marks are ``here ^ min(here, min(left, 0xFFFE) + 1)`` masked by ``cells - 1`` (a
    colliding column: 0): min, add, xor, and on uint16 lanes with plain stores, a form LLVM
    keeps in 16-bit lanes (comparisons, or the collision mask OR-ed in before the min, widen
    the loop to 64-bit lanes, about 4x slower; a masked store of byte flags stalls the word
    reads of :func:`_follow_chains`). ``min(left, 0xFFFE) + 1`` keeps an unreachable left
    neighbour at 0xFFFF."""
    one = np.uint16(1)
    cl = np.uint64(co - 1)
    c = np.uint64(co)
    for q in range(np.uint64(s + 1), np.uint64(e)):
        here = buf[c + q]
        marks[q] = (here ^ min(here, min(buf[cl + q], np.uint16(0xFFFE)) + one)) & \
            (np.uint16(row[q]) - one)


@numba.njit(cache=True, nogil=True, inline="always")
def _follow_chains(buf, co, row, marks, words, s, e):  # pragma: no cover - compiled
    """The robot-1 moves inside [s, e): from each marked column, while they improve. The
    marks of [s + 1, e) are read as 64-bit words (``words``: ``marks`` viewed as uint64),
    four columns each, eight words at a time; lanes outside the range are stale and
    ignored."""
    last = (e - 1) >> 2
    q = s + 1
    w = q >> 2
    while w <= last:
        if w + 8 <= last + 1:
            acc = words[w] | words[w + 1] | words[w + 2] | words[w + 3] | words[w + 4] | \
                words[w + 5] | words[w + 6] | words[w + 7]
            if acc == 0:
                w += 8
                continue
        if words[w] == 0:
            w += 1
            continue
        q = max(w << 2, q)
        qe = min((w << 2) + 4, e)
        while q < qe:
            if marks[q]:
                v = np.int64(buf[co + q - 1]) + 1
                while q < e and row[q] == 0 and v < buf[co + q]:
                    buf[co + q] = np.uint16(v)
                    v += 1
                    q += 1
            else:
                q += 1
        w = max(w + 1, q >> 2)  # past the words a chain ran over


@numba.njit(cache=True, nogil=True, inline="always")
def _extend(buf, co, row, e, n1, n2, i, bound):  # pragma: no cover - compiled
    """Robot-1 moves past the window, from column e - 1 while free and within ``bound``
    (along them g grows by one per column and the lower bound on the remaining makespan
    falls by at most one, so past the first cell over the bound all are); returns the new
    end."""
    v = np.int64(buf[co + e - 1]) + 1
    j = e
    while j < n2 and v < 0xFFFF and row[j] == 0 and \
            v + i + max(n1 - 1 - i, n2 - 1 - j) <= bound:
        buf[co + j] = np.uint16(v)
        v += 1
        j += 1
    return j


@numba.njit(cache=True, nogil=True)
def _copy(src, dst):  # pragma: no cover - compiled
    """dst[:] = src[:] as one vectorised loop (numba's slice assignment is several times
    slower)."""
    for q in range(src.shape[0]):
        dst[q] = src[q]


@numba.njit(cache=True, nogil=True)
def dp_2d_windows_kernel(collision, wait0, wait1, bound, capacity, limit):  # pragma: no cover
    """Forward pass: ``(rows, lo (n1,), hi (n1,), base (n1,), buf uint16)``.

    Row i's g values for columns ``lo[i]..hi[i]`` are ``buf[base[i] + j]`` (0xFFFF:
    unreachable or colliding); ``rows < n1`` when row ``rows`` has no reachable cell. A row's
    window is trimmed at both ends to the cells whose cost plus the lower bound
    ``max(n1-1-i, n2-1-j)`` on their remaining makespan is at most ``bound``; every cell of a
    schedule of makespan <= bound passes, so when the goal's cost is <= bound it and the
    traced path are those of the unbounded pass. ``capacity``: first size of ``buf`` (it
    grows by doubling); ``rows = -1`` when the windows would need more than ``limit``
    cells (a row reserves room for its robot-1 moves up to column n2 - 1, so a pass within
    a row of the limit gives way too). Needs ``n2 <= G_MAX_STEPS``.
    """
    n1, n2 = collision.shape
    cells = collision.view(np.uint8)
    inf = G_INF
    m1 = np.empty(n2, dtype=np.uint16)
    for j in range(n2):
        m1[j] = 0 if wait1[j] else inf
    marks = np.zeros(((n2 + 16) >> 2) << 2, dtype=np.uint16)
    words = marks.view(np.uint64)
    lo = np.zeros(n1, dtype=np.int64)
    hi = np.full(n1, -1, dtype=np.int64)
    base = np.zeros(n1, dtype=np.int64)
    buf = np.empty(max(min(capacity, limit), n2 + 4), dtype=np.uint16)
    pos = 0  # the next row's left guard
    po = 0
    plo = 0
    phi = -1
    for i in range(n1):
        row = cells[i]
        if i == 0:
            s = 0
            e = 1
        else:
            s = plo
            e = min(phi + 2, n2)
        need = pos + (n2 if wait0[i] else e) - s + 2  # the row's most, with its guards
        if need > buf.shape[0]:
            if need > limit:
                return -1, lo, hi, base, buf
            grown = np.empty(min(max(need, 2 * buf.shape[0]), limit), dtype=np.uint16)
            _copy(buf[:pos], grown[:pos])
            buf = grown
        co = pos + 1 - s  # > po (see the guards): every index below is >= 0
        buf[pos] = inf  # column s - 1
        if i == 0:
            buf[co] = inf if row[0] else 0
        else:
            _from_above(buf, po, co, row, m1, s, e)
        end = e
        if wait0[i]:
            _mark_improvements(buf, co, row, marks, s, e)
            _follow_chains(buf, co, row, marks, words, s, e)
            end = _extend(buf, co, row, e, n1, n2, i, bound)
        a = s
        b = end - 1
        while a <= b:
            g = buf[co + a]
            if g != inf and np.int64(g) + i + max(n1 - 1 - i, n2 - 1 - a) <= bound:
                break
            a += 1
        while b >= a:
            g = buf[co + b]
            if g != inf and np.int64(g) + i + max(n1 - 1 - i, n2 - 1 - b) <= bound:
                break
            b -= 1
        if a > b:
            return i, lo, hi, base, buf
        buf[co + a - 1] = inf  # the next row reads columns a - 1 .. b + 1 of this one
        buf[co + b + 1] = inf
        lo[i] = a
        hi[i] = b
        base[i] = co
        pos = co + b + 2
        po = co
        plo = a
        phi = b
    return n1, lo, hi, base, buf


@numba.njit(cache=True, nogil=True)
def trace_windows_2d(lo, hi, base, buf, wait1, n1, n2, length):  # pragma: no cover
    """The path (int64 (length, 2)) back from the goal: at each cell the first of (both ran,
    robot 0 ran, robot 1 ran) whose predecessor's cost is one less (same g for the first
    two), the order in which the back-pointer pass breaks ties. (A cell outside its row's
    window is unreachable; only the row above is looked up.)"""
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    g = np.int64(buf[base[i] + j])
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        if i > 0:
            a = lo[i - 1]
            b = hi[i - 1]
            o = base[i - 1]
            if j > 0 and a <= j - 1 <= b and buf[o + j - 1] == g:
                i -= 1
                j -= 1
                continue
            if wait1[j] and a <= j <= b and buf[o + j] == g:
                i -= 1
                continue
        j -= 1  # robot 1 ran alone: g one less
        g -= 1
    return path


def _goal_cost(rows: int, lo, hi, base, buf, n1: int, n2: int) -> int:
    """The goal's makespan from a windowed pass, or -1 when it was not reached."""
    if rows < n1 or hi[n1 - 1] != n2 - 1:
        return -1
    g = int(buf[base[n1 - 1] + n2 - 1])
    return -1 if g == int(G_INF) else g + n1 - 1


def _farthest_windows(rows: int, lo, hi) -> tuple[int, int] | None:
    """Reachable cell with the largest i + j (the first such row) of an unbounded pass, whose
    windows end at a reachable cell."""
    if rows == 0:
        return None
    score = np.arange(rows) + hi[:rows]
    i = int(np.argmax(score))
    return i, int(hi[i])


@numba.njit(cache=True, nogil=True)
def _pure_parallel_free(collision):  # pragma: no cover - compiled
    """Both robots run from the start until one has finished: every cell of it is free (a
    finished robot may always wait)."""
    n1, n2 = collision.shape
    k = min(n1, n2)
    for q in range(k):
        if collision[q, q]:
            return False
    for i in range(k, n1):
        if collision[i, n2 - 1]:
            return False
    for j in range(k, n2):
        if collision[n1 - 1, j]:
            return False
    return True


_COARSE = 4  # block side of the grid whose makespan bounds the fine pass (small matrices)
_COARSE_MIN_SIDE = 64


@numba.njit(cache=True, nogil=True)
def _block_wait(wait, f):  # pragma: no cover - compiled
    """``bool (ceil(n/f),)``: True where ``wait`` is True at every step of the block."""
    n = wait.shape[0]
    m = -(-n // f)
    out = np.ones(m, dtype=np.bool_)
    for q in range(n):
        if not wait[q]:
            out[q // f] = False
    return out


def block_waits(wait0: np.ndarray, wait1: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """The wait masks of the ``f x f`` block grid: a robot may wait in a block only where it
    may wait at every step of it."""
    return _block_wait(wait0, f), _block_wait(wait1, f)


@numba.njit(cache=True, nogil=True, inline="always")
def _block_row_4(cells, b, s, acc, words, brow):  # pragma: no cover - compiled
    """``brow[q]`` for q in [s, ceil(n2/4)): block (b, q) of the 4 x 4 grid collides (its
    four rows OR-ed from column 4 s on, then four columns read as one 32-bit word; ``acc``
    holds ``4 ceil(n2/4)`` bytes, zero past n2, ``words`` is it viewed as uint32)."""
    n1, n2 = cells.shape
    first = 4 * b
    k = min(4, n1 - first)
    r0 = cells[first]
    r1 = cells[first + min(1, k - 1)]  # a last block of fewer rows repeats its last row
    r2 = cells[first + min(2, k - 1)]
    r3 = cells[first + k - 1]
    for q in range(np.uint64(4 * s), np.uint64(n2)):
        acc[q] = r0[q] | r1[q] | r2[q] | r3[q]
    for q in range(np.uint64(s), np.uint64(words.shape[0])):
        brow[q] = words[q] != 0


@numba.njit(cache=True, nogil=True)
def coarse_cost_4(collision, wait0, wait1):  # pragma: no cover - compiled
    """The makespan of the 4 x 4 block grid of ``collision`` (a block collides when any of
    its cells does; ``wait0`` / ``wait1``: the blocks' wait masks), or -1 when its goal is
    unreachable: the windowed pass of :func:`dp_2d_windows_kernel`, unbounded, on two
    rolling rows (only the makespan is needed), each block row built as it is swept from
    its window's first column on (the blocks left of it are never read)."""
    n1, n2 = collision.shape
    cells = collision.view(np.uint8)
    m1 = -(-n1 // 4)
    m2 = -(-n2 // 4)
    inf = G_INF
    mask1 = np.empty(m2, dtype=np.uint16)
    for j in range(m2):
        mask1[j] = 0 if wait1[j] else inf
    acc = np.zeros(4 * m2, dtype=np.uint8)
    words = acc.view(np.uint32)
    brow = np.zeros(m2, dtype=np.uint8)
    marks = np.zeros(((m2 + 16) >> 2) << 2, dtype=np.uint16)
    mwords = marks.view(np.uint64)
    rows = np.full(2 * (m2 + 2), inf, dtype=np.uint16)  # two rows of columns -1 .. m2
    po = m2 + 3
    co = 1
    plo = 0
    phi = -1
    for i in range(m1):
        if i == 0:
            s = 0
            e = 1
        else:
            s = plo
            e = min(phi + 2, m2)
        _block_row_4(cells, i, s, acc, words, brow)
        rows[co + s - 1] = inf
        if i == 0:
            rows[co] = inf if brow[0] else 0
        else:
            _from_above(rows, po, co, brow, mask1, s, e)
        end = e
        if wait0[i]:
            _mark_improvements(rows, co, brow, marks, s, e)
            _follow_chains(rows, co, brow, marks, mwords, s, e)
            end = _extend(rows, co, brow, e, m1, m2, i, _UNBOUNDED)
        a = s
        b = end - 1
        while a <= b and rows[co + a] == inf:
            a += 1
        while b >= a and rows[co + b] == inf:
            b -= 1
        if a > b:
            return -1
        rows[co + a - 1] = inf
        rows[co + b + 1] = inf
        po, co = co, po
        plo = a
        phi = b
    if phi != m2 - 1:
        return -1
    return np.int64(rows[po + m2 - 1]) + m1 - 1


def coarse_upper_bound(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray
                       ) -> int | None:
    """An upper bound on the optimal makespan from the conservative ``4 x 4`` block grid (a
    block collides when any of its cells does; waits as in :func:`block_waits`): a schedule
    through it maps to a free fine one of at most 4 times its makespan plus 8. None when
    that grid has no schedule (narrow corridors)."""
    f = _COARSE
    cost = int(coarse_cost_4(collision, *block_waits(wait0, wait1, f)))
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
        rows, lo, hi, base, buf = dp_2d_windows_kernel(collision, wait0, wait1, int(bound),
                                                       n1 * (width + 2) + n2 + 4,
                                                       WINDOW_CELLS_LIMIT)
        if rows < 0:  # the windows would outgrow the limit: 2 bits per cell instead
            return _dp_2d_backpointers(collision, wait0, wait1)
        cost = _goal_cost(rows, lo, hi, base, buf, n1, n2)
        if 0 <= cost <= bound:
            return trace_windows_2d(lo, hi, base, buf, wait1, n1, n2, cost + 1), cost, (
                n1 - 1, n2 - 1)
        del buf
    if bounds and bounds[-1] >= _UNBOUNDED:
        return None, -1, _farthest_windows(rows, lo, hi)
    return None, -1, None


def _dp_2d_backpointers(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray):
    """:func:`dp_2d` for robot-1 step counts above ``G_MAX_STEPS``: the back-pointer pass
    (2 bits per cell), bounded by a slack of (n1 + n2) / 16 first, then unbounded."""
    n1, n2 = collision.shape
    back = np.zeros((n1, (n2 + 3) // 4), dtype=np.uint8)
    cost = int(INF)
    slack = max(16, (n1 + n2) // 16)
    if slack < min(n1, n2) - 1:
        cost = int(dp_2d_kernel(collision, wait0, wait1, back, max(n1, n2) - 1 + slack))
        if cost >= int(INF):
            back[:] = 0
    if cost >= int(INF):
        cost = int(dp_2d_kernel(collision, wait0, wait1, back, int(INF)))
    if cost >= int(INF):
        fi, fj = farthest_2d(collision, back)
        return None, -1, None if fi < 0 else (int(fi), int(fj))
    return trace_2d(back, n1, n2, cost + 1), cost, (n1 - 1, n2 - 1)


def dp_2d(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray):
    """Optimal 2-D schedule: ``(path int64 (S, 2) or None, makespan or -1, farthest (i, j))``.

    Inputs must already be checked (``as_collision_matrix``, ``wait_masks``). Windowed passes
    bounded by :func:`dp_2d_bounds` (each exact whenever it reaches the goal), then
    unbounded. Memory: 2 bytes per cell of the
    windows. Ties prefer the move in which most robots run, as in the back-pointer pass.
    """
    if collision.shape[1] > G_MAX_STEPS:
        return _dp_2d_backpointers(collision, wait0, wait1)
    return dp_2d_windows(collision, wait0, wait1, dp_2d_bounds(collision, wait0, wait1))


# --------------------------------------------------------------------------------------------
# n-D (dense over the implicit tensor; collisions looked up in the pairwise matrices)
# --------------------------------------------------------------------------------------------
def pack_pairs(step_counts: Sequence[int], pair_matrices: dict) -> tuple[np.ndarray, ...]:
    """Flatten the pairwise matrices for the kernels: ``(pa, pb, offsets, flat uint8)``."""
    keys = sorted(pair_matrices)
    pa = np.array([a for a, _ in keys], dtype=np.int64)
    pb = np.array([b for _, b in keys], dtype=np.int64)
    offsets = np.zeros(len(keys) + 1, dtype=np.int64)
    for p, key in enumerate(keys):
        offsets[p + 1] = offsets[p] + pair_matrices[key].size
    flat = np.empty(int(offsets[-1]), dtype=np.uint8)
    for p, key in enumerate(keys):
        m = pair_matrices[key]
        if m.shape != (step_counts[key[0]], step_counts[key[1]]):
            raise ScheduleInputError(f"pair {key}: shape {m.shape} does not match step counts")
        flat[offsets[p]:offsets[p + 1]] = m.reshape(-1).view(np.uint8)
    return pa, pb, offsets, flat


@numba.njit(cache=True, nogil=True)
def row_major_strides(counts, first):  # pragma: no cover - compiled
    """``int64 (k,)``: strides of the row-major flat index over robots ``first..k-1``
    (``strides[r] = 0`` for ``r < first``; ``first = 1``: the index within a slab of fixed
    robot-0 step)."""
    k = counts.shape[0]
    strides = np.zeros(k, dtype=np.int64)
    s = 1
    for r in range(k - 1, first - 1, -1):
        strides[r] = s
        s *= counts[r]
    return strides


@numba.njit(cache=True, nogil=True, inline="always")
def next_in_slab(state, counts):  # pragma: no cover - compiled
    """Advance ``state`` to the next state in C order over robots 1..k-1 (robot 0 fixed)."""
    r = counts.shape[0] - 1
    while r >= 1:
        state[r] += 1
        if state[r] < counts[r]:
            break
        state[r] = 0
        r -= 1


@numba.njit(cache=True, nogil=True, inline="always")
def flat_index(state, strides):  # pragma: no cover - compiled
    """Row-major flat index of ``state`` (int64 (k,))."""
    f = 0
    for r in range(state.shape[0]):
        f += state[r] * strides[r]
    return f


@numba.njit(cache=True, nogil=True, inline="always")
def collides(state, counts, pa, pb, offsets, flat):  # pragma: no cover - compiled
    """True when any robot pair collides in ``state`` (int64 (k,))."""
    for p in range(pa.shape[0]):
        a = pa[p]
        b = pb[p]
        if flat[offsets[p] + state[a] * counts[b] + state[b]]:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def _dp_nd_kernel(counts, pa, pb, offsets, flat, waits, wait_off, back):  # pragma: no cover
    k = counts.shape[0]
    nmoves = (1 << k) - 1
    slab = 1
    for r in range(1, k):
        slab *= counts[r]
    strides = row_major_strides(counts, 1)
    prev = np.full(slab, INF, dtype=np.int32)
    cur = np.full(slab, INF, dtype=np.int32)
    state = np.zeros(k, dtype=np.int64)
    flat_index = 0
    for i0 in range(counts[0]):
        state[0] = i0
        for r in range(1, k):
            state[r] = 0
        for q in range(slab):
            val = INF
            code = 0
            if not collides(state, counts, pa, pb, offsets, flat):
                if q == 0 and i0 == 0:
                    val = 0
                else:
                    best = INF
                    # most robots running first, so ties prefer fuller moves
                    for m in range(nmoves, 0, -1):
                        ok = True
                        off = q
                        for r in range(k):
                            if (m >> r) & 1:
                                if state[r] == 0:
                                    ok = False
                                    break
                                if r > 0:
                                    off -= strides[r]
                            elif not waits[wait_off[r] + state[r]]:
                                ok = False
                                break
                        if not ok:
                            continue
                        d = prev[off] if (m & 1) else cur[off]
                        if d < best:
                            best = d
                            code = m
                    if best < INF:
                        val = best + 1
            cur[q] = val
            bit = flat_index * k
            back[bit >> 6] |= np.uint64(code) << np.uint64(bit & 63)
            if bit & 63 > 64 - k:  # code straddles two words
                back[(bit >> 6) + 1] |= np.uint64(code) >> np.uint64(64 - (bit & 63))
            flat_index += 1
            next_in_slab(state, counts)
        prev, cur = cur, prev
    return prev[slab - 1]


@numba.njit(cache=True, nogil=True)
def _read_code(back, flat_index, k):  # pragma: no cover - compiled
    bit = flat_index * k
    v = back[bit >> 6] >> np.uint64(bit & 63)
    if bit & 63 > 64 - k:
        v |= back[(bit >> 6) + 1] << np.uint64(64 - (bit & 63))
    return np.int64(v & np.uint64((1 << k) - 1))


@numba.njit(cache=True, nogil=True)
def _trace_nd(back, counts, length):  # pragma: no cover - compiled
    k = counts.shape[0]
    strides = row_major_strides(counts, 0)
    path = np.empty((length, k), dtype=np.int64)
    state = counts - 1
    for t in range(length - 1, -1, -1):
        path[t] = state
        if t == 0:
            break
        code = _read_code(back, flat_index(state, strides), k)
        for r in range(k):
            if (code >> r) & 1:
                state[r] -= 1
    return path


@numba.njit(cache=True, nogil=True)
def _farthest_nd(back, counts, origin_free):  # pragma: no cover - compiled
    k = counts.shape[0]
    total = 1
    for r in range(k):
        total *= counts[r]
    state = np.zeros(k, dtype=np.int64)
    best_sum = -1
    best = np.full(k, -1, dtype=np.int64)
    for f in range(total):
        reach = (f == 0 and origin_free) or _read_code(back, f, k) != 0
        if reach:
            s = 0
            for r in range(k):
                s += state[r]
            if s > best_sum:
                best_sum = s
                best[:] = state
        r = k - 1
        while r >= 0:
            state[r] += 1
            if state[r] < counts[r]:
                break
            state[r] = 0
            r -= 1
    return best


def dp_nd_table_bytes(step_counts: Sequence[int]) -> int:
    """Bytes of the dense n-D dp's back-pointers (k bits per cell) plus its two cost slabs."""
    k = len(step_counts)
    total = int(np.prod(np.array(step_counts, dtype=np.float64)))
    slab = total // max(int(step_counts[0]), 1)
    return total * k // 8 + 8 * slab + 16


def dp_nd(step_counts: Sequence[int], pair_matrices: dict, waits: Sequence[np.ndarray],
          max_bytes: int = 2 << 30):
    """Optimal n-D schedule over the full (implicit) tensor: ``(path or None, makespan, far)``.

    Time is O(prod(n) * 2^k); memory is k bits per cell. Refuses (``SpaceTooLargeError``) when
    the back-pointers would exceed ``max_bytes``; use ``astar`` for large spaces.
    """
    counts = np.array(step_counts, dtype=np.int64)
    k = len(counts)
    need = dp_nd_table_bytes(step_counts)
    if need > max_bytes:
        raise SpaceTooLargeError(
            f"dp over {'x'.join(map(str, step_counts))} needs {need / 2**30:.2f} GiB of tables "
            f"(limit {max_bytes / 2**30:.2f} GiB); use --algo astar for large n-robot spaces"
        )
    pa, pb, offsets, flat = pack_pairs(step_counts, pair_matrices)
    wait_off = np.zeros(k + 1, dtype=np.int64)
    for r in range(k):
        wait_off[r + 1] = wait_off[r] + counts[r]
    wflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
    total = int(np.prod(counts))
    back = np.zeros(total * k // 64 + 2, dtype=np.uint64)
    cost = int(_dp_nd_kernel(counts, pa, pb, offsets, flat, wflat, wait_off, back))
    if cost >= int(INF):
        origin_free = not bool(collides(np.zeros(k, np.int64), counts, pa, pb, offsets, flat))
        far = _farthest_nd(back, counts, origin_free)
        return None, -1, (None if far[0] < 0 else tuple(int(x) for x in far))
    return _trace_nd(back, counts, cost + 1), cost, tuple(int(n) - 1 for n in counts)
