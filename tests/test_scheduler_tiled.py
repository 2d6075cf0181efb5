"""Tiled matrices: storage, barrier tiles, and the exact dp over them against the dense dp."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import scheduler
from scheduler import CoordinationSpace, TiledMatrix, barrier_tiles, with_barriers
from scheduler.barriers import barrier_rows
from scheduler.dp import dp_2d
from scheduler.tiled import (
    dp_tiled,
    dp_tiled_windows_kernel,
    tile_lower_bound_terms,
    tiled_lower_bound,
    trace_windows_tiled,
)


def _barriers(rng, n1, n2, k):
    """Staircase barriers of k plies per robot, as jobs.ply_barriers makes them."""
    cuts = [np.sort(rng.choice(np.arange(1, n - 1), size=2 * k - 2, replace=False))
            for n in (n1, n2)]
    out = []
    for m in range(1, k):  # ply m: robot r waits at its approach, the other passes its done
        for w, p in ((0, 1), (1, 0)):
            wait = int(cuts[w][2 * m - 1])
            done = int(cuts[p][2 * m - 2])
            out.append((w, wait, p, done))
    return out


def test_round_trip_and_lookup():
    """A tiled matrix gives back its dense cells; tiles not stored read True."""
    rng = np.random.default_rng(0)
    m = rng.random((37, 29)) < 0.3
    stored = rng.random((5, 4)) < 0.7
    t = TiledMatrix.from_dense(m, 8, stored)
    dense = t.dense()
    mask = t.computed_mask()
    assert np.array_equal(dense[mask], m[mask]) and dense[~mask].all()
    assert t.stored_cells() == int(mask.sum())
    i, j = rng.integers(0, 37, 50), rng.integers(0, 29, 50)
    assert np.array_equal(t[i, j], dense[i, j])
    assert np.array_equal(t[:, 0], dense[:, 0]) and np.array_equal(t[-1, :], dense[-1, :])
    assert t[3, 4] == dense[3, 4]
    with pytest.raises(scheduler.ScheduleInputError):
        TiledMatrix(t.shape, t.tile, t.offsets, t.bits[:-1])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(20, 90), st.integers(20, 90), st.integers(1, 4),
       st.sampled_from([8, 16]))
def test_barrier_tiles_are_exactly_the_blocked_tiles(seed, n1, n2, plies, tile):
    """A tile is skipped iff with_barriers blocks every one of its cells."""
    rng = np.random.default_rng(seed)
    bars = _barriers(rng, n1, n2, plies) if plies > 1 else []
    blocked = with_barriers((n1, n2), {(0, 1): np.zeros((n1, n2), bool)}, bars)[(0, 1)]
    lo, hi = barrier_rows((n1, n2), bars, 0, 1)
    cols = np.arange(n2)
    assert np.array_equal(blocked, ~((cols >= lo[:, None]) & (cols < hi[:, None])))
    skip = barrier_tiles((n1, n2), bars, 0, 1, tile)
    for r in range(skip.shape[0]):
        for c in range(skip.shape[1]):
            assert skip[r, c] == blocked[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile].all()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 80), st.integers(2, 80), st.integers(1, 4),
       st.floats(0.0, 0.35), st.booleans())
def test_dp_tiled_equals_dense_dp(seed, n1, n2, plies, density, masks):
    """On barrier-blocked matrices dp_tiled gives dp_2d's path, makespan and farthest state."""
    rng = np.random.default_rng(seed)
    m = rng.random((n1, n2)) < density
    m[0, 0] = m[-1, -1] = False
    bars = _barriers(rng, n1, n2, plies) if plies > 1 and min(n1, n2) > 2 * plies else []
    dense = with_barriers((n1, n2), {(0, 1): m}, bars)[(0, 1)]
    skip = barrier_tiles((n1, n2), bars, 0, 1, 8)
    tiled = with_barriers((n1, n2), {(0, 1): TiledMatrix.from_dense(m, 8, ~skip)}, bars)[(0, 1)]
    assert np.array_equal(tiled.dense(), dense)
    w0 = rng.random(n1) < 0.8 if masks else np.ones(n1, bool)
    w1 = rng.random(n2) < 0.8 if masks else np.ones(n2, bool)
    w0[-1] = w1[-1] = True
    want = dp_2d(dense, w0, w1)
    got = dp_tiled(tiled, w0, w1)
    assert got[1] == want[1] and got[2] == want[2]
    if want[0] is None:
        assert got[0] is None
    else:
        assert np.array_equal(got[0], want[0])
        space = CoordinationSpace((n1, n2), {(0, 1): tiled}, (w0, w1))
        sched = scheduler.solve(space, allow_infeasible=True)
        assert sched.makespan_steps == want[1]
        assert scheduler.path_problem(space, sched.path) is None


def _barred_tiled(seed, n1, n2, plies, density, tile):
    """A random matrix with ply barriers: (dense, tiled with the barrier tiles not stored)."""
    rng = np.random.default_rng(seed)
    m = rng.random((n1, n2)) < density
    m[0, 0] = m[-1, -1] = False
    bars = _barriers(rng, n1, n2, plies) if plies > 1 and min(n1, n2) > 2 * plies else []
    dense = with_barriers((n1, n2), {(0, 1): m}, bars)[(0, 1)]
    skip = barrier_tiles((n1, n2), bars, 0, 1, tile)
    tiled = with_barriers((n1, n2), {(0, 1): TiledMatrix.from_dense(m, tile, ~skip)},
                          bars)[(0, 1)]
    return rng, dense, tiled


@settings(max_examples=80, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 120), st.integers(2, 120), st.integers(1, 5),
       st.floats(0.0, 0.4), st.booleans(), st.sampled_from([8, 12, 16]))
def test_bounded_tiled_passes_equal_unbounded_and_dense(seed, n1, n2, plies, density, masks,
                                                        tile):
    """Every bounded windowed pass that reaches the goal gives the unbounded pass's path."""
    rng, dense, tiled = _barred_tiled(seed, n1, n2, plies, density, tile)
    w0 = rng.random(n1) < 0.8 if masks else np.ones(n1, bool)
    w1 = rng.random(n2) < 0.8 if masks else np.ones(n2, bool)
    w0[-1] = w1[-1] = True
    want = dp_2d(dense, w0, w1)
    unbounded = dp_tiled(tiled, w0, w1, bounds=[])
    assert unbounded[1] == want[1] and unbounded[2] == want[2]
    low = tiled_lower_bound(tiled)
    assert want[1] < 0 or low <= want[1]  # admissible
    if want[0] is None:
        assert dp_tiled(tiled, w0, w1)[0] is None
        return
    assert np.array_equal(unbounded[0], want[0])
    # the tightest bound that holds the optimum, a looser one, and the default schedule
    for bound in ([want[1]], [want[1] + 7], [low, want[1] + 1], None):
        got = dp_tiled(tiled, w0, w1, bounds=bound)
        assert got[1] == want[1] and np.array_equal(got[0], want[0])
    # the passes that fail stay below the optimum; one below it finds nothing
    passes = []
    assert dp_tiled(tiled, w0, w1, passes=passes)[1] == want[1]
    assert passes[-1][2] == want[1] and all(p[2] == -1 and p[0] < want[1] for p in passes[:-1])
    n1_, n2_ = tiled.shape
    s0, s1 = tile_lower_bound_terms(tiled.stored, tiled.tile, n1_, n2_)
    cost = dp_tiled_windows_kernel(tiled.offsets, tiled.bits, tiled.tile, n1_, n2_, w0, w1,
                                    s0, s1, want[1] - 1, np.empty(8, np.uint8))[0]
    assert cost == -1


def _lower_bound_holds(seed, n1, n2, plies, density, tile, inflate):
    """The bounded pass with the lower-bound terms raised by ``inflate`` steps (0: as built)
    at the optimum as bound: does it still give dp_2d's makespan and path?"""
    _, dense, tiled = _barred_tiled(seed, n1, n2, plies, density, tile)
    w0, w1 = np.ones(n1, bool), np.ones(n2, bool)
    path, makespan, _ = dp_2d(dense, w0, w1)
    if path is None:
        return True
    s0, s1 = tile_lower_bound_terms(tiled.stored, tiled.tile, n1, n2)
    # a wrong bound: every cell's remaining makespan claimed `inflate` steps longer
    s0 = np.maximum(s0, n2 - n1 + inflate) if inflate else s0
    cost, _, lo, hi, base, back = dp_tiled_windows_kernel(
        tiled.offsets, tiled.bits, tiled.tile, n1, n2, w0, w1, s0, s1, makespan,
        np.empty(8, np.uint8))
    if cost != makespan:
        return False
    got = trace_windows_tiled(lo, hi, base, back, n1, n2, cost + 1)
    return bool(np.array_equal(got, path))


def test_wrong_lower_bound_is_caught():
    """The pass is exact with its own lower bound, and fails with one that overestimates."""
    cases = [(seed, 60, 50, 3, 0.25, 8) for seed in range(12)]
    assert all(_lower_bound_holds(*c, inflate=0) for c in cases)
    assert not all(_lower_bound_holds(*c, inflate=3) for c in cases)


def test_lower_bound_sees_the_ply_barriers():
    """With ply barriers the start's lower bound exceeds max(n1, n2) - 1 where one robot's
    ply is much longer than the other's, and never exceeds the optimum."""
    n1, n2, tile = 96, 96, 8
    # ply 0: robot 0 steps 0-15, robot 1 steps 0-63; ply 1 the rest
    bars = [(0, 15, 1, 63), (1, 63, 0, 15)]
    m = np.zeros((n1, n2), bool)
    skip = barrier_tiles((n1, n2), bars, 0, 1, tile)
    tiled = with_barriers((n1, n2), {(0, 1): TiledMatrix.from_dense(m, tile, ~skip)},
                          bars)[(0, 1)]
    dense = with_barriers((n1, n2), {(0, 1): m}, bars)[(0, 1)]
    _, opt, _ = dp_2d(dense, np.ones(n1, bool), np.ones(n2, bool))
    assert n1 - 1 < tiled_lower_bound(tiled) <= opt


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 90), st.integers(2, 90), st.integers(1, 4),
       st.floats(0.0, 0.3), st.sampled_from([8, 12]))
def test_interlocks_of_a_tiled_pair_equal_the_dense_ones(seed, n1, n2, plies, density, tile):
    """Interlock requirements and interlocks read tile by tile equal the dense matrix's."""
    from scheduler.interlocks import compile_interlocks, first_steps, interlock_requirements

    rng, dense, tiled = _barred_tiled(seed, n1, n2, plies, density, tile)
    path = dp_2d(dense, np.ones(n1, bool), np.ones(n2, bool))[0]
    if path is None:  # any monotone path: the requirements do not need a free one
        path = np.stack([np.r_[np.arange(n1), np.full(n2 - 1, n1 - 1)],
                         np.r_[np.zeros(n1 - 1, np.int64), np.arange(n2)]], axis=1)
    fb, fa = first_steps(path, 0, 1, n1), first_steps(path, 1, 0, n2)
    want = interlock_requirements(dense, fb, fa)
    got = interlock_requirements(tiled, fb, fa)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    if dp_2d(dense, np.ones(n1, bool), np.ones(n2, bool))[0] is not None:
        still = [rng.random(n1) < 0.5, rng.random(n2) < 0.5]
        assert compile_interlocks(path, {(0, 1): tiled}, still) == \
            compile_interlocks(path, {(0, 1): dense}, still)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 90), st.integers(2, 90), st.integers(1, 4),
       st.floats(0.0, 0.35), st.sampled_from([8, 12]))
def test_tiled_tie_break_equals_the_dense_one(seed, n1, n2, plies, density, tile):
    """The tie-break on a tiled pair gives dp_2d_tie's path and (T, W, S), and solve() with
    moving masks runs it on tiled pairs (never dense)."""
    from scheduler.tiebreak import dp_2d_tie, dp_tiled_tie

    rng, dense, tiled = _barred_tiled(seed, n1, n2, plies, density, tile)
    w0, w1 = rng.random(n1) < 0.8, rng.random(n2) < 0.8
    w0[-1] = w1[-1] = True
    mv = (rng.random(n1) < 0.6, rng.random(n2) < 0.6)
    plain = dp_2d(dense, w0, w1)
    if plain[0] is None:
        return
    want = dp_2d_tie(dense, w0, w1, *mv, plain[1])
    got = dp_tiled_tie(tiled, w0, w1, *mv, plain[1])
    assert got[1] == want[1] and np.array_equal(got[0], want[0])
    sched = scheduler.solve(CoordinationSpace((n1, n2), {(0, 1): tiled}, (w0, w1)), moving=mv)
    assert (sched.makespan_steps, sched.waits_in_motion, sched.switches) == want[1]
    assert np.array_equal(sched.path, want[0])
