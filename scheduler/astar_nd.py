"""A* for k robots over the implicit coordination space (the tensor is never materialised).

States are flat indices into the (never allocated) tensor, kept in an open-addressing hash
table, so memory grows with the states touched, not with prod(n). Collisions are looked up in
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

_EMPTY = np.int64(-1)


@numba.njit(cache=True, nogil=True, inline="always")
def _slot(keys, key, mask):  # pragma: no cover - compiled
    h = (np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)) >> np.uint64(20)
    s = np.int64(h & np.uint64(mask))
    while keys[s] != _EMPTY and keys[s] != key:
        s = (s + 1) & mask
    return s


@numba.njit(cache=True, nogil=True)
def _grow(keys, g, par, closed):  # pragma: no cover - compiled
    cap = keys.shape[0] * 2
    mask = cap - 1
    nkeys = np.full(cap, _EMPTY, dtype=np.int64)
    ng = np.empty(cap, dtype=np.int32)
    npar = np.empty(cap, dtype=np.int64)
    nclosed = np.zeros(cap, dtype=np.bool_)
    for s in range(keys.shape[0]):
        if keys[s] != _EMPTY:
            t = _slot(nkeys, keys[s], mask)
            nkeys[t] = keys[s]
            ng[t] = g[s]
            npar[t] = par[s]
            nclosed[t] = closed[s]
    return nkeys, ng, npar, nclosed


@numba.njit(cache=True, nogil=True)
def _heap_push(keys, vals, size, key, val):  # pragma: no cover - compiled
    if size == keys.shape[0]:
        nk = np.empty(2 * size, dtype=np.int64)
        nv = np.empty(2 * size, dtype=np.int64)
        nk[:size] = keys
        nv[:size] = vals
        keys, vals = nk, nv
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if keys[parent] <= key:
            break
        keys[pos] = keys[parent]
        vals[pos] = vals[parent]
        pos = parent
    keys[pos] = key
    vals[pos] = val
    return keys, vals, size + 1


@numba.njit(cache=True, nogil=True)
def _heap_pop(keys, vals, size):  # pragma: no cover - compiled
    top_val = vals[0]
    size -= 1
    key = keys[size]
    val = vals[size]
    pos = 0
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        if child + 1 < size and keys[child + 1] < keys[child]:
            child += 1
        if keys[child] >= key:
            break
        keys[pos] = keys[child]
        vals[pos] = vals[child]
        pos = child
    if size > 0:
        keys[pos] = key
        vals[pos] = val
    return top_val, size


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
def astar_nd_kernel(counts, pa, pb, offsets, flat, ctg, waits, wait_off, use_h):  # pragma: no cover
    """Returns ``(path int64 (S, k) or empty, expanded, farthest state (k,))``.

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
    keys = np.full(cap, _EMPTY, dtype=np.int64)
    gtab = np.empty(cap, dtype=np.int32)
    par = np.empty(cap, dtype=np.int64)
    closed = np.zeros(cap, dtype=np.bool_)
    used = 0
    head = np.full(f_max + 1, -1, dtype=np.int64)
    node_key = np.empty(1024, dtype=np.int64)
    node_next = np.empty(1024, dtype=np.int64)
    n_nodes = 0
    free = -1
    state = np.zeros(k, dtype=np.int64)
    nxt = np.zeros(k, dtype=np.int64)
    far = np.full(k, -1, dtype=np.int64)
    far_sum = -1
    empty = np.zeros((0, k), dtype=np.int64)
    if collides(state, counts, pa, pb, offsets, flat):
        return empty, 0, far
    h0 = _heuristic(state, counts, pa, pb, offsets, ctg) if use_h else 0
    if h0 < 0:
        far[:] = 0
        return empty, 0, far
    t = _slot(keys, 0, cap - 1)
    keys[t] = 0
    gtab[t] = 0
    par[t] = -1
    used = 1
    node_key[0] = 0
    node_next[0] = -1
    n_nodes = 1
    head[h0] = 0
    f_cur = h0
    expanded = 0
    found = False
    nmoves = (1 << k) - 1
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
        t = _slot(keys, key, cap - 1)
        if closed[t]:
            continue
        closed[t] = True
        expanded += 1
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
            break
        g = gtab[t] + 1
        for m in range(1, nmoves + 1):
            ok = True
            nkey = key
            for r in range(k):
                if (m >> r) & 1:
                    if state[r] + 1 >= counts[r]:
                        ok = False
                        break
                    nxt[r] = state[r] + 1
                    nkey += strides[r]
                else:
                    if not waits[wait_off[r] + state[r]]:
                        ok = False
                        break
                    nxt[r] = state[r]
            if not ok:
                continue
            if use_h:
                # the pairwise cost-to-go is -1 on the pair's collision cells too
                h = _heuristic(nxt, counts, pa, pb, offsets, ctg)
                if h < 0:
                    continue
            else:
                if collides(nxt, counts, pa, pb, offsets, flat):
                    continue
                h = 0
            u = _slot(keys, nkey, cap - 1)
            if keys[u] == _EMPTY:
                keys[u] = nkey
                gtab[u] = g
                par[u] = key
                used += 1
            elif closed[u] or gtab[u] <= g:
                continue
            else:
                gtab[u] = g
                par[u] = key
            if free >= 0:
                node = free
                free = node_next[node]
            else:
                if n_nodes == node_key.shape[0]:
                    nk = np.empty(2 * n_nodes, dtype=np.int64)
                    nn = np.empty(2 * n_nodes, dtype=np.int64)
                    nk[:n_nodes] = node_key
                    nn[:n_nodes] = node_next
                    node_key, node_next = nk, nn
                node = n_nodes
                n_nodes += 1
            fv = g + h
            node_key[node] = nkey
            node_next[node] = head[fv]
            head[fv] = node
            if 2 * used > cap:
                keys, gtab, par, closed = _grow(keys, gtab, par, closed)
                cap *= 2
    if not found:
        return empty, expanded, far
    t = _slot(keys, goal_key, cap - 1)
    length = gtab[t] + 1
    path = np.empty((length, k), dtype=np.int64)
    key = goal_key
    for i in range(length - 1, -1, -1):
        rem = key
        for r in range(k):
            path[i, r] = rem // strides[r]
            rem -= path[i, r] * strides[r]
        t = _slot(keys, key, cap - 1)
        key = par[t]
    return path, expanded, far


def pairwise_cost_to_go(step_counts, pair_matrices, waits) -> tuple[np.ndarray, ...]:
    """``(pa, pb, offsets, flat collisions, flat int32 cost-to-go)`` of every given pair."""
    pa, pb, offsets, flat = pack_pairs(step_counts, pair_matrices)
    ctg = np.empty(int(offsets[-1]), dtype=np.int32)
    for p, key in enumerate(sorted(pair_matrices)):
        a, b = key
        d = _cost_to_go_2d_kernel(pair_matrices[key], waits[a], waits[b])
        ctg[offsets[p]:offsets[p + 1]] = d.ravel()
    return pa, pb, offsets, flat, ctg


def astar_nd(step_counts, pair_matrices, waits, use_heuristic: bool = True):
    """Optimal k-robot schedule: ``(path or None, expanded states, farthest state or None)``."""
    counts = np.array(step_counts, dtype=np.int64)
    if float(np.prod(counts.astype(np.float64))) >= 2.0 ** 62:
        from .errors import SpaceTooLargeError

        raise SpaceTooLargeError(f"space {step_counts} has too many states for 64-bit keys")
    pa, pb, offsets, flat, ctg = pairwise_cost_to_go(step_counts, pair_matrices, waits)
    wait_off = np.zeros(len(counts) + 1, dtype=np.int64)
    wait_off[1:] = np.cumsum(counts)
    wflat = np.concatenate([np.asarray(w, dtype=np.bool_) for w in waits])
    path, expanded, far = astar_nd_kernel(counts, pa, pb, offsets, flat, ctg, wflat, wait_off,
                                          use_heuristic)
    if path.shape[0] == 0:
        return None, int(expanded), (None if far[0] < 0 else tuple(int(x) for x in far))
    return path, int(expanded), tuple(int(n) - 1 for n in counts)
