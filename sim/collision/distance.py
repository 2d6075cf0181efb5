"""Exact distance primitives on triangles, segments, capsules and boxes (numba, no FCL).

The building blocks of the fast collision method (:mod:`sim.collision.fast`, which adds the
tile culling on top): each is a plain function of coordinates, compiled with numba
(``fastmath`` off, so the bits are reproducible), with a known-answer test in
``tests/test_collision_distance.py``. Distances are in metres.

- :func:`obb_gap`: a lower bound on the distance between two oriented boxes (separating axes).
- :func:`seg_seg_dist` / :func:`seg_dist_v`: segment-segment distance (Ericson 5.1.9).
- :func:`point_tri_dist`: point-triangle distance (Ericson 5.1.5).
- :func:`edge_side`, :func:`pierce`: does an edge cross a triangle, robustly or marginally.
- :func:`tri_tri_dist`: triangle-triangle distance when no edge pierces the other triangle.
- :func:`tri_tri`: classify a triangle pair against a clearance: FREE, HIT or UNSURE (band).
- :func:`capsule_gap`: gap between two capsules, one mapped into the other's frame.
- :func:`hull_gap`: a lower bound on the distance between two posed convex hulls (Gilbert's
  algorithm on their Minkowski difference; every iterate gives a valid bound).
"""

from __future__ import annotations

import numba as nb
import numpy as np

FREE, HIT, UNSURE = 0, 1, 2
BAND_M = 1e-6
BAND_CONTACT_M = 1e-4
PIERCE_M = 1e-4
PIERCE_TOL_M = 1e-9

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit
def obb_gap(Ca, Aa, ha, Cb, Ab, hb):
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
def seg_seg_dist(p1x, p1y, p1z, q1x, q1y, q1z, p2x, p2y, p2z, q2x, q2y, q2z):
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
def seg_dist_v(P, i, Q, k):
    """Distance between segments ``P[i, 0] P[i, 1]`` and ``Q[k, 0] Q[k, 1]`` (arrays (.., 2, 3))."""
    return seg_seg_dist(P[i, 0, 0], P[i, 0, 1], P[i, 0, 2], P[i, 1, 0], P[i, 1, 1], P[i, 1, 2],
                         Q[k, 0, 0], Q[k, 0, 1], Q[k, 0, 2], Q[k, 1, 0], Q[k, 1, 1], Q[k, 1, 2])


@_jit
def point_tri_dist(px, py, pz, ax, ay, az, bx, by, bz, cx, cy, cz):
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
                return min(seg_seg_dist(px, py, pz, px, py, pz, ax, ay, az, bx, by, bz),
                           seg_seg_dist(px, py, pz, px, py, pz, bx, by, bz, cx, cy, cz),
                           seg_seg_dist(px, py, pz, px, py, pz, cx, cy, cz, ax, ay, az))
            v = vb / denom
            w = vc / denom
            qx = ax + abx * v + acx * w
            qy = ay + aby * v + acy * w
            qz = az + abz * v + acz * w
    dx, dy, dz = px - qx, py - qy, pz - qz
    return np.sqrt(dx * dx + dy * dy + dz * dz)


@_jit
def edge_side(e0x, e0y, e0z, e1x, e1y, e1z, x, y, z, nx, ny, nz):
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
def pierce(U, iu, iv, T, margin):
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
        s = edge_side(T[k, 0], T[k, 1], T[k, 2], T[(k + 1) % 3, 0], T[(k + 1) % 3, 1],
                       T[(k + 1) % 3, 2], x, y, z, nx, ny, nz)
        if not s >= -PIERCE_TOL_M:  # outside (or a zero-length edge: leave it to distances)
            return 0
        if s <= margin:
            robust = False
    return 1 if robust else 2


@_jit
def tri_tri_dist(P, Q):
    """Distance between triangles ``P, Q (3, 3)`` assuming no edge pierces the other triangle:
    the smallest of the 9 edge-edge and 6 vertex-face distances."""
    d = 1e300
    for k in range(3):
        d = min(d, point_tri_dist(P[k, 0], P[k, 1], P[k, 2], Q[0, 0], Q[0, 1], Q[0, 2],
                                   Q[1, 0], Q[1, 1], Q[1, 2], Q[2, 0], Q[2, 1], Q[2, 2]))
        d = min(d, point_tri_dist(Q[k, 0], Q[k, 1], Q[k, 2], P[0, 0], P[0, 1], P[0, 2],
                                   P[1, 0], P[1, 1], P[1, 2], P[2, 0], P[2, 1], P[2, 2]))
        k1 = (k + 1) % 3
        for m in range(3):
            m1 = (m + 1) % 3
            d = min(d, seg_seg_dist(P[k, 0], P[k, 1], P[k, 2], P[k1, 0], P[k1, 1], P[k1, 2],
                                     Q[m, 0], Q[m, 1], Q[m, 2], Q[m1, 0], Q[m1, 1], Q[m1, 2]))
    return d


@_jit
def tri_tri(P, Q, clearance, dout):
    """Classify triangles ``P, Q (3, 3)`` (same frame) against the clearance: FREE (farther
    than the band), HIT (certainly closer / intersecting) or UNSURE. On FREE and HIT,
    ``dout[0]`` is their distance (m), or on a HIT by a piercing edge ``PIERCE_TOL_M``, an
    upper bound (the crossing point is within it of both triangles)."""
    marginal = False
    for k in range(3):
        r = pierce(P, k, (k + 1) % 3, Q, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
            dout[0] = PIERCE_TOL_M
            return HIT
        if r == 2:
            marginal = True
        r = pierce(Q, k, (k + 1) % 3, P, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
            dout[0] = PIERCE_TOL_M
            return HIT
        if r == 2:
            marginal = True
    d = tri_tri_dist(P, Q)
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
def capsule_gap(M, p0, p1, ra, q0, q1, rb):
    """Gap (m) between capsule (``p0, p1 (3,)`` in a's frame, radius ``ra``) mapped by
    ``M (3, 4)`` into b's frame and capsule (``q0, q1``, ``rb``); negative if they overlap."""
    x0 = M[0, 0] * p0[0] + M[0, 1] * p0[1] + M[0, 2] * p0[2] + M[0, 3]
    y0 = M[1, 0] * p0[0] + M[1, 1] * p0[1] + M[1, 2] * p0[2] + M[1, 3]
    z0 = M[2, 0] * p0[0] + M[2, 1] * p0[1] + M[2, 2] * p0[2] + M[2, 3]
    x1 = M[0, 0] * p1[0] + M[0, 1] * p1[1] + M[0, 2] * p1[2] + M[0, 3]
    y1 = M[1, 0] * p1[0] + M[1, 1] * p1[1] + M[1, 2] * p1[2] + M[1, 3]
    z1 = M[2, 0] * p1[0] + M[2, 1] * p1[1] + M[2, 2] * p1[2] + M[2, 3]
    return seg_seg_dist(x0, y0, z0, x1, y1, z1, q0[0], q0[1], q0[2],
                         q1[0], q1[1], q1[2]) - ra - rb


@_jit
def _support(hv, s0, s1, T, dx, dy, dz, out):
    """The vertex of ``hv[s0:s1]`` (link frame) posed by ``T (4, 4)`` farthest along the world
    direction ``(dx, dy, dz)``: written to ``out (3,)`` in the world frame."""
    lx = T[0, 0] * dx + T[1, 0] * dy + T[2, 0] * dz
    ly = T[0, 1] * dx + T[1, 1] * dy + T[2, 1] * dz
    lz = T[0, 2] * dx + T[1, 2] * dy + T[2, 2] * dz
    best = -1e300
    bk = s0
    for k in range(s0, s1):
        v = hv[k, 0] * lx + hv[k, 1] * ly + hv[k, 2] * lz
        if v > best:
            best = v
            bk = k
    for r in range(3):
        out[r] = T[r, 0] * hv[bk, 0] + T[r, 1] * hv[bk, 1] + T[r, 2] * hv[bk, 2] + T[r, 3]


@_jit
def _dot(W, i, x, y, z):
    return W[i, 0] * x + W[i, 1] * y + W[i, 2] * z


@_jit
def _closest_segment(W, ia, ib, out, keep):
    """Closest point to the origin on the segment ``W[ia] W[ib]`` -> ``out (3,)``; the vertex
    indices of the feature it lies on go to ``keep``, their count is returned."""
    ax, ay, az = W[ia, 0], W[ia, 1], W[ia, 2]
    ex, ey, ez = W[ib, 0] - ax, W[ib, 1] - ay, W[ib, 2] - az
    ee = ex * ex + ey * ey + ez * ez
    t = -(ax * ex + ay * ey + az * ez) / ee if ee > 0.0 else 0.0
    if t <= 0.0:
        out[0], out[1], out[2] = ax, ay, az
        keep[0] = ia
        return 1
    if t >= 1.0:
        out[0], out[1], out[2] = W[ib, 0], W[ib, 1], W[ib, 2]
        keep[0] = ib
        return 1
    out[0], out[1], out[2] = ax + t * ex, ay + t * ey, az + t * ez
    keep[0] = ia
    keep[1] = ib
    return 2


@_jit
def _closest_triangle(W, ia, ib, ic, out, keep):
    """Closest point to the origin on the triangle ``W[ia] W[ib] W[ic]`` (Ericson 5.1.5, by
    Voronoi regions) -> ``out (3,)``; feature vertex indices to ``keep``, count returned."""
    ax, ay, az = W[ia, 0], W[ia, 1], W[ia, 2]
    bx, by, bz = W[ib, 0], W[ib, 1], W[ib, 2]
    cx, cy, cz = W[ic, 0], W[ic, 1], W[ic, 2]
    abx, aby, abz = bx - ax, by - ay, bz - az
    acx, acy, acz = cx - ax, cy - ay, cz - az
    d1 = -(abx * ax + aby * ay + abz * az)
    d2 = -(acx * ax + acy * ay + acz * az)
    if d1 <= 0.0 and d2 <= 0.0:
        out[0], out[1], out[2] = ax, ay, az
        keep[0] = ia
        return 1
    d3 = -(abx * bx + aby * by + abz * bz)
    d4 = -(acx * bx + acy * by + acz * bz)
    if d3 >= 0.0 and d4 <= d3:
        out[0], out[1], out[2] = bx, by, bz
        keep[0] = ib
        return 1
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        v = d1 / (d1 - d3)
        out[0], out[1], out[2] = ax + v * abx, ay + v * aby, az + v * abz
        keep[0] = ia
        keep[1] = ib
        return 2
    d5 = -(abx * cx + aby * cy + abz * cz)
    d6 = -(acx * cx + acy * cy + acz * cz)
    if d6 >= 0.0 and d5 <= d6:
        out[0], out[1], out[2] = cx, cy, cz
        keep[0] = ic
        return 1
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        w = d2 / (d2 - d6)
        out[0], out[1], out[2] = ax + w * acx, ay + w * acy, az + w * acz
        keep[0] = ia
        keep[1] = ic
        return 2
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
        w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out[0], out[1], out[2] = bx + w * (cx - bx), by + w * (cy - by), bz + w * (cz - bz)
        keep[0] = ib
        keep[1] = ic
        return 2
    denom = va + vb + vc
    if denom == 0.0:  # degenerate (collinear) triangle: its longest edge holds the answer
        return _closest_segment(W, ia, ic if (acx * acx + acy * acy + acz * acz)
                                > (abx * abx + aby * aby + abz * abz) else ib, out, keep)
    v = vb / denom
    w = vc / denom
    out[0] = ax + abx * v + acx * w
    out[1] = ay + aby * v + acy * w
    out[2] = az + abz * v + acz * w
    keep[0] = ia
    keep[1] = ib
    keep[2] = ic
    return 3


_FACES = ((0, 1, 2, 3), (0, 1, 3, 2), (0, 2, 3, 1), (1, 2, 3, 0))


@_jit
def _closest_simplex(W, n, out, keep, tmp, tkeep):
    """Closest point to the origin on the simplex ``W[:n]`` (n = 1..4) -> ``out (3,)``; ``W`` is
    reduced in place to the vertices of the feature holding it, whose count is returned (0:
    the origin is inside the tetrahedron)."""
    if n == 1:
        out[0], out[1], out[2] = W[0, 0], W[0, 1], W[0, 2]
        return 1
    if n == 2:
        k = _closest_segment(W, 0, 1, out, keep)
    elif n == 3:
        k = _closest_triangle(W, 0, 1, 2, out, keep)
    else:
        k = -1
        best = 1e300
        for f in range(4):
            ia, ib, ic, idd = _FACES[f]
            abx, aby, abz = W[ib, 0] - W[ia, 0], W[ib, 1] - W[ia, 1], W[ib, 2] - W[ia, 2]
            acx, acy, acz = W[ic, 0] - W[ia, 0], W[ic, 1] - W[ia, 1], W[ic, 2] - W[ia, 2]
            nx, ny, nz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
            side_o = -_dot(W, ia, nx, ny, nz)
            side_d = _dot(W, idd, nx, ny, nz) - _dot(W, ia, nx, ny, nz)
            if side_o * side_d > 0.0:  # the origin is on the tetrahedron's side of this face
                continue
            kk = _closest_triangle(W, ia, ib, ic, tmp, tkeep)
            d = tmp[0] * tmp[0] + tmp[1] * tmp[1] + tmp[2] * tmp[2]
            if d < best:
                best = d
                k = kk
                out[0], out[1], out[2] = tmp[0], tmp[1], tmp[2]
                for m in range(kk):
                    keep[m] = tkeep[m]
        if k < 0:
            out[0] = out[1] = out[2] = 0.0
            return 0
    for m in range(k):  # keep[] is increasing, so rows move only downwards
        r = keep[m]
        W[m, 0], W[m, 1], W[m, 2] = W[r, 0], W[r, 1], W[r, 2]
    return k


@_jit
def hull_gap(hva, sa0, sa1, Ta, hvb, sb0, sb1, Tb, z, limit, enough, tol, max_iter, work):
    """Lower bound (m) on the distance between the convex hulls of ``hva[sa0:sa1]`` posed by
    ``Ta (4, 4)`` and ``hvb[sb0:sb1]`` posed by ``Tb``, hence on the distance between any
    bodies inside them. For any ``z != 0``, ``dist >= min_w z.w / |z|`` over the Minkowski
    difference ``D = B - A``, attained at ``w = support_B(-z) - support_A(z)``; GJK moves ``z``
    to the point of ``conv D`` closest to the origin (``|z|`` is an upper bound on the hulls'
    distance). Every iterate gives a valid bound, so the answer never depends on GJK's
    convergence, only its tightness does. ``z (3,)``: the starting direction from A to B
    (world frame), overwritten with the last iterate (a warm start for nearby poses). Stops
    when ``|z| <= limit`` (no bound above ``limit`` exists), when the bound reaches
    ``enough``, when it is within ``tol`` of ``|z|``, or after ``max_iter`` iterations.
    ``work (8, 3)`` float scratch. Returns -1e300 when no positive bound was found."""
    W = work[0:4]
    pa = work[4]
    pb = work[5]
    out = work[6]
    tmp = work[7]
    keep = np.empty(3, dtype=np.int64)
    tkeep = np.empty(3, dtype=np.int64)
    zx, zy, zz = z[0], z[1], z[2]
    nz = np.sqrt(zx * zx + zy * zy + zz * zz)
    if nz == 0.0:
        zx, zy, zz, nz = 1.0, 0.0, 0.0, 1.0
    best = -1e300
    n = 0
    for it in range(max_iter):
        _support(hva, sa0, sa1, Ta, zx, zy, zz, pa)
        _support(hvb, sb0, sb1, Tb, -zx, -zy, -zz, pb)
        sx, sy, sz = pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]
        bound = (zx * sx + zy * sy + zz * sz) / nz
        best = max(best, bound)
        if best >= enough or (it > 0 and nz - best <= tol):
            break
        W[n, 0], W[n, 1], W[n, 2] = sx, sy, sz
        n = _closest_simplex(W, n + 1, out, keep, tmp, tkeep)
        if n == 0:
            break
        zx, zy, zz = out[0], out[1], out[2]
        nz = np.sqrt(zx * zx + zy * zy + zz * zz)
        if nz <= limit or nz == 0.0 or n == 4:
            break
    if nz > 0.0:
        z[0], z[1], z[2] = zx, zy, zz
    return best
