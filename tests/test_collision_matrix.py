"""Collision core: the fast method equals the FCL brute force bit for bit, known answers,
symmetry, the n-robot tensor, between-step motion bounds and input checks."""

from __future__ import annotations

import itertools
import tempfile
import warnings

import numpy as np
import pytest
from scenes import arm_fk, base_pose, demo_pair, make_arm, smooth_joint_path

from sim.collision import (
    BetweenStepsWarning,
    CollisionInputError,
    TensorTooLargeError,
    collision_matrix,
    dense_tensor,
    pair_matrices,
    prepare_links,
    step_motion,
)

QUIET = {"executor": "serial", "progress": False, "tile": 64}


def _both(links_a, T_a, links_b, T_b, clearance_m):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        fast = collision_matrix(links_a, T_a, links_b, T_b, clearance_m, method="fast", **QUIET)
        brute = collision_matrix(links_a, T_a, links_b, T_b, clearance_m, method="brute",
                                 **QUIET)
    return fast, brute


@pytest.mark.parametrize("clearance_m", [0.01, 0.0, 0.05])
def test_fast_equals_brute_two_ur10(clearance_m):
    """Two UR10s that meet: fast and brute give the same bits, with both kinds of cells."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(36, 44, distance_m=0.9, seed=3)
    fast, brute = _both(arm_a.collision_links, T_a, arm_b.collision_links, T_b, clearance_m)
    assert fast.shape == (36, 44) and fast.dtype == bool
    assert 0.02 < brute.mean() < 0.9
    np.testing.assert_array_equal(fast, brute)


@pytest.mark.slow
def test_fast_equals_brute_on_a_longer_pair(scale):
    """The same agreement on longer motions (40 x 36 steps by default, 400 x 360 with
    SIM_TEST_SCALE=full), where block culling and the witnesses do most of the work."""
    n_a, n_b = scale((40, 36), (400, 360))
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(n_a, n_b, distance_m=1.0, seed=7, n_knots=6)
    fast, brute = _both(arm_a.collision_links, T_a, arm_b.collision_links, T_b, 0.01)
    assert brute.any() and not brute.all()
    np.testing.assert_array_equal(fast, brute)


def test_fast_equals_brute_three_robots():
    """Three UR10s around a triangle: all three pair matrices agree with brute force."""
    rng = np.random.default_rng(11)
    arms = [make_arm(f"r{k}", base_pose(0.52 * np.cos(a), 0.52 * np.sin(a), a + np.pi))
            for k, a in enumerate((0.0, 2.1, 4.2))]
    poses = [arm_fk(arm, smooth_joint_path(rng, n, n_knots=3))
             for arm, n in zip(arms, (24, 28, 20), strict=True)]
    links = [prepare_links(arm.collision_links) for arm in arms]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        fast = pair_matrices(links, poses, 0.01, **QUIET)
        brute = pair_matrices(links, poses, 0.01, method="brute", **QUIET)
    assert sorted(fast) == [(0, 1), (0, 2), (1, 2)]
    for key in fast:
        np.testing.assert_array_equal(fast[key], brute[key])
    assert any(m.any() for m in brute.values())


def test_fast_equals_brute_robots_units():
    """The real cell units (shuttle carriage, UR10, AFP head) on one rail agree with brute."""
    from robots import build_cell, fk_links, preset_cell

    with tempfile.TemporaryDirectory() as tmp:
        cell = build_cell(preset_cell(2), tmp)
    rng = np.random.default_rng(5)
    poses = []
    for unit, rail in zip(cell.units, ((-0.6, 0.1), (0.1, 0.8)), strict=True):
        n = 30
        q = np.repeat(np.asarray(unit.home_q, float)[None], n, axis=0)
        q[:, 0] = np.linspace(*rail, n)
        q[:, 1:] += 0.4 * np.sin(np.linspace(0, 3, n)[:, None] * rng.uniform(0.5, 2, 6)
                                 + rng.uniform(0, 6, 6))
        poses.append(fk_links(unit, q))
    u0, u1 = cell.units
    fast, brute = _both(u0.collision_links, poses[0], u1.collision_links, poses[1], 0.01)
    np.testing.assert_array_equal(fast, brute)


def test_far_apart_all_free():
    """Arms 8 m apart never come within the clearance."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(40, 40, distance_m=8.0, seed=1)
    fast, brute = _both(arm_a.collision_links, T_a[:12], arm_b.collision_links, T_b[:12], 0.05)
    assert not brute.any()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        full = collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b, 0.05,
                                **QUIET)
    assert not full.any() and not fast.any()


def test_copy_of_itself_collides_everywhere():
    """A unit against a copy of itself at the same place: the fixed bases coincide, so every
    cell collides; at clearance 0 the identical geometry still counts as touching."""
    arm = make_arm("a", base_pose(0.0))
    T = arm_fk(arm, smooth_joint_path(np.random.default_rng(2), 16))
    for clearance_m in (0.01, 0.0):
        fast, brute = _both(arm.collision_links, T, arm.collision_links, T, clearance_m)
        assert brute.all() and fast.all()


def test_symmetry():
    """C_ab equals C_ba transposed."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(50, 40, distance_m=0.9, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        ab = collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b, **QUIET)
        ba = collision_matrix(arm_b.collision_links, T_b, arm_a.collision_links, T_a, **QUIET)
    assert ab.any()
    np.testing.assert_array_equal(ab, ba.T)


def test_tile_size_does_not_change_bits():
    """Different tilings (and the packed output) give the same matrix."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(70, 50, distance_m=0.9, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        ref = collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b,
                               executor="serial", progress=False, tile=512)
        packed = collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b,
                                  executor="serial", progress=False, tile=24, packed=True)
    assert packed.bits.shape == (70, 7)
    np.testing.assert_array_equal(packed.unpack(), ref)


def test_dense_tensor_is_or_of_pairs_and_refuses_large():
    """The dense tensor is the OR of the pair matrices; too large a tensor is refused."""
    rng = np.random.default_rng(0)
    counts = (5, 6, 7)
    pairs = {(a, b): rng.random((counts[a], counts[b])) < 0.2
             for a, b in itertools.combinations(range(3), 2)}
    tensor = dense_tensor(pairs, counts)
    for i, j, k in itertools.product(*(range(c) for c in counts)):
        assert tensor[i, j, k] == (pairs[(0, 1)][i, j] or pairs[(0, 2)][i, k]
                                   or pairs[(1, 2)][j, k])
    with pytest.raises(TensorTooLargeError, match="GiB"):
        dense_tensor(pairs, (15000, 15000, 15000))


def test_step_motion_bounds_vertex_motion_and_warns():
    """The per-step bound covers every vertex's actual displacement, and a clearance below
    the combined motion warns."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(60, 60, distance_m=0.9, seed=4)
    links = prepare_links(arm_a.collision_links)
    bound = step_motion(links, T_a)
    actual = np.zeros(59)
    for k in range(links.n_links):
        v, _ = links.link_mesh(k)
        w = np.einsum("tij,vj->tvi", T_a[:, k, :3, :3], v) + T_a[:, k, None, :3, 3]
        actual = np.maximum(actual, np.linalg.norm(w[1:] - w[:-1], axis=-1).max(axis=1))
    assert np.all(bound >= actual - 1e-12)
    assert np.all(bound <= 3 * actual + 1e-3)  # and it is not absurdly loose
    with pytest.warns(BetweenStepsWarning, match="combined per-step motion"):
        collision_matrix(arm_a.collision_links, T_a[:8], arm_b.collision_links, T_b[:8],
                         0.001, **QUIET)


def test_bad_input_is_refused():
    """Wrong pose shapes, non-rotations, bad clearance or method give CollisionInputError."""
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(4, 4)
    links_a, links_b = arm_a.collision_links, arm_b.collision_links
    with pytest.raises(CollisionInputError, match=r"\(T, 7, 4, 4\)"):
        collision_matrix(links_a, T_a[:, :5], links_b, T_b, **QUIET)
    bad = T_a.copy()
    bad[2, 3, :3, :3] *= 2.0
    with pytest.raises(CollisionInputError, match="link 3 at step 2"):
        collision_matrix(links_a, bad, links_b, T_b, **QUIET)
    with pytest.raises(CollisionInputError, match="clearance_m"):
        collision_matrix(links_a, T_a, links_b, T_b, -0.01, **QUIET)
    with pytest.raises(CollisionInputError, match="method"):
        collision_matrix(links_a, T_a, links_b, T_b, method="magic", **QUIET)
    with pytest.raises(CollisionInputError, match="face indices"):
        class Broken:  # any object with vertices/faces is a link
            vertices = np.zeros((3, 3))
            faces = np.array([[0, 1, 5]])

        collision_matrix([Broken()], T_a[:, :1], links_b, T_b, **QUIET)
