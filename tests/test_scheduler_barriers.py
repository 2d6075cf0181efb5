"""Barriers as blocked cells: exact against a brute-force search that enforces the rule."""

from __future__ import annotations

import numpy as np
import pytest
from _scheduler_brute import bfs_makespan
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import CoordinationSpace, ScheduleInputError, check_path, solve, with_barriers


@st.composite
def space_with_barriers(draw):
    k = draw(st.integers(2, 3))
    counts = tuple(draw(st.integers(2, 6 if k == 2 else 4)) for _ in range(k))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pairs = {(a, b): rng.random((counts[a], counts[b])) < 0.15
             for a in range(k) for b in range(a + 1, k) if draw(st.booleans())}
    barriers = []
    for _ in range(draw(st.integers(1, 3))):
        w, p = draw(st.permutations(range(k)))[:2]
        barriers.append((w, draw(st.integers(0, counts[w] - 1)), p,
                         draw(st.integers(0, counts[p] - 1))))
    return counts, pairs, barriers


@settings(max_examples=40, deadline=None)
@given(space_with_barriers())
def test_barrier_cells_give_the_rule_constrained_optimum(case):
    """The optimum over the barred matrices equals a BFS that applies the rule directly,
    and its path never has a waiting robot past its step before the other has arrived."""
    counts, pairs, barriers = case
    space0 = CoordinationSpace(counts, pairs)

    def forbidden(s):
        return space0.collides(s) or any(s[w] > ws and s[p] < ps for w, ws, p, ps in barriers)

    ref = bfs_makespan(counts, forbidden)
    space = CoordinationSpace(counts, with_barriers(counts, pairs, barriers))
    for algo in ("dp", "astar"):
        s = solve(space, algo, allow_infeasible=True)
        assert s.makespan_steps == ref, algo
        if s.feasible:
            check_path(space, s.path)
            for w, ws, p, ps in barriers:
                assert not np.any((s.path[:, w] > ws) & (s.path[:, p] < ps))


def test_barriers_leave_the_inputs_alone_and_are_checked():
    """Barred pairs are copies; unbarred pairs pass through; bad barriers are refused."""
    m = np.zeros((4, 5), bool)
    out = with_barriers((4, 5, 3), {(0, 1): m}, [(1, 2, 0, 3)])
    assert not m.any() and out[(0, 1)] is not m
    expect = np.zeros((4, 5), bool)
    expect[:3, 3:] = True  # robot 1 beyond step 2 while robot 0 before step 3
    assert np.array_equal(out[(0, 1)], expect)
    assert with_barriers((4, 5), {(0, 1): m}, [])[(0, 1)] is m
    with pytest.raises(ScheduleInputError, match="steps outside"):
        with_barriers((4, 5), {}, [(0, 4, 1, 0)])
    with pytest.raises(ScheduleInputError, match="robots must differ"):
        with_barriers((4, 5), {}, [(0, 1, 0, 2)])
