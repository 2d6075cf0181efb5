"""Known answers for each numba distance primitive of sim.collision.distance."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.collision.distance import (
    BAND_M,
    FREE,
    HIT,
    PIERCE_M,
    UNSURE,
    capsule_gap,
    edge_side,
    hull_gap,
    obb_gap,
    pierce,
    point_tri_dist,
    seg_dist_v,
    seg_seg_dist,
    tri_tri,
    tri_tri_dist,
)

TRI = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def test_obb_gap_of_separated_and_overlapping_boxes():
    """Unit cubes 3 m apart on x have gap 2 m; rotated 45 deg about z the gap is 3 - sqrt(2)/2
    - 1/2; overlapping cubes give a negative bound."""
    eye, half = np.eye(3), np.full(3, 0.5)
    assert obb_gap(np.zeros(3), eye, half, np.array([3.0, 0, 0]), eye, half) == \
        pytest.approx(2.0, abs=1e-12)
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert obb_gap(np.zeros(3), eye, half, np.array([3.0, 0, 0]), rot, half) == \
        pytest.approx(3.0 - 0.5 - np.sqrt(2) / 2, abs=1e-12)
    assert obb_gap(np.zeros(3), eye, half, np.array([0.5, 0, 0]), eye, half) < 0.0


def test_segment_distances():
    """Parallel, crossing, skew and point-like segments."""
    assert seg_seg_dist(0, 0, 0, 1, 0, 0, 0, 2, 0, 1, 2, 0) == pytest.approx(2.0)
    assert seg_seg_dist(-1, 0, 0, 1, 0, 0, 0, -1, 0, 0, 1, 0) == pytest.approx(0.0)
    assert seg_seg_dist(0, 0, 0, 1, 0, 0, 0.5, -1, 3, 0.5, 1, 3) == pytest.approx(3.0)
    # beyond the ends: endpoint (1, 0, 0) to endpoint (4, 4, 0)
    assert seg_seg_dist(0, 0, 0, 1, 0, 0, 4, 4, 0, 4, 5, 0) == pytest.approx(5.0)
    assert seg_seg_dist(0, 0, 0, 0, 0, 0, 3, 4, 0, 3, 4, 0) == pytest.approx(5.0)
    P = np.array([[[0.0, 0, 0], [1, 0, 0]]])
    Q = np.array([[[0.0, 2, 0], [1, 2, 0]]])
    assert seg_dist_v(P, 0, Q, 0) == pytest.approx(2.0)


def test_point_triangle_distance_in_every_region():
    """Above the face, beyond a vertex, beyond an edge, and on a degenerate triangle."""
    args = TRI.ravel()
    assert point_tri_dist(0.2, 0.2, 0.7, *args) == pytest.approx(0.7)
    assert point_tri_dist(-3.0, -4.0, 0.0, *args) == pytest.approx(5.0)
    assert point_tri_dist(0.5, -2.0, 0.0, *args) == pytest.approx(2.0)
    assert point_tri_dist(1.0, 1.0, 0.0, *args) == pytest.approx(np.sqrt(2) / 2)
    flat = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]).ravel()
    assert point_tri_dist(1.0, 3.0, 0.0, *flat) == pytest.approx(3.0)


def test_edge_side_and_pierce():
    """Signed in-plane distance from an edge; a segment through the face pierces robustly,
    one beside the face does not, one grazing an edge only marginally."""
    n = (0.0, 0.0, 1.0)
    assert edge_side(0, 0, 0, 1, 0, 0, 0.3, 0.25, 0, *n) == pytest.approx(0.25)
    assert edge_side(0, 0, 0, 1, 0, 0, 0.3, -0.5, 0, *n) == pytest.approx(-0.5)
    assert np.isnan(edge_side(0, 0, 0, 0, 0, 0, 1, 1, 0, *n))
    through = np.array([[0.2, 0.2, -1.0], [0.2, 0.2, 1.0]])
    beside = np.array([[2.0, 2.0, -1.0], [2.0, 2.0, 1.0]])
    grazing = np.array([[0.5, 0.0, -1.0], [0.5, 0.0, 1.0]])
    assert pierce(through, 0, 1, TRI, PIERCE_M) == 1
    assert pierce(beside, 0, 1, TRI, PIERCE_M) == 0
    assert pierce(grazing, 0, 1, TRI, PIERCE_M) == 2


def test_triangle_pairs():
    """Parallel triangles h apart: distance h, FREE above the clearance band with the
    distance, HIT below it, UNSURE inside; crossing triangles HIT."""
    lifted = TRI + np.array([0.0, 0.0, 0.3])
    assert tri_tri_dist(TRI, lifted) == pytest.approx(0.3)
    d = np.zeros(1)
    assert tri_tri(TRI, lifted, 0.1, d) == FREE and d[0] == pytest.approx(0.3)
    assert tri_tri(TRI, lifted, 0.5, d) == HIT
    assert tri_tri(TRI, lifted, 0.3 + 0.1 * BAND_M, d) == UNSURE
    crossing = np.array([[0.2, 0.2, -1.0], [0.2, 0.2, 1.0], [0.3, 0.1, 1.0]])
    assert tri_tri(TRI, crossing, 0.0, d) == HIT


def test_capsule_gap_with_a_frame_change():
    """Two parallel capsules 2 m apart (radii 0.25, 0.5) have gap 1.25 m, also when capsule
    a's frame is moved by the map M."""
    M = np.eye(4)[:3]
    p0, p1 = np.array([0.0, 0, 0]), np.array([1.0, 0, 0])
    q0, q1 = np.array([0.0, 2, 0]), np.array([1.0, 2, 0])
    assert capsule_gap(M, p0, p1, 0.25, q0, q1, 0.5) == pytest.approx(1.25)
    M = M.copy()
    M[:, 3] = (0.0, 1.0, 0.0)  # a's frame shifted 1 m towards b
    assert capsule_gap(M, p0, p1, 0.25, q0, q1, 0.5) == pytest.approx(0.25)


def _posed(rot_z: float, t) -> np.ndarray:
    c, s = np.cos(rot_z), np.sin(rot_z)
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


CUBE = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])


def test_hull_gap_of_cubes_converges_to_the_distance():
    """Unit cubes 3 m apart have hull distance 2 m; rotated 45 deg about z, 2.5 - sqrt(2)/2;
    overlapping cubes give no bound above the limit; z keeps the last iterate."""
    work = np.empty((8, 3))
    z = np.array([1.0, 0.3, -0.2])
    g = hull_gap(CUBE, 0, 8, _posed(0, [0, 0, 0]), CUBE, 0, 8, _posed(0, [3, 0, 0]), z, -1.0,
                 1e300, 1e-12, 64, work)
    assert g == pytest.approx(2.0, abs=1e-9)
    assert np.linalg.norm(z) == pytest.approx(2.0, abs=1e-9)
    z = np.zeros(3)
    g = hull_gap(CUBE, 0, 8, _posed(0, [0, 0, 0]), CUBE, 0, 8, _posed(np.pi / 4, [3, 0, 0]), z,
                 -1.0, 1e300, 1e-12, 64, work)
    assert g == pytest.approx(2.5 - np.sqrt(2) / 2, abs=1e-9)
    g = hull_gap(CUBE, 0, 8, _posed(0, [0, 0, 0]), CUBE, 0, 8, _posed(0.3, [0.6, 0.2, 0]),
                 np.array([1.0, 0, 0]), 0.01, 1e300, 1e-12, 64, work)
    assert g <= 0.01


def test_hull_gap_never_exceeds_the_true_distance():
    """On random convex point sets (seeded), every bound (any iteration budget, any start) is
    at most the distance that FCL measures between their hulls, and converges to it."""
    import fcl
    from scipy.spatial import ConvexHull

    rng = np.random.default_rng(7)
    work = np.empty((8, 3))
    for _ in range(40):
        pa, pb = rng.normal(size=(30, 3)), rng.normal(size=(25, 3)) * rng.uniform(0.2, 2)
        Ta, Tb = _posed(rng.uniform(0, 6), rng.normal(size=3)), _posed(rng.uniform(0, 6),
                                                                         rng.normal(size=3) * 3)
        hulls = []
        for p, T in ((pa, Ta), (pb, Tb)):
            h = ConvexHull(p)
            m = fcl.BVHModel()
            m.beginModel(len(p), len(h.simplices))
            m.addSubModel(p, h.simplices)
            m.endModel()
            hulls.append(fcl.CollisionObject(m, fcl.Transform(T[:3, :3], T[:3, 3])))
        d = fcl.distance(*hulls, fcl.DistanceRequest(), fcl.DistanceResult())
        for iters in (1, 2, 3, 200):
            z = rng.normal(size=3)
            g = hull_gap(pa, 0, len(pa), Ta, pb, 0, len(pb), Tb, z, -1.0, 1e300, 0.0, iters,
                         work)
            assert g <= max(d, 0.0) + 1e-9
        if d > 1e-3:
            assert g == pytest.approx(d, abs=1e-6)


def _features_min(P: np.ndarray, Q: np.ndarray) -> float:
    """The smallest of the 6 vertex-face and 9 edge-edge distances, each by its own primitive."""
    d = [point_tri_dist(*P[k], *Q.ravel()) for k in range(3)]
    d += [point_tri_dist(*Q[k], *P.ravel()) for k in range(3)]
    d += [seg_seg_dist(*P[k], *P[(k + 1) % 3], *Q[m], *Q[(m + 1) % 3])
          for k in range(3) for m in range(3)]
    return min(d)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.lists(st.floats(-0.05, 0.05, allow_nan=False), min_size=18, max_size=18),
       st.sampled_from([0.0, 0.004, 0.012, 0.03]), st.booleans())
def test_tri_tri_distance_is_the_smallest_feature_distance(xs, shift, flat):
    """tri_tri_dist (squared distances, one root) equals bit for bit the smallest of the 15
    feature distances; tri_tri's reported distance of a non-piercing pair is that value, and
    its class follows the clearance band."""
    P = np.array(xs[:9]).reshape(3, 3)
    Q = np.array(xs[9:]).reshape(3, 3) + shift
    if flat:  # coplanar triangles, the case the pierce tests leave to the distances
        P[:, 2] = Q[:, 2] = 0.0
    d = _features_min(P, Q)
    assert tri_tri_dist(P, Q) == d
    dout = np.empty(1)
    res = tri_tri(P, Q, 0.01, dout)
    pierced = any(pierce(P, k, (k + 1) % 3, Q, PIERCE_M) or pierce(Q, k, (k + 1) % 3, P, PIERCE_M)
                  for k in range(3))
    if not pierced:
        assert dout[0] == d
        assert res == (HIT if d < 0.01 - BAND_M else UNSURE if d <= 0.01 + BAND_M else FREE)
