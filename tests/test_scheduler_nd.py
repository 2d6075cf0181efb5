"""n-robot solvers: implicit A* and dense dp against breadth-first search on the dense tensor."""

from __future__ import annotations

import numpy as np
import pytest
from _scheduler_brute import bfs_makespan
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import (
    CoordinationSpace,
    NoScheduleError,
    SpaceTooLargeError,
    UnsupportedOptionError,
    check_path,
    reallike_matrix,
    solve,
)


@st.composite
def small_space(draw):
    k = draw(st.integers(3, 4))
    counts = tuple(draw(st.integers(1, 5 if k == 3 else 4)) for _ in range(k))
    density = draw(st.sampled_from([0.0, 0.2, 0.4]))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pairs = {}
    for a in range(k):
        for b in range(a + 1, k):
            if draw(st.booleans()) or a == 0:
                pairs[(a, b)] = rng.random((counts[a], counts[b])) < density
    masks = [rng.random(n) < 0.7 for n in counts] if draw(st.booleans()) else None
    return CoordinationSpace(counts, pairs, masks)


@settings(max_examples=50)
@given(small_space())
def test_nd_solvers_match_bfs_on_dense_tensor(space):
    """dp, astar and dijkstra give the makespan of a BFS over the dense collision tensor."""
    dense = space.dense()
    ref = bfs_makespan(space.step_counts, lambda s: bool(dense[s]), space.can_wait)
    for algo in ("dp", "astar", "dijkstra"):
        s = solve(space, algo, allow_infeasible=True)
        assert s.makespan_steps == ref, algo
        if s.feasible:
            check_path(space, s.path)
            assert s.weighted_cost >= s.makespan_steps


def test_dense_tensor_is_the_or_of_the_pairs():
    """dense()[i, j, l] == C01[i, j] | C02[i, l] | C12[j, l]."""
    rng = np.random.default_rng(0)
    c01, c02, c12 = (rng.random((4, 5)) < 0.3, rng.random((4, 3)) < 0.3,
                     rng.random((5, 3)) < 0.3)
    space = CoordinationSpace((4, 5, 3), {(0, 1): c01, (0, 2): c02, (2, 1): c12.T})
    ref = c01[:, :, None] | c02[:, None, :] | c12[None, :, :]
    assert np.array_equal(space.dense(), ref)
    with pytest.raises(SpaceTooLargeError, match="GiB"):
        CoordinationSpace((2000, 2000, 2000), {}).dense()


def test_astar_equals_dense_dp_on_three_real_like_pairs():
    """A* on 3 x 120 real-like pairs equals the dense dp; both give valid schedules."""
    rng = np.random.default_rng(5)
    n = 120
    pairs = {(0, 1): reallike_matrix(rng, n, n, 0.35), (1, 2): reallike_matrix(rng, n, n, 0.3),
             (0, 2): reallike_matrix(rng, n, n, 0.2)}
    space = CoordinationSpace((n, n, n), pairs)
    a = solve(space, "astar")
    d = solve(space, "dp")
    assert a.makespan_steps == d.makespan_steps
    check_path(space, a.path)
    check_path(space, d.path)
    assert a.visited < d.visited  # A* touches a fraction of the 1.7e6 cells


def test_nd_infeasible_and_unsupported():
    """A blocked n-D space names its farthest state; 2-D-only solvers refuse n robots."""
    c = np.zeros((4, 4), dtype=bool)
    c[2, :] = True
    space = CoordinationSpace((4, 4, 3), {(0, 1): c})
    for algo in ("dp", "astar"):
        with pytest.raises(NoScheduleError) as exc:
            solve(space, algo)
        assert exc.value.farthest_state == (1, 3, 2)
    with pytest.raises(UnsupportedOptionError):
        solve(space, "biastar")
    with pytest.raises(UnsupportedOptionError):
        solve(space, "astar", band=2)


def test_astar_memory_limit_is_a_clear_error():
    """An A* that would touch more states than max_bytes allows stops with SpaceTooLargeError."""
    c = np.zeros((60, 60), bool)
    c[30, 30] = True  # one reachable collision cell per pair: one group of three robots
    space = CoordinationSpace((60, 60, 60), {(0, 1): c, (1, 2): c})
    with pytest.raises(SpaceTooLargeError, match="GiB"):
        solve(space, "dijkstra", max_bytes=1 << 20)
    assert solve(space, "astar", max_bytes=1 << 20).makespan_steps == 60  # waits once
