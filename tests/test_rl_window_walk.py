"""`dqn-window`: the scan network read on a receding window. It never reads outside its view
(the window, its coarse levels and the goal-edge strips; cells outside poisoned: the same
actions), equals the whole-matrix scan when the view holds
the whole matrix, and an untrained network read the same way fails (the score is real)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scheduler import TiledMatrix, cost_to_go_2d, reallike_matrix
from scheduler.rl.errors import RLConfigError
from scheduler.rl.families import (
    diagonal_blocked,
    geometry_large_matrices,
    load_geometry_matrices,
    production_windows,
    tiled_block,
)
from scheduler.rl.networks import ScanQNet
from scheduler.rl.policy import load_shipped_policy, policy_solve
from scheduler.rl.scan_walk import scan_walk
from scheduler.rl.window_walk import (
    SHIPPED_VIEW,
    WindowScanner,
    WindowSpec,
    plan_segment,
    run_window_episodes,
    view_marks,
    view_reach,
    window_observation,
    window_walk,
)

SMALL = WindowSpec(window=64, coarse=16, factor=8, levels=1, act=16, edge_strip=True)
#: the shipped view's shape in small: two coarse levels on the matrix's fixed lattice
LATTICE = WindowSpec(window=64, act=32, pyramid=((4, 32), (16, 16)), lattice=True,
                     edge_strip=True)


def _scanner() -> WindowScanner:
    return WindowScanner(load_shipped_policy("dqn").net)


def _valid(path: np.ndarray, m: np.ndarray) -> bool:
    steps = np.diff(path, axis=0)
    monotone = ((steps >= 0) & (steps <= 1)).all() and (steps.sum(axis=1) > 0).all()
    ends = path[0].tolist() == [0, 0] and path[-1].tolist() == [m.shape[0] - 1, m.shape[1] - 1]
    return bool(monotone and ends and not m[path[:, 0], path[:, 1]].any())


def _keep_view(poisoned: np.ndarray, m: np.ndarray, spec: WindowSpec, i: int, j: int) -> None:
    """Copy the view of ``m`` at (i, j) (``spec.view_box``: the square that holds every level,
    and the two goal-edge strips over it) into ``poisoned``."""
    r0, r1, c0, c1 = spec.view_box((i, j))
    poisoned[r0:r1, c0:c1] = m[r0:r1, c0:c1]
    poisoned[-1, c0:c1] = m[-1, c0:c1]
    poisoned[r0:r1, -1] = m[r0:r1, -1]


def test_observation_reads_only_its_extent():
    """The view at (i, j) is a function of the cells in [i, i + extent) x [j, j + extent)
    and of the last row / last column strips over the same extent."""
    m = reallike_matrix(np.random.default_rng(1), 400, 380)
    e = SMALL.extent()
    assert e == 128 and LATTICE.extent() == 256
    rng = np.random.default_rng(2)
    o = (101, 90)
    for spec in (SMALL, LATTICE):
        poisoned = rng.random(m.shape) < 0.5
        _keep_view(poisoned, m, spec, *o)
        a, b = window_observation(m, o, spec), window_observation(poisoned, o, spec)
        for ga, gb in zip(a.grids, b.grids, strict=True):
            np.testing.assert_array_equal(ga, gb)
        np.testing.assert_array_equal(a.last_row, b.last_row)
        np.testing.assert_array_equal(a.last_col, b.last_col)
    assert a.corners == ((101, 90), (100, 88), (96, 80))  # the lattice: multiples of 4, 16
    assert LATTICE.view_box(o) == (96, 352, 80, 336)
    assert a.grids[1].shape == (32, 32) and a.grids[2].shape == (16, 16)
    s = window_observation(m, o, SMALL)
    assert s.grids[0].shape == (64, 64) and s.grids[1].shape == (16, 16)
    assert s.last_row.shape == (e,) and s.last_col.shape == (e,)


def test_goal_edge_strip_marks_a_last_row_dead_end_beyond_the_window():
    """A collision on the last row beyond the 64-cell window (a 1/64 fraction of its coarse
    block, which every tau reads as free) makes the window's last-row cells dead with the
    strip, as the exact reach says; without the strip the view shows them live."""
    m = np.zeros((200, 300), dtype=bool)
    m[199, 100] = True
    o = (152, 0)
    exact = cost_to_go_2d(m) >= 0
    with_strip = view_marks(window_observation(m, o, SMALL), 0.5)
    no_strip = view_marks(window_observation(m, o, WindowSpec(
        window=64, coarse=16, factor=8, levels=1, act=16, edge_strip=False)), 0.5)
    assert with_strip.shape == (48, 64)
    assert not with_strip[47].any() and no_strip[47].all()
    np.testing.assert_array_equal(with_strip, exact[152:200, 0:64])
    m2 = m.T.copy()  # the same along the last column
    col = view_marks(window_observation(m2, (0, 152), SMALL), 0.5)
    assert not col[:, 47].any() and col[:, :47].all()


def test_actions_unchanged_when_cells_outside_every_view_are_poisoned():
    """At every replanning point of an episode, the planned moves are the same on a matrix
    whose cells outside that point's view are random: the walker reads nothing else."""
    scanner = _scanner()
    rng = np.random.default_rng(5)
    for k, spec in enumerate((SMALL, LATTICE)):
        m = reallike_matrix(np.random.default_rng([11, k]), 360, 330, collision_fraction=0.25)
        ep = window_walk(scanner, m, spec)
        origins = ep.path[:-1:spec.act]
        assert len(origins) >= 5
        for o in origins[::2][:4]:
            i, j = (int(v) for v in o)
            plan, _ = plan_segment(scanner, m, (i, j), spec)
            poisoned = rng.random(m.shape) < 0.5
            _keep_view(poisoned, m, spec, i, j)
            assert (poisoned != m).any()
            again, _ = plan_segment(scanner, poisoned, (i, j), spec)
            assert again == plan


def test_window_holding_the_whole_matrix_equals_the_scan():
    """With the view as large as the matrix (no coarse level), the windowed walk plays the
    whole-matrix scan's episode move for move."""
    net = load_shipped_policy("dqn").net
    scanner = WindowScanner(net)
    for k in range(3):
        m = reallike_matrix(np.random.default_rng([4, k]), 300, 280)
        a = scan_walk(net, m)
        b = window_walk(scanner, m, WindowSpec(window=512, levels=0, act=100, marks=False))
        assert np.array_equal(a.path, b.path) and a.success == b.success
        assert b.episode_return == pytest.approx(a.episode_return, abs=1e-9)


def test_view_reach_is_exact_when_the_view_holds_the_matrix():
    """The view's own marks equal the exact reach of the matrix when the view covers it."""
    for k in range(4):
        m = reallike_matrix(np.random.default_rng([6, k]), 120, 100, collision_fraction=0.3)
        obs = window_observation(m, (0, 0), WindowSpec(window=128, levels=0, act=16))
        exact = cost_to_go_2d(m) >= 0
        np.testing.assert_array_equal(view_marks(obs, 0.5), exact)
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, :] = True
    alive = view_reach(blocked, np.ones(4, bool), np.zeros(4, bool), -1, -1)
    assert not alive[0].any() and alive[2].all()


def test_dqn_window_small_sample_of_true_geometry():
    """`dqn-window` (no solver information, no shield) on 3 held-out true geometry matrices of
    2100-2600 steps, larger than its 2048-cell window: every one solved, mean gap within the
    5 % floor; and `policy_solve` reads a 600 x 560 real-like matrix the same way."""
    policy = load_shipped_policy("dqn-window")
    assert policy.window == SHIPPED_VIEW and policy.any_size
    mats = geometry_large_matrices(3, sizes=(2100, 2600))
    assert all(max(m.shape) > policy.window.window for m in mats)
    gaps = []
    for m, ep in zip(mats, run_window_episodes(policy, mats), strict=True):
        assert ep.success and _valid(ep.path, m) and ep.interventions == 0
        gaps.append(ep.steps / cost_to_go_2d(m)[0, 0] - 1)
    assert np.mean(gaps) <= 0.05
    m = reallike_matrix(np.random.default_rng(7), 600, 560)
    path, info = policy_solve(m, algo="dqn-window")
    assert info["success"] and _valid(path, m) and info["shield_interventions"] == 0
    assert info["steps"] <= 1.05 * cost_to_go_2d(m)[0, 0]


def test_untrained_scan_through_the_window_fails():
    """A scan network with random weights, read through the same window (marks off), fails
    most real-like matrices; with the exact shield it reaches the goal on all of them."""
    torch.manual_seed(0)
    scanner = WindowScanner(ScanQNet(40).eval())
    spec = WindowSpec(window=64, coarse=16, factor=8, levels=1, act=16, marks=False)
    mats = [reallike_matrix(np.random.default_rng([3, k]), 200, 190, collision_fraction=0.4)
            for k in range(6)]
    assert sum(window_walk(scanner, m, spec).success for m in mats) <= 1
    assert all(window_walk(scanner, m, spec, ctg=cost_to_go_2d(m)).success for m in mats)


def test_window_spec_checks():
    """A view whose act exceeds half the window, or whose window is not a multiple of the
    block factor, is refused with a message."""
    with pytest.raises(RLConfigError, match="act"):
        WindowSpec(window=64, act=40)
    with pytest.raises(RLConfigError, match="multiple"):
        WindowSpec(window=60, factor=8, act=16)


def test_production_windows_have_the_stated_properties():
    """The held-out production windows (a tiled matrix with a staircase of stored tiles, as a
    whole part's pair): each lies beyond ``start`` and wholly inside stored tiles, equals the
    dense matrix there, has >= 2 % collisions, free corners, a blocked diagonal and a schedule;
    the same seed gives the same windows."""
    g = load_geometry_matrices()["wingcover-2r-s0_0_1"]  # 3277 x 3067, true FCL
    stored = np.zeros((13, 12), dtype=bool)  # 256-cell tiles: a two-block staircase
    stored[:6, :6] = True
    stored[4:, 4:] = True
    tiled = TiledMatrix.from_dense(g, 256, stored)
    dense = tiled.dense()
    start = (1100, 1000)
    mats, boxes = production_windows(tiled, 4, start, sizes=(300, 700), return_boxes=True)
    again = production_windows(tiled, 4, start, sizes=(300, 700))
    assert len(mats) == 4
    for m, m2, (i0, j0, s1, s2) in zip(mats, again, boxes, strict=True):
        np.testing.assert_array_equal(m, m2)
        assert m.shape == (s1, s2) and 300 <= min(m.shape) and max(m.shape) <= 700
        assert i0 >= start[0] and j0 >= start[1]
        assert stored[i0 // 256:(i0 + s1 - 1) // 256 + 1, j0 // 256:(j0 + s2 - 1) // 256 + 1].all()
        np.testing.assert_array_equal(m, dense[i0:i0 + s1, j0:j0 + s2])
        np.testing.assert_array_equal(m, g[i0:i0 + s1, j0:j0 + s2])
        assert m.mean() >= 0.02 and not m[0, 0] and not m[-1, -1] and diagonal_blocked(m)
        assert cost_to_go_2d(m)[0, 0] >= 0
    block = tiled_block(tiled, 1800, 2000, 100, 300)  # a tile not stored reads True
    assert block.all() and not stored[1800 // 256, 100 // 256]
