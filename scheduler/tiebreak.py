"""The tie-break among equally short schedules: wait where the robot stands still, switch least.

Many schedules share the optimal makespan, and the plain solvers pick one of them arbitrarily.
A controller can follow only some of them: a robot that waits in the middle of a motion has
to brake and restart (beyond its limits when the wait lasts one 4 ms tick), while a robot that
waits where its program is at rest just holds. So among the shortest schedules we prefer, in
this order (a lexicographic cost, every term additive over the moves):

1. ``T``: the number of moves (the makespan; never traded for anything below);
2. ``W``: waiting robot-steps at *moving* steps, ``moving[r][s]`` True (robot r's program is
   in motion at its step s, so pausing there needs a brake-and-restart);
3. ``S``: switches between running and waiting, per robot: a robot that runs in one move and
   waits in the next (or the reverse) counts one. The first move has no predecessor and
   costs none; a robot at its last step has finished and counts neither waits nor switches.

The exact optimum of this cost is a shortest path in the space of (state, last move): the
moves' costs depend on the previous move, so each cell keeps one label per incoming move
(3 in 2-D, 2^k - 1 in k-D). The labels are packed into one int64,
``T << 42 | W << 21 | S``, so one integer comparison is the lexicographic one.

2-D ``dp``: one forward pass over the cells with ``g_T + max(n1-1-i, n2-1-j) <= T*`` (``T*``
from the plain fast pass; the bound keeps every state of every shortest schedule, so the
result is exact), one byte of back-pointers per cell (2 bits per label). n-D ``dp``: the same
over the dense tensor. ``astar`` (any k): a lexicographic A* over (state, last move) with the
plain A*'s admissible, consistent makespan heuristic ``(h_T, 0, 0)``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numba
import numpy as np

from .astar_nd import _heuristic as _heuristic_
from .dp import collides as collides_
from .dp import flat_index, next_in_slab, row_major_strides
from .errors import ScheduleInputError
from .search import heap_pop, heap_push
from .tiled import _bit_spread, _cell, _fill_row, _remaining_lower_bound

T_UNIT = np.int64(1) << np.int64(42)
W_UNIT = np.int64(1) << np.int64(21)
_BIG = np.int64(1) << np.int64(62)
_FIELD = (1 << 21) - 1


def unpack_cost(key: int) -> tuple[int, int, int]:
    """``(T, W, S)`` of a packed lexicographic cost."""
    key = int(key)
    return key >> 42, (key >> 21) & _FIELD, key & _FIELD


def moving_masks(moving: Sequence[object] | None, step_counts: Sequence[int]
                 ) -> tuple[np.ndarray, ...]:
    """One ``bool (n_r,)`` mask per robot (True = the program moves at that step; default all
    False: every step counts as standstill, so only switches are minimised)."""
    counts = tuple(int(n) for n in step_counts)
    if moving is None:
        return tuple(np.zeros(n, dtype=np.bool_) for n in counts)
    if len(moving) != len(counts):
        raise ScheduleInputError(
            f"moving: expected one mask per robot ({len(counts)}), got {len(moving)}")
    out = []
    for r, (mask, n) in enumerate(zip(moving, counts, strict=True)):
        if mask is None:
            out.append(np.zeros(n, dtype=np.bool_))
            continue
        m = np.asarray(mask)
        if m.shape != (n,):
            raise ScheduleInputError(f"moving[{r}] (robot {r}): expected shape ({n},), got "
                                     f"{m.shape}")
        if m.dtype != np.bool_ and not (np.issubdtype(m.dtype, np.integer)
                                        and (m.size == 0 or (m.min() >= 0 and m.max() <= 1))):
            raise ScheduleInputError(f"moving[{r}] (robot {r}): expected bool values, got "
                                     f"dtype {m.dtype}")
        out.append(np.ascontiguousarray(m, dtype=np.bool_))
    return tuple(out)


@numba.njit(cache=True, nogil=True, inline="always")
def _step_cost(m, p, state, counts, moving, mov_off, k):  # pragma: no cover - compiled
    """Packed cost of move ``m`` from ``state`` after move ``p`` (0 = none)."""
    c = T_UNIT
    for r in range(k):
        if state[r] >= counts[r] - 1:
            continue
        run = (m >> r) & 1
        if run == 0 and moving[mov_off[r] + state[r]]:
            c += W_UNIT
        if p != 0 and run != ((p >> r) & 1):
            c += 1
    return c


# --------------------------------------------------------------------------------------------
# 2-D
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True, inline="always")
def _cost2(m, p, i, j, n1, n2, mv0, mv1):  # pragma: no cover - compiled
    c = T_UNIT
    if i < n1 - 1:
        if (m & 1) == 0 and mv0[i]:
            c += W_UNIT
        if p != 0 and (m & 1) != (p & 1):
            c += 1
    if j < n2 - 1:
        if (m & 2) == 0 and mv1[j]:
            c += W_UNIT
        if p != 0 and (m & 2) != (p & 2):
            c += 1
    return c


@numba.njit(cache=True, nogil=True)
def _dp_2d_tie_kernel(collision, wait0, wait1, mv0, mv1, bound, back):  # pragma: no cover
    """Forward pass over (cell, last move); ``back`` uint8 (n1, n2) zeroed by the caller:
    bits 2(m-1)..2(m-1)+1 hold the previous move of label m. Returns the goal's labels
    (int64 (4,), index = last move; >= _BIG when unreachable).

    The three labels of a cell are unrolled: m = 3 (both run) from (i-1, j-1), m = 1 (robot
    0 runs, robot 1 waits at j) from (i-1, j), m = 2 (robot 1 runs, robot 0 waits at i) from
    (i, j-1); a switch costs 1 per robot whose bit differs, nothing for a finished robot. The
    origin holds 0 in all three labels, so each first move picks its own label at no switch
    cost. Only each row's reachable window is swept (plus the chain of m = 2 moves past it),
    and labels whose makespan plus ``max(n1-1-i, n2-1-j)`` exceeds ``bound`` are dropped.
    """
    n1, n2 = collision.shape
    p1 = np.full(n2 + 1, _BIG, dtype=np.int64)
    p2 = np.full(n2 + 1, _BIG, dtype=np.int64)
    p3 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c1 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c2 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c3 = np.full(n2 + 1, _BIG, dtype=np.int64)
    best = np.full(4, _BIG, dtype=np.int64)
    plo = 0
    phi = -1
    for i in range(n1):
        a0 = 1 if i < n1 - 1 else 0
        wt0 = W_UNIT if (a0 and mv0[i]) else np.int64(0)
        can0 = wait0[i]
        start = plo if i > 0 else 0
        stop = phi + 2 if i > 0 else 1
        stop = min(stop, n2)
        if start > 0:
            c1[start - 1] = _BIG
            c2[start - 1] = _BIG
            c3[start - 1] = _BIG
        lo = -1
        hi = -1
        row = collision[i]
        j = start
        while j < n2:
            if j >= stop and hi != j - 1:
                break
            l1 = _BIG
            l2 = _BIG
            l3 = _BIG
            code = 0
            if not row[j]:
                if i == 0 and j == 0:
                    l1 = 0
                    l2 = 0
                    l3 = 0
                else:
                    lb = max(n1 - 1 - i, n2 - 1 - j)
                    if i > 0 and plo <= j - 1 <= phi:
                        x1 = p1[j - 1] + 1
                        x2 = p2[j - 1] + 1
                        x3 = p3[j - 1]
                        v = x3
                        b = 3
                        if x2 < v:
                            v = x2
                            b = 2
                        if x1 < v:
                            v = x1
                            b = 1
                        if v < _BIG:
                            v += T_UNIT
                            if (v >> 42) + lb <= bound:
                                l3 = v
                                code |= b << 4
                    if i > 0 and wait1[j] and plo <= j <= phi:
                        a1 = 1 if j < n2 - 1 else 0
                        x1 = p1[j]
                        x2 = p2[j] + 1 + a1
                        x3 = p3[j] + a1
                        v = x1
                        b = 1
                        if x3 < v:
                            v = x3
                            b = 3
                        if x2 < v:
                            v = x2
                            b = 2
                        if v < _BIG:
                            v += T_UNIT
                            if a1 and mv1[j]:
                                v += W_UNIT
                            if (v >> 42) + lb <= bound:
                                l1 = v
                                code |= b
                    if j > 0 and can0:
                        x1 = c1[j - 1] + 1 + a0
                        x2 = c2[j - 1]
                        x3 = c3[j - 1] + a0
                        v = x2
                        b = 2
                        if x3 < v:
                            v = x3
                            b = 3
                        if x1 < v:
                            v = x1
                            b = 1
                        if v < _BIG:
                            v += T_UNIT + wt0
                            if (v >> 42) + lb <= bound:
                                l2 = v
                                code |= b << 2
            c1[j] = l1
            c2[j] = l2
            c3[j] = l3
            back[i, j] = code
            if l1 < _BIG or l2 < _BIG or l3 < _BIG:
                if lo < 0:
                    lo = j
                hi = j
            j += 1
        c1[j] = _BIG
        c2[j] = _BIG
        c3[j] = _BIG
        if hi < 0:
            return best
        p1, c1 = c1, p1
        p2, c2 = c2, p2
        p3, c3 = c3, p3
        plo = lo
        phi = hi
    best[1] = p1[n2 - 1]
    best[2] = p2[n2 - 1]
    best[3] = p3[n2 - 1]
    return best


@numba.njit(cache=True, nogil=True)
def _trace_2d_tie(back, n1, n2, m, length):  # pragma: no cover - compiled
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        p = (back[i, j] >> (2 * (m - 1))) & 3
        i -= m & 1
        j -= (m >> 1) & 1
        m = p
    return path


def dp_2d_tie(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray, moving0: np.ndarray,
              moving1: np.ndarray, bound: int):
    """Lexicographically best 2-D schedule among those of makespan <= ``bound``:
    ``(path int64 (S, 2) or None, (T, W, S))``. Inputs must already be checked;
    ``bound`` is the optimal makespan from the plain pass (any larger value is exact too,
    only slower)."""
    n1, n2 = collision.shape
    back = np.zeros((n1, n2), dtype=np.uint8)
    labels = _dp_2d_tie_kernel(collision, wait0, wait1, moving0, moving1, int(bound), back)
    if n1 == 1 and n2 == 1:
        return (np.zeros((1, 2), dtype=np.int64), (0, 0, 0)) if not collision[0, 0] else (
            None, (-1, -1, -1))
    m = int(np.argmin(labels[1:])) + 1
    if labels[m] >= _BIG:
        return None, (-1, -1, -1)
    cost = unpack_cost(labels[m])
    return _trace_2d_tie(back, n1, n2, m, cost[0] + 1), cost


def path_cost(path: np.ndarray, step_counts: Sequence[int], moving: Sequence[np.ndarray]
              ) -> tuple[int, int, int]:
    """``(T, W, S)`` of a schedule ``path int (S, k)`` (the tie-break's cost, see above)."""
    p = np.asarray(path, dtype=np.int64)
    if len(p) < 2:
        return 0, 0, 0
    counts = np.asarray(step_counts, dtype=np.int64)
    run = np.diff(p, axis=0).astype(bool)  # (M, k)
    active = p[:-1] < counts[None, :] - 1  # not finished at the move's start
    w = 0
    for r, mv in enumerate(moving):
        w += int((~run[:, r] & active[:, r] & np.asarray(mv, bool)[p[:-1, r]]).sum())
    sw = int(((run[1:] != run[:-1]) & active[1:]).sum())
    return len(p) - 1, w, sw


# --------------------------------------------------------------------------------------------
# n-D dense dp over (state, last move)
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _dp_nd_tie_kernel(counts, pa, pb, offsets, flat, waits, wait_off, moving, bound,
                      back):  # pragma: no cover - compiled
    """``back`` uint8 (prod(n), 2^k): the previous move of each (state, last move) label
    (0 = the origin). Returns the goal's labels int64 (2^k,)."""
    k = counts.shape[0]
    nm = 1 << k
    slab = 1
    for r in range(1, k):
        slab *= counts[r]
    strides = row_major_strides(counts, 1)
    prev = np.full((nm, slab), _BIG, dtype=np.int64)
    cur = np.full((nm, slab), _BIG, dtype=np.int64)
    state = np.zeros(k, dtype=np.int64)
    pstate = np.zeros(k, dtype=np.int64)
    f = 0
    for i0 in range(counts[0]):
        state[0] = i0
        for r in range(1, k):
            state[r] = 0
        for q in range(slab):
            for m in range(1, nm):
                cur[m, q] = _BIG
            if not collides_(state, counts, pa, pb, offsets, flat):
                if f == 0:
                    for m in range(1, nm):
                        cur[m, q] = 0
                else:
                    lb = 0
                    for r in range(k):
                        lb = max(lb, counts[r] - 1 - state[r])
                    for m in range(1, nm):
                        ok = True
                        off = q
                        for r in range(k):
                            if (m >> r) & 1:
                                if state[r] == 0:
                                    ok = False
                                    break
                                pstate[r] = state[r] - 1
                                if r > 0:
                                    off -= strides[r]
                            else:
                                if not waits[wait_off[r] + state[r]]:
                                    ok = False
                                    break
                                pstate[r] = state[r]
                        if not ok:
                            continue
                        at_origin = True
                        for r in range(k):
                            if pstate[r] != 0:
                                at_origin = False
                        bestv = _BIG
                        bestp = 0
                        for p in range(1, nm):
                            src = prev[p, off] if (m & 1) else cur[p, off]
                            if src >= _BIG:
                                continue
                            v = src + _step_cost(m, 0 if at_origin else p, pstate, counts,
                                                 moving, wait_off, k)
                            if v < bestv:
                                bestv = v
                                bestp = 0 if at_origin else p
                            if at_origin:
                                break
                        if bestv < _BIG and (bestv >> 42) + lb <= bound:
                            cur[m, q] = bestv
                            back[f, m] = bestp
            f += 1
            next_in_slab(state, counts)
        prev, cur = cur, prev
    out = np.empty(nm, dtype=np.int64)
    out[0] = _BIG
    for m in range(1, nm):
        out[m] = prev[m, slab - 1]
    return out


@numba.njit(cache=True, nogil=True)
def _trace_nd_tie(back, counts, m, length):  # pragma: no cover - compiled
    k = counts.shape[0]
    strides = row_major_strides(counts, 0)
    path = np.empty((length, k), dtype=np.int64)
    state = counts - 1
    for t in range(length - 1, -1, -1):
        path[t] = state
        if t == 0:
            break
        p = back[flat_index(state, strides), m]
        for r in range(k):
            if (m >> r) & 1:
                state[r] -= 1
        m = p
    return path


def dp_nd_tie_bytes(step_counts: Sequence[int]) -> int:
    """Bytes of the tie-break dp's tables: 2^k per cell plus two label slabs."""
    counts = np.array(step_counts, dtype=np.float64)
    k = len(counts)
    total = float(np.prod(counts))
    return int(total * (1 << k) + 16 * (1 << k) * total / counts[0])


def dp_nd_tie(step_counts, pair_matrices, waits, moving, bound: int, max_bytes: int = 2 << 30):
    """Lexicographically best n-D schedule of makespan <= ``bound`` over the dense tensor:
    ``(path or None, (T, W, S))``. Memory: 2^k bytes of back-pointers per cell."""
    from .dp import pack_pairs
    from .errors import SpaceTooLargeError

    counts = np.array(step_counts, dtype=np.int64)
    k = len(counts)
    total = int(np.prod(counts))
    need = dp_nd_tie_bytes(step_counts)
    if need > max_bytes:
        raise SpaceTooLargeError(
            f"the tie-break dp over {'x'.join(map(str, step_counts))} needs "
            f"{need / 2**30:.2f} GiB of tables (limit {max_bytes / 2**30:.2f} GiB); use "
            "--algo astar")
    pa, pb, offsets, flat = pack_pairs(step_counts, pair_matrices)
    wait_off = np.zeros(k + 1, dtype=np.int64)
    wait_off[1:] = np.cumsum(counts)
    wflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
    mflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in moving])
    back = np.zeros((total, 1 << k), dtype=np.uint8)
    labels = _dp_nd_tie_kernel(counts, pa, pb, offsets, flat, wflat, wait_off, mflat,
                               int(bound), back)
    if total == 1:
        if collides_(np.zeros(k, np.int64), counts, pa, pb, offsets, flat):
            return None, (-1, -1, -1)
        return np.zeros((1, k), dtype=np.int64), (0, 0, 0)
    m = int(np.argmin(labels[1:])) + 1
    if labels[m] >= _BIG:
        return None, (-1, -1, -1)
    cost = unpack_cost(labels[m])
    return _trace_nd_tie(back, counts, m, cost[0] + 1), cost


# --------------------------------------------------------------------------------------------
# lexicographic A* over (state, last move), any k
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _hslot(keys, key, mask):  # pragma: no cover - compiled
    h = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)
    s = np.int64(h & np.uint64(mask))
    while True:
        e = keys[s]
        if e == -1 or e == key:  # noqa: PLR1714 - numba
            return s
        s = (s + 1) & mask


@numba.njit(cache=True, nogil=True)
def _astar_tie_kernel(counts, pa, pb, offsets, flat, ctg, waits, wait_off, moving,
                      max_slots, bound):  # pragma: no cover - compiled
    """Returns ``(path (S, k) or empty, expanded, best packed cost)``; expanded -2 = the
    table would outgrow ``max_slots``. Node id = flat state << k | last move."""
    k = counts.shape[0]
    nm = 1 << k
    strides = row_major_strides(counts, 0)
    goal = strides[0] * counts[0] - 1
    empty = np.zeros((0, k), dtype=np.int64)
    cap = 1 << 16
    keys = np.full(cap, -1, dtype=np.int64)
    gval = np.zeros(cap, dtype=np.int64)
    par = np.zeros(cap, dtype=np.int64)
    closed = np.zeros(cap, dtype=np.bool_)
    used = 0
    hk = np.empty(1024, dtype=np.int64)
    hv = np.empty(1024, dtype=np.int64)
    hs = 0
    state = np.zeros(k, dtype=np.int64)
    nstate = np.zeros(k, dtype=np.int64)
    if collides_(state, counts, pa, pb, offsets, flat):
        return empty, 0, _BIG
    h0 = _heuristic_(state, counts, pa, pb, offsets, ctg)
    if h0 < 0:
        return empty, 0, _BIG
    # the origin: node 0 with "last move" 0 (no switch cost on the first move)
    sl = _hslot(keys, 0, cap - 1)
    keys[sl] = 0
    gval[sl] = 0
    par[sl] = -1
    used = 1
    hk, hv, hs = heap_push(hk, hv, hs, np.int64(h0) << 42, 0)
    expanded = 0
    found = -1
    while hs > 0:
        fk, node, hs = heap_pop(hk, hv, hs)
        sl = _hslot(keys, node, cap - 1)
        if closed[sl]:
            continue
        closed[sl] = True
        expanded += 1
        g = gval[sl]
        flat_s = node >> k
        p = node & (nm - 1)
        if flat_s == goal:
            found = node
            break
        rem = flat_s
        for r in range(k):
            state[r] = rem // strides[r]
            rem -= state[r] * strides[r]
        for m in range(1, nm):
            ok = True
            for r in range(k):
                if (m >> r) & 1:
                    if state[r] + 1 >= counts[r]:
                        ok = False
                        break
                    nstate[r] = state[r] + 1
                else:
                    if not waits[wait_off[r] + state[r]]:
                        ok = False
                        break
                    nstate[r] = state[r]
            if not ok:
                continue
            h = _heuristic_(nstate, counts, pa, pb, offsets, ctg)
            if h < 0 or collides_(nstate, counts, pa, pb, offsets, flat):
                continue
            ng = g + _step_cost(m, p, state, counts, moving, wait_off, k)
            if (ng >> 42) + h > bound:  # on no schedule of the optimal makespan
                continue
            nflat = 0
            for r in range(k):
                nflat += nstate[r] * strides[r]
            nnode = (nflat << k) | m
            t = _hslot(keys, nnode, cap - 1)
            if keys[t] == -1:
                keys[t] = nnode
                gval[t] = ng
                par[t] = node
                used += 1
            elif closed[t] or gval[t] <= ng:
                continue
            else:
                gval[t] = ng
                par[t] = node
            hk, hv, hs = heap_push(hk, hv, hs, ng + (np.int64(h) << 42), nnode)
            if 10 * used > 7 * cap:
                if 2 * cap > max_slots:
                    return empty, -2, _BIG
                ncap = 2 * cap
                nk = np.full(ncap, -1, dtype=np.int64)
                ng2 = np.zeros(ncap, dtype=np.int64)
                np2 = np.zeros(ncap, dtype=np.int64)
                nc = np.zeros(ncap, dtype=np.bool_)
                for q in range(cap):
                    if keys[q] != -1:
                        u = _hslot(nk, keys[q], ncap - 1)
                        nk[u] = keys[q]
                        ng2[u] = gval[q]
                        np2[u] = par[q]
                        nc[u] = closed[q]
                keys, gval, par, closed = nk, ng2, np2, nc
                cap = ncap
    if found < 0:
        return empty, expanded, _BIG
    sl = _hslot(keys, found, cap - 1)
    best = gval[sl]
    length = (best >> 42) + 1
    path = np.empty((length, k), dtype=np.int64)
    node = found
    for t in range(length - 1, -1, -1):
        rem = node >> k
        for r in range(k):
            path[t, r] = rem // strides[r]
            rem -= path[t, r] * strides[r]
        node = par[_hslot(keys, node, cap - 1)]
    return path, expanded, best


def astar_tie(step_counts, pair_matrices, waits, moving, max_bytes: int = 3 << 30,
              bound: int | None = None):
    """Lexicographically best schedule by A* over (state, last move):
    ``(path or None, expanded, (T, W, S))``. ``bound``: the optimal makespan when known
    (states whose makespan lower bound exceeds it are not generated)."""
    from .astar_nd import pairwise_cost_to_go
    from .errors import SpaceTooLargeError

    counts = np.array(step_counts, dtype=np.int64)
    k = len(counts)
    if float(np.prod(counts.astype(np.float64))) * (1 << k) >= 2.0 ** 62:
        raise SpaceTooLargeError(f"space {'x'.join(map(str, step_counts))} is too large for "
                                 "the tie-break A*'s state keys")
    pa, pb, offsets, flat, ctg = pairwise_cost_to_go(step_counts, pair_matrices, waits)
    wait_off = np.zeros(k + 1, dtype=np.int64)
    wait_off[1:] = np.cumsum(counts)
    wflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
    mflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in moving])
    max_slots = max(1 << 16, 1 << int(np.log2(max(max_bytes // 40, 1))))
    path, expanded, best = _astar_tie_kernel(counts, pa, pb, offsets, flat, ctg, wflat,
                                             wait_off, mflat, max_slots,
                                             int(bound) if bound is not None else 1 << 40)
    if expanded == -2:
        raise SpaceTooLargeError(
            f"tie-break astar over {'x'.join(map(str, step_counts))}: the touched (state, "
            f"last move) pairs would exceed the {max_bytes / 2**30:.1f} GiB allowed; raise "
            "max_bytes or drop the tie-break (moving=None)")
    if path.shape[0] == 0:
        return None, int(expanded), (-1, -1, -1)
    return path, int(expanded), unpack_cost(best)


# --------------------------------------------------------------------------------------------
# 2-D over a tiled matrix (a whole part): the same pass over the windows of the bound
# --------------------------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _dp_tiled_tie_kernel(offsets, bits, tile, n1, n2, wait0, wait1, mv0, mv1, s0, s1, bound,
                         back):  # pragma: no cover - compiled
    """:func:`_dp_2d_tie_kernel` on a :class:`scheduler.TiledMatrix` (its cells unpacked a
    row window at a time, tiles not stored blocked) with the tiled pass's admissible lower
    bound (``scheduler.tiled._remaining_lower_bound``: every state of every schedule of
    makespan <= ``bound`` is kept, so the result is exact), one byte of back-pointers per
    cell of each row's swept window ``[ws, we)`` from ``base[i]`` of ``back`` (grown by
    doubling). Returns ``(labels int64 (4,), ws, we, base, back)``."""
    p1 = np.full(n2 + 1, _BIG, dtype=np.int64)
    p2 = np.full(n2 + 1, _BIG, dtype=np.int64)
    p3 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c1 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c2 = np.full(n2 + 1, _BIG, dtype=np.int64)
    c3 = np.full(n2 + 1, _BIG, dtype=np.int64)
    best = np.full(4, _BIG, dtype=np.int64)
    ws = np.zeros(n1, dtype=np.int64)
    we = np.zeros(n1, dtype=np.int64)
    base = np.zeros(n1, dtype=np.int64)
    row = np.ones(n2 + 16, dtype=np.uint8)
    row64 = row[:(n2 + 16) >> 3 << 3].view(np.uint64)
    spread = _bit_spread()
    pos = 0
    plo = 0
    phi = -1
    for i in range(n1):
        a0 = 1 if i < n1 - 1 else 0
        wt0 = W_UNIT if (a0 and mv0[i]) else np.int64(0)
        can0 = wait0[i]
        start = plo if i > 0 else 0
        stop = phi + 2 if i > 0 else 1
        stop = min(stop, n2)
        if pos + n2 - start > back.shape[0]:  # room for the row's whole chain
            grown = np.empty(max(pos + n2 - start, 2 * back.shape[0]), dtype=np.uint8)
            grown[:pos] = back[:pos]
            back = grown
        r = i // tile
        _fill_row(offsets, bits, tile, n2, r, i - r * tile, start, stop, row, row64, spread)
        if start > 0:
            c1[start - 1] = _BIG
            c2[start - 1] = _BIG
            c3[start - 1] = _BIG
        lo = -1
        hi = -1
        j = start
        while j < n2:
            if j >= stop and hi != j - 1:
                break
            l1 = _BIG
            l2 = _BIG
            l3 = _BIG
            code = 0
            blocked = row[j] != 0 if j < stop else _cell(offsets, bits, tile, n1, n2, i, j)
            if not blocked:
                if i == 0 and j == 0:
                    l1 = 0
                    l2 = 0
                    l3 = 0
                else:
                    lb = _remaining_lower_bound(s0, s1, n1, n2, i, j)
                    if i > 0 and plo <= j - 1 <= phi:
                        x1 = p1[j - 1] + 1
                        x2 = p2[j - 1] + 1
                        x3 = p3[j - 1]
                        v = x3
                        b = 3
                        if x2 < v:
                            v = x2
                            b = 2
                        if x1 < v:
                            v = x1
                            b = 1
                        if v < _BIG:
                            v += T_UNIT
                            if (v >> 42) + lb <= bound:
                                l3 = v
                                code |= b << 4
                    if i > 0 and wait1[j] and plo <= j <= phi:
                        a1 = 1 if j < n2 - 1 else 0
                        x1 = p1[j]
                        x2 = p2[j] + 1 + a1
                        x3 = p3[j] + a1
                        v = x1
                        b = 1
                        if x3 < v:
                            v = x3
                            b = 3
                        if x2 < v:
                            v = x2
                            b = 2
                        if v < _BIG:
                            v += T_UNIT
                            if a1 and mv1[j]:
                                v += W_UNIT
                            if (v >> 42) + lb <= bound:
                                l1 = v
                                code |= b
                    if j > 0 and can0:
                        x1 = c1[j - 1] + 1 + a0
                        x2 = c2[j - 1]
                        x3 = c3[j - 1] + a0
                        v = x2
                        b = 2
                        if x3 < v:
                            v = x3
                            b = 3
                        if x1 < v:
                            v = x1
                            b = 1
                        if v < _BIG:
                            v += T_UNIT + wt0
                            if (v >> 42) + lb <= bound:
                                l2 = v
                                code |= b << 2
            c1[j] = l1
            c2[j] = l2
            c3[j] = l3
            back[pos + j - start] = code
            if l1 < _BIG or l2 < _BIG or l3 < _BIG:
                if lo < 0:
                    lo = j
                hi = j
            j += 1
        c1[j] = _BIG
        c2[j] = _BIG
        c3[j] = _BIG
        ws[i] = start
        we[i] = j
        base[i] = pos
        pos += j - start
        if hi < 0:
            return best, ws, we, base, back
        p1, c1 = c1, p1
        p2, c2 = c2, p2
        p3, c3 = c3, p3
        plo = lo
        phi = hi
    best[1] = p1[n2 - 1]
    best[2] = p2[n2 - 1]
    best[3] = p3[n2 - 1]
    return best, ws, we, base, back


@numba.njit(cache=True, nogil=True)
def _trace_tiled_tie(ws, base, back, n1, n2, m, length):  # pragma: no cover - compiled
    path = np.empty((length, 2), dtype=np.int64)
    i = n1 - 1
    j = n2 - 1
    for s in range(length - 1, -1, -1):
        path[s, 0] = i
        path[s, 1] = j
        if s == 0:
            break
        p = (back[base[i] + j - ws[i]] >> (2 * (m - 1))) & 3
        i -= m & 1
        j -= (m >> 1) & 1
        m = p
    return path


def dp_tiled_tie(matrix, wait0: np.ndarray, wait1: np.ndarray, moving0: np.ndarray,
                 moving1: np.ndarray, bound: int):
    """:func:`dp_2d_tie` on a :class:`scheduler.TiledMatrix` (never dense): the same labels,
    order and result over the cells within ``bound`` by the tiled pass's lower bound (1 byte
    per such cell: about 1 G for a whole part). ``bound``: the plain optimum."""
    from .tiled import tile_lower_bound_terms

    n1, n2 = matrix.shape
    s0, s1 = tile_lower_bound_terms(matrix.stored, matrix.tile, n1, n2)
    back = np.empty(max(1024, 64 * n1), dtype=np.uint8)
    labels, ws, _, base, back = _dp_tiled_tie_kernel(
        matrix.offsets, matrix.bits, matrix.tile, n1, n2,
        np.ascontiguousarray(wait0, np.bool_), np.ascontiguousarray(wait1, np.bool_),
        np.ascontiguousarray(moving0, np.bool_), np.ascontiguousarray(moving1, np.bool_),
        s0, s1, int(bound), back)
    if n1 == 1 and n2 == 1:
        return (np.zeros((1, 2), dtype=np.int64), (0, 0, 0)) if not matrix[0, 0] else (
            None, (-1, -1, -1))
    m = int(np.argmin(labels[1:])) + 1
    if labels[m] >= _BIG:
        return None, (-1, -1, -1)
    cost = unpack_cost(labels[m])
    return _trace_tiled_tie(ws, base, back, n1, n2, m, cost[0] + 1), cost
