"""The standstill-only group solve with its budgeted fallback (sim.execution.run)."""

import numpy as np
from test_execution import LIM, _program

from scheduler import CoordinationSpace, path_problem, solve
from sim.execution.run import executable_ticks, make_executable, solve_tie_broken


def _chain(seed: int):
    """3 rest-to-rest rail moves chained by pairs (0,1), (1,2) with two blocks each."""
    rng = np.random.default_rng(seed)
    progs = [_program(int(rng.integers(0, 80)), 0.3, int(rng.integers(0, 80)))
             for _ in range(3)]
    n = [len(p.q) for p in progs]
    pairs = {}
    for a, b in ((0, 1), (1, 2)):
        m = np.zeros((n[a], n[b]), bool)
        for _ in range(2):
            i, j = rng.integers(60, min(n[a], n[b]) - 60, 2)
            m[i:i + 40, j:j + 40] = True
        pairs[(a, b)] = m
    return progs, CoordinationSpace(tuple(n), pairs)


def test_budgeted_standstill_schedule_against_the_braked_plain_one():
    """With no budget for the standstill-only search, prioritized planning gives a bounded
    schedule (558 steps, plain optimum 543); the plain one executed brakes in motion beyond
    the limits, so the standstill one is kept: executable at its grid makespan, no
    collision, every limit fraction <= 1."""
    progs, space = _chain(33)
    lims = [LIM] * 3
    s = solve_tie_broken(space, progs, lims, "astar", max_expansions=0)
    plain = solve(space, "astar")
    assert path_problem(space, s.path) is None and not s.optimal
    assert s.lower_bound_steps <= plain.makespan_steps < s.makespan_steps
    assert s.algo.startswith("astar waits at standstill") and s.waits_in_motion == 0
    assert s.fallback.startswith("prioritized planning")
    assert executable_ticks(progs, lims, space.pair_matrices, plain.path) is None
    assert executable_ticks(progs, lims, space.pair_matrices, s.path) == s.makespan_steps
    res = make_executable(progs, lims, space.pair_matrices, s.path)
    assert res.collisions == () and res.held_in_motion == 0
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for fr in res.fractions
               for k in ("vel", "acc", "jerk"))
