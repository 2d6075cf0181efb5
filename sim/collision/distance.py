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
    than the band), HIT (certainly closer / intersecting) or UNSURE. On FREE, ``dout[0]`` is
    their distance (m)."""
    marginal = False
    for k in range(3):
        r = pierce(P, k, (k + 1) % 3, Q, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
            return HIT
        if r == 2:
            marginal = True
        r = pierce(Q, k, (k + 1) % 3, P, PIERCE_M)
        if r == 1 or (r == 2 and clearance > 0.0):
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
