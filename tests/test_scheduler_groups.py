"""Independent robot groups: the split, the merge, and the merged schedule's optimality."""

from __future__ import annotations

import numpy as np
from _scheduler_brute import bfs_makespan
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import CoordinationSpace, check_path, reallike_matrix, solve
from scheduler.groups import binding_pairs, interaction_groups


@st.composite
def grouped_space(draw):
    k = draw(st.integers(3, 4))
    counts = tuple(draw(st.integers(1, 5 if k == 3 else 4)) for _ in range(k))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pairs = {}
    for a in range(k):
        for b in range(a + 1, k):
            kind = draw(st.sampled_from(["none", "empty", "some"]))
            if kind == "empty":
                pairs[(a, b)] = np.zeros((counts[a], counts[b]), bool)
            elif kind == "some":
                pairs[(a, b)] = rng.random((counts[a], counts[b])) < 0.25
    masks = [rng.random(n) < 0.7 for n in counts] if draw(st.booleans()) else None
    return CoordinationSpace(counts, pairs, masks)


@settings(max_examples=60)
@given(grouped_space())
def test_grouped_solve_matches_bfs_on_dense_tensor(space):
    """Split-solve-merge gives the dense BFS optimum and a path valid for every pair."""
    dense = space.dense()
    ref = bfs_makespan(space.step_counts, lambda s: bool(dense[s]), space.can_wait)
    for algo in ("dp", "astar"):
        s = solve(space, algo, allow_infeasible=True)
        assert s.makespan_steps == ref, (algo, s.groups)
        assert sorted(r for g in s.groups for r in g) == list(range(space.n_robots))
        if s.feasible:
            check_path(space, s.path)


def test_two_independent_pairs_split_and_merge():
    """Four robots, collisions only in (0, 1) and (2, 3): two groups, makespan = max."""
    rng = np.random.default_rng(3)
    c01 = reallike_matrix(rng, 300, 280, 0.3)
    c23 = reallike_matrix(rng, 250, 320, 0.3)
    counts = (300, 280, 250, 320)
    pairs = {(0, 1): c01, (2, 3): c23, (0, 2): np.zeros((300, 250), bool)}
    space = CoordinationSpace(counts, pairs)
    assert interaction_groups(space) == ((0, 1), (2, 3))
    s = solve(space, "dp")
    a = solve(c01, "dp")
    b = solve(c23, "dp")
    assert s.makespan_steps == max(a.makespan_steps, b.makespan_steps)
    assert s.path.shape == (s.makespan_steps + 1, 4)
    assert s.groups == ((0, 1), (2, 3))
    check_path(space, s.path)


def test_four_units_of_forty_thousand_steps():
    """4 units, two of 40 000 steps (1.6e15 joint states), in two pairs: solved exactly."""
    n, m = 40_000, 1_000
    c = np.zeros((n, m), bool)
    c[15_000:25_000, 300:700] = True  # one blob that both units must pass in turn
    d = c[::-1].copy()
    space = CoordinationSpace((n, m, n, m), {(0, 1): c, (2, 3): d})
    s = solve(space, "dp")
    assert s.groups == ((0, 1), (2, 3))
    check_path(space, s.path)
    assert s.makespan_steps == max(solve(c, "dp").makespan_steps, solve(d, "dp").makespan_steps)


def test_unreachable_collision_cells_do_not_bind():
    """Collision cells behind a wall of others, or off every wait-respecting path, split."""
    c = np.zeros((6, 6), bool)
    c[4:, 4:] = True  # the goal collides: reachable, binds
    wall = np.zeros((6, 6), bool)
    wall[3, 3] = True
    no_wait = np.zeros(6, bool)  # neither robot may wait: only the diagonal is reachable
    space = CoordinationSpace((6, 6, 6), {(0, 1): wall, (1, 2): c},
                              [no_wait, no_wait, None])
    assert binding_pairs(space) == [(0, 1), (1, 2)]  # (3, 3) lies on the diagonal
    off = np.zeros((6, 6), bool)
    off[1, 4] = True  # off the diagonal: no wait-respecting path of the pair reaches it
    space = CoordinationSpace((6, 6, 6), {(0, 1): off}, [no_wait, no_wait, None])
    assert binding_pairs(space) == []
    assert interaction_groups(space) == ((0,), (1,), (2,))
    s = solve(space, "dp")
    check_path(space, s.path)
    assert s.makespan_steps == 5


def test_infeasible_group_names_the_joint_farthest_state():
    """A blocked group's farthest state, the other robots at their goals."""
    c = np.zeros((4, 4), bool)
    c[2, :] = True
    space = CoordinationSpace((4, 4, 5, 5), {(0, 1): c, (2, 3): np.eye(5, dtype=bool)[::-1]})
    s = solve(space, "dp", allow_infeasible=True)
    assert not s.feasible
    assert s.farthest_state == (1, 3, 4, 4)
