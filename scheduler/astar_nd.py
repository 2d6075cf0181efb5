"""A* for k robots over the implicit coordination space (the tensor is never materialised).

States are flat indices into the (never allocated) tensor, kept in an open-addressing hash
table of one 64-bit word per state (key, g, closed flag), so memory grows with the states
touched (about 12-16 bytes each), not with prod(n). Collisions are looked up in
the pairwise matrices.

Heuristic: for every robot pair (a, b) the exact 2-D cost-to-go ``D_ab`` (one ``cost_to_go_2d``
pass over the pair's matrix with the pair's wait masks) and for every robot its remaining
steps; ``h(s) = max(max_ab D_ab[s_a, s_b], max_r (n_r - 1 - s_r))``. Projecting any k-robot
schedule onto robots (a, b) (dropping the moves where neither runs) gives a valid 2-D schedule
with no more moves, so each term is a lower bound (admissible); each term is consistent in
2-D and unchanged by moves that leave its robots waiting, so the maximum is consistent too.
A state whose pair projection cannot reach the pair's goal (``D_ab = -1``) is a dead end and is
pruned. With ``use_h`` False the same code is Dijkstra.
"""

from __future__ import annotations

import numba
import numpy as np

from .dp import _cost_to_go_2d_kernel, collides, pack_pairs

_G_BITS = 20  # g < 2^20 steps
_KEY_LIMIT = 1 << (63 - _G_BITS - 1)  # flat state index + 1 must fit in the remaining bits


# One uint64 per hash slot: (key + 1) << 21 | g << 1 | closed; 0 = empty. Parents are not
# stored: the path is recovered backwards through closed states whose g is one less.
@numba.njit(cache=True, nogil=True, inline="always")
def _slot(table, key, mask):  # pragma: no cover - compiled
    h = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(24)
    s = np.int64(h & np.uint64(mask))
    tag = np.int64(key + 1)
    while True:
        e = table[s]
        if e == 0 or (e >> 21) == tag:
            return s
        s = (s + 1) & mask


@numba.njit(cache=True, nogil=True)
def _grow(table):  # pragma: no cover - compiled
    cap = table.shape[0] * 2
    new = np.zeros(cap, dtype=np.int64)
    for s in range(table.shape[0]):
        e = table[s]
        if e != 0:
            new[_slot(new, (e >> 21) - 1, cap - 1)] = e
    return new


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


@numba.njit(cache=True, nogil=True)
def astar_nd_kernel(counts, pa, pb, offsets, flat, ctg, waits, wait_off, use_h,
                    max_slots):  # pragma: no cover
    """Returns ``(path int64 (S, k) or empty, expanded, generated, farthest state (k,))``;
    ``expanded`` is -2 when the hash table would outgrow ``max_slots``.

    The open list is a bucket queue on f (all moves cost 1 and h is consistent, so the smallest
    open f never decreases), last-in first-out within a bucket: among equal f the most recently
    generated, deepest states are expanded first. Bucket nodes are recycled through a free list.
    """
    k = counts.shape[0]
    strides = np.zeros(k, dtype=np.int64)
    s = 1
    f_max = 1
    for r in range(k - 1, -1, -1):
        strides[r] = s
        s *= counts[r]
        f_max += counts[r]
    goal_key = s - 1
    cap = 1 << 16
    table = np.zeros(cap, dtype=np.int64)
    used = 0
    head = np.full(f_max + 1, -1, dtype=np.int32)
    node_key = np.empty(1024, dtype=np.int64)
    node_next = np.empty(1024, dtype=np.int32)
    n_nodes = 0
    free = -1
    state = np.zeros(k, dtype=np.int64)
    nxt = np.zeros(k, dtype=np.int64)
    far = np.full(k, -1, dtype=np.int64)
    far_sum = -1
    empty = np.zeros((0, k), dtype=np.int64)
    if collides(state, counts, pa, pb, offsets, flat):
        return empty, 0, 0, far
    h0 = _heuristic(state, counts, pa, pb, offsets, ctg) if use_h else 0
    if h0 < 0:
        far[:] = 0
        return empty, 0, 0, far
    table[_slot(table, 0, cap - 1)] = np.int64(1) << 21
    used = 1
    node_key[0] = 0
    node_next[0] = -1
    n_nodes = 1
    head[h0] = 0
    f_cur = h0
    expanded = 0
    found = False
    nmoves = (1 << k) - 1
    g_goal = -1
    n_pairs = pa.shape[0]
    base = np.zeros(max(n_pairs, 1), dtype=np.int64)
    move_delta = np.zeros(nmoves + 1, dtype=np.int64)
    for m in range(1, nmoves + 1):
        for r in range(k):
            if (m >> r) & 1:
                move_delta[m] += strides[r]
    paired = np.zeros(k, dtype=np.bool_)
    for p in range(n_pairs):
        paired[pa[p]] = True
        paired[pb[p]] = True
    all_paired = paired.all()
    while True:
        while f_cur <= f_max and head[f_cur] < 0:
            f_cur += 1
        if f_cur > f_max:
            break
        node = head[f_cur]
        head[f_cur] = node_next[node]
        key = node_key[node]
        node_next[node] = free
        free = node
        t = _slot(table, key, cap - 1)
        e = table[t]
        if e & 1:
            continue
        table[t] = e | 1
        expanded += 1
        g = (e >> 1) & ((1 << _G_BITS) - 1)
        rem = key
        tot = 0
        for r in range(k):
            state[r] = rem // strides[r]
            rem -= state[r] * strides[r]
            tot += state[r]
        if tot > far_sum:
            far_sum = tot
            far[:] = state
        if key == goal_key:
            found = True
            g_goal = g
            break
        g += 1
        # which robots may advance (not finished) and which may wait here, as bit masks
        adv = 0
        wait_ok = 0
        for r in range(k):
            if state[r] + 1 < counts[r]:
                adv |= 1 << r
            if waits[wait_off[r] + state[r]]:
                wait_ok |= 1 << r
        for p in range(n_pairs):
            base[p] = offsets[p] + state[pa[p]] * counts[pb[p]] + state[pb[p]]
        for m in range(1, nmoves + 1):
            if (m & ~adv) != 0 or (~m & nmoves & ~wait_ok) != 0:
                continue
            nkey = key + move_delta[m]
            if use_h:
                # the pairwise cost-to-go is -1 on the pair's collision cells too
                h = 0
                if not all_paired:
                    for r in range(k):
                        rem_r = counts[r] - 1 - state[r] - ((m >> r) & 1)
                        h = max(h, rem_r)
                dead = False
                for p in range(n_pairs):
                    d = ctg[base[p] + ((m >> pa[p]) & 1) * counts[pb[p]] + ((m >> pb[p]) & 1)]
                    if d < 0:
                        dead = True
                        break
                    h = max(h, d)
                if dead:
                    continue
            else:
                hit = False
                for p in range(n_pairs):
                    if flat[base[p] + ((m >> pa[p]) & 1) * counts[pb[p]] + ((m >> pb[p]) & 1)]:
                        hit = True
                        break
                if hit:
                    continue
                h = 0
            u = _slot(table, nkey, cap - 1)
            e = table[u]
            if e == 0:
                used += 1
            elif (e & 1) or ((e >> 1) & ((1 << _G_BITS) - 1)) <= g:
                continue
            table[u] = (nkey + 1) << 21 | g << 1
            if free >= 0:
                node = free
                free = node_next[node]
            else:
                if n_nodes == node_key.shape[0]:
                    nk = np.empty(2 * n_nodes, dtype=np.int64)
                    nn = np.empty(2 * n_nodes, dtype=np.int32)
                    nk[:n_nodes] = node_key
                    nn[:n_nodes] = node_next
                    node_key, node_next = nk, nn
                node = n_nodes
                n_nodes += 1
            fv = g + h
            node_key[node] = nkey
            node_next[node] = head[fv]
            head[fv] = node
            if 10 * used > 7 * cap:
                if 2 * cap > max_slots:
                    return empty, -2, used, far
                table = _grow(table)
                cap *= 2
    if not found:
        return empty, expanded, used, far
    # backwards through closed states whose g is one less (closed g values are optimal)
    path = np.empty((g_goal + 1, k), dtype=np.int64)
    path[g_goal] = counts - 1
    cur = counts - 1
    key = goal_key
    for i in range(g_goal - 1, -1, -1):
        done = False
        for m in range(nmoves, 0, -1):
            ok = True
            pkey = key
            for r in range(k):
                if (m >> r) & 1:
                    if cur[r] == 0:
                        ok = False
                        break
                    nxt[r] = cur[r] - 1
                    pkey -= strides[r]
                else:
                    if not waits[wait_off[r] + cur[r]]:
                        ok = False
                        break
                    nxt[r] = cur[r]
            if not ok:
                continue
            e = table[_slot(table, pkey, cap - 1)]
            if e != 0 and (e & 1) and ((e >> 1) & ((1 << _G_BITS) - 1)) == i:
                path[i] = nxt
                cur = path[i].copy()
                key = pkey
                done = True
                break
        if not done:  # cannot happen with a consistent heuristic
            return empty, -1, used, far
    return path, expanded, used, far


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

    Refuses (``SpaceTooLargeError``) when the touched states would need more than about
    ``max_bytes`` (hash table plus open list, ~20 bytes per state).
    """
    from .errors import SpaceTooLargeError

    counts = np.array(step_counts, dtype=np.int64)
    if float(np.prod(counts.astype(np.float64))) >= _KEY_LIMIT or int(counts.sum()) >= 1 << 20:
        raise SpaceTooLargeError(
            f"space {'x'.join(map(str, step_counts))} is too large for the A* state keys "
            f"(at most {_KEY_LIMIT:.2e} states and 2^20 steps in all)"
        )
    pa, pb, offsets, flat, ctg = pairwise_cost_to_go(step_counts, pair_matrices, waits)
    wait_off = np.zeros(len(counts) + 1, dtype=np.int64)
    wait_off[1:] = np.cumsum(counts)
    wflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
    max_slots = max(1 << 16, 1 << int(np.log2(max(max_bytes // 20, 1))))
    path, expanded, used, far = astar_nd_kernel(counts, pa, pb, offsets, flat, ctg, wflat,
                                                wait_off, use_heuristic, max_slots)
    if expanded == -2:
        raise SpaceTooLargeError(
            f"astar over {'x'.join(map(str, step_counts))}: more than {used} states touched "
            f"would exceed the {max_bytes / 2**30:.1f} GiB allowed; raise max_bytes, or use dp "
            f"(needs {np.prod(counts.astype(np.float64)) * len(counts) / 8 / 2**30:.1f} GiB)"
        )
    if expanded < 0:  # pragma: no cover - would be a solver bug
        raise RuntimeError("A* path reconstruction failed")
    if path.shape[0] == 0:
        if use_heuristic and far[0] >= 0 and float(np.prod(counts.astype(np.float64))) <= 2e8:
            # the heuristic prunes dead ends early; search without it for the farthest
            # reachable state the error message names
            _, more, _, far2 = astar_nd_kernel(counts, pa, pb, offsets, flat, ctg, wflat,
                                               wait_off, False, max_slots)
            if more >= 0:
                expanded += more
                far = far2
        return None, int(expanded), (None if far[0] < 0 else tuple(int(x) for x in far))
    return path, int(expanded), tuple(int(n) - 1 for n in counts)
