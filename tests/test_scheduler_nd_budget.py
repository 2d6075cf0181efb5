"""The n-robot A* within a budget: a feasible schedule with a proven gap, never a hang."""

import json

import numpy as np
import pytest

import scheduler
from scheduler.astar_nd import astar_nd, astar_nd_budgeted
from scheduler.schedule import path_problem
from scheduler.space import CoordinationSpace


def linked_chain(n: int, k: int, seed: int, blocks: int) -> CoordinationSpace:
    """k robots of n steps in a row: pairs (0,1), (1,2), ... with random collision blocks."""
    rng = np.random.default_rng(seed)
    pairs = {}
    for a in range(k - 1):
        m = np.zeros((n, n), bool)
        for _ in range(blocks):
            i, j = rng.integers(2, n - 8, 2)
            h, w = rng.integers(2, 8, 2)
            m[i:i + h, j:j + w] = True
        pairs[(a, a + 1)] = m
    waits = tuple(np.concatenate([rng.random(n - 1) < 0.8, [True]]) for _ in range(k))
    return CoordinationSpace((n,) * k, pairs, waits)


# (n, k, seed, blocks): linked 4-unit chains whose exact A* expands 5000-10000 states
CASES = [(50, 4, 3, 6), (60, 4, 0, 10), (60, 4, 6, 10)]


@pytest.mark.parametrize("case", CASES)
def test_tiny_budget_gives_valid_path_with_proven_gap(case):
    """With 1000 expansions the fallback path is valid and opt, lower bound and w agree."""
    space = linked_chain(*case)
    exact = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=None)
    assert exact.optimal and exact.visited > 1000
    sched = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=1000)
    assert sched.feasible
    assert path_problem(space, sched.path) is None  # pairs, monotone moves, wait masks
    opt = exact.makespan_steps
    assert sched.makespan_steps >= opt
    if sched.optimal:  # the incumbent met the bound: then it is an optimum
        assert sched.makespan_steps == opt
        return
    assert sched.lower_bound_steps <= opt < sched.makespan_steps or (
        sched.lower_bound_steps <= opt == sched.makespan_steps)
    assert sched.makespan_steps <= sched.weight * sched.lower_bound_steps
    assert sched.makespan_steps <= sched.weight * opt
    assert sched.gap == pytest.approx(sched.makespan_steps / sched.lower_bound_steps - 1)
    out = sched.to_json()
    assert out["optimal"] is False and out["lower_bound_steps"] == sched.lower_bound_steps
    assert out["gap"] == pytest.approx(sched.gap, abs=1e-6)


def test_fallback_taken_and_deterministic():
    """A budget of 1000 expansions forces the fallback; the same input gives the same path."""
    space = linked_chain(*CASES[0])
    a = astar_nd_budgeted(space.step_counts, space.pair_matrices, space.can_wait,
                          time_budget_s=None, max_expansions=1000)
    b = astar_nd_budgeted(space.step_counts, space.pair_matrices, space.can_wait,
                          time_budget_s=None, max_expansions=1000)
    path, _, far, lower, w = a
    assert w is not None and lower is not None and far == space.goal
    assert np.array_equal(path, b[0]) and lower == b[3] and w == b[4]
    exact, _, _ = astar_nd(space.step_counts, space.pair_matrices, space.can_wait)
    assert lower <= len(exact) - 1 <= len(path) - 1 <= w * lower


def test_big_budget_equals_exact():
    """A budget that is not hit returns the exact optimum, with the same schedule.json keys."""
    for case in CASES:
        space = linked_chain(*case)
        exact = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=None)
        big = scheduler.solve(space, "astar", time_budget_s=600.0, max_expansions=10**9)
        assert big.optimal and big.lower_bound_steps is None and big.gap is None
        assert np.array_equal(big.path, exact.path)
        a, b = exact.to_json(), big.to_json()
        a.pop("solve_seconds")
        b.pop("solve_seconds")
        assert json.dumps(a) == json.dumps(b) and "optimal" not in a


def test_budgeted_group_bounds_merge():
    """Two linked groups of 4: the merged schedule is valid and its bound is the groups'."""
    one = linked_chain(*CASES[0])
    two = linked_chain(*CASES[1])
    n1, n2 = one.step_counts, two.step_counts
    pairs = dict(one.pair_matrices)
    pairs.update({(a + 4, b + 4): m for (a, b), m in two.pair_matrices.items()})
    space = CoordinationSpace(n1 + n2, pairs, one.can_wait + two.can_wait)
    exact = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=None)
    sched = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=1000)
    assert len(sched.groups) == 2 and path_problem(space, sched.path) is None
    assert sched.makespan_steps >= exact.makespan_steps
    if not sched.optimal:
        assert sched.lower_bound_steps <= exact.makespan_steps
        assert sched.makespan_steps <= sched.weight * sched.lower_bound_steps


def test_no_search_ends_gives_prioritized_or_refuses():
    """With 0 expansions prioritized planning's schedule (never worse than one robot after
    the other where that is free), with a proven bound, or a clear refusal."""
    from scheduler import SpaceTooLargeError
    from scheduler.schedule import sequential_free

    spaces = [linked_chain(*case) for case in CASES]
    for sp in spaces[:2]:  # the same chains with the one-after-the-other cells freed
        pairs = {}
        for key, mat in sp.pair_matrices.items():
            m = mat.copy()
            m[:, 0] = False
            m[-1, :] = False
            pairs[key] = m
        waits = tuple(np.concatenate([[True], w[1:]]) for w in sp.can_wait)
        spaces.append(CoordinationSpace(sp.step_counts, pairs, waits))
    assert any(sequential_free(sp) for sp in spaces)
    for space in spaces:
        exact = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=None)
        try:
            sched = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=0)
        except SpaceTooLargeError as exc:
            assert not sequential_free(space) and "raise the budget" in str(exc)
            continue
        assert path_problem(space, sched.path) is None
        assert sched.makespan_steps >= exact.makespan_steps
        if sequential_free(space):
            assert sched.makespan_steps <= sched.sequential_steps
        if sched.optimal:
            assert sched.makespan_steps == exact.makespan_steps
            continue
        assert sched.fallback.startswith("prioritized planning, order [")
        assert sched.lower_bound_steps <= exact.makespan_steps
        assert sched.makespan_steps <= sched.weight * sched.lower_bound_steps * (1 + 1e-12)
