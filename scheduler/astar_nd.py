"""A* for k robots over the implicit coordination space (the tensor is never materialised).

No product of step counts appears anywhere: a state is stored once, as its k step indices
(int32), in an append-only table with its g, its parent and a closed flag; an open-addressing
hash of the index tuple finds it. Memory grows with the states touched (about 4k + 17 bytes
each), not with prod(n). The pair matrices are read bit-packed and the pairwise cost-to-go
from checkpoints (:mod:`scheduler.ctg`): memory per pair is 1 bit per cell plus
``2 n_a n_b / 256`` int32 values, not the dense ``4 n_a n_b`` bytes of a full table.

Heuristic: for every colliding robot pair (a, b) the exact 2-D cost-to-go ``D_ab`` (with the
pair's wait masks) and for every robot its remaining steps;
``h(s) = max(max_ab D_ab[s_a, s_b], max_r (n_r - 1 - s_r))``. Projecting any k-robot
schedule onto robots (a, b) (dropping the moves where neither runs) gives a valid 2-D schedule
with no more moves, so each term is a lower bound (admissible); each term is consistent in
2-D and unchanged by moves that leave its robots waiting, so the maximum is consistent too.
A pair without a collision cell has ``D_ab = max(n_a - 1 - s_a, n_b - 1 - s_b)`` (both run
until each has finished), already in the second term. A state whose pair projection cannot
reach the pair's goal (``D_ab = -1``) is a dead end and is pruned. With ``use_h`` False the
same code is Dijkstra (collisions read from the bits).

The open list is a bucket queue on f (all moves cost 1 and h is consistent, so the smallest
open f never decreases; a closed state is final), last-in first-out within a bucket: among
equal f the most recently generated, deepest states are expanded first, and the move in
which every robot runs is generated last, so the search runs down free diagonals first.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from .ctg import PairTables, ctg_at, pair_hit
from .dp import _cost_to_go_2d_kernel, pack_pairs

BYTES_PER_STATE_EXTRA = 21  # g, parent, closed flag, hash slots at <= 70 % load, open node


@numba.njit(cache=True, nogil=True, inline="always")
def _heuristic(state, counts, pa, pb, offsets, ctg):  # pragma: no cover - compiled
    k = counts.shape[0]
    h = 0
    for r in range(k):
        rem = counts[r] - 1 - state[r]
        h = max(h, rem)
    for p in range(pa.shape[0]):
        d = ctg[offsets[p] + state[pa[p]] * counts[pb[p]] + state[pb[p]]]
        if d < 0:
            return -1
        h = max(h, d)
    return h


@numba.njit(cache=True, nogil=True, inline="always")
def _hash(st, sid, k):  # pragma: no cover - compiled
    h = np.uint64(0x243F6A8885A308D3)
    for r in range(k):
        h = (h ^ np.uint64(st[sid, r])) * np.uint64(0x9E3779B97F4A7C15)
        h ^= h >> np.uint64(29)
    return h


@numba.njit(cache=True, nogil=True, inline="always")
def _hash_state(state, k):  # pragma: no cover - compiled
    h = np.uint64(0x243F6A8885A308D3)
    for r in range(k):
        h = (h ^ np.uint64(state[r])) * np.uint64(0x9E3779B97F4A7C15)
        h ^= h >> np.uint64(29)
    return h


@numba.njit(cache=True)  # not nogil: it reads the clock through numba.objmode
def astar_nd_kernel(counts, meta, offs, bits, waits, wait_off, rows, cols, tslot, pool,
                    owner, stats, use_h, max_states, wnum=1, wden=1,
                    deadline=np.inf, max_expanded=-1, upper=-1):  # pragma: no cover - compiled
    """Returns ``(path int64 (S, k) or empty, expanded, generated, farthest state (k,),
    lower bound)``; ``expanded`` is -2 when more than ``max_states`` states would be stored
    and -3 when ``time.perf_counter()`` passed ``deadline`` (checked every 4096 expansions)
    or more than ``max_expanded`` (>= 0) states were expanded.

    ``wnum / wden`` = w >= 1 orders the open list by ``wden g + wnum h`` (weighted A*: no
    state is reopened, so with a consistent h the path found costs at most w x optimum).
    With w = 1 the lower bound is the smallest open f when the search stopped (every
    schedule passes an open state, whose f = g + h does not exceed its makespan).
    ``upper`` > 0: only paths of fewer than ``upper`` moves are sought (a state with
    g + h >= upper is not stored: h is admissible); none found: an empty path."""
    k = counts.shape[0]
    n_pairs = meta.shape[0]
    f_max = 1
    for r in range(k):
        f_max += counts[r]
    f_lim = (wden + wnum) * f_max
    cap_s = 1 << 12
    st = np.empty((cap_s, k), dtype=np.int32)
    gs = np.empty(cap_s, dtype=np.int32)
    par = np.empty(cap_s, dtype=np.int32)
    closed = np.zeros(cap_s, dtype=np.uint8)
    n_st = 0
    hcap = 1 << 13
    ht = np.full(hcap, -1, dtype=np.int32)
    head = np.full(f_lim + 1, -1, dtype=np.int32)
    node_id = np.empty(1024, dtype=np.int32)
    node_next = np.empty(1024, dtype=np.int32)
    n_nodes = 0
    free = -1
    state = np.zeros(k, dtype=np.int64)
    nxt = np.zeros(k, dtype=np.int64)
    far = np.full(k, -1, dtype=np.int64)
    far_sum = -1
    empty = np.zeros((0, k), dtype=np.int64)
    nmoves = (1 << k) - 1
    # per pair: the four values at (s_a + da, s_b + db), index 2 * da + db
    quad = np.zeros((max(n_pairs, 1), 4), dtype=np.int64)
    for p in range(n_pairs):
        if pair_hit(meta, offs, bits, p, 0, 0):
            return empty, 0, 0, far, -1
    h0 = 0
    for r in range(k):
        h0 = max(h0, counts[r] - 1)
    if use_h:
        for p in range(n_pairs):
            d = ctg_at(meta, offs, bits, waits, wait_off, rows, cols, tslot, pool, owner,
                       stats, p, 0, 0)
            if d < 0:
                far[:] = 0
                return empty, 0, 0, far, -1
            h0 = max(h0, d)
    else:
        h0 = 0
    st[0, :] = 0
    gs[0] = 0
    par[0] = -1
    n_st = 1
    ht[np.int64(_hash(st, 0, k) & np.uint64(hcap - 1))] = 0
    node_id[0] = 0
    node_next[0] = -1
    n_nodes = 1
    lb = h0
    f_cur = wnum * h0
    head[f_cur] = 0
    expanded = 0
    goal_id = -1
    while True:
        while f_cur <= f_lim and head[f_cur] < 0:
            f_cur += 1
        if f_cur > f_lim:
            break
        if wnum == wden:
            lb = f_cur // wden
        node = head[f_cur]
        head[f_cur] = node_next[node]
        sid = node_id[node]
        node_next[node] = free
        free = node
        if closed[sid]:
            continue
        closed[sid] = 1
        expanded += 1
        if max_expanded >= 0 and expanded > max_expanded:
            return empty, -3, n_st, far, lb
        if (expanded & 4095) == 0 and deadline < np.inf:
            with numba.objmode(now="float64"):
                now = time.perf_counter()
            if now > deadline:
                return empty, -3, n_st, far, lb
        tot = 0
        at_goal = True
        for r in range(k):
            state[r] = st[sid, r]
            tot += state[r]
            if state[r] != counts[r] - 1:
                at_goal = False
        if tot > far_sum:
            far_sum = tot
            far[:] = state
        if at_goal:
            goal_id = sid
            break
        g = gs[sid] + 1
        adv = 0
        wait_ok = 0
        for r in range(k):
            if state[r] + 1 < counts[r]:
                adv |= 1 << r
            if waits[wait_off[r] + state[r]]:
                wait_ok |= 1 << r
        for p in range(n_pairs):
            a = meta[p, 0]
            b = meta[p, 1]
            for q in range(4):
                da = q >> 1
                db = q & 1
                if (da and not (adv >> a) & 1) or (db and not (adv >> b) & 1):
                    quad[p, q] = -1
                elif use_h:
                    quad[p, q] = ctg_at(meta, offs, bits, waits, wait_off, rows, cols, tslot,
                                        pool, owner, stats, p, state[a] + da, state[b] + db)
                else:
                    quad[p, q] = -1 if pair_hit(meta, offs, bits, p, state[a] + da,
                                                state[b] + db) else 0
        for m in range(1, nmoves + 1):
            if (m & ~adv) != 0 or (~m & nmoves & ~wait_ok) != 0:
                continue
            h = 0
            if use_h:
                for r in range(k):
                    h = max(h, counts[r] - 1 - state[r] - ((m >> r) & 1))
            dead = False
            for p in range(n_pairs):
                d = quad[p, 2 * ((m >> meta[p, 0]) & 1) + ((m >> meta[p, 1]) & 1)]
                if d < 0:
                    dead = True
                    break
                if use_h and d > h:
                    h = d
            if dead or (upper > 0 and g + h >= upper):
                continue
            for r in range(k):
                nxt[r] = state[r] + ((m >> r) & 1)
            hv = _hash_state(nxt, k)
            slot = np.int64(hv & np.uint64(hcap - 1))
            while True:
                e = ht[slot]
                if e < 0:
                    break
                same = True
                for r in range(k):
                    if st[e, r] != nxt[r]:
                        same = False
                        break
                if same:
                    break
                slot = (slot + 1) & (hcap - 1)
            e = ht[slot]
            if e >= 0:
                if closed[e] or gs[e] <= g:
                    continue
                gs[e] = g
                par[e] = sid
                nid = e
            else:
                if n_st >= max_states:
                    return empty, -2, n_st, far, lb
                if n_st == st.shape[0]:
                    c2 = 2 * n_st
                    st2 = np.empty((c2, k), dtype=np.int32)
                    st2[:n_st] = st[:n_st]
                    st = st2
                    gs2 = np.empty(c2, dtype=np.int32)
                    gs2[:n_st] = gs[:n_st]
                    gs = gs2
                    par2 = np.empty(c2, dtype=np.int32)
                    par2[:n_st] = par[:n_st]
                    par = par2
                    cl2 = np.zeros(c2, dtype=np.uint8)
                    cl2[:n_st] = closed[:n_st]
                    closed = cl2
                nid = n_st
                n_st += 1
                for r in range(k):
                    st[nid, r] = nxt[r]
                gs[nid] = g
                par[nid] = sid
                ht[slot] = nid
                if 10 * n_st > 7 * hcap:
                    hcap *= 2
                    ht = np.full(hcap, -1, dtype=np.int32)
                    for q in range(n_st):
                        s2 = np.int64(_hash(st, q, k) & np.uint64(hcap - 1))
                        while ht[s2] >= 0:
                            s2 = (s2 + 1) & (hcap - 1)
                        ht[s2] = q
            if free >= 0:
                node = free
                free = node_next[node]
            else:
                if n_nodes == node_id.shape[0]:
                    ni = np.empty(2 * n_nodes, dtype=np.int32)
                    nn = np.empty(2 * n_nodes, dtype=np.int32)
                    ni[:n_nodes] = node_id
                    nn[:n_nodes] = node_next
                    node_id, node_next = ni, nn
                node = n_nodes
                n_nodes += 1
            fv = wden * g + wnum * h
            node_id[node] = nid
            node_next[node] = head[fv]
            head[fv] = node
            f_cur = min(f_cur, fv)  # weighted: a child's f may be smaller (by up to w - 1)
    if goal_id < 0:
        return empty, expanded, n_st, far, lb
    length = gs[goal_id] + 1
    path = np.empty((length, k), dtype=np.int64)
    sid = goal_id
    for t in range(length - 1, -1, -1):
        for r in range(k):
            path[t, r] = st[sid, r]
        sid = par[sid]
    return path, expanded, n_st, far, lb


def pairwise_cost_to_go(step_counts, pair_matrices, waits) -> tuple[np.ndarray, ...]:
    """``(pa, pb, offsets, flat collisions, flat int32 cost-to-go)`` of every given pair."""
    pa, pb, offsets, flat = pack_pairs(step_counts, pair_matrices)
    ctg = np.empty(int(offsets[-1]), dtype=np.int32)
    for p, key in enumerate(sorted(pair_matrices)):
        a, b = key
        d = _cost_to_go_2d_kernel(pair_matrices[key], waits[a], waits[b])
        ctg[offsets[p]:offsets[p + 1]] = d.ravel()
    return pa, pb, offsets, flat, ctg


# the weights of the budgeted fallback (numerator, denominator): a first incumbent with
# w = 2 (then w = 8 if w = 2 ran out of its time), then improved with w = 5/4 while time is left
FALLBACK_WEIGHTS = ((2, 1), (8, 1))
IMPROVE_WEIGHT = (5, 4)


def _prepare(step_counts, pair_matrices, waits, use_heuristic, max_bytes):
    from .errors import SpaceTooLargeError

    counts = np.array(step_counts, dtype=np.int64)
    k = len(counts)
    if int(counts.sum()) >= 1 << 31:
        raise SpaceTooLargeError(f"astar: {int(counts.sum())} steps in all; at most 2^31")
    tables = PairTables(step_counts, pair_matrices, waits, cost_to_go=False)
    if use_heuristic:
        tables.compute_cost_to_go(useful_waits(waits, tables.busy_steps()))
    per_state = 4 * k + BYTES_PER_STATE_EXTRA
    max_states = (max_bytes - tables.nbytes) // per_state
    if max_states < 1 << 12:
        raise SpaceTooLargeError(
            f"astar over {'x'.join(map(str, step_counts))}: the pair tables alone need "
            f"{tables.nbytes / 2**30:.2f} GiB of the {max_bytes / 2**30:.2f} GiB allowed; "
            "raise max_bytes")
    return counts, tables, per_state, min(max_states, (1 << 31) - 1)


def _too_large(step_counts, used, max_bytes):
    from .errors import SpaceTooLargeError

    return SpaceTooLargeError(
        f"astar over {'x'.join(map(str, step_counts))}: more than {used} states touched "
        f"would exceed the {max_bytes / 2**30:.1f} GiB allowed; raise max_bytes"
    )


def _infeasible_far(step_counts, pair_matrices, waits, counts, use_heuristic, per_state,
                    expanded, far):
    if use_heuristic and far[0] >= 0:
        # the heuristic prunes dead ends early; search without it (within a small memory
        # budget) for the farthest reachable state that the error message names
        plain = PairTables(step_counts, pair_matrices, waits, cost_to_go=False)
        _, more, _, far2, _ = astar_nd_kernel(counts, *_kernel_args(plain), False,
                                              max(1 << 12, (256 << 20) // per_state))
        if more >= 0:
            expanded += more
            far = far2
    return None, int(expanded), (None if far[0] < 0 else tuple(int(x) for x in far))


def astar_nd(step_counts, pair_matrices, waits, use_heuristic: bool = True,
             max_bytes: int = 3 << 30):
    """Optimal k-robot schedule: ``(path or None, expanded states, farthest state or None)``.

    ``pair_matrices``: ``{(a, b): bool (n_a, n_b)}`` dense or :class:`scheduler.TiledMatrix`.
    Refuses (``SpaceTooLargeError``) when the pair tables plus the touched states would need
    more than about ``max_bytes``; no product of step counts limits it.
    """
    counts, tables, per_state, max_states = _prepare(step_counts, pair_matrices, waits,
                                                     use_heuristic, max_bytes)
    path, expanded, used, far, _ = astar_nd_kernel(counts, *_kernel_args(tables),
                                                   use_heuristic, max_states)
    if expanded == -2:
        raise _too_large(step_counts, used, max_bytes)
    if path.shape[0] == 0:
        return _infeasible_far(step_counts, pair_matrices, waits, counts, use_heuristic,
                               per_state, expanded, far)
    return path, int(expanded), tuple(int(n) - 1 for n in counts)


def astar_nd_budgeted(step_counts, pair_matrices, waits, time_budget_s: float | None = 60.0,
                      max_expansions: int | None = None, max_bytes: int = 3 << 30,
                      fallback=None):
    """The exact A* within a budget, else a schedule with a proven gap.

    Returns ``(path or None, expanded, farthest state or None, lower_bound_steps or None,
    weight or None)``; the last two are None when the exact search finished (the path is
    optimal, the same as :func:`astar_nd`'s). The exact search gets ``max_expansions``
    expanded states (None: no limit; deterministic: the same input gives the same path),
    half of ``time_budget_s`` (None: no limit; a safety net: where the clock stops a search
    the result depends on the machine) and the memory ``max_bytes``. When one runs out,
    the smallest open f = g + h is a lower bound on the optimum; weighted A*
    (``FALLBACK_WEIGHTS``: f = g + w h, no state reopened, h consistent, so the path found
    costs at most w x optimum) finds an incumbent, then w = 5/4 tries to improve it in the
    time left; the best one is kept. The lower bound returned is the larger of the exact
    search's and ceil(makespan / w) of the incumbent's search, so makespan <= w x bound.
    Each weighted search (w = 2, 8, 5/4) gets the same expansion budget, and the time left;
    when w = 8 too runs out, ``(None, states, None, lower bound, inf)``.

    ``fallback``: a callable ``(lower bound) -> path or None`` (e.g. prioritized planning,
    :mod:`scheduler.prioritized`), called once the exact search has run out; its path is the
    incumbent (returned as optimal where it meets the lower bound) instead of the w = 2 / 8
    searches, and the w = 5/4 search then only looks for a shorter path (a state with
    g + h >= its makespan is not stored). When it is kept, the weight returned is its
    makespan / lower bound.
    """
    counts, tables, per_state, max_states = _prepare(step_counts, pair_matrices, waits,
                                                     True, max_bytes)
    args = _kernel_args(tables)
    t0 = time.perf_counter()
    deadline = np.inf if time_budget_s is None else t0 + 0.5 * float(time_budget_s)
    cap = -1 if max_expansions is None else int(max_expansions)
    path, expanded, used, far, lb = astar_nd_kernel(counts, *args, True, max_states, 1, 1,
                                                    deadline, cap)
    if expanded >= 0:
        if path.shape[0] == 0:
            return (*_infeasible_far(step_counts, pair_matrices, waits, counts, True,
                                     per_state, expanded, far), None, None)
        return path, int(expanded), tuple(int(n) - 1 for n in counts), None, None
    total = int(used)
    lower = int(lb)
    goal = tuple(int(n) - 1 for n in counts)
    best, best_w, proven = None, None, lower
    if fallback is not None:
        best = fallback(lower)
        if best is not None and best.shape[0] - 1 <= lower:  # meets the bound: optimal
            return best, total, goal, None, None
    # a weighted search that ends proves optimum >= makespan / w; not one that was cut by
    # an incumbent's makespan (states on an optimal path may have been cut)
    cut = best is not None
    for i, (num, den) in enumerate(() if cut else FALLBACK_WEIGHTS):
        last = i == len(FALLBACK_WEIGHTS) - 1
        dl = np.inf if time_budget_s is None else (
            t0 + (1.0 if last else 0.75) * float(time_budget_s))
        p, e, u, _, _ = astar_nd_kernel(counts, *args, True, max_states, num, den, dl, cap)
        total += int(u)
        if e >= 0 and p.shape[0] == 0:  # pragma: no cover - the exact search would know
            return None, total, None, None, None
        if e >= 0:
            best, best_w = p, num / den
            proven = max(proven, -(-(p.shape[0] - 1) * den // num))
            break
    if best is None:  # the caller falls back to a constructed schedule (or refuses)
        return None, total, None, lower, float("inf")
    end = np.inf if time_budget_s is None else t0 + float(time_budget_s)
    if time.perf_counter() < end and (end < np.inf or cap >= 0):
        num, den = IMPROVE_WEIGHT
        p, e, u, _, _ = astar_nd_kernel(counts, *args, True, max_states, num, den, end, cap,
                                        best.shape[0] - 1 if cut else -1)
        total += int(u)
        if e >= 0 and p.shape[0] and p.shape[0] < best.shape[0]:
            best, best_w = p, None if cut else num / den
            if not cut:
                proven = max(proven, -(-(p.shape[0] - 1) * den // num))
    makespan = best.shape[0] - 1
    lower = max(lower, proven)
    if lower >= makespan:  # the incumbent meets the bound: optimal after all
        return best, total, goal, None, None
    if best_w is None:  # the fallback's path, or one found below its makespan:
        best_w = -(-makespan * 10**6 // lower) / 10**6  # makespan / lower, rounded up
    return best, total, goal, lower, best_w


def useful_waits(waits, busy) -> list[np.ndarray]:
    """The wait masks narrowed to the waits that some optimal schedule needs.

    A robot waiting at step x can wait at a later step y instead (running on through steps
    x+1..y first) when it may wait at y and steps x+1..y are free (``busy`` False: no
    collision cell with any robot at any step): on those steps it collides with nobody, and
    from y on the schedule is unchanged, with the same makespan. So waits are kept only at
    the steps with no such y (the last step of every stretch of free steps, and steps before
    a busy one); a robot with no busy step ahead waits only at its last step. The narrowed
    masks keep at least one optimal schedule, and the pairwise cost-to-go computed with them
    is a tighter, still admissible bound for the narrowed space."""
    out = []
    for mask, b in zip(waits, busy, strict=True):
        w = np.asarray(mask, dtype=np.bool_)
        n = w.shape[0]
        movable = np.zeros(n, dtype=np.bool_)
        for x in range(n - 2, -1, -1):
            movable[x] = (not b[x + 1]) and (w[x + 1] or movable[x + 1])
        keep = w & ~movable
        keep[-1] = True
        out.append(keep)
    return out


def _kernel_args(tables: PairTables):
    meta = tables.meta if tables.n_pairs else np.zeros((0, tables.meta.shape[1]), np.int64)
    return (meta, *tables.args()[1:])
