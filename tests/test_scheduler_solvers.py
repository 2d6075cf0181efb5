"""Every exact solver and graph representation against brute force, paths checked."""

from __future__ import annotations

import numpy as np
import pytest
from _scheduler_brute import brute_makespan_2d, brute_weighted_2d
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import (
    CoordinationSpace,
    NoScheduleError,
    ScheduleInputError,
    SpaceTooLargeError,
    UnsupportedOptionError,
    check_path,
    cost_to_go_2d,
    path_problem,
    solve,
)
from scheduler.solve import GRAPH_ALGOS

VARIANTS = [("dp", None, False)] + [
    (algo, band, drop)
    for algo in (*GRAPH_ALGOS, "dijkstra-matrix")
    for band, drop in ((None, False), (None, True), (1, False), (1, True))
]


@st.composite
def small_problem(draw, max_n=6, with_masks=True):
    n1 = draw(st.integers(1, max_n))
    n2 = draw(st.integers(1, max_n))
    density = draw(st.sampled_from([0.0, 0.15, 0.3, 0.5]))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    masks = None
    if with_masks and draw(st.booleans()):
        masks = (rng.random(n1) < 0.7, rng.random(n2) < 0.7)
    return collision, masks


@settings(max_examples=60)
@given(small_problem())
def test_every_solver_matches_brute_force(problem):
    """All algorithms on all representations: brute-force optimum (band: optimum or none)."""
    collision, masks = problem
    space = CoordinationSpace.from_matrix(collision, masks)
    ref = brute_makespan_2d(collision, masks)
    for algo, band, drop in VARIANTS:
        s = solve(space, algo, band=band, drop_collision_vertices=drop, allow_infeasible=True)
        if band is None:
            assert s.makespan_steps == ref, (algo, band, drop)
        else:  # the band may exclude every optimal path, never admit a shorter one
            assert s.makespan_steps == -1 or s.makespan_steps >= ref
            wide = solve(space, algo, band=max(collision.shape), drop_collision_vertices=drop,
                         allow_infeasible=True)
            assert wide.makespan_steps == ref
        if s.feasible:
            check_path(space, s.path)
            assert s.seconds == pytest.approx(s.makespan_steps * 0.004)
            assert s.visited >= 1


@settings(max_examples=40)
@given(small_problem(with_masks=True))
def test_weighted_optimum_equals_makespan_optimum(problem):
    """In 2-D the source's weight ranks paths like the makespan: both optima coincide."""
    collision, masks = problem
    ref_w = brute_weighted_2d(collision, masks)
    s = solve(collision, "dijkstra", can_wait=masks, allow_infeasible=True)
    assert s.weighted_cost == ref_w
    d = solve(collision, "dp", can_wait=masks, allow_infeasible=True)
    assert d.weighted_cost == ref_w


@settings(max_examples=40)
@given(small_problem(max_n=7))
def test_cost_to_go_matches_brute_force_from_every_cell(problem):
    """cost_to_go_2d(i, j) equals brute force on the sub-matrix starting at (i, j)."""
    collision, masks = problem
    d = cost_to_go_2d(collision, masks)
    n1, n2 = collision.shape
    for i in range(n1):
        for j in range(n2):
            sub_masks = None if masks is None else (masks[0][i:], masks[1][j:])
            assert d[i, j] == brute_makespan_2d(collision[i:, j:], sub_masks)


def test_paths_are_valid_on_source_matrices():
    """On the source's random 30-40 matrices every solver returns the same valid optimum."""
    from scheduler import source_random_matrix

    rng = np.random.default_rng(7)
    for _ in range(5):
        c = source_random_matrix(rng)
        space = CoordinationSpace.from_matrix(c)
        ref = solve(space, "dp")
        check_path(space, ref.path)
        assert ref.makespan_steps == cost_to_go_2d(c)[0, 0]
        for algo, band, drop in VARIANTS[1:]:
            s = solve(space, algo, band=None if band is None else 10,
                      drop_collision_vertices=drop)
            assert s.makespan_steps == ref.makespan_steps
            assert s.weighted_cost == ref.weighted_cost
            check_path(space, s.path)


def test_astar_settles_fewer_vertices_than_dijkstra():
    """The goal-directed searches settle fewer vertices than plain Dijkstra (the source's point)."""
    from scheduler import reallike_matrix

    c = reallike_matrix(3, 120, 110, 0.4)
    dij = solve(c, "dijkstra")
    ast = solve(c, "astar")
    bia = solve(c, "biastar")
    assert ast.makespan_steps == dij.makespan_steps == bia.makespan_steps
    assert ast.visited < dij.visited
    assert bia.visited < dij.visited


def test_wait_masks_are_honoured():
    """A robot that may not wait forces the other robot's waits elsewhere (or makes it longer)."""
    c = np.zeros((6, 4), dtype=bool)
    free = solve(c, "dp")
    assert free.makespan_steps == 5
    # robot 1 may never wait before its last step: robot 0 cannot run alone early on
    masks = (np.ones(6, bool), np.array([False, False, False, True]))
    for algo in ("dp", "astar", "dijkstra", "bidijkstra", "biastar", "dijkstra-matrix"):
        s = solve(c, algo, can_wait=masks)
        check_path(CoordinationSpace.from_matrix(c, masks), s.path)
        assert s.makespan_steps == 5
        # the only way: 3 diagonal moves first, then robot 0 alone while robot 1 has finished
        assert s.path[:4].tolist() == [[0, 0], [1, 1], [2, 2], [3, 3]]
    early_wait = np.array([[0, 0], [1, 0], [2, 1], [3, 2], [4, 3], [5, 3]])
    assert path_problem(CoordinationSpace.from_matrix(c), early_wait) is None
    assert "robot 1 waits" in path_problem(CoordinationSpace.from_matrix(c, masks), early_wait)


def test_infeasible_reports_the_farthest_state():
    """A wall across the matrix gives NoScheduleError (exit 3) naming where it is blocked."""
    c = np.zeros((6, 6), dtype=bool)
    c[3, :] = True
    for algo in ("dp", "astar", "biastar", "dijkstra-matrix"):
        with pytest.raises(NoScheduleError) as exc:
            solve(c, algo)
        assert exc.value.exit_code == 3
        assert exc.value.farthest_state == (2, 5)
        assert "[2, 5]" in str(exc.value)
    s = solve(c, "dp", allow_infeasible=True)
    assert not s.feasible and s.farthest_state == (2, 5) and s.path.shape == (0, 2)
    c2 = np.zeros((4, 4), dtype=bool)
    c2[0, 0] = True
    with pytest.raises(NoScheduleError, match="start"):
        solve(c2)
    c3 = np.zeros((4, 4), dtype=bool)
    c3[-1, -1] = True
    with pytest.raises(NoScheduleError, match="goal"):
        solve(c3, "astar")


def test_band_too_narrow_says_so():
    """A band that excludes every schedule says to widen it."""
    c = np.zeros((12, 12), dtype=bool)
    c[2:10, 2:10] = True  # forces a detour along the border
    assert solve(c).feasible
    with pytest.raises(NoScheduleError, match="band"):
        solve(c, "astar", band=0)


def test_bad_inputs_are_clear_errors():
    """Wrong dtype, shape, algo or option: ScheduleInputError / UnsupportedOptionError."""
    with pytest.raises(ScheduleInputError, match="dtype"):
        solve(np.zeros((3, 3)))
    with pytest.raises(ScheduleInputError, match="2-D"):
        solve(np.zeros(3, dtype=bool))
    with pytest.raises(ScheduleInputError, match="algo"):
        solve(np.zeros((3, 3), dtype=bool), "bfs")
    with pytest.raises(ScheduleInputError, match="can_wait"):
        solve(np.zeros((3, 3), dtype=bool), can_wait=(np.ones(2, bool), np.ones(3, bool)))
    with pytest.raises(UnsupportedOptionError):
        solve(np.zeros((3, 3), dtype=bool), "dp", band=3)
    with pytest.raises(ScheduleInputError, match="band"):
        solve(np.zeros((3, 3), dtype=bool), "astar", band=-1)
    with pytest.raises(SpaceTooLargeError, match="dijkstra-matrix"):
        solve(np.zeros((100, 100), dtype=bool), "dijkstra-matrix")


def test_baselines():
    """Sequential makespan and the free-diagonal flag are reported beside the optimum."""
    c = np.zeros((5, 7), dtype=bool)
    s = solve(c)
    assert s.makespan_steps == 6 and s.diagonal_free and s.sequential_free
    assert s.sequential_steps == 10
    assert s.weighted_cost == 4 * 1 + 2 * 2
    c[2, 2] = True  # blocks the pure diagonal; two spare waits keep the makespan
    s = solve(c)
    assert not s.diagonal_free and s.makespan_steps == 6
    c[:, 0] = True
    c[0, 0] = False
    c[4, 0] = True
    assert not solve(c).sequential_free


@settings(max_examples=60)
@given(st.integers(2, 90), st.integers(2, 90), st.sampled_from([0.1, 0.3, 0.45, 0.6]),
       st.booleans(), st.integers(0, 2**31 - 1))
def test_dp_windowed_sweep_matches_backward_cost_to_go(n1, n2, density, masked, seed):
    """The forward dp (reachable-window sweep) agrees with the backward full-table pass."""
    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    collision[0, 0] = collision[-1, -1] = False
    masks = (rng.random(n1) < 0.8, rng.random(n2) < 0.8) if masked else None
    s = solve(collision, "dp", can_wait=masks, allow_infeasible=True)
    assert s.makespan_steps == cost_to_go_2d(collision, masks)[0, 0]
    if s.feasible:
        check_path(CoordinationSpace.from_matrix(collision, masks), s.path)
    else:
        far = s.farthest_state
        assert far is not None and far != (n1 - 1, n2 - 1)


def test_path_checker_names_each_violation():
    """check_path (used on every solver's output) rejects each kind of invalid path."""
    c = np.zeros((4, 4), dtype=bool)
    c[1, 2] = True
    space = CoordinationSpace.from_matrix(c, (np.ones(4, bool), np.array([0, 1, 1, 1], bool)))
    good = np.array([[0, 0], [1, 1], [2, 2], [3, 3]])
    assert path_problem(space, good) is None
    cases = {
        "out of bounds": [[0, 0], [1, 1], [2, 2], [3, 3], [4, 3]],
        "not at the origin": [[1, 1], [2, 2], [3, 3]],
        "not at the goal": [[0, 0], [1, 1], [2, 2]],
        "not a unit move": [[0, 0], [2, 2], [3, 3]],
        "in collision": [[0, 0], [0, 1], [1, 2], [2, 3], [3, 3]],
        "robot 1 waits": [[0, 0], [1, 0], [2, 1], [3, 2], [3, 3]],
    }
    for reason, path in cases.items():
        with pytest.raises(ScheduleInputError, match=reason):
            check_path(space, np.array(path))
    with pytest.raises(ScheduleInputError, match="not a unit move"):
        check_path(space, np.array([[0, 0], [1, 1], [1, 1], [2, 2], [3, 3]]))
    with pytest.raises(ScheduleInputError, match="shape"):
        check_path(space, np.zeros((3, 3), dtype=int))
