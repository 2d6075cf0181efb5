"""n-robot A* without product limits: checkpointed cost-to-go, bit-packed and tiled pairs,
narrowed wait masks, and spaces far beyond the old 2^42-state key limit."""

from __future__ import annotations

import numpy as np
from _scheduler_brute import bfs_makespan
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import CoordinationSpace, TiledMatrix, check_path, solve
from scheduler.astar_nd import astar_nd, useful_waits
from scheduler.ctg import PairTables
from scheduler.dp import cost_to_go_2d


def _masks(rng, n, p=0.7):
    m = rng.random(n) < p
    m[-1] = True
    return m


@settings(max_examples=30)
@given(st.integers(1, 600), st.integers(1, 600), st.integers(0, 2**31 - 1),
       st.sampled_from([0.0, 0.02, 0.2]))
def test_checkpointed_cost_to_go_equals_the_dense_pass(n1, n2, seed, density):
    """Every value recomputed from the checkpoints equals cost_to_go_2d (waits included)."""
    rng = np.random.default_rng(seed)
    m = rng.random((n1, n2)) < density
    w0, w1 = _masks(rng, n1), _masks(rng, n2)
    ref = cost_to_go_2d(m, (w0, w1))
    if not m.any():
        m[rng.integers(n1), rng.integers(n2)] = True  # an empty pair is not kept
        ref = cost_to_go_2d(m, (w0, w1))
    t = PairTables((n1, n2), {(0, 1): m}, (w0, w1), pool_bytes=1 << 20)
    ii = rng.integers(0, n1, 400)
    jj = rng.integers(0, n2, 400)
    got = np.array([t.value(0, i, j) for i, j in zip(ii, jj, strict=True)])
    assert np.array_equal(got, ref[ii, jj])
    assert all(t.hit(0, i, j) == m[i, j] for i, j in zip(ii[:50], jj[:50], strict=True))


def test_tiled_pair_reads_unstored_tiles_as_collisions():
    """A tiled pair's tiles that are not stored collide, in the bits and the cost-to-go."""
    rng = np.random.default_rng(3)
    m = rng.random((100, 90)) < 0.05
    m[0, 0] = m[-1, -1] = False
    stored = np.ones((13, 12), bool)
    stored[5, 7] = False
    tm = TiledMatrix.from_dense(m, 8, stored)
    dense = tm.dense()
    t = PairTables((100, 90), {(0, 1): tm}, (np.ones(100, bool), np.ones(90, bool)))
    ref = cost_to_go_2d(dense)
    got = np.array([[t.value(0, i, j) for j in range(90)] for i in range(100)])
    assert np.array_equal(got, ref)
    assert t.hit(0, 41, 57) and dense[41, 57]


@st.composite
def tiled_space(draw):
    k = draw(st.integers(3, 4))
    counts = tuple(draw(st.integers(1, 6 if k == 3 else 4)) for _ in range(k))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    pairs = {}
    for a in range(k):
        for b in range(a + 1, k):
            if draw(st.booleans()) or a == 0:
                m = rng.random((counts[a], counts[b])) < draw(st.sampled_from([0.1, 0.3]))
                pairs[(a, b)] = TiledMatrix.from_dense(m, 8) if draw(st.booleans()) else m
    masks = [rng.random(n) < 0.7 for n in counts] if draw(st.booleans()) else None
    return CoordinationSpace(counts, pairs, masks)


@settings(max_examples=60)
@given(tiled_space())
def test_astar_with_tiled_pairs_matches_bfs(space):
    """3-4 robots with dense and tiled pairs: astar, dp and dijkstra give the BFS optimum."""
    dense = CoordinationSpace(space.step_counts, {
        key: np.asarray(m) for key, m in space.pair_matrices.items()}, space.can_wait).dense()
    ref = bfs_makespan(space.step_counts, lambda s: bool(dense[s]), space.can_wait)
    for algo in ("astar", "dp", "dijkstra"):
        s = solve(space, algo, allow_infeasible=True)
        assert s.makespan_steps == ref, algo
        if s.feasible:
            check_path(space, s.path)


@settings(max_examples=60)
@given(st.integers(0, 2**31 - 1))
def test_narrowed_waits_keep_the_optimum(seed):
    """BFS with the narrowed wait masks (useful_waits) finds the same makespan as with all."""
    rng = np.random.default_rng(seed)
    counts = tuple(int(x) for x in rng.integers(2, 9, 3))
    pairs = {(0, 1): rng.random(counts[:2]) < 0.15,
             (1, 2): rng.random(counts[1:]) < 0.15}
    masks = [_masks(rng, n, 0.8) for n in counts]
    space = CoordinationSpace(counts, pairs, masks)
    busy = PairTables(counts, space.pair_matrices, space.can_wait, cost_to_go=False).busy_steps()
    assert all(np.array_equal(b, ref) for b, ref in zip(busy, [
        pairs[(0, 1)].any(1), pairs[(0, 1)].any(0) | pairs[(1, 2)].any(1),
        pairs[(1, 2)].any(0)], strict=True))
    narrow = useful_waits(space.can_wait, busy)
    assert all((n <= w).all() for n, w in zip(narrow, space.can_wait, strict=True))
    dense = space.dense()
    full = bfs_makespan(counts, lambda s: bool(dense[s]), space.can_wait)
    assert bfs_makespan(counts, lambda s: bool(dense[s]), narrow) == full


def _blocked_start_space(n: int, m: int = 8) -> tuple[CoordinationSpace, int]:
    """Robots 0-2 of n steps, robot 3 of m: robot 3 may leave its step 0 only once robot 1
    is at step >= 200, and robot 0 may pass step 100 only once robot 3 has finished. The
    optimum: robot 3 leaves at t = 200, finishes at 200 + m - 2; robot 0 waits at step 99
    until then and finishes (n - 1 - 100) steps later."""
    c03 = np.zeros((n, m), bool)
    c03[100:, :m - 1] = True
    c13 = np.zeros((n, m), bool)
    c13[:200, 1:] = True
    c23 = np.zeros((n, m), bool)
    c23[n // 2, 3] = True  # robot 3 is long finished by then: never binds, never hit
    space = CoordinationSpace((n, n, n, m), {(0, 3): c03, (1, 3): c13, (2, 3): c23})
    return space, (200 + m - 2) + (n - 1 - 100)


def test_astar_blocked_start_small_equals_dense_dp():
    """The small form of the large case below: A* = the dense dp = the formula."""
    space, expect = _blocked_start_space(260, 5)
    a = solve(space, "astar")
    assert a.makespan_steps == expect == solve(space, "dp").makespan_steps
    check_path(space, a.path)


def test_astar_four_robots_beyond_the_old_key_limit():
    """4 robots, 60 000 x 60 000 x 60 000 x 8 steps (1.7e15 states, beyond the old A*'s
    2^42 keys and 2^20 steps): solved exactly, the path checked against every pair."""
    space, expect = _blocked_start_space(60_000)
    path, expanded, far = astar_nd(space.step_counts, space.pair_matrices, space.can_wait,
                                   max_bytes=1 << 30)
    assert path is not None and far == space.goal
    assert len(path) - 1 == expect
    check_path(space, path)
    assert expanded < 10 * len(path)
