"""The source's random matrices and the real-like generator: sizes, clusters, feasibility."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scheduler import (
    ScheduleInputError,
    cost_to_go_2d,
    reallike_matrix,
    reallike_pairs,
    source_random_matrix,
)
from scheduler.generate import CLUSTER_OFFSETS


def test_source_matrix_sizes_clusters_and_feasibility():
    """n in [30, 40], at most ceil((n1+n2)/5) clusters of 7 cells, inside, always feasible."""
    rng = np.random.default_rng(0)
    sizes = set()
    for _ in range(200):
        c = source_random_matrix(rng)
        n1, n2 = c.shape
        sizes.update(c.shape)
        assert 30 <= n1 <= 40 and 30 <= n2 <= 40
        assert c.dtype == np.bool_
        assert 7 <= c.sum() <= 7 * math.ceil((n1 + n2) / 5)
        assert cost_to_go_2d(c)[0, 0] >= max(n1, n2) - 1
    assert min(sizes) == 30 and max(sizes) == 40
    assert len(CLUSTER_OFFSETS) == 7 and len({tuple(o) for o in CLUSTER_OFFSETS}) == 7


def test_source_matrix_cluster_centres_follow_the_padded_range():
    """Centres come from [n_max - n_k + 1, n_max - 2] padded, i.e. [1, n_k - 2]: no cell at
    the last row/column is reachable except through a cluster arm."""
    rng = np.random.default_rng(1)
    hits = np.zeros((32, 37), dtype=int)
    for _ in range(300):
        hits += source_random_matrix(rng, 32, 37)
    assert hits[1:-1, 1:-1].min() > 0  # every interior cell is hit sometimes
    assert hits[0, -1] == 0 and hits[-1, 0] == 0  # the two dropped corners never are


def test_generators_are_deterministic():
    """Same seed -> identical matrix; different seed -> different."""
    a = source_random_matrix(np.random.default_rng(3), 37, 40)
    b = source_random_matrix(np.random.default_rng(3), 37, 40)
    c = source_random_matrix(np.random.default_rng(4), 37, 40)
    assert a.shape == (37, 40) and np.array_equal(a, b) and not np.array_equal(a, c)
    r1 = reallike_matrix(11, 300, 280, 0.4)
    r2 = reallike_matrix(np.random.default_rng(11), 300, 280, 0.4)
    assert np.array_equal(r1, r2)


@pytest.mark.parametrize("fraction", [0.3, 0.4, 0.5])
def test_reallike_fraction_and_feasible(fraction):
    """Real-like matrices reach the collision fraction (minus the corridor) and are feasible."""
    c = reallike_matrix(np.random.default_rng(2), 500, 480, fraction)
    assert c.shape == (500, 480)
    assert fraction - 0.03 <= c.mean() <= fraction + 0.1
    d = cost_to_go_2d(c)
    assert d[0, 0] >= 499


def test_generator_input_errors():
    """Too small sizes and bad fractions are refused clearly."""
    with pytest.raises(ScheduleInputError):
        source_random_matrix(0, 2, 30)
    with pytest.raises(ScheduleInputError):
        reallike_matrix(0, 100, 100, 0.99)


def test_reallike_pairs_admit_a_joint_schedule():
    """Every pair has its blobs, and the k-robot space as a whole is feasible."""
    from scheduler import CoordinationSpace, solve

    fractions = {(0, 1): 0.4, (1, 2): 0.4, (0, 2): 0.3}
    for seed in range(3):
        pairs = reallike_pairs(seed, (60, 70, 50), fractions)
        for key, m in pairs.items():
            assert m.mean() >= fractions[key] - 0.08
        space = CoordinationSpace((60, 70, 50), pairs)
        assert solve(space, "astar").makespan_steps == solve(space, "dp").makespan_steps
