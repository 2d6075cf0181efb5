"""The fast exact method: certified culling over blocks of steps, then an exact thresholded
triangle test, then FCL for the rare cells the first two cannot decide.

Why it is exact (bit-identical to :mod:`sim.collision.brute`):

1. Block culling. Every link is wrapped in a capsule (:func:`geometry.fit_capsule`). Over a
   block of steps each capsule endpoint stays within ``dev`` of its pose at the block's
   reference step, so every swept point does too (points of a segment are convex combinations
   of its endpoints) and the swept link lies inside the reference capsule grown by ``dev``.
   If the grown capsules of every link pair are more than ``clearance + CULL_EPS_M`` apart,
   every cell of the block pair is free. Blocks of 128 steps, then 16, then single steps.
2. Triangle test. For the surviving link pairs of a cell (closest capsule bound first), a
   dual sphere-tree traversal compares triangle pairs. A triangle pair decides HIT only when
   its distance is below ``clearance - BAND_M`` (or, at clearance 0, when an edge pierces the
   other triangle by more than ``PIERCE_M``), MISS only when it is above ``clearance + BAND_M``;
   anything inside the band is UNSURE. The band (1 micrometre; 0.1 mm at clearance 0, where
   FCL's own intersection tolerances apply) is far wider than floating-point error.
3. FCL. An UNSURE cell is evaluated by the brute-force oracle itself.

Three further exact shortcuts (all certificates, none a heuristic on the answer):

4. Boxes. Every link also has an oriented box containing its vertices (``geometry.fit_obb``).
   For any unit n, dist(X, Y) >= min n.Y - max n.X, so the largest projection gap on the 15
   separating axes (:func:`_obb_gap`) bounds the link pair's distance from below. A box is the
   convex hull of its 8 corners, so over a block the swept link stays inside the reference
   box grown by the largest corner deviation (as for capsules). Box-like links (carriages,
   risers: 12 triangles whose capsule is ~0.4 m fat) are culled here instead of reaching the
   triangle test in every cell.
5. HIT witnesses. The triangle pair that made the previous cell of the row (or the last cell
   of the column) HIT is re-tested first at the new poses with the same thresholded
   :func:`_tri_tri`; a HIT there is a HIT of the cell (an OR over all triangle pairs).
6. Distance memory. A FREE traversal with reach ``clearance + band + MEMORY_REACH_M`` returns
   a lower bound on the pair's distance (every triangle pair is culled by a bounding-capsule
   gap or measured). Since no point of a link moves more than its cumulative motion bound
   (``motion_bound.cumulative_link_motion``), the pair is FREE at any other cell where the
   bound minus both links' motion since then is still above the band.

A cell is HIT as soon as one link pair hits (the matrix entry is an OR over link pairs).
"""

from __future__ import annotations

import numba as nb
import numpy as np

FREE, HIT, UNSURE = 0, 1, 2
CULL_EPS_M = 1e-7
BAND_M = 1e-6
BAND_CONTACT_M = 1e-4
PIERCE_M = 1e-4
PIERCE_TOL_M = 1e-9
BLOCK_COARSE = 128
BLOCK_FINE = 16
MEMORY_REACH_M = 0.003
_STACK = 1024

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


def block_deviation(P0: np.ndarray, P1: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Per block of ``block`` steps and link: the reference step (block middle) and the largest
    distance of either capsule endpoint from its reference position. ``P0, P1 (T, L, 3)`` ->
    ``ref (B,) int``, ``dev (B, L)`` m."""
    T = P0.shape[0]
    n_blocks = -(-T // block)
    ref = np.minimum(np.arange(n_blocks) * block + block // 2, T - 1)
    dev = np.zeros((n_blocks, P0.shape[1]))
    for b in range(n_blocks):
        s = slice(b * block, min((b + 1) * block, T))
        d0 = np.linalg.norm(P0[s] - P0[ref[b]], axis=-1).max(axis=0)
        d1 = np.linalg.norm(P1[s] - P1[ref[b]], axis=-1).max(axis=0)
        dev[b] = np.maximum(d0, d1)
    return ref, dev


def corner_deviation(C: np.ndarray, ref: np.ndarray, block: int) -> np.ndarray:
    """Per block and link: the largest distance of any box corner ``C (T, L, 8, 3)`` from its
    position at the block's reference step ``ref (B,)`` -> ``dev (B, L)`` m."""
    T = C.shape[0]
    dev = np.zeros((len(ref), C.shape[1]))
    for b in range(len(ref)):
        s = slice(b * block, min((b + 1) * block, T))
        dev[b] = np.linalg.norm(C[s] - C[ref[b]], axis=-1).max(axis=(0, 2))
    return dev


@_jit
def _obb_gap(Ca, Aa, ha, Cb, Ab, hb):
    """Lower bound (m) on the distance between boxes ``(centre (3,), axes (3, 3) columns,
    half extents (3,))``: the largest separation of their projections on the 15 axes of the
    separating-axis test (for any unit n, dist >= min n.Y - max n.X). Negative if they may
    overlap."""
    dx, dy, dz = Cb[0] - Ca[0], Cb[1] - Ca[1], Cb[2] - Ca[2]
    best = -1e300
    for k in range(15):
        if k < 3:
            nx, ny, nz = Aa[0, k], Aa[1, k], Aa[2, k]
        elif k < 6:
            nx, ny, nz = Ab[0, k - 3], Ab[1, k - 3], Ab[2, k - 3]
        else:
            p = (k - 6) // 3
            q = (k - 6) % 3
            ux, uy, uz = Aa[0, p], Aa[1, p], Aa[2, p]
            vx, vy, vz = Ab[0, q], Ab[1, q], Ab[2, q]
            nx = uy * vz - uz * vy
            ny = uz * vx - ux * vz
            nz = ux * vy - uy * vx
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nn < 1e-6:
            continue
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        sep = abs(nx * dx + ny * dy + nz * dz)
        for m in range(3):
            sep -= ha[m] * abs(nx * Aa[0, m] + ny * Aa[1, m] + nz * Aa[2, m])
            sep -= hb[m] * abs(nx * Ab[0, m] + ny * Ab[1, m] + nz * Ab[2, m])
        best = max(best, sep)
    return best


@_jit
def _seg_seg_dist(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):
    """Distance between segments p1q1 and p2q2 (Ericson, Real-Time Collision Detection 5.1.9)."""
    d1x, d1y, d1z = q1x - p1x, q1y - p1y, q1z - p1z
    d2x, d2y, d2z = q2x - p2x, q2y - p2y, q2z - p2z
    rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-300
    if a <= tiny and e <= tiny:
        s = 0.0
        t = 0.0
    elif a <= tiny:
        s = 0.0
        t = min(max(f / e, 0.0), 1.0)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            t = 0.0
            s = min(max(-c / a, 0.0), 1.0)
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denom = a * e - b * b
            s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = min(max(-c / a, 0.0), 1.0)
            elif t > 1.0:
                t = 1.0
                s = min(max((b - c) / a, 0.0), 1.0)
    cx = p1x + d1x * s - (p2x + d2x * t)
    cy = p1y + d1y * s - (p2y + d2y * t)
    cz = p1z + d1z * s - (p2z + d2z * t)
    return np.sqrt(cx * cx + cy * cy + cz * cz)


@_jit
def _seg_dist_v(P, i, Q, k):
    """Distance between segments ``P[i, 0] P[i, 1]`` and ``Q[k, 0] Q[k, 1]`` (arrays (.., 2, 3))."""
    return _seg_seg_dist(P[i, 0, 0], P[i, 0, 1], P[i, 0, 2], P[i, 1, 0], P[i, 1, 1], P[i, 1, 2],
                         Q[k, 0, 0], Q[k, 0, 1], Q[k, 0, 2], Q[k, 1, 0], Q[k, 1, 1], Q[k, 1, 2])


@_jit
def _point_tri_dist(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
    """Distance from point p to triangle abc (Ericson, Real-Time Collision Detection 5.1.5)."""
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    apx, apy, apz = px - ax, py - ay, pz - az
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = ax, ay, az
    else:
        bpx, bpy, bpz = px - bx, py - by, pz - bz
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - cx, py - cy, pz - cz
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = bx, by, bz
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = ax + v * abx, ay + v * aby, az + v * abz
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = cx, cy, cz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = ax + w * acx, ay + w * acy, az + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        else:
            denom = va + vb + vc
            if not denom > 0.0:  # degenerate triangle: the closest of its edges
                return min(_seg_seg_dist(px, py, pz, px, py, pz, ax, ay, az, bx, by, bz),
                           _seg_seg_dist(px, py, pz, px, py, pz, bx, by, bz, cx, cy, cz),
                           _seg_seg_dist(px, py, pz, px, py, pz, cx, cy, cz, ax, ay, az))
            v = vb / denom
            w = vc / denom
            qx = ax + abx * v + acx * w
            qy = ay + aby * v + acy * w
            qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@_jit
def _edge_side(e0x, e0y, e0z, e1x, e1y, e1z, x, y, z, nx, ny, nz):
    """Signed in-plane distance of point (x, y, z) from the edge line e0e1 (positive on the
    side the unit normal n turns towards); nan for a zero-length edge."""
    edx, edy, edz = e1x - e0x, e1y - e0y, e1z - e0z
    le = np.sqrt(edx * edx + edy * edy + edz * edz)
    if le <= 1e-300:
        return np.nan
    rx, ry, rz = x - e0x, y - e0y, z - e0z
    cx = edy * rz - edz * ry
    cy = edz * rx - edx * rz
    cz = edx * ry - edy * rx
    return (cx * nx + cy * ny + cz * nz) / le


@_jit
def _pierce(U, iu, iv, T, margin):
    """Does segment ``U[iu] U[iv]`` cross triangle ``T (3, 3)``? 0: no (or not transversally),
    1: yes with ``margin`` m to spare (endpoints off the plane, crossing point inside every
    edge), 2: crossing within ``PIERCE_TOL_M`` of the triangle but not robustly."""
    ax, ay, az = T[0, 0], T[0, 1], T[0, 2]
    bx, by, bz = T[1, 0], T[1, 1], T[1, 2]
    cx, cy, cz = T[2, 0], T[2, 1], T[2, 2]
    ux, uy, uz = U[iu, 0], U[iu, 1], U[iu, 2]
    vx, vy, vz = U[iv, 0], U[iv, 1], U[iv, 2]
    e1x, e1y, e1z = bx - ax, by - ay, bz - az
    e2x, e2y, e2z = cx - ax, cy - ay, cz - az
    nx = e1y * e2z - e1z * e2y
    ny = e1z * e2x - e1x * e2z
    nz = e1x * e2y - e1y * e2x
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    if nn <= 1e-300:
        return 0
    nx, ny, nz = nx / nn, ny / nn, nz / nn
    su = nx * (ux - ax) + ny * (uy - ay) + nz * (uz - az)
    sv = nx * (vx - ax) + ny * (vy - ay) + nz * (vz - az)
    if su * sv > 0.0 or su == sv:
        return 0
    f = su / (su - sv)
    x, y, z = ux + f * (vx - ux), uy + f * (vy - uy), uz + f * (vz - uz)
    robust = abs(su) > margin and abs(sv) > margin
    for k in range(3):
        s = _edge_side(T[k, 0], T[k, 1], T[k, 2], T[(k + 1) % 3, 0], T[(k + 1) % 3, 1],
                       T[(k + 1) % 3, 2], x, y, z, nx, ny, nz)
        if not s >= -PIERCE_TOL_M:  # outside (or a zero-length edge: leave it to distances)
            return 0
        if s <= margin:
            robust = False
    return 1 if robust else 2


@_jit
def _tri_tri_dist(P, Q):
    """Distance between triangles ``P, Q (3, 3)`` assuming no edge pierces the other triangle:
    the smallest of the 9 edge-edge and 6 vertex-face distances."""
    d = 1e300
    for k in range(3):
        d = min(d, _point_tri_dist(P[k, 0], P[k, 1], P[k, 2], Q[0, 0], Q[0, 1], Q[0, 2],
                                   Q[1, 0], Q[1, 1], Q[1, 2], Q[2, 0], Q[2, 1], Q[2, 2]))
        d = min(d, _point_tri_dist(Q[k, 0], Q[k, 1], Q[k, 2], P[0, 0], P[0, 1], P[0, 2],
                                   P[1, 0], P[1, 1], P[1, 2], P[2, 0], P[2, 1], P[2, 2]))
        k1 = (k + 1) % 3
        for m in range(3):
            m1 = (m + 1) % 3
            d = min(d, _seg_seg_dist(P[k, 0], P[k, 1], P[k, 2], P[k1, 0], P[k1, 1], P[k1, 2],
                                     Q[m, 0], Q[m, 1], Q[m, 2], Q[m1, 0], Q[m1, 1], Q[m1, 2]))
    return d


@_jit
def _tri_tri(P, Q, clearance, dout):
    """Classify triangles ``P, Q (3, 3)`` (same frame) against the clearance: FREE (farther
    than the band), HIT (certainly closer / intersecting) or UNSURE. On FREE, ``dout[0]`` is
    their distance (m)."""
    marginal = False
    for k in range(3):
        r = _pierce(P, k, (k + 1) % 3, Q, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
            return HIT
        if r == 2:
            marginal = True
        r = _pierce(Q, k, (k + 1) % 3, P, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
            return HIT
        if r == 2:
            marginal = True
    d = _tri_tri_dist(P, Q)
    if not d >= 0.0:  # nan from a degenerate triangle: let FCL decide
        return UNSURE
    dout[0] = d
    if clearance > 0.0:
        if d < clearance - BAND_M:
            return HIT
        if d <= clearance + BAND_M:
            return UNSURE
        return FREE
    if marginal or d <= BAND_CONTACT_M:
        return UNSURE
    return FREE


@_jit
def _capsule_gap(M, p0, p1, ra, q0, q1, rb):
    """Gap (m) between capsule (``p0, p1 (3,)`` in a's frame, radius ``ra``) mapped by
    ``M (3, 4)`` into b's frame and capsule (``q0, q1``, ``rb``); negative if they overlap."""
    x0 = M[0, 0] * p0[0] + M[0, 1] * p0[1] + M[0, 2] * p0[2] + M[0, 3]
    y0 = M[1, 0] * p0[0] + M[1, 1] * p0[1] + M[1, 2] * p0[2] + M[1, 3]
    z0 = M[2, 0] * p0[0] + M[2, 1] * p0[1] + M[2, 2] * p0[2] + M[2, 3]
    x1 = M[0, 0] * p1[0] + M[0, 1] * p1[1] + M[0, 2] * p1[2] + M[0, 3]
    y1 = M[1, 0] * p1[0] + M[1, 1] * p1[1] + M[1, 2] * p1[2] + M[1, 3]
    z1 = M[2, 0] * p1[0] + M[2, 1] * p1[1] + M[2, 2] * p1[2] + M[2, 3]
    return _seg_seg_dist(x0, y0, z0, x1, y1, z1, q0[0], q0[1], q0[2],
                         q1[0], q1[1], q1[2]) - ra - rb


@_jit
def _link_pair(la, Ta, va, fa, n0a, n1a, nra, nla, nrra, nfa, nna, toa, roota, t0a, t1a, tra,
               lb, Tb, vb, fb, n0b, n1b, nrb, nlb, nrrb, nfb, nnb, tob, rootb, t0b, t1b, trb,
               clearance, stack, triP, triQ, M, hit_cache, extra, lbout):
    """Exact thresholded test of link ``la`` of a (world pose ``Ta (4, 4)``) against link ``lb``
    of b: dual traversal of their capsule trees in b's link frame, nearer node pairs first.
    FREE, HIT or UNSURE. ``hit_cache (La, Lb, 2)``: the triangle pair that hit last time for
    this link pair, tried first (neighbouring cells usually collide in the same place).
    ``extra`` (m): culling reach beyond the clearance band; on FREE, ``lbout[0]`` is a lower
    bound on the link pair's distance: every triangle pair is either culled by a bounding
    capsule gap or measured, so the smallest culled gap or measured distance bounds them all
    (a larger ``extra`` measures more pairs and gives a larger bound)."""
    # x_b = M[:, :3] x_a + M[:, 3] with M = Tb^-1 Ta
    for r in range(3):
        for c in range(3):
            M[r, c] = Tb[0, r] * Ta[0, c] + Tb[1, r] * Ta[1, c] + Tb[2, r] * Ta[2, c]
        M[r, 3] = (Tb[0, r] * (Ta[0, 3] - Tb[0, 3]) + Tb[1, r] * (Ta[1, 3] - Tb[1, 3])
                   + Tb[2, r] * (Ta[2, 3] - Tb[2, 3]))
    reach = clearance + (BAND_M if clearance > 0.0 else BAND_CONTACT_M) + CULL_EPS_M + extra
    unsure = False
    low = 1e300
    dout = np.empty(1)
    fi = hit_cache[la, lb, 0]
    if fi >= 0:
        fj = hit_cache[la, lb, 1]
        for k in range(3):
            p = va[fa[fi, k]]
            q = vb[fb[fj, k]]
            for r in range(3):
                triP[k, r] = M[r, 0] * p[0] + M[r, 1] * p[1] + M[r, 2] * p[2] + M[r, 3]
                triQ[k, r] = q[r]
        if _tri_tri(triP, triQ, clearance, dout) == HIT:
            return HIT
    na0 = roota[la]
    nb0 = rootb[lb]
    g0 = _capsule_gap(M, n0a[na0], n1a[na0], nra[na0], n0b[nb0], n1b[nb0], nrb[nb0])
    if g0 > reach:
        lbout[0] = g0
        return FREE
    stack[0, 0] = na0
    stack[0, 1] = nb0
    top = 1
    while top > 0:
        top -= 1
        na = stack[top, 0]
        nbb = stack[top, 1]
        leaf_a = nla[na] < 0
        leaf_b = nlb[nbb] < 0
        if leaf_a and leaf_b:
            for ia in range(nfa[na], nfa[na] + nna[na]):
                fi = toa[ia]
                placed = False
                for ib in range(nfb[nbb], nfb[nbb] + nnb[nbb]):
                    fj = tob[ib]
                    gap = _capsule_gap(M, t0a[fi], t1a[fi], tra[fi], t0b[fj], t1b[fj], trb[fj])
                    if gap > reach:
                        low = min(low, gap)
                        continue
                    if not placed:
                        for k in range(3):
                            p = va[fa[fi, k]]
                            for r in range(3):
                                triP[k, r] = (M[r, 0] * p[0] + M[r, 1] * p[1] + M[r, 2] * p[2]
                                              + M[r, 3])
                        placed = True
                    for k in range(3):
                        q = vb[fb[fj, k]]
                        triQ[k, 0] = q[0]
                        triQ[k, 1] = q[1]
                        triQ[k, 2] = q[2]
                    res = _tri_tri(triP, triQ, clearance, dout)
                    if res == FREE:
                        low = min(low, dout[0])
                    if res == HIT:
                        hit_cache[la, lb, 0] = fi
                        hit_cache[la, lb, 1] = fj
                        return HIT
                    if res == UNSURE:
                        unsure = True
            continue
        if top + 2 > stack.shape[0]:
            return UNSURE  # cannot happen for trees of sane depth; stay exact anyway
        if leaf_a or (not leaf_b and nrb[nbb] > nra[na]):
            a1 = na
            b1 = nlb[nbb]
            a2 = na
            b2 = nrrb[nbb]
        else:
            a1 = nla[na]
            b1 = nbb
            a2 = nrra[na]
            b2 = nbb
        g1 = _capsule_gap(M, n0a[a1], n1a[a1], nra[a1], n0b[b1], n1b[b1], nrb[b1])
        g2 = _capsule_gap(M, n0a[a2], n1a[a2], nra[a2], n0b[b2], n1b[b2], nrb[b2])
        if g1 > g2:  # pop the nearer pair first
            a1, b1, g1, a2, b2, g2 = a2, b2, g2, a1, b1, g1
        if g2 <= reach:
            stack[top, 0] = a2
            stack[top, 1] = b2
            top += 1
        else:
            low = min(low, g2)
        if g1 <= reach:
            stack[top, 0] = a1
            stack[top, 1] = b1
            top += 1
        else:
            low = min(low, g1)
    lbout[0] = low
    return UNSURE if unsure else FREE


@_jit
def _witness_hit(la, Ta, va, fa, fi, lb, Tb, vb, fb, fj, clearance, triP, triQ):
    """Re-test one remembered triangle pair (triangle ``fi`` of link ``la`` of a, ``fj`` of
    link ``lb`` of b) at new poses ``Ta, Tb (4, 4)``, both placed in the world. True only when
    :func:`_tri_tri` says HIT, which is a certificate for the cell whatever the culling says
    (the cell is an OR over all link and triangle pairs)."""
    for k in range(3):
        p = va[fa[fi, k]]
        q = vb[fb[fj, k]]
        for r in range(3):
            triP[k, r] = Ta[r, 0] * p[0] + Ta[r, 1] * p[1] + Ta[r, 2] * p[2] + Ta[r, 3]
            triQ[k, r] = Tb[r, 0] * q[0] + Tb[r, 1] * q[1] + Tb[r, 2] * q[2] + Tb[r, 3]
    dout = np.empty(1)
    return _tri_tri(triP, triQ, clearance, dout) == HIT


@_jit
def _blocks_free(capA, devA, capB, devB, radA, radB, oCA, oAA, ohA, odevA, oCB, oAB, ohB,
                 odevB, limit, mask):
    """Block-pair test: capsules at the reference steps ``capA (L, 2, 3)`` grown by ``devA (L,)``,
    then (for pairs the capsules cannot separate) boxes ``oCA (L, 3)``, ``oAA (L, 3, 3)``,
    ``ohA (L, 3)`` grown by ``odevA (L,)``. Writes the link pairs that may be within ``limit``
    into ``mask (La, Lb)``; True if none."""
    free = True
    for la in range(capA.shape[0]):
        for lb in range(capB.shape[0]):
            d = _seg_dist_v(capA, la, capB, lb) - radA[la] - radB[lb] - devA[la] - devB[lb]
            near = d <= limit
            if near:
                g = (_obb_gap(oCA[la], oAA[la], ohA[la], oCB[lb], oAB[lb], ohB[lb])
                     - odevA[la] - odevB[lb])
                near = g <= limit
            mask[la, lb] = near
            if near:
                free = False
    return free


@_jit
def classify_tile(i0, i1, j0, j1, capA, capB, radA, radB,
                  refA_c, devA_c, refB_c, devB_c, refA_f, devA_f, refB_f, devB_f,
                  TA, TB, oCA, oAA, ohA, odevA_c, odevA_f, oCB, oAB, ohB, odevB_c, odevB_f,
                  va, fa, n0a, n1a, nra, nla, nrra, nfa, nna, toa, roota, t0a, t1a, tra,
                  vb, fb, n0b, n1b, nrb, nlb, nrrb, nfb, nnb, tob, rootb, t0b, t1b, trb,
                  clearance, cumA, cumB, extra):
    """Classify the cells ``[i0, i1) x [j0, j1)``: ``(i1 - i0, j1 - j0) int8`` of FREE / HIT /
    UNSURE. ``capA (Ta, La, 2, 3)`` world capsule endpoints per step, ``TA (Ta, La, 4, 4)``;
    world boxes ``oCA (Ta, La, 3)``, ``oAA (Ta, La, 3, 3)``, half extents ``ohA (La, 3)``, their
    corner deviations per coarse / fine block ``odevA_c``, ``odevA_f``; ``cumA (Ta, La)`` the
    cumulative per-link motion bound (:func:`motion_bound.cumulative_link_motion`), ``extra``
    (m) the culling reach beyond the band used to get useful distance lower bounds.

    Distance memory (exact MISS by coherence): when link pair (la, lb) is proven FREE at cell
    (i, j) with distance lower bound ``lb``, then at any cell (i', j') its distance is at least
    ``lb - |cumA[i', la] - cumA[i, la]| - |cumB[j', lb] - cumB[j, lb]|`` (no point of either
    link moves farther than its motion bound), so the pair is FREE there without a test when
    that exceeds the clearance band."""
    La = capA.shape[1]
    Lb = capB.shape[1]
    out = np.zeros((i1 - i0, j1 - j0), dtype=np.int8)
    limit = clearance + CULL_EPS_M
    mask_c = np.zeros((La, Lb), dtype=np.bool_)
    mask_f = np.zeros((La, Lb), dtype=np.bool_)
    pair_a = np.empty(La * Lb, dtype=np.int64)
    pair_b = np.empty(La * Lb, dtype=np.int64)
    pair_d = np.empty(La * Lb)
    stack = np.empty((_STACK, 2), dtype=np.int64)
    triP = np.empty((3, 3))
    triQ = np.empty((3, 3))
    M = np.empty((3, 4))
    hit_cache = np.full((La, Lb, 2), -1, dtype=np.int64)
    free_lim = clearance + (BAND_M if clearance > 0.0 else BAND_CONTACT_M) + CULL_EPS_M
    mem_lb = np.full((La, Lb), -1.0)
    mem_i = np.zeros((La, Lb), dtype=np.int64)
    mem_j = np.zeros((La, Lb), dtype=np.int64)
    lbout = np.empty(1)
    # witnesses (la, lb, fi, fj) of the last HIT cell of each column and of the last cell
    col_hit = np.full((j1 - j0, 4), -1, dtype=np.int64)
    last_hit = np.full(4, -1, dtype=np.int64)
    bc = BLOCK_COARSE
    bf = BLOCK_FINE
    for ci in range(i0 // bc, (i1 - 1) // bc + 1):
        for cj in range(j0 // bc, (j1 - 1) // bc + 1):
            if _blocks_free(capA[refA_c[ci]], devA_c[ci], capB[refB_c[cj]], devB_c[cj],
                            radA, radB, oCA[refA_c[ci]], oAA[refA_c[ci]], ohA, odevA_c[ci],
                            oCB[refB_c[cj]], oAB[refB_c[cj]], ohB, odevB_c[cj], limit, mask_c):
                continue
            for fi in range(max(ci * bc, i0) // bf, (min((ci + 1) * bc, i1) - 1) // bf + 1):
                for fj in range(max(cj * bc, j0) // bf, (min((cj + 1) * bc, j1) - 1) // bf + 1):
                    if _blocks_free(capA[refA_f[fi]], devA_f[fi], capB[refB_f[fj]],
                                    devB_f[fj], radA, radB, oCA[refA_f[fi]], oAA[refA_f[fi]],
                                    ohA, odevA_f[fi], oCB[refB_f[fj]], oAB[refB_f[fj]], ohB,
                                    odevB_f[fj], limit, mask_f):
                        continue
                    for i in range(max(fi * bf, i0), min((fi + 1) * bf, i1)):
                        for j in range(max(fj * bf, j0), min((fj + 1) * bf, j1)):
                            hit = False
                            for w in range(2):
                                wit = last_hit if w == 0 else col_hit[j - j0]
                                if wit[0] >= 0 and _witness_hit(
                                        wit[0], TA[i, wit[0]], va, fa, wit[2], wit[1],
                                        TB[j, wit[1]], vb, fb, wit[3], clearance, triP, triQ):
                                    if w == 1:
                                        last_hit[:] = wit
                                    hit = True
                                    break
                            if hit:
                                out[i - i0, j - j0] = HIT
                                col_hit[j - j0, :] = last_hit
                                continue
                            n = 0
                            for la in range(La):
                                for lb in range(Lb):
                                    if not mask_f[la, lb]:
                                        continue
                                    d = (_seg_dist_v(capA[i], la, capB[j], lb)
                                         - radA[la] - radB[lb])
                                    if d > limit:
                                        continue
                                    g = _obb_gap(oCA[i, la], oAA[i, la], ohA[la], oCB[j, lb],
                                                 oAB[j, lb], ohB[lb])
                                    if g > limit:
                                        continue
                                    d = max(d, g)
                                    if (mem_lb[la, lb] - abs(cumA[i, la] - cumA[mem_i[la, lb], la])
                                            - abs(cumB[j, lb] - cumB[mem_j[la, lb], lb])
                                            > free_lim):
                                        continue
                                    # insertion sort: closest bound first
                                    k = n
                                    while k > 0 and pair_d[k - 1] > d:
                                        pair_d[k] = pair_d[k - 1]
                                        pair_a[k] = pair_a[k - 1]
                                        pair_b[k] = pair_b[k - 1]
                                        k -= 1
                                    pair_d[k] = d
                                    pair_a[k] = la
                                    pair_b[k] = lb
                                    n += 1
                            state = FREE
                            for k in range(n):
                                r = _link_pair(pair_a[k], TA[i, pair_a[k]], va, fa, n0a, n1a,
                                               nra, nla, nrra, nfa, nna, toa, roota, t0a, t1a,
                                               tra, pair_b[k], TB[j, pair_b[k]], vb, fb, n0b,
                                               n1b, nrb, nlb, nrrb, nfb, nnb, tob, rootb, t0b,
                                               t1b, trb, clearance, stack, triP, triQ, M,
                                               hit_cache, extra, lbout)
                                if r == FREE:
                                    mem_lb[pair_a[k], pair_b[k]] = lbout[0]
                                    mem_i[pair_a[k], pair_b[k]] = i
                                    mem_j[pair_a[k], pair_b[k]] = j
                                if r == HIT:
                                    state = HIT
                                    last_hit[0] = pair_a[k]
                                    last_hit[1] = pair_b[k]
                                    last_hit[2] = hit_cache[pair_a[k], pair_b[k], 0]
                                    last_hit[3] = hit_cache[pair_a[k], pair_b[k], 1]
                                    col_hit[j - j0, :] = last_hit
                                    break
                                if r == UNSURE:
                                    state = UNSURE
                            if state != HIT:
                                col_hit[j - j0, 0] = -1
                            out[i - i0, j - j0] = state
    return out
