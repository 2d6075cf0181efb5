"""Prioritized planning (scheduler.prioritized): feasible, never below the optimum, bounded."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import scheduler
from scheduler import TiledMatrix
from scheduler.prioritized import UnitPlanner, joint_path, prioritized
from scheduler.schedule import diagonal_free, diagonal_path, path_problem, sequential_free
from scheduler.space import CoordinationSpace


def random_space(seed: int, density: float = 0.12) -> CoordinationSpace:
    """3-4 robots of 5-24 steps, random pairs (some missing), random wait masks."""
    rng = np.random.default_rng(seed)
    k = int(rng.integers(3, 5))
    counts = tuple(int(x) for x in rng.integers(5, 25, k))
    pairs = {}
    for a, b in itertools.combinations(range(k), 2):
        if rng.random() < 0.7:
            m = rng.random((counts[a], counts[b])) < density
            m[0, 0] = m[-1, -1] = False
            pairs[(a, b)] = m
    waits = tuple(np.concatenate([rng.random(n - 1) < 0.7, [True]]) for n in counts)
    return CoordinationSpace(counts, pairs, waits)


def exact(space: CoordinationSpace):
    return scheduler.solve(space, "astar", allow_infeasible=True, time_budget_s=None,
                           max_expansions=None)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 10**6))
def test_feasible_and_never_below_the_optimum(seed):
    """Every schedule found is valid (pairs, moves, wait masks) and >= the exact optimum."""
    space = random_space(seed)
    res = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
    opt = exact(space)
    if res.path is None:
        return
    assert path_problem(space, res.path) is None
    assert opt.feasible and res.makespan == len(res.path) - 1 >= opt.makespan_steps
    if sequential_free(space):  # the order 0, 1, ... holds the one-after-the-other schedule
        assert res.makespan <= opt.sequential_steps


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(0, 10**6))
def test_optimal_where_the_bound_is_tight(seed):
    """Where the units need not wait (pure parallel free), it finds max(n) - 1 exactly."""
    space = random_space(seed, density=0.05)
    if not diagonal_free(space):
        pairs = {}
        diag = diagonal_path(space.step_counts)
        for (a, b), mat in space.pair_matrices.items():
            m = mat.copy()
            m[diag[:, a], diag[:, b]] = False
            pairs[(a, b)] = m
        space = CoordinationSpace(space.step_counts, pairs, space.can_wait)
    res = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
    assert res.makespan == max(space.step_counts) - 1 == exact(space).makespan_steps


def test_mostly_optimal_on_random_groups():
    """On random feasible groups (10 % random collision cells, much harder than a ply's
    sparse pairs) it finds a schedule for >= 75 % and the optimum for >= 70 % (measured:
    70 and 65 of 86)."""
    found = optimal = total = 0
    for seed in range(100):
        space = random_space(seed, density=0.1)
        opt = exact(space)
        if not opt.feasible:
            continue
        total += 1
        res = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
        found += res.path is not None
        optimal += res.makespan == opt.makespan_steps
    assert total >= 60 and found >= 0.75 * total and optimal >= 0.7 * total


def test_every_collision_check_counts():
    """Unit 2 against two fixed partners that each block its straight run: the plan avoids
    both, and planned against either partner alone it collides with the other."""
    n = 40
    gap = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :])
    m02, m12 = gap <= 2, gap <= 8  # avoiding unit 0 delays unit 2 too little for unit 1
    m02[:8], m02[13:] = False, False  # unit 0 and unit 2 meet around step 10
    m12[:25], m12[31:] = False, False  # unit 1 and unit 2 around step 28
    space = CoordinationSpace((n, n, n), {(0, 2): m02, (1, 2): m12})
    straight = np.arange(n)
    planner = UnitPlanner(space.step_counts, space.pair_matrices, space.can_wait)
    both = planner.plan(2, {0: straight, 1: straight}, late=True)
    assert path_problem(space, joint_path(space.step_counts, {0: straight, 1: straight,
                                                              2: both})) is None
    assert len(both) > n
    for alone, other in ((0, 1), (1, 0)):
        plan = planner.plan(2, {alone: straight}, late=True)
        state = joint_path(space.step_counts, {0: straight, 1: straight, 2: plan})
        problem = path_problem(space, state)
        assert problem is not None and "collision" in problem
        pair = (other, 2)
        assert space.pair_matrices[pair][state[:, other], state[:, 2]].any()


def stacked_chain(n: int, seed: int = 0) -> CoordinationSpace:
    """4 units of n steps in a chain; in each pair the second unit runs through a block in
    the middle of the first's program (delays stack), plus random small blocks."""
    rng = np.random.default_rng(seed)
    pairs = {}
    for a in range(3):
        m = np.zeros((n, n), bool)
        m[n // 3:2 * n // 3, n // 3 - n // 60:n // 3 + n // 20] = True
        for _ in range(8):
            i, j = rng.integers(n // 20, n - n // 20, 2)
            m[i:i + n // 100 + 1, j:j + n // 100 + 1] = True
        pairs[(a, a + 1)] = m
    waits = tuple(np.concatenate([rng.random(n - 1) < 0.9, [True]]) for _ in range(4))
    return CoordinationSpace((n,) * 4, pairs, waits)


def test_checkpoints_do_not_change_the_schedule():
    """Tracing back from every K-th reachability set gives the same schedule for any K."""
    space = stacked_chain(300)
    paths = [prioritized(space.step_counts, space.pair_matrices, space.can_wait,
                         checkpoint=K).path for K in (1, 3, 64, 256)]
    assert paths[0] is not None and len(paths[0]) > 300
    assert all(np.array_equal(paths[0], p) for p in paths[1:])


def test_standstill_masks_are_honoured():
    """With waits only at a few steps the schedule waits only there (the standstill-only
    variant) and is never shorter than with waits anywhere."""
    space = random_space(11, density=0.08)
    rng = np.random.default_rng(0)
    still = tuple(np.concatenate([rng.random(n - 1) < 0.3, [True]])
                  for n in space.step_counts)
    strict = CoordinationSpace(space.step_counts, space.pair_matrices, still)
    res = prioritized(strict.step_counts, strict.pair_matrices, strict.can_wait)
    if res.path is not None:
        assert path_problem(strict, res.path) is None
        assert res.makespan >= exact(strict).makespan_steps >= exact(space).makespan_steps


def test_tiled_pairs_give_the_dense_result():
    """Bit-packed tiled pairs (tiles of 8, one not stored: True by rule) plan like dense."""
    space = random_space(3, density=0.1)
    tiled = {key: TiledMatrix.from_dense(m, 8) for key, m in space.pair_matrices.items()}
    a = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
    b = prioritized(space.step_counts, tiled, space.can_wait)
    assert a.makespan == b.makespan and np.array_equal(a.path, b.path)


def test_long_chain_with_stacked_delays():
    """A 4 x 3000 chain whose delays stack: prioritized planning gives a valid schedule, and
    the budgeted solve (1000 expansions) keeps the better one with a proven bound."""
    space = stacked_chain(3000)
    res = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
    assert path_problem(space, res.path) is None and res.makespan > 3000
    sched = scheduler.solve(space, "astar", time_budget_s=None, max_expansions=1000)
    assert path_problem(space, sched.path) is None
    assert sched.makespan_steps <= res.makespan
    if not sched.optimal:
        assert sched.lower_bound_steps < sched.makespan_steps and sched.fallback
        assert sched.to_json()["fallback"] == sched.fallback


@pytest.mark.slow
def test_linked_chain_of_four_sparse_tiled_units(scale):
    """The benchmark's linked 4-unit chain (bit-packed pairs, ~0.3 % collision cells in
    rectangles; 4 x 2000 by default, 4 x 40 000 with SIM_TEST_SCALE=full): prioritized
    planning within 5 % of the pairwise bound, and the budgeted solve feasible with a gap
    of at most 5 % (or exact)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from bench_scheduler_nd import linked_space

    from scheduler.ctg import PairTables

    space = linked_space("episodes", scale(2000, 40_000), 0)
    res = prioritized(space.step_counts, space.pair_matrices, space.can_wait)
    assert path_problem(space, res.path) is None
    tables = PairTables(space.step_counts, space.pair_matrices, space.can_wait)
    bound = max(tables.value(p, 0, 0) for p in range(tables.n_pairs))
    assert bound <= res.makespan <= 1.05 * bound
    sched = scheduler.solve(space, "astar", time_budget_s=None)
    assert path_problem(space, sched.path) is None and sched.makespan_steps <= res.makespan
    assert sched.optimal or (sched.gap <= 0.05 and sched.fallback)
