"""Exact culling bounds of the fast method: box separating-axis gaps and cumulative per-link
motion never exceed what they bound."""

from __future__ import annotations

import numpy as np
from hypothesis import given, seed, settings
from hypothesis import strategies as st
from scenes import arm_fk, base_pose, make_arm, smooth_joint_path

from sim.collision import prepare_links
from sim.collision.distance import obb_gap
from sim.collision.geometry import fit_obb
from sim.collision.motion_bound import cumulative_link_motion


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@seed(5)
@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_obb_gap_is_a_distance_lower_bound(s):
    """The box gap is at most the distance between the point clouds the boxes were fitted to."""
    rng = np.random.default_rng(s)
    a = rng.normal(size=(30, 3)) * rng.uniform(0.01, 0.5, 3) @ _rotation(rng).T
    b = rng.normal(size=(30, 3)) * rng.uniform(0.01, 0.5, 3) @ _rotation(rng).T
    b = b + rng.uniform(-1.0, 1.0, 3)
    ca, aa, ha = fit_obb(a)
    cb, ab, hb = fit_obb(b)
    # every point lies in its box
    assert np.all(np.abs((a - ca) @ aa) <= ha)
    assert np.all(np.abs((b - cb) @ ab) <= hb)
    gap = obb_gap(ca, aa, ha, cb, ab, hb)
    dist = np.linalg.norm(a[:, None] - b[None], axis=-1).min()
    assert gap <= dist + 1e-12


def test_cumulative_motion_bounds_vertex_displacement():
    """No vertex of a UR10 link moves farther between any two steps than the cumulative bound."""
    rng = np.random.default_rng(2)
    arm = make_arm("a", base_pose(0.0, 0.0, 0.0))
    T = arm_fk(arm, smooth_joint_path(rng, 40, n_knots=4))
    links = prepare_links(arm.collision_links)
    cum = cumulative_link_motion(links, T)
    assert cum.shape == T.shape[:2] and np.all(np.diff(cum, axis=0) > 0)
    for k in range(links.n_links):
        v, _ = links.link_mesh(k)
        w = np.einsum("tij,vj->tvi", T[:, k, :3, :3], v) + T[:, k, None, :3, 3]
        for i, j in ((0, 39), (5, 6), (10, 30)):
            moved = np.linalg.norm(w[j] - w[i], axis=-1).max()
            assert moved <= abs(cum[j, k] - cum[i, k])
            assert abs(cum[j, k] - cum[i, k]) < 10 * moved + 1e-3  # and it is not vacuous


def test_convex_parts_cover_every_triangle_inside_their_hulls():
    """Each triangle of a UR10 link lies in exactly one convex part of that link, and every
    vertex of a part's triangles is inside the part's hull (no support value above the hull's)."""
    arm = make_arm("a", base_pose(0.0, 0.0, 0.0))
    L = prepare_links(arm.collision_links)
    rng = np.random.default_rng(3)
    dirs = rng.normal(size=(64, 3))
    for k in range(L.n_links):
        seen = []
        for p in range(L.part_start[k], L.part_start[k + 1]):
            todo, faces = [L.part_node[p]], []
            while todo:
                n = todo.pop()
                if L.node_left[n] < 0:
                    faces += list(L.tri_order[L.node_first[n]:L.node_first[n] + L.node_count[n]])
                else:
                    todo += [L.node_left[n], L.node_right[n]]
            seen += faces
            v = L.vertices[L.faces[faces]].reshape(-1, 3)
            hull = L.hull_vertices[L.part_hull[p]:L.part_hull[p + 1]]
            assert np.all((v @ dirs.T).max(axis=0) <= (hull @ dirs.T).max(axis=0) + 1e-12)
        assert sorted(seen) == list(range(L.face_start[k], L.face_start[k + 1]))
