"""The tie-break among shortest schedules (dp 2-D / n-D, astar) against brute force."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _scheduler_brute import all_paths_2d, moves
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import CoordinationSpace, UnsupportedOptionError, check_path, solve
from scheduler.tiebreak import moving_masks, path_cost


def _all_paths(space: CoordinationSpace):
    """Every valid schedule of a small space (depth-first, independent of the solvers)."""
    counts, k = space.step_counts, space.n_robots
    if space.collides(space.origin):
        return []
    out = []

    def rec(path):
        s = path[-1]
        if s == space.goal:
            out.append(np.array(path))
            return
        for m in moves(k):
            nxt = tuple(a + d for a, d in zip(s, m, strict=True))
            if any(n >= c for n, c in zip(nxt, counts, strict=True)):
                continue
            if any(d == 0 and not space.can_wait[r][s[r]] for r, d in enumerate(m)):
                continue
            if space.collides(nxt):
                continue
            path.append(nxt)
            rec(path)
            path.pop()

    rec([space.origin])
    return out


@st.composite
def problem(draw, k=2, max_n=6):
    counts = tuple(draw(st.integers(1, max_n)) for _ in range(k))
    seed = draw(st.integers(0, 2**31 - 1))
    density = draw(st.sampled_from([0.0, 0.15, 0.3]))
    rng = np.random.default_rng(seed)
    pairs = {(a, b): rng.random((counts[a], counts[b])) < density
             for a, b in itertools.combinations(range(k), 2)}
    waits = tuple(rng.random(n) < 0.8 for n in counts) if draw(st.booleans()) else None
    moving = tuple(rng.random(n) < draw(st.sampled_from([0.3, 0.7])) for n in counts)
    return CoordinationSpace(counts, pairs, waits), moving


def _check_against_brute(space, moving, algos):
    paths = _all_paths(space)
    for algo in algos:
        s = solve(space, algo, moving=moving, allow_infeasible=True)
        if not paths:
            assert not s.feasible
            continue
        ref = min(path_cost(p, space.step_counts, moving) for p in paths)
        check_path(space, s.path)
        got = path_cost(s.path, space.step_counts, moving)
        assert got == ref, (algo, got, ref)
        assert (s.makespan_steps, s.waits_in_motion, s.switches) == ref
        assert s.makespan_steps == solve(space, algo).makespan_steps  # optimum kept


@settings(max_examples=80, deadline=None, derandomize=True)
@given(problem(k=2))
def test_2d_tiebreak_matches_brute_force(case):
    """2-D dp and astar: lexicographic (makespan, waits in motion, switches) = brute force."""
    _check_against_brute(*case, ("dp", "astar"))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(problem(k=3, max_n=4))
def test_3d_tiebreak_matches_brute_force(case):
    """3 robots: the dense dp and the lexicographic A* both find the brute-force optimum."""
    _check_against_brute(*case, ("dp", "astar"))


def test_wait_moves_to_the_standstill_step():
    """Robot 0 must yield to robot 1; it moves everywhere except at its step 2, and the
    tie-break puts the whole wait there (the plain dp waits where robot 0 is in motion)."""
    n1, n2 = 14, 12
    c = np.zeros((n1, n2), dtype=bool)
    c[4:7, 0:10] = True  # robot 0 may enter steps 4..6 only once robot 1 has passed step 9
    still = 1
    moving = (np.arange(n1) != still, np.zeros(n2, dtype=bool))
    plain = solve(c)
    tie = solve(c, moving=moving)
    assert tie.makespan_steps == plain.makespan_steps
    assert path_cost(plain.path, c.shape, moving)[1] > 0
    assert tie.waits_in_motion == 0
    run0 = np.diff(tie.path[:, 0]) == 1
    waits_at = set(tie.path[:-1, 0][~run0].tolist()) - {n1 - 1}
    assert waits_at == {still}
    assert tie.switches == 2  # robot 0: run -> wait -> run, robot 1 never waits


def test_switches_are_merged_into_one_wait():
    """With no standstill information the tie-break still waits in one block, not many."""
    rng = np.random.default_rng(3)
    c = rng.random((40, 40)) < 0.15
    c[0, 0] = c[-1, -1] = False
    for algo in ("dp", "astar"):
        s = solve(c, algo, moving=None, allow_infeasible=True)
        if not s.feasible:
            continue
        t = solve(c, algo, moving=moving_masks(None, c.shape))
        best = min(path_cost(p, c.shape, moving_masks(None, c.shape))
                   for p in [t.path])
        assert t.makespan_steps == s.makespan_steps
        assert best[2] <= path_cost(s.path, c.shape, moving_masks(None, c.shape))[2]


def test_tiebreak_refuses_other_algorithms():
    """The moving masks belong to dp and astar; the graph searches refuse them."""
    c = np.zeros((4, 4), dtype=bool)
    with pytest.raises(UnsupportedOptionError):
        solve(c, "dijkstra", moving=(np.ones(4, bool), np.ones(4, bool)))


def test_brute_reference_agrees_with_the_2d_enumeration():
    """The n-robot enumeration used here finds the same schedules as the 2-D one."""
    rng = np.random.default_rng(5)
    c = rng.random((5, 4)) < 0.3
    c[0, 0] = False
    space = CoordinationSpace.from_matrix(c)
    assert len(_all_paths(space)) == len(all_paths_2d(c))
