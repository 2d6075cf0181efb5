"""Graph searches on ``GridGraph`` (numba): Dijkstra, A*, bidirectional Dijkstra and A*, and
Dijkstra on a dense adjacency matrix (the source's slow baseline). All minimise the source's
weighted cost (diagonal 1, straight 2), which in 2-D ranks paths exactly like the makespan.

Heuristic (A*): the weighted cost of the remaining moves with no collisions,
``h(i, j) = 2 max(a, b) - min(a, b)`` with ``a, b`` the steps left per robot. It is the exact
cost in an empty matrix, so it never overestimates (admissible), and it is a metric on the grid,
so ``h(u) <= w(u, v) + h(v)`` for every edge (consistent): no vertex is settled twice.

Bidirectional A* uses the averaged potential ``p(v) = (h_goal(v) - h_start(v)) / 2`` in both
directions (Ikeda et al.; Goldberg & Harrelson): the reduced edge weights are the same for the
forward and the reversed graph and non-negative, so the bidirectional Dijkstra stopping rule
``top_forward + top_backward >= mu`` (mu = best meeting path found so far) stays exact. A
search that stops at the first meeting vertex is not exact; this one is.
"""

from __future__ import annotations

import numba
import numpy as np

_W = np.array([2.0, 2.0, 1.0])
_TIE = 2.0 ** -20  # ties of f broken toward smaller h (deeper vertices), exact in float64


@numba.njit(cache=True, nogil=True, inline="always")
def _h(a, b):  # pragma: no cover - compiled
    return 2.0 * max(a, b) - min(a, b)


@numba.njit(cache=True, nogil=True)
def heap_push(keys, vals, size, key, val):  # pragma: no cover - compiled
    """Push ``(key, val)`` on the binary min-heap ``keys/vals[:size]`` (grown by doubling);
    returns ``(keys, vals, size)``. Any numeric key and value dtypes."""
    if size == keys.shape[0]:
        nk = np.empty(2 * size, dtype=keys.dtype)
        nv = np.empty(2 * size, dtype=vals.dtype)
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
def heap_pop(keys, vals, size):  # pragma: no cover - compiled
    """Pop the smallest key: ``(key, val, size)``."""
    top_key = keys[0]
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
    return top_key, top_val, size


@numba.njit(cache=True, nogil=True)
def astar_kernel(succ, blocked, cells, n2, gi, gj, src, dst, use_h):  # pragma: no cover
    """Dijkstra (``use_h`` False) or A*: ``(cost, parent (V,), settled)``."""
    V = succ.shape[0]
    dist = np.full(V, np.inf)
    parent = np.full(V, -1, dtype=np.int32)
    closed = np.zeros(V, dtype=np.bool_)
    keys = np.empty(1024, dtype=np.float64)
    vals = np.empty(1024, dtype=np.int32)
    size = 0
    dist[src] = 0.0
    keys, vals, size = heap_push(keys, vals, size, 0.0, src)
    settled = 0
    while size > 0:
        _, u, size = heap_pop(keys, vals, size)
        if closed[u]:
            continue
        closed[u] = True
        settled += 1
        if u == dst:
            break
        du = dist[u]
        for m in range(3):
            v = succ[u, m]
            if v < 0 or closed[v] or blocked[v]:  # blocked: an infinite-weight edge
                continue
            nd = du + _W[m]
            if nd < dist[v]:
                dist[v] = nd
                parent[v] = u
                key = nd
                if use_h:
                    c = cells[v]
                    hv = _h(gi - c // n2, gj - c % n2)
                    key = nd + hv + _TIE * hv
                keys, vals, size = heap_push(keys, vals, size, key, v)
    return dist[dst], parent, settled


@numba.njit(cache=True, nogil=True, inline="always")
def _potential(c, n2, gi, gj, use_h):  # pragma: no cover - compiled
    if not use_h:
        return 0.0
    i = c // n2
    j = c % n2
    return 0.5 * (_h(gi - i, gj - j) - _h(i, j))


@numba.njit(cache=True, nogil=True)
def bidi_kernel(succ, pred, blocked, cells, n2, gi, gj, src, dst, use_h):  # pragma: no cover
    """Bidirectional Dijkstra or A*: ``(meet vertex or -1, parent_f, parent_b, settled)``."""
    V = succ.shape[0]
    dist_f = np.full(V, np.inf)
    dist_b = np.full(V, np.inf)
    par_f = np.full(V, -1, dtype=np.int32)
    par_b = np.full(V, -1, dtype=np.int32)
    closed_f = np.zeros(V, dtype=np.bool_)
    closed_b = np.zeros(V, dtype=np.bool_)
    kf = np.empty(1024, dtype=np.float64)
    vf = np.empty(1024, dtype=np.int32)
    kb = np.empty(1024, dtype=np.float64)
    vb = np.empty(1024, dtype=np.int32)
    sf = 0
    sb = 0
    dist_f[src] = 0.0
    dist_b[dst] = 0.0
    kf, vf, sf = heap_push(kf, vf, sf, 0.0, src)
    kb, vb, sb = heap_push(kb, vb, sb, 0.0, dst)
    mu = np.inf
    meet = -1
    if src == dst:
        return src, par_f, par_b, 1
    settled = 0
    while sf > 0 and sb > 0:
        if kf[0] + kb[0] >= mu:
            break
        forward = kf[0] <= kb[0]
        if forward:
            _, u, sf = heap_pop(kf, vf, sf)
            if closed_f[u]:
                continue
            closed_f[u] = True
        else:
            _, u, sb = heap_pop(kb, vb, sb)
            if closed_b[u]:
                continue
            closed_b[u] = True
        settled += 1
        pu = _potential(cells[u], n2, gi, gj, use_h)
        for m in range(3):
            v = succ[u, m] if forward else pred[u, m]
            if v < 0 or blocked[v]:
                continue
            pv = _potential(cells[v], n2, gi, gj, use_h)
            if forward:
                if closed_f[v]:
                    continue
                nd = dist_f[u] + _W[m] - pu + pv
                if nd < dist_f[v]:
                    dist_f[v] = nd
                    par_f[v] = u
                    kf, vf, sf = heap_push(kf, vf, sf, nd, v)
                if dist_b[v] < np.inf and nd + dist_b[v] < mu:
                    mu = nd + dist_b[v]
                    meet = v
            else:
                if closed_b[v]:
                    continue
                # reversed edge v -> u of weight w: reduced w - p(v) + p(u), as seen backward
                nd = dist_b[u] + _W[m] + pu - pv
                if nd < dist_b[v]:
                    dist_b[v] = nd
                    par_b[v] = u
                    kb, vb, sb = heap_push(kb, vb, sb, nd, v)
                if dist_f[v] < np.inf and nd + dist_f[v] < mu:
                    mu = nd + dist_f[v]
                    meet = v
    return meet, par_f, par_b, settled


@numba.njit(cache=True, nogil=True)
def matrix_dijkstra_kernel(adjacency, src, dst):  # pragma: no cover - compiled
    """O(V^2) Dijkstra on a dense ``(V, V)`` weight matrix (inf = no edge)."""
    V = adjacency.shape[0]
    dist = np.full(V, np.inf)
    parent = np.full(V, -1, dtype=np.int32)
    done = np.zeros(V, dtype=np.bool_)
    dist[src] = 0.0
    settled = 0
    for _ in range(V):
        u = -1
        best = np.inf
        for v in range(V):
            if not done[v] and dist[v] < best:
                best = dist[v]
                u = v
        if u < 0:
            break
        done[u] = True
        settled += 1
        if u == dst:
            break
        row = adjacency[u]
        for v in range(V):
            nd = best + row[v]
            if nd < dist[v]:
                dist[v] = nd
                parent[v] = u
    return dist[dst], parent, settled


def chain(parent: np.ndarray, start: int, stop: int) -> list[int]:
    """Vertices from ``start`` following ``parent`` until ``stop`` (inclusive)."""
    out = [start]
    v = start
    while v != stop:
        v = int(parent[v])
        if v < 0:
            raise RuntimeError("broken parent chain")  # pragma: no cover - a solver bug
        out.append(v)
    return out
