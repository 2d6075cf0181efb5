"""The bounded dp passes and the cell-only baselines agree with their full-length references."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from scheduler import CoordinationSpace, path_problem, reallike_matrix, solve
from scheduler.dp import (
    G_MAX_STEPS,
    INF,
    dp_2d,
    dp_2d_bounds,
    dp_2d_kernel,
    dp_2d_windows,
    farthest_2d,
    trace_2d,
)
from scheduler.schedule import (
    diagonal_free,
    diagonal_path,
    sequential_free,
    sequential_path,
    weighted_cost,
)


def _unbounded_dp(collision, w0, w1):
    """The single unbounded pass: (path or None, makespan or -1, farthest)."""
    n1, n2 = collision.shape
    back = np.zeros((n1, (n2 + 3) // 4), dtype=np.uint8)
    cost = int(dp_2d_kernel(collision, w0, w1, back, int(INF)))
    if cost >= int(INF):
        fi, fj = farthest_2d(collision, back)
        return None, -1, None if fi < 0 else (int(fi), int(fj))
    return trace_2d(back, n1, n2, cost + 1), cost, (n1 - 1, n2 - 1)


def _assert_same(collision, w0, w1):
    ref = _unbounded_dp(collision, w0, w1)
    got = dp_2d(collision, w0, w1)
    assert got[1] == ref[1] and got[2] == ref[2]
    if ref[0] is None:
        assert got[0] is None
    else:
        np.testing.assert_array_equal(got[0], ref[0])


@settings(max_examples=80)
@given(st.integers(1, 150), st.integers(1, 150), st.sampled_from([0.05, 0.2, 0.35, 0.5]),
       st.booleans(), st.booleans(), st.integers(0, 2**31 - 1))
def test_bounded_dp_gives_the_unbounded_path(n1, n2, density, masked, clear_ends, seed):
    """Bounded passes return the same makespan, path (ties included) and farthest state."""
    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    if clear_ends:
        collision[0, 0] = collision[-1, -1] = False
    w0 = rng.random(n1) < 0.8 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.8 if masked else np.ones(n2, dtype=bool)
    w0[-1] = w1[-1] = True
    _assert_same(collision, w0, w1)


def test_bounded_dp_on_reallike_and_detour_matrices():
    """Real-like blobs, a schedule that needs the full sequential detour, and a wall."""
    rng = np.random.default_rng(7)
    ones = (np.ones(400, dtype=bool), np.ones(300, dtype=bool))
    for frac in (0.3, 0.5):
        _assert_same(reallike_matrix(rng, 400, 300, frac), *ones)
    detour = np.ones((400, 300), dtype=bool)
    detour[:, 0] = detour[-1, :] = False  # only the sequential schedule is free
    _assert_same(detour, *ones)
    assert dp_2d(detour, *ones)[1] == 400 + 300 - 3  # one diagonal at the corner
    wall = reallike_matrix(rng, 400, 300, 0.3)
    wall[200, :] = True  # infeasible: the farthest state comes from the unbounded pass
    _assert_same(wall, *ones)


@settings(max_examples=12, deadline=None)
@given(st.integers(256, 420), st.integers(256, 420), st.sampled_from([0.04, 0.15, 0.3]),
       st.booleans(), st.integers(0, 2**31 - 1))
def test_long_detours_keep_the_unbounded_path(n1, n2, detour, masked, seed):
    """Real-like matrices with long detours and wait masks: the same makespan, path and
    farthest state as the back-pointer pass, also through bounded windowed passes."""
    rng = np.random.default_rng(seed)
    collision = reallike_matrix(rng, n1, n2, 0.5, detour=detour)
    w0 = rng.random(n1) < 0.97 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.97 if masked else np.ones(n2, dtype=bool)
    w0[-1] = w1[-1] = True
    _assert_same(collision, w0, w1)
    ref = _unbounded_dp(collision, w0, w1)
    low = max(n1, n2) - 1
    got = dp_2d_windows(collision, w0, w1, [low, low + 16, low + 128, 1 << 62])
    assert got[1] == ref[1] and got[2] == ref[2]
    if ref[0] is not None:
        np.testing.assert_array_equal(got[0], ref[0])


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 60), st.integers(1, 60), st.sampled_from([0.05, 0.2, 0.35, 0.5]),
       st.booleans(), st.booleans(), st.lists(st.integers(0, 40), max_size=3),
       st.integers(0, 2**31 - 1))
def test_windowed_passes_match_the_backpointer_pass(n1, n2, density, masked, clear_ends, slacks,
                                                    seed):
    """Windowed passes bounded by any slacks, then unbounded: the back-pointer pass's result;
    a bound below the optimum reaches no goal (never a wrong one)."""
    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    if clear_ends:
        collision[0, 0] = collision[-1, -1] = False
    w0 = rng.random(n1) < 0.8 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.8 if masked else np.ones(n2, dtype=bool)
    w0[-1] = w1[-1] = True
    ref = _unbounded_dp(collision, w0, w1)
    low = max(n1, n2) - 1
    got = dp_2d_windows(collision, w0, w1, [low + s for s in sorted(slacks)] + [1 << 62])
    assert got[1] == ref[1] and got[2] == ref[2]
    if ref[0] is not None:
        np.testing.assert_array_equal(got[0], ref[0])
    for s in slacks:
        alone = dp_2d_windows(collision, w0, w1, [low + s])
        if ref[1] >= 0 and low + s >= ref[1]:
            np.testing.assert_array_equal(alone[0], ref[0])
        else:
            assert alone[0] is None and alone[1] == -1


def test_bounds_of_large_matrices():
    """Just the lower bound when the pure-parallel schedule is free; small matrices the block
    grid's makespan (an upper bound), large ones a growing slack; robot-1 step counts above
    the uint16 range use the back-pointer pass, with the same result."""
    assert dp_2d_bounds(np.zeros((300, 200), dtype=bool)) == [299, 1 << 62]
    last_forbidden = (np.ones(5, dtype=bool), np.array([True, True, False]))
    _assert_same(np.zeros((5, 3), dtype=bool), *last_forbidden)  # pure parallel not allowed
    m = reallike_matrix(np.random.default_rng(3), 300, 200, 0.4, detour=0.2)
    ones = (np.ones(300, dtype=bool), np.ones(200, dtype=bool))
    bounds = dp_2d_bounds(m, *ones)
    assert bounds[-1] == 1 << 62 and len(bounds) <= 2
    if len(bounds) == 2:
        assert bounds[0] >= dp_2d(m, *ones)[1]
    big = np.zeros((5000, 4000), dtype=bool)
    assert dp_2d_bounds(big) == [4999, 1 << 62]
    big[10, 10] = True
    bounds = dp_2d_bounds(big)
    assert bounds[0] == 4999 + 64 and bounds[-1] == 1 << 62 and bounds == sorted(bounds)
    wide = np.zeros((3, G_MAX_STEPS + 5), dtype=bool)
    wide[1, : G_MAX_STEPS // 2] = True
    ones = (np.ones(3, dtype=bool), np.ones(wide.shape[1], dtype=bool))
    _assert_same(wide, *ones)
    assert dp_2d(wide, *ones)[1] == wide.shape[1] - 1


@settings(max_examples=60)
@given(st.lists(st.integers(1, 9), min_size=2, max_size=4), st.sampled_from([0.0, 0.05, 0.2]),
       st.booleans(), st.integers(0, 2**31 - 1))
def test_cell_baselines_match_the_path_checker(counts, density, masked, seed):
    """sequential_free / diagonal_free equal path_problem on the full baseline paths."""
    rng = np.random.default_rng(seed)
    k = len(counts)
    pairs = {(a, b): rng.random((counts[a], counts[b])) < density
             for a in range(k) for b in range(a + 1, k) if rng.random() < 0.8}
    masks = [rng.random(n) < 0.6 for n in counts] if masked else None
    space = CoordinationSpace(tuple(counts), pairs, masks)
    seq = sequential_path(space.step_counts)
    assert sequential_free(space) == (path_problem(space, seq) is None)
    assert diagonal_free(space) == (path_problem(space, diagonal_path(space.step_counts)) is None)
    for path in (seq, diagonal_path(space.step_counts)):
        moved = np.diff(path, axis=0)
        assert weighted_cost(path) == int(np.sum(1 + k - moved.sum(axis=1)))


def test_solve_on_the_reallike_matrix_matches_the_unbounded_pass():
    """``solve`` on a 1761 x 1649 real-like matrix returns the unbounded dp's schedule."""
    m = reallike_matrix(np.random.default_rng(1761), 1761, 1649, 0.5)
    s = solve(m, "dp")
    ref, cost, _ = _unbounded_dp(m, np.ones(1761, dtype=bool), np.ones(1649, dtype=bool))
    assert s.makespan_steps == cost
    np.testing.assert_array_equal(s.path, ref)
    assert s.weighted_cost == 2 * (1761 + 1649 - 2) - 3 * (1761 + 1649 - 2 - cost)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 80), st.integers(1, 80), st.sampled_from([0.1, 0.3, 0.5]),
       st.booleans(), st.integers(0, 2**31 - 1))
def test_pure_parallel_tiebreak_equals_the_tiebreak_pass(n1, n2, density, masked, seed):
    """A free pure-parallel schedule is the tie-break's answer without a search: the same path
    and cost as the tie-break pass over the band (which it skips)."""
    from scheduler.schedule import diagonal_path
    from scheduler.tiebreak import dp_2d_tie

    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    path = diagonal_path((n1, n2))
    collision[path[:, 0], path[:, 1]] = False
    w0 = rng.random(n1) < 0.6 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.6 if masked else np.ones(n2, dtype=bool)
    moving = (rng.random(n1) < 0.7, rng.random(n2) < 0.7)
    space = CoordinationSpace((n1, n2), {(0, 1): collision}, (w0, w1))
    got = solve(space, "dp", moving=moving)
    ref_path, ref_cost = dp_2d_tie(space.matrix, *space.can_wait, *moving, max(n1, n2) - 1)
    assert (got.makespan_steps, got.waits_in_motion, got.switches) == ref_cost
    assert ref_cost == (max(n1, n2) - 1, 0, 0)
    np.testing.assert_array_equal(got.path, ref_path)
    assert solve(space, "astar", moving=moving).path.tolist() == got.path.tolist()


def test_windows_over_the_memory_limit_fall_back_to_back_pointers(monkeypatch):
    """Windows that would outgrow WINDOW_CELLS_LIMIT give way to the back-pointer pass (2 bits
    per cell), with the same path."""
    from scheduler import dp

    m = reallike_matrix(np.random.default_rng(11), 300, 280, 0.5, detour=0.2)
    ones = (np.ones(300, dtype=bool), np.ones(280, dtype=bool))
    ref = _unbounded_dp(m, *ones)
    monkeypatch.setattr(dp, "WINDOW_CELLS_LIMIT", 1000)
    got = dp.dp_2d_windows(m, *ones, [1 << 62])
    assert got[1] == ref[1]
    np.testing.assert_array_equal(got[0], ref[0])


def _forward_costs(collision, w0, w1):
    """Exact cost from the start of every cell (-1: colliding or unreachable), cell by cell."""
    n1, n2 = collision.shape
    cost = np.full((n1, n2), -1, dtype=np.int64)
    for i in range(n1):
        for j in range(n2):
            if collision[i, j]:
                continue
            if i == 0 and j == 0:
                cost[i, j] = 0
                continue
            preds = []
            if i > 0 and j > 0:
                preds.append(cost[i - 1, j - 1])
            if i > 0 and w1[j]:
                preds.append(cost[i - 1, j])
            if j > 0 and w0[i]:
                preds.append(cost[i, j - 1])
            preds = [p for p in preds if p >= 0]
            if preds:
                cost[i, j] = min(preds) + 1
    return cost


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 40), st.integers(1, 140), st.integers(0, 6), st.sampled_from([0.0, 0.1, 0.3]),
       st.booleans(), st.integers(0, 2**31 - 1))
def test_windows_kernel_values_are_the_exact_costs(n1, n2, walls, density, masked, seed):
    """The unbounded windowed pass stores every reachable cell with its exact cost: long
    robot-1 chains under walls (across the 4-column mark words and 32-column blocks), rows
    where robot 0 may not wait, unreachable free cells."""
    from scheduler.dp import dp_2d_windows_kernel

    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    for _ in range(walls):  # a wall: a long blocked run, reached around from its left end
        i, j = int(rng.integers(0, n1)), int(rng.integers(0, n2))
        collision[i, j:j + int(rng.integers(1, n2 + 1))] = True
    collision[0, 0] = False
    w0 = rng.random(n1) < 0.8 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.8 if masked else np.ones(n2, dtype=bool)
    w0[-1] = w1[-1] = True
    want = _forward_costs(collision, w0, w1)
    rows, lo, hi, base, buf = dp_2d_windows_kernel(collision, w0, w1, 1 << 62, 16, 1 << 29)
    got = np.full((n1, n2), -1, dtype=np.int64)
    for i in range(rows):
        g = buf[base[i] + lo[i]:base[i] + hi[i] + 1].astype(np.int64)
        got[i, lo[i]:hi[i] + 1] = np.where(g == 0xFFFF, -1, g + i)
    np.testing.assert_array_equal(got, want)
    assert rows == n1 or not (want[rows:] >= 0).any()


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 90), st.integers(1, 90), st.sampled_from([0.0, 0.002, 0.01, 0.3]),
       st.integers(0, 6), st.booleans(), st.integers(0, 2**31 - 1))
def test_coarse_cost_is_the_block_grids_makespan(n1, n2, density, walls, masked, seed):
    """The bound's pass (block rows built as they are swept, two rolling rows) gives the
    makespan dp_2d finds on the 4 x 4 block grid built in full (-1 where it has none), also
    with thin walls (one row or column of cells) to go around."""
    from scheduler.dp import block_waits, coarse_cost_4

    rng = np.random.default_rng(seed)
    collision = rng.random((n1, n2)) < density
    for _ in range(walls):
        i, j = int(rng.integers(0, n1)), int(rng.integers(0, n2))
        if rng.random() < 0.5:
            collision[i, j:j + int(rng.integers(1, n2 + 1))] = True
        else:
            collision[i:i + int(rng.integers(1, n1 + 1)), j] = True
    w0 = rng.random(n1) < 0.9 if masked else np.ones(n1, dtype=bool)
    w1 = rng.random(n2) < 0.9 if masked else np.ones(n2, dtype=bool)
    w0[-1] = w1[-1] = True
    padded = np.zeros((-(-n1 // 4) * 4, -(-n2 // 4) * 4), dtype=bool)
    padded[:n1, :n2] = collision
    blocks = padded.reshape(padded.shape[0] // 4, 4, padded.shape[1] // 4, 4).any(axis=(1, 3))
    waits = block_waits(w0, w1, 4)
    assert int(coarse_cost_4(collision, *waits)) == dp_2d(blocks, *waits)[1]
