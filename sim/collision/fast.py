"""The fast exact method: certified culling over blocks of steps (tile culling, this module),
then an exact thresholded triangle test (the primitives of :mod:`sim.collision.distance`),
then FCL for the rare cells the first two cannot decide.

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
   separating axes (:func:`obb_gap`) bounds the link pair's distance from below. A box is the
   convex hull of its 8 corners, so over a block the swept link stays inside the reference
   box grown by the largest corner deviation (as for capsules). Box-like links (carriages,
   risers: 12 triangles whose capsule is ~0.4 m fat) are culled here instead of reaching the
   triangle test in every cell.
5. HIT witnesses. The triangle pair that made the previous cell of the row (or the last cell
   of the column) HIT is re-tested first at the new poses with the same thresholded
   :func:`tri_tri`; a HIT there is a HIT of the cell (an OR over all triangle pairs). Before
   that, hit memory: a pair at distance at most d at cell (i, j) is at most d plus both
   links' motion bounds apart at any other cell, so it still hits while that stays below the
   clearance band (no test at all in the interior of collision regions).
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

from .distance import (
    BAND_CONTACT_M,
    BAND_M,
    FREE,
    HIT,
    UNSURE,
    capsule_gap,
    hull_gap,
    obb_gap,
    seg_dist_v,
    tri_tri,
)

CULL_EPS_M = 1e-7
BLOCK_COARSE = 128
BLOCK_FINE = 16
MEMORY_REACH_M = 0.003
HULL_TOL_M = 1e-4
HULL_ITER = 32
HULL_ENOUGH_M = 0.01  # a part-pair bound this far above the band is good enough to remember
_STACK = 4096

_jit = nb.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


def _block_max(x: np.ndarray, block: int) -> np.ndarray:
    """Per block of ``block`` rows of ``x (T, ...)``: the largest value -> ``(B, ...)``."""
    T = x.shape[0]
    n_blocks = -(-T // block)
    full = (T // block) * block
    out = np.empty((n_blocks, *x.shape[1:]))
    if full:
        out[:T // block] = x[:full].reshape(T // block, block, *x.shape[1:]).max(axis=1)
    if full < T:
        out[-1] = x[full:].max(axis=0)
    return out


def block_refs(n_steps: int, block: int) -> np.ndarray:
    """The reference step (block middle, clipped to the last step) of every block of
    ``block`` steps: ``(B,) int``."""
    n_blocks = -(-n_steps // block)
    return np.minimum(np.arange(n_blocks) * block + block // 2, n_steps - 1)


def block_deviation(P0: np.ndarray, P1: np.ndarray, block: int) -> tuple[np.ndarray, np.ndarray]:
    """Per block of ``block`` steps and link: the reference step (block middle) and the largest
    distance of either capsule endpoint from its reference position. ``P0, P1 (T, L, 3)`` ->
    ``ref (B,) int``, ``dev (B, L)`` m."""
    T = P0.shape[0]
    n_blocks = -(-T // block)
    ref = block_refs(T, block)
    of = np.minimum(np.arange(T) // block, n_blocks - 1)
    d0 = np.linalg.norm(P0 - P0[ref[of]], axis=-1)
    d1 = np.linalg.norm(P1 - P1[ref[of]], axis=-1)
    return ref, _block_max(np.maximum(d0, d1), block)


@_jit
def _pose_deviation(T, points, ref, block, out):
    """``out (B, L)``: per block of ``block`` steps and link, the largest distance of any of
    the link-frame ``points (L, K, 3)`` posed by ``T (T, L, 4, 4)`` from its position at the
    block's reference step ``ref (B,)``: ``|(R_t - R_ref) p + t_t - t_ref|``."""
    n_blocks = ref.shape[0]
    out[:, :] = 0.0
    for t in range(T.shape[0]):
        b = min(t // block, n_blocks - 1)
        r = ref[b]
        for m in range(T.shape[1]):
            worst = out[b, m]
            for k in range(points.shape[1]):
                d2 = 0.0
                for i in range(3):
                    d = T[t, m, i, 3] - T[r, m, i, 3]
                    for j in range(3):
                        d += (T[t, m, i, j] - T[r, m, i, j]) * points[m, k, j]
                    d2 += d * d
                worst = max(worst, d2)
            out[b, m] = worst
    for b in range(n_blocks):
        for m in range(T.shape[1]):
            out[b, m] = np.sqrt(out[b, m])


def pose_deviation(T: np.ndarray, points: np.ndarray, ref: np.ndarray, block: int) -> np.ndarray:
    """Per block of ``block`` steps and link: the largest distance of any link-frame point
    ``points (L, K, 3)`` posed by ``T (T, L, 4, 4)`` from its position at the block's
    reference step ``ref (B,)`` -> ``dev (B, L)`` m (one pass, no posed copies). Rounding
    differs from posing first by ulps, far inside ``CULL_EPS_M``."""
    out = np.empty((len(ref), T.shape[1]))
    _pose_deviation(np.ascontiguousarray(T, dtype=np.float64),
                    np.ascontiguousarray(points, dtype=np.float64),
                    np.ascontiguousarray(ref, dtype=np.int64), int(block), out)
    return out


def corner_deviation(C: np.ndarray, ref: np.ndarray, block: int) -> np.ndarray:
    """Per block and link: the largest distance of any box corner ``C (T, L, 8, 3)`` from its
    position at the block's reference step ``ref (B,)`` -> ``dev (B, L)`` m."""
    of = np.minimum(np.arange(C.shape[0]) // block, len(ref) - 1)
    return _block_max(np.linalg.norm(C - C[ref[of]], axis=-1).max(axis=2), block)


@_jit
def _link_pair(la, Ta, va, fa, n0a, n1a, nra, nla, nrra, nfa, nna, toa, roota, t0a, t1a, tra,
               lb, Tb, vb, fb, n0b, n1b, nrb, nlb, nrrb, nfb, nnb, tob, rootb, t0b, t1b, trb,
               clearance, stack, triP, triQ, M, hit_cache, extra, lbout,
               psa, pna, pha, hva, psb, pnb, phb, hvb, part_z, part_lb, part_ij, hull_work,
               i, cumA, j, cumB):
    """Exact thresholded test of link ``la`` of a (world pose ``Ta (4, 4)``) against link ``lb``
    of b: dual traversal of their capsule trees in b's link frame, nearer node pairs first.
    FREE, HIT or UNSURE. ``hit_cache (La, Lb, 2)``: the triangle pair that hit last time for
    this link pair, tried first (neighbouring cells usually collide in the same place).
    ``extra`` (m): culling reach beyond the clearance band; on FREE, ``lbout[0]`` is a lower
    bound on the link pair's distance (on HIT, an upper bound: the hitting triangle pair's
    distance, see :func:`tri_tri`): every triangle pair is either culled by a bounding
    capsule gap or measured, so the smallest culled gap or measured distance bounds them all
    (a larger ``extra`` measures more pairs and gives a larger bound).

    Convex parts first: every pair of parts (``psa (La + 1,)``, ``pna (Pa,)`` tree nodes,
    ``pha (Pa + 1,)`` ranges of hull vertices ``hva``, see :class:`geometry.LinkSet`) is culled
    by its node capsules, or certified FREE by a lower bound on its hulls' distance above the
    band (:func:`hull_gap`, warm-started from ``part_z (Pa, Pb, 3)``); only the part pairs
    left over are traversed down to triangles. Part pairs have a distance memory of their own
    (``part_lb (Pa, Pb)`` m, proven at cell ``part_ij (Pa, Pb, 2)``; the links' cumulative
    motion bounds ``cumA (Ta, La)``, ``cumB`` at this cell ``(i, j)``), as in
    :func:`classify_tile`. Every triangle pair belongs to exactly one part
    pair, so the result is that of the full traversal, and the certified bounds (near-exact
    distances) make the distance memory effective."""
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
        if tri_tri(triP, triQ, clearance, dout) == HIT:
            lbout[0] = dout[0]
            return HIT
    na0 = roota[la]
    nb0 = rootb[lb]
    g0 = capsule_gap(M, n0a[na0], n1a[na0], nra[na0], n0b[nb0], n1b[nb0], nrb[nb0])
    if g0 > reach:
        lbout[0] = g0
        return FREE
    free_lim = clearance + (BAND_M if clearance > 0.0 else BAND_CONTACT_M) + CULL_EPS_M
    top = 0
    for pa in range(psa[la], psa[la + 1]):
        na = pna[pa]
        for pb in range(psb[lb], psb[lb + 1]):
            nbb = pnb[pb]
            if part_lb[pa, pb] > free_lim:
                rem = (part_lb[pa, pb] - abs(cumA[i, la] - cumA[part_ij[pa, pb, 0], la])
                       - abs(cumB[j, lb] - cumB[part_ij[pa, pb, 1], lb]))
                if rem > free_lim:
                    low = min(low, rem)
                    continue
            gap = capsule_gap(M, n0a[na], n1a[na], nra[na], n0b[nbb], n1b[nbb], nrb[nbb])
            if gap > reach:
                low = min(low, gap)
                part_lb[pa, pb] = gap
                part_ij[pa, pb, 0] = i
                part_ij[pa, pb, 1] = j
                continue
            z = part_z[pa, pb]
            if z[0] == 0.0 and z[1] == 0.0 and z[2] == 0.0:
                for r in range(3):  # from the midpoint of a's node capsule to b's
                    wa = Ta[r, 3]
                    wb = Tb[r, 3]
                    for c in range(3):
                        wa += Ta[r, c] * 0.5 * (n0a[na, c] + n1a[na, c])
                        wb += Tb[r, c] * 0.5 * (n0b[nbb, c] + n1b[nbb, c])
                    z[r] = wb - wa
            g = hull_gap(hva, pha[pa], pha[pa + 1], Ta, hvb, phb[pb], phb[pb + 1], Tb, z,
                         free_lim, free_lim + HULL_ENOUGH_M, HULL_TOL_M, HULL_ITER, hull_work)
            if g > free_lim:
                low = min(low, g)
                part_lb[pa, pb] = g
                part_ij[pa, pb, 0] = i
                part_ij[pa, pb, 1] = j
                continue
            if top + 1 > stack.shape[0]:
                return UNSURE
            stack[top, 0] = na
            stack[top, 1] = nbb
            top += 1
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
                    gap = capsule_gap(M, t0a[fi], t1a[fi], tra[fi], t0b[fj], t1b[fj], trb[fj])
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
                    res = tri_tri(triP, triQ, clearance, dout)
                    if res == FREE:
                        low = min(low, dout[0])
                    if res == HIT:
                        hit_cache[la, lb, 0] = fi
                        hit_cache[la, lb, 1] = fj
                        lbout[0] = dout[0]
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
        g1 = capsule_gap(M, n0a[a1], n1a[a1], nra[a1], n0b[b1], n1b[b1], nrb[b1])
        g2 = capsule_gap(M, n0a[a2], n1a[a2], nra[a2], n0b[b2], n1b[b2], nrb[b2])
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
def _witness_hit(la, Ta, va, fa, fi, lb, Tb, vb, fb, fj, clearance, triP, triQ, dout):
    """Re-test one remembered triangle pair (triangle ``fi`` of link ``la`` of a, ``fj`` of
    link ``lb`` of b) at new poses ``Ta, Tb (4, 4)``, both placed in the world. Its distance
    (an upper bound, see :func:`tri_tri`) when :func:`tri_tri` says HIT, which is a
    certificate for the cell whatever the culling says (the cell is an OR over all link and
    triangle pairs); -1 otherwise."""
    for k in range(3):
        p = va[fa[fi, k]]
        q = vb[fb[fj, k]]
        for r in range(3):
            triP[k, r] = Ta[r, 0] * p[0] + Ta[r, 1] * p[1] + Ta[r, 2] * p[2] + Ta[r, 3]
            triQ[k, r] = Tb[r, 0] * q[0] + Tb[r, 1] * q[1] + Tb[r, 2] * q[2] + Tb[r, 3]
    if tri_tri(triP, triQ, clearance, dout) == HIT:
        return dout[0]
    return -1.0


@_jit
def _blocks_free(capA, devA, capB, devB, radA, radB, oCA, oAA, ohA, odevA, oCB, oAB, ohB,
                 odevB, limit, prior, mask):
    """Block-pair test: capsules at the reference steps ``capA (L, 2, 3)`` grown by ``devA (L,)``,
    then (for pairs the capsules cannot separate) boxes ``oCA (L, 3)``, ``oAA (L, 3, 3)``,
    ``ohA (L, 3)`` grown by ``odevA (L,)``. Writes the link pairs that may be within ``limit``
    into ``mask (La, Lb)``; True if none. Only the pairs of ``prior (La, Lb)`` are tested:
    the others were culled over an enclosing block pair, which covers this one."""
    free = True
    for la in range(capA.shape[0]):
        for lb in range(capB.shape[0]):
            if not prior[la, lb]:
                mask[la, lb] = False
                continue
            d = seg_dist_v(capA, la, capB, lb) - radA[la] - radB[lb] - devA[la] - devB[lb]
            near = d <= limit
            if near:
                g = (obb_gap(oCA[la], oAA[la], ohA[la], oCB[lb], oAB[lb], ohB[lb])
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
                  clearance, cumA, cumB, extra, psa, pna, pha, hva, psb, pnb, phb, hvb):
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
    that exceeds the clearance band. ``psa, pna, pha, hva`` (and b's): the convex parts, see
    :func:`_link_pair`."""
    La = capA.shape[1]
    Lb = capB.shape[1]
    out = np.zeros((i1 - i0, j1 - j0), dtype=np.int8)
    limit = clearance + CULL_EPS_M
    mask_c = np.zeros((La, Lb), dtype=np.bool_)
    mask_f = np.zeros((La, Lb), dtype=np.bool_)
    every = np.ones((La, Lb), dtype=np.bool_)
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
    part_z = np.zeros((len(pna), len(pnb), 3))
    part_lb = np.full((len(pna), len(pnb)), -1.0)
    part_ij = np.zeros((len(pna), len(pnb), 2), dtype=np.int64)
    hull_work = np.empty((8, 3))
    # witnesses (la, lb, fi, fj) of the last HIT cell of each column and of the last cell
    # (la, lb, fi, fj, i, j): the pair hit at cell (i, j) at distance (at most) *_d
    col_hit = np.full((j1 - j0, 6), -1, dtype=np.int64)
    col_d = np.zeros(j1 - j0)
    last_hit = np.full(6, -1, dtype=np.int64)
    last_d = np.zeros(1)
    dout = np.empty(1)
    hit_lim = clearance - BAND_M - CULL_EPS_M
    bc = BLOCK_COARSE
    bf = BLOCK_FINE
    for ci in range(i0 // bc, (i1 - 1) // bc + 1):
        for cj in range(j0 // bc, (j1 - 1) // bc + 1):
            if _blocks_free(capA[refA_c[ci]], devA_c[ci], capB[refB_c[cj]], devB_c[cj],
                            radA, radB, oCA[refA_c[ci]], oAA[refA_c[ci]], ohA, odevA_c[ci],
                            oCB[refB_c[cj]], oAB[refB_c[cj]], ohB, odevB_c[cj], limit, every,
                            mask_c):
                continue
            for fi in range(max(ci * bc, i0) // bf, (min((ci + 1) * bc, i1) - 1) // bf + 1):
                for fj in range(max(cj * bc, j0) // bf, (min((cj + 1) * bc, j1) - 1) // bf + 1):
                    if _blocks_free(capA[refA_f[fi]], devA_f[fi], capB[refB_f[fj]],
                                    devB_f[fj], radA, radB, oCA[refA_f[fi]], oAA[refA_f[fi]],
                                    ohA, odevA_f[fi], oCB[refB_f[fj]], oAB[refB_f[fj]], ohB,
                                    odevB_f[fj], limit, mask_c, mask_f):
                        continue
                    for i in range(max(fi * bf, i0), min((fi + 1) * bf, i1)):
                        for j in range(max(fj * bf, j0), min((fj + 1) * bf, j1)):
                            hit = False
                            for w in range(2):
                                wit = last_hit if w == 0 else col_hit[j - j0]
                                wd = last_d if w == 0 else col_d[j - j0:j - j0 + 1]
                                if wit[0] < 0:
                                    continue
                                # hit memory: the pair is still closer than the band
                                hit = clearance > 0.0 and (
                                    wd[0] + abs(cumA[i, wit[0]] - cumA[wit[4], wit[0]])
                                    + abs(cumB[j, wit[1]] - cumB[wit[5], wit[1]]) < hit_lim)
                                if not hit:
                                    d = _witness_hit(wit[0], TA[i, wit[0]], va, fa, wit[2],
                                                     wit[1], TB[j, wit[1]], vb, fb, wit[3],
                                                     clearance, triP, triQ, dout)
                                    if d >= 0.0:
                                        hit = True
                                        wd[0] = d
                                        wit[4] = i
                                        wit[5] = j
                                if hit:
                                    if w == 1:
                                        last_hit[:] = wit
                                        last_d[0] = wd[0]
                                    break
                            if hit:
                                out[i - i0, j - j0] = HIT
                                col_hit[j - j0, :] = last_hit
                                col_d[j - j0] = last_d[0]
                                continue
                            n = 0
                            for la in range(La):
                                for lb in range(Lb):
                                    if not mask_f[la, lb]:
                                        continue
                                    d = (seg_dist_v(capA[i], la, capB[j], lb)
                                         - radA[la] - radB[lb])
                                    if d > limit:
                                        continue
                                    g = obb_gap(oCA[i, la], oAA[i, la], ohA[la], oCB[j, lb],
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
                                               hit_cache, extra, lbout, psa, pna, pha, hva,
                                               psb, pnb, phb, hvb, part_z, part_lb, part_ij,
                                               hull_work, i, cumA, j, cumB)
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
                                    last_hit[4] = i
                                    last_hit[5] = j
                                    last_d[0] = lbout[0]
                                    col_hit[j - j0, :] = last_hit
                                    col_d[j - j0] = last_d[0]
                                    break
                                if r == UNSURE:
                                    state = UNSURE
                            if state != HIT:
                                col_hit[j - j0, 0] = -1
                            out[i - i0, j - j0] = state
    return out
