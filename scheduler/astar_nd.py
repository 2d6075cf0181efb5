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


@numba.njit(cache=True, nogil=True)
def astar_nd_kernel(counts, meta, offs, bits, waits, wait_off, rows, cols, tslot, pool,
                    owner, stats, use_h, max_states):  # pragma: no cover - compiled
    """Returns ``(path int64 (S, k) or empty, expanded, generated, farthest state (k,))``;
    ``expanded`` is -2 when more than ``max_states`` states would be stored."""
    k = counts.shape[0]
    n_pairs = meta.shape[0]
    f_max = 1
    for r in range(k):
        f_max += counts[r]
    cap_s = 1 << 12
    st = np.empty((cap_s, k), dtype=np.int32)
    gs = np.empty(cap_s, dtype=np.int32)
    par = np.empty(cap_s, dtype=np.int32)
    closed = np.zeros(cap_s, dtype=np.uint8)
    n_st = 0
    hcap = 1 << 13
    ht = np.full(hcap, -1, dtype=np.int32)
    head = np.full(f_max + 1, -1, dtype=np.int32)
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
            return empty, 0, 0, far
    h0 = 0
    for r in range(k):
        h0 = max(h0, counts[r] - 1)
    if use_h:
        for p in range(n_pairs):
            d = ctg_at(meta, offs, bits, waits, wait_off, rows, cols, tslot, pool, owner,
                       stats, p, 0, 0)
            if d < 0:
                far[:] = 0
                return empty, 0, 0, far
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
    head[h0] = 0
    f_cur = h0
    expanded = 0
    goal_id = -1
    while True:
        while f_cur <= f_max and head[f_cur] < 0:
            f_cur += 1
        if f_cur > f_max:
            break
        node = head[f_cur]
        head[f_cur] = node_next[node]
        sid = node_id[node]
        node_next[node] = free
        free = node
        if closed[sid]:
            continue
        closed[sid] = 1
        expanded += 1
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
            if dead:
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
                    return empty, -2, n_st, far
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
            fv = g + h
            node_id[node] = nid
            node_next[node] = head[fv]
            head[fv] = node
    if goal_id < 0:
        return empty, expanded, n_st, far
    length = gs[goal_id] + 1
    path = np.empty((length, k), dtype=np.int64)
    sid = goal_id
    for t in range(length - 1, -1, -1):
        for r in range(k):
            path[t, r] = st[sid, r]
        sid = par[sid]
    return path, expanded, n_st, far


def pairwise_cost_to_go(step_counts, pair_matrices, waits) -> tuple[np.ndarray, ...]:
    """``(pa, pb, offsets, flat collisions, flat int32 cost-to-go)`` of every given pair."""
    pa, pb, offsets, flat = pack_pairs(step_counts, pair_matrices)
    ctg = np.empty(int(offsets[-1]), dtype=np.int32)
    for p, key in enumerate(sorted(pair_matrices)):
        a, b = key
        d = _cost_to_go_2d_kernel(pair_matrices[key], waits[a], waits[b])
        ctg[offsets[p]:offsets[p + 1]] = d.ravel()
    return pa, pb, offsets, flat, ctg


def astar_nd(step_counts, pair_matrices, waits, use_heuristic: bool = True,
             max_bytes: int = 3 << 30):
    """Optimal k-robot schedule: ``(path or None, expanded states, farthest state or None)``.

    ``pair_matrices``: ``{(a, b): bool (n_a, n_b)}`` dense or :class:`scheduler.TiledMatrix`.
    Refuses (``SpaceTooLargeError``) when the pair tables plus the touched states would need
    more than about ``max_bytes``; no product of step counts limits it.
    """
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
    path, expanded, used, far = astar_nd_kernel(counts, *_kernel_args(tables), use_heuristic,
                                                min(max_states, (1 << 31) - 1))
    if expanded == -2:
        raise SpaceTooLargeError(
            f"astar over {'x'.join(map(str, step_counts))}: more than {used} states touched "
            f"would exceed the {max_bytes / 2**30:.1f} GiB allowed; raise max_bytes"
        )
    if path.shape[0] == 0:
        if use_heuristic and far[0] >= 0:
            # the heuristic prunes dead ends early; search without it (within a small memory
            # budget) for the farthest reachable state that the error message names
            plain = PairTables(step_counts, pair_matrices, waits, cost_to_go=False)
            _, more, _, far2 = astar_nd_kernel(counts, *_kernel_args(plain), False,
                                               max(1 << 12, (256 << 20) // per_state))
            if more >= 0:
                expanded += more
                far = far2
        return None, int(expanded), (None if far[0] < 0 else tuple(int(x) for x in far))
    return path, int(expanded), tuple(int(n) - 1 for n in counts)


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
