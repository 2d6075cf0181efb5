"""Matrix families: training generators and held-out families make feasible matrices with the
stated properties, held-out seeds are fixed, and the harness scores random actions as bad."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import cost_to_go_2d, solve
from scheduler.rl.evaluation import RandomPolicy, evaluate_families, format_family_report
from scheduler.rl.families import (
    HELDOUT_FAMILIES,
    TrainingFamilies,
    bar_shape,
    detour_walls,
    diagonal_blocked,
    ellipse_shape,
    geometry_large_matrices,
    geometry_window,
    load_geometry_matrices,
    or_pool,
    random_connected_shape,
    random_walk_clusters,
    random_walk_shape,
    source_density,
)


def _connected(cells: np.ndarray, eight: bool = False) -> bool:
    todo, seen = [tuple(cells[0])], {tuple(cells[0])}
    pool = {tuple(c) for c in cells}
    steps = [(1, 0), (-1, 0), (0, 1), (0, -1)] + ([(1, 1), (1, -1), (-1, 1), (-1, -1)]
                                                   if eight else [])
    while todo:
        i, j = todo.pop()
        for c in ((i + di, j + dj) for di, dj in steps):
            if c in pool and c not in seen:
                seen.add(c)
                todo.append(c)
    return len(seen) == len(pool)


def _has_schedule(m: np.ndarray) -> bool:
    return bool(cost_to_go_2d(m)[0, 0] >= 0)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.integers(3, 15))
def test_cluster_shapes_are_connected_and_sized(seed, size):
    """Random shapes and walks: 4-connected, of the asked size; bars on an axis; ellipses whole."""
    rng = np.random.default_rng(seed)
    for cells in (random_connected_shape(rng, size), random_walk_shape(rng, size)):
        assert len({tuple(c) for c in cells}) == size and _connected(cells)
    for axis in (0, 1):
        bar = bar_shape(rng, axis)
        extent = bar.max(axis=0) - bar.min(axis=0) + 1
        assert 3 <= extent[axis] <= 15 and extent[1 - axis] <= 2
    assert _connected(ellipse_shape(rng), eight=True)  # thin rotated ellipses: 8-connected


def test_training_families_are_feasible_and_varied():
    """Training draws: sizes 30-40, a schedule, densities from the source's level to ~50 %,
    both blocked and free diagonals."""
    rng = np.random.default_rng(7)
    fam = TrainingFamilies()
    mats = [fam.draw(rng) for _ in range(40)]
    dens = np.array([m.mean() for m in mats])
    for m in mats:
        assert 30 <= m.shape[0] <= 40 and 30 <= m.shape[1] <= 40
        assert not m[0, 0] and not m[-1, -1] and _has_schedule(m)
    assert dens.max() > 0.35 and dens.min() < 0.2
    sparse = dens <= 2 * np.array([source_density(*m.shape) for m in mats])
    assert 0.1 < sparse.mean() < 0.6  # a quarter drawn near the source's level, plus chance
    assert all(d >= 0.6 * source_density(*m.shape) for d, m in zip(dens, mats, strict=True))
    blocked = np.array([diagonal_blocked(m) for m in mats])
    assert 0.2 < blocked.mean() < 0.8


def test_training_families_are_deterministic():
    """The same generator state gives the same matrix."""
    a = TrainingFamilies().draw(np.random.default_rng(3))
    b = TrainingFamilies().draw(np.random.default_rng(3))
    assert np.array_equal(a, b)


def test_heldout_families_are_fixed_feasible_and_as_described():
    """Each held-out family: fixed seeds (same matrices twice), sizes 30-40, a schedule, a
    blocked diagonal mostly, and each family's own signature."""
    for fam in HELDOUT_FAMILIES:
        mats = fam.matrices(12)
        again = fam.matrices(12)
        assert all(np.array_equal(a, b) for a, b in zip(mats, again, strict=True))
        for m in mats:
            assert 30 <= m.shape[0] <= 40 and 30 <= m.shape[1] <= 40 and _has_schedule(m)
        assert np.mean([diagonal_blocked(m) for m in mats]) > 0.5, fam.name
    rng = np.random.default_rng(1)
    m = random_walk_clusters(rng)
    assert m.sum() <= 7 * np.ceil((m.shape[0] + m.shape[1]) / 5)
    walls = detour_walls(rng)
    longest = max(np.max(np.diff(np.flatnonzero(np.r_[0, r, 0] == 0))) - 1
                  for r in [*walls, *walls.T])
    assert longest >= 0.55 * 30  # a wall far longer than any 15-cell training bar


def test_geometry_windows_come_from_the_shipped_matrices():
    """The shipped FCL matrices load; a window is an OR-pooled block of one, with a schedule."""
    sources = load_geometry_matrices()
    assert all(m.dtype == np.bool_ and min(m.shape) >= 1000 for m in sources.values())
    w = geometry_window(np.random.default_rng(0), list(sources.values()))
    assert _has_schedule(w) and w.mean() >= 0.04 and diagonal_blocked(w)
    # OR-pooling keeps every collision: a pooled block is free only if all its cells are
    src = next(iter(sources.values()))[:400, :400]
    pooled = or_pool(src, 8)
    free_i, free_j = np.nonzero(~pooled)
    for i, j in zip(free_i[:50], free_j[:50], strict=True):
        assert not src[8 * i:8 * i + 8, 8 * j:8 * j + 8].any()


@pytest.mark.slow
def test_geometry_large_matrices_have_schedules():
    """The dqn-local held-out set: geometry matrices and windows of 1000-5000 steps, feasible."""
    mats = geometry_large_matrices(4)
    for m in mats:
        assert 1000 <= min(m.shape) and max(m.shape) <= 5000
        assert solve(m, "dp").makespan_steps > 0


def test_harness_scores_random_actions_as_bad():
    """Random actions fail the floors on every held-out family (the harness can fail)."""
    result = evaluate_families(RandomPolicy(seed=0), episodes=30, latency_episodes=2)
    assert set(result) == {f.name for f in HELDOUT_FAMILIES}
    for row in result.values():
        assert row["success_rate"] < 0.5 and not row["meets_floors"]
        assert row["collisions"] + row["time_limits"] >= 15
    assert "NOT met" in format_family_report(result)


def test_cli_evaluate_families_json(capsys):
    """`sim evaluate dqn --families` prints one row per held-out family (tiny sample)."""
    import json

    from sim.cli import main

    assert main(["evaluate", "dqn", "--families", "--episodes", "3", "--latency-episodes", "1",
                 "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert set(rows) == {f.name for f in HELDOUT_FAMILIES}
    assert all(r["episodes"] == 3 and 0.0 <= r["success_rate"] <= 1.0 for r in rows.values())


def test_validation_set_is_open_training_families_and_the_source_generator():
    """`--eval-set validation`: the first half open training-family matrices (density at most
    twice the source's), the rest the source's generator; fixed by the seed; never a held-out
    family's matrices; bad option values are refused."""
    from scheduler.rl.config import DDQNConfig
    from scheduler.rl.errors import RLConfigError
    from scheduler.rl.training import eval_matrices

    cfg = DDQNConfig(network="scan", matrix_family="families", eval_set="validation", seed=3)
    mats = eval_matrices(cfg, 12)
    again = eval_matrices(cfg, 12)
    assert len(mats) == 12 and all(np.array_equal(a, b) for a, b in zip(mats, again, strict=True))
    for m in mats[:6]:
        assert m.mean() <= 2 * source_density(*m.shape) + 0.02 and cost_to_go_2d(m)[0, 0] > 0
    for m in mats[6:]:  # the source's generator: ceil((n1+n2)/5) clusters of 7 cells
        assert 30 <= min(m.shape) and max(m.shape) <= 40 and m.sum() <= 7 * -(-sum(m.shape) // 5)
    held = [x for f in HELDOUT_FAMILIES for x in f.matrices(6)]
    assert not any(a.shape == b.shape and np.array_equal(a, b) for a in mats for b in held)
    for bad in ({"select_by": "luck"}, {"eval_set": "heldout"}, {"sparse_share": 1.5}):
        with pytest.raises(RLConfigError):
            DDQNConfig(network="scan", **bad)
