"""Executable coordination: interlocks, interlocked timing, limits, disturbances, export."""

from __future__ import annotations

import types

import numpy as np
import pytest

from jobs.timing import speed_profile
from scheduler import CoordinationSpace, reallike_matrix, solve
from scheduler.interlocks import collisions, compile_interlocks, violations
from sim.execution.export import read_controller_csv, write_controller_csv
from sim.execution.limits import JointLimits, limit_fractions, moving_mask
from sim.execution.run import make_executable, moving_masks
from sim.execution.timing import base_plan, check_collisions, joint_positions, simulate

LIM = JointLimits(np.full(7, 1.0), np.full(7, 1.0), np.full(7, 10.0))


def _program(n_rest_front: int, length_m: float, n_rest_back: int, speed=0.25, accel=0.8):
    """A rest-to-rest rail move (S-curve ramps), other joints still; phase transit."""
    s = speed_profile(length_m, speed, accel)
    x = np.concatenate([np.zeros(n_rest_front), s, np.full(n_rest_back, s[-1])])
    q = np.zeros((len(x), 7))
    q[:, 0] = x
    return types.SimpleNamespace(q=q, phase=np.full(len(x), 4, dtype=np.int8),
                                 joint_names=tuple(f"j{i}" for i in range(7)))


def test_limit_fractions_by_finite_differences():
    """Known answer: x = a t^2 / 2 at 4 ms has acceleration a, jerk 0 inside."""
    t = np.arange(100) * 0.004
    q = np.zeros((100, 7))
    q[:, 3] = 0.5 * 0.5 * t**2
    fr = limit_fractions(q, LIM)
    assert fr["acc"]["fraction"] == pytest.approx(0.5)
    assert fr["acc"]["joint"] == 3
    assert fr["jerk"]["fraction"] == pytest.approx(0.0, abs=1e-6)
    assert fr["vel"]["fraction"] == pytest.approx(0.5 * 0.004 * 98.5)  # the last mean speed


def test_two_crossings_give_a_handful_of_interlocks():
    """Two collision regions crossed: a few interlocks, not one per collision cell, and the
    schedule itself satisfies them."""
    c = np.zeros((200, 180), dtype=bool)
    c[40:70, 0:60] = True    # robot 0 waits for robot 1 here
    c[120:150, 150:180] = True  # robot 1 waits for robot 0 here
    s = solve(c)
    ils = compile_interlocks(s.path, {(0, 1): c})
    assert 1 <= len(ils) <= 6, ils
    assert c.sum() > 1000
    assert violations(s.path.astype(float), ils) == []
    assert {il.waiter for il in ils} == {0, 1}


def _requirements_reference(c, fb, fa):
    """Per-cell numpy reference of ``scheduler.interlocks.interlock_requirements``."""
    ii, jj = np.nonzero(c)
    req_a = np.full(c.shape[0], -1, np.int64)
    req_b = np.full(c.shape[1], -1, np.int64)
    left = jj < fb[ii]
    np.maximum.at(req_a, ii[left], jj[left])
    above = ii < fa[jj]
    np.maximum.at(req_b, jj[above], ii[above])
    return req_a, req_b


def test_interlock_requirements_skip_free_rows_exactly():
    """The pass over the rows with a collision cell gives the per-cell answer (odd widths,
    free rows and free matrices, unaligned and read-only views)."""
    from scheduler.interlocks import first_steps, interlock_requirements

    rng = np.random.default_rng(11)
    for n_a, n_b, density in ((1, 1, 1.0), (7, 3, 0.5), (53, 37, 0.02), (130, 61, 0.001),
                              (64, 64, 0.0)):
        big = rng.random((n_a + 1, n_b + 3)) < density
        for c in (big[:n_a, :n_b].copy(), big[1:, 3:].copy(),
                  np.frombuffer(big.tobytes(), np.bool_, n_a * n_b, offset=1).reshape(n_a, n_b)):
            path = np.array([[0, 0]] + [[i, j] for i, j in zip(
                np.sort(rng.integers(0, n_a, n_a + n_b)),
                np.sort(rng.integers(0, n_b, n_a + n_b)), strict=True)] + [[n_a - 1, n_b - 1]])
            path = np.maximum.accumulate(path, axis=0)
            fb, fa = first_steps(path, 0, 1, n_a), first_steps(path, 1, 0, n_b)
            got = interlock_requirements(c, fb, fa)
            want = _requirements_reference(c, fb, fa)
            assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])


def test_interlocks_keep_random_disturbed_executions_collision_free():
    """Real-like matrices: 200 random disturbances (slowdowns, start delays, pauses) of the
    interlocked execution never put two robots on a collision cell."""
    rng = np.random.default_rng(7)
    for trial in range(3):
        c = reallike_matrix(rng, 400, 380, 0.4)
        s = solve(c)
        ils = compile_interlocks(s.path, {(0, 1): c})
        progs = [_program(0, 0.0, n - 1) for n in c.shape]  # standing still: may pause anywhere
        plans = [base_plan(p.q, p.phase, LIM) for p in progs]
        nominal, _ = simulate(plans, ils)
        assert collisions(nominal, {(0, 1): c}) == []
        for i in range(70):
            sig, _ = simulate(plans, ils, start_delay_ticks=rng.integers(0, 500, 2),
                              slowdowns=rng.uniform(0, 0.3, (2, 10)), slow_len=50,
                              pause_prob=0.05, pause_ticks=40, seed=1000 * trial + i)
            assert check_collisions(sig, {(0, 1): c}) == [], (trial, i)
            assert (sig[-1] == np.array(c.shape) - 1).all()


def test_interlocks_in_three_robots():
    """Three robots: the interlocks of every pair keep disturbed executions collision-free."""
    rng = np.random.default_rng(3)
    from scheduler import reallike_pairs

    pairs = reallike_pairs(rng, (120, 110, 100), {(0, 1): 0.3, (1, 2): 0.3, (0, 2): 0.2})
    space = CoordinationSpace((120, 110, 100), pairs)
    s = solve(space, "astar")
    ils = compile_interlocks(s.path, space.pair_matrices)
    progs = [_program(0, 0.0, n - 1) for n in space.step_counts]
    plans = [base_plan(p.q, p.phase, LIM) for p in progs]
    for i in range(40):
        sig, _ = simulate(plans, ils, start_delay_ticks=rng.integers(0, 200, 3),
                          slowdowns=rng.uniform(0, 0.3, (3, 6)), slow_len=30,
                          pause_prob=0.05, pause_ticks=20, seed=i)
        assert check_collisions(sig, space.pair_matrices) == []


def _yield_case():
    """Robot 1 may leave its start only once robot 0 passed step 100; robot 0 may enter steps
    150..199 only once robot 1 passed 149: robot 0 must yield in the middle of its move."""
    p0 = _program(0, 0.4, 0)
    p1 = _program(0, 0.3, 0)
    n0, n1 = len(p0.q), len(p1.q)
    c = np.zeros((n0, n1), dtype=bool)
    c[0:101, 1:3] = True
    c[150:200, 0:150] = True
    return [p0, p1], c


def test_unavoidable_mid_motion_yield_brakes_within_limits():
    """The tie-break cannot move robot 0's wait to a standstill step; the timing brakes it
    to rest at the hold step and restarts it within the limits, collision-free at 1 ms."""
    progs, c = _yield_case()
    lims = [LIM, LIM]
    masks = moving_masks(progs, lims)
    s = solve(c, moving=masks)
    assert s.waits_in_motion > 0  # unavoidable
    res = make_executable(progs, lims, {(0, 1): c}, s.path)
    assert res.brakes[0], "robot 0 should brake"
    assert res.collisions == ()
    assert res.held_in_motion <= 1  # at most a tick where the brake lands between samples
    for fr in res.fractions:
        for kind in ("vel", "acc", "jerk"):
            assert fr[kind]["fraction"] <= 1.0, (kind, fr)
    # it really brakes mid-course (to rest, or nearly when the partner clears in time)
    v = np.abs(np.diff(res.q[0][:, 0]))
    mid = (res.sigma[1:, 0] > 60) & (res.sigma[1:, 0] < len(progs[0].q) - 60)
    assert v[mid].min() < 0.2 * v.max()
    assert len(res.sigma) - 1 >= s.makespan_steps


def test_moving_mask_marks_rest():
    """Standstill at both ends of a rest-to-rest move, motion in between."""
    p = _program(5, 0.2, 5)
    m = moving_mask(p.q, LIM)
    assert not m[:4].any() and not m[-4:].any() and m[len(m) // 2]


def test_controller_csv_round_trip(tmp_path):
    """The CSV reads back to the same timed trajectory (bit for bit) with its events."""
    progs, c = _yield_case()
    s = solve(c, moving=moving_masks(progs, [LIM, LIM]))
    res = make_executable(progs, [LIM, LIM], {(0, 1): c}, s.path)
    t = np.arange(len(res.sigma)) * 0.004
    for r in range(2):
        path = write_controller_csv(tmp_path / f"robot{r}.csv", r, t, res.sigma[:, r],
                                    res.q[r], progs[r].joint_names, res.interlocks)
        back = read_controller_csv(path)
        assert np.array_equal(back.t, t)
        assert np.array_equal(back.q, res.q[r])
        assert np.array_equal(back.step, res.sigma[:, r])
        assert back.joint_names == progs[r].joint_names
        kinds = [e.split()[0] for ev in back.events for e in ev]
        mine = [il for il in res.interlocks if r in (il.waiter, il.signaller)]
        assert len(kinds) == len(mine)


def _late_partner_case():
    """Robot 0 may enter its steps 150..199 (in the middle of its move) only once robot 1
    passed its step 99; robot 1 stands still, so nominally it passes in time."""
    p0 = _program(0, 0.4, 0)
    p1 = _program(0, 0.0, 400)
    c = np.zeros((len(p0.q), len(p1.q)), dtype=bool)
    c[150:200, 0:100] = True
    return [p0, p1], c


def test_waiter_brakes_within_limits_behind_a_late_partner():
    """Under a disturbance (the partner starts 1.2 s late) the robot that must wait in the
    middle of its move brakes to rest within its limits at the hold step, waits there and
    restarts; without the brake variants the same execution stops in one tick."""
    progs, c = _late_partner_case()
    lims = [LIM, LIM]
    s = solve(c, moving=moving_masks(progs, lims))
    res = make_executable(progs, lims, {(0, 1): c}, s.path)
    assert res.held_in_motion == 0 and res.brakes == ((), ())  # nominally no wait
    (il,) = [x for x in res.interlocks if x.waiter == 0]
    assert [r for r, _ in res.variants] == [0] and res.variants[0][1].hold == il.enter_step - 1
    delay = np.array([0, 300])
    sudden, held = simulate(res.plans, res.interlocks, start_delay_ticks=delay)
    assert held > 0  # the instantaneous stop the variants replace
    sig, held = simulate(res.plans, res.interlocks, start_delay_ticks=delay,
                         brakes=res.variants)
    assert held == 0
    assert check_collisions(sig, {(0, 1): c}) == []
    q0 = joint_positions(progs[0].q, sig[:, 0])
    fr = limit_fractions(q0, LIM)
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for k in ("vel", "acc", "jerk")), fr
    assert limit_fractions(joint_positions(progs[0].q, sudden[:, 0]), LIM)["acc"][
        "fraction"] > 1.5
    # it came to rest on the hold step and waited there for the signal
    at_hold = np.flatnonzero(sig[:, 0] == il.enter_step - 1)
    assert len(at_hold) > 50
    assert sig[at_hold[-1] + 1, 1] >= il.passed_step + 1 - 1e-9
    assert (sig[-1] == np.array(c.shape) - 1).all()


def test_brakes_keep_random_disturbed_executions_collision_free():
    """Random start delays, slowdowns and pauses with the brake variants: collision-free,
    and the waiter never stops in motion in one tick."""
    rng = np.random.default_rng(11)
    progs, c = _late_partner_case()
    lims = [LIM, LIM]
    s = solve(c, moving=moving_masks(progs, lims))
    res = make_executable(progs, lims, {(0, 1): c}, s.path)
    for i in range(40):
        sig, held = simulate(res.plans, res.interlocks, start_delay_ticks=[0, rng.integers(500)],
                             slowdowns=np.c_[np.zeros(8), rng.uniform(0, 0.3, 8)].T,
                             slow_len=50, pause_prob=0.02, pause_ticks=30, seed=i,
                             brakes=res.variants)
        assert check_collisions(sig, {(0, 1): c}) == [], i
        assert held == 0, i
        assert (sig[-1] == np.array(c.shape) - 1).all()


def test_urscript_round_trip_and_brake_branch(tmp_path):
    """The URScript programs read back to the same timed trajectory (bit for bit) with their
    handshakes; the waiter's brake branch is the brake variant, within the limits when it
    replaces the nominal ticks."""
    from sim.execution.urscript import brake_branches, read_urscript, write_urscript

    progs, c = _late_partner_case()
    lims = [LIM, LIM]
    s = solve(c, moving=moving_masks(progs, lims))
    res = make_executable(progs, lims, {(0, 1): c}, s.path)
    for r in range(2):
        still = ~moving_mask(progs[r].q, LIM)
        branches = brake_branches(r, res.sigma[:, r], progs[r].q, still, res.variants,
                                  res.interlocks)
        assert len(branches) == (1 if r == 0 else 0)
        path = write_urscript(tmp_path / f"robot{r}.script", r, res.sigma[:, r], res.q[r],
                              res.interlocks, branches)
        text = path.read_text()
        assert "servoj(q, t=0.004" in text and "e-" not in text
        back = read_urscript(path)
        assert np.array_equal(back.q, res.q[r])
        assert np.array_equal(back.t, np.arange(len(res.q[r])) * 0.004)
        kinds = sorted(e.split()[0] for ev in back.events for e in ev)
        if r == 1:
            assert kinds == ["SIGNAL"] * sum(il.signaller == 1 for il in res.interlocks)
            continue
        (b,) = back.branches
        n, start, meet, bq, _, hold = branches[0]
        assert (b.interlocks, b.tick, b.meet_tick) == (n, start, meet)
        assert np.array_equal(b.q, bq[:-1])
        # the braked program: nominal up to the branch, the brake with a 100-tick wait at
        # rest, then nominal again from where both stand still
        spliced = np.concatenate([res.q[0][:start], bq[:hold], np.repeat(bq[hold:hold + 1],
                                  100, axis=0), bq[hold:-1], res.q[0][meet:]])
        fr = limit_fractions(spliced, LIM)
        assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for k in ("vel", "acc", "jerk")), fr
        assert np.abs(np.diff(bq[hold - 1:hold + 2, 0])).max() < 1e-4  # at rest at the hold


def _shared_hold_case():
    """Robot 0 may enter its steps 150..199 (mid-move) only once robot 1 passed its step 99
    and robot 2 its step 79: two interlocks share robot 0's hold step."""
    p0 = _program(0, 0.4, 0)
    p1 = _program(0, 0.0, 400)
    p2 = _program(0, 0.0, 380)
    n0, n1, n2 = len(p0.q), len(p1.q), len(p2.q)
    c01 = np.zeros((n0, n1), dtype=bool)
    c01[150:200, 0:100] = True
    c02 = np.zeros((n0, n2), dtype=bool)
    c02[150:200, 0:80] = True
    return [p0, p1, p2], {(0, 1): c01, (0, 2): c02, (1, 2): np.zeros((n1, n2), dtype=bool)}


def _run_urscript(text: str, bit_tick: dict[int, int], max_ticks: int = 100_000):
    """A small interpreter of what ``write_urscript`` writes: ``(q (T, 7), the ticks)`` when
    input bit ``n`` becomes set at tick ``bit_tick[n]``. ``fs_tick`` is one tick, ``sync()``
    one tick at the last position; ``if``/``while not`` read the bits at the current tick."""
    from sim.execution.urscript import BIT_READ, TICK_LINE

    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    out: list[list[float]] = []

    def cond(expr: str, tick: int) -> bool:
        return all(tick >= bit_tick.get(int(n), max_ticks) for n in BIT_READ.findall(expr))

    def block(i: int, indent: int, run: bool) -> int:
        """Run (or skip) the lines at ``indent`` from ``i``; the index after the block."""
        while i < len(lines):
            ln = lines[i]
            ind = len(ln) - len(ln.lstrip())
            s = ln.strip()
            if ind < indent:
                return i
            m = TICK_LINE.match(ln)
            if m:
                if run:
                    arm = [float(x) for x in m.group(1).split(",")]
                    out.append([float(m.group(2)), *arm])
                i += 1
            elif s.startswith("while not "):
                while run and not cond(s, len(out)):
                    out.append(out[-1])  # sync(): one tick at rest
                    assert len(out) < max_ticks
                i = block(i + 1, ind + 2, False)
                i += 1  # end
            elif s.startswith("if "):
                take = cond(s, len(out))
                i = block(i + 1, ind + 2, run and take)
                assert lines[i].strip() == "else:"
                i = block(i + 1, ind + 2, run and not take)
                i += 1  # end
            elif s.startswith("def ") and s.endswith("():") and "fs_tick" not in s:
                i = block(i + 1, ind + 2, run)
                i += 1
            elif s.startswith("def fs_tick"):
                i += 4  # def, write_output_float_register, servoj, end
            else:
                i += 1  # write_output_boolean_register, sync(), a call
        return i

    block(0, 0, True)
    return np.array(out)


def test_urscript_brake_branch_waits_for_every_interlock_of_its_hold_step(tmp_path):
    """Two interlocks share robot 0's hold step (passed in motion): the brake branch reads
    both bits and waits for both. With one partner on time and the other late, the program
    (run by a small URScript interpreter) brakes within the limits, waits at rest until
    the late bit too is set, and never passes the hold step before; the round trip stays
    bit for bit."""
    from sim.execution.urscript import brake_branches, read_urscript, write_urscript

    progs, pairs = _shared_hold_case()
    lims = [LIM] * 3
    s = solve(CoordinationSpace(tuple(len(p.q) for p in progs), pairs), "astar",
              moving=moving_masks(progs, lims))
    res = make_executable(progs, lims, pairs, s.path)
    assert res.collisions == () and res.held_in_motion == 0
    shared = [n for n, il in enumerate(res.interlocks) if il.waiter == 0]
    holds = {res.interlocks[n].enter_step - 1 for n in shared}
    assert len(shared) == 2 and len(holds) == 1, res.interlocks
    assert {res.interlocks[n].signaller for n in shared} == {1, 2}
    (hold,) = holds
    still = ~moving_mask(progs[0].q, LIM)
    branches = brake_branches(0, res.sigma[:, 0], progs[0].q, still, res.variants,
                              res.interlocks)
    assert len(branches) == 1 and branches[0][0] == tuple(shared)
    path = write_urscript(tmp_path / "robot0.script", 0, res.sigma[:, 0], res.q[0],
                          res.interlocks, branches)
    text = path.read_text()
    a, b = shared
    both = f"read_input_boolean_register({a}) and read_input_boolean_register({b})"
    assert f"  if {both}:" in text and f"    while not ({both}):" in text
    back = read_urscript(path)
    assert np.array_equal(back.q, res.q[0])
    (br,) = back.branches
    assert br.interlocks == tuple(shared) and np.array_equal(br.q, branches[0][3][:-1])
    # the nominal run: both bits set in time, the executed trajectory itself
    q_on_time = _run_urscript(text, {a: 0, b: 0})
    assert np.array_equal(q_on_time, res.q[0])
    enter_x = progs[0].q[hold + 1, 0]
    for late in (a, b):  # either partner late: the robot brakes and waits for it
        ticks = {a: 0, b: 0, late: 900}
        q = _run_urscript(text, ticks)
        assert len(q) > len(res.q[0]) + 100
        assert (q[:900, 0] < enter_x).all(), late  # not into the enter step early
        assert q[-1, 0] == res.q[0][-1, 0]
        fr = limit_fractions(q, LIM)
        assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for k in ("vel", "acc", "jerk")), fr


def test_two_independent_pairs_are_tie_broken_group_by_group():
    """4 units, two independent pairs: each pair gets its own 2-D tie-break (the whole 4-D
    space is far above the n-robot tie-break's limit, where the plain optimum used to be
    taken, waiting in motion); the optimum is kept, no wait falls in motion, and the
    execution needs no brake, stays collision-free and within the limits."""
    from scheduler.tiebreak import path_cost
    from sim.execution.run import TIE_BREAK_MAX_CELLS_ND, solve_tie_broken

    p0, p1 = _program(60, 0.3, 0), _program(0, 0.3, 60)
    n0, n1 = len(p0.q), len(p1.q)
    c = np.zeros((n0, n1), dtype=bool)
    c[150:200, 0:n1 - 80] = True  # robot 0 may enter 150..199 once robot 1 passed n1 - 81
    progs, lims = [p0, p1, p0, p1], [LIM] * 4
    free = np.zeros((n0, n1), dtype=bool)
    pairs = {(0, 1): c, (2, 3): c, (0, 2): np.zeros((n0, n0), bool), (0, 3): free,
             (1, 2): free.T.copy(), (1, 3): np.zeros((n1, n1), bool)}
    space = CoordinationSpace((n0, n1, n0, n1), pairs)
    assert space.n_cells > TIE_BREAK_MAX_CELLS_ND
    masks = moving_masks(progs, lims)
    plain = solve(space, "astar")
    assert path_cost(plain.path, space.step_counts, masks)[1] > 0  # the plain one does
    s = solve_tie_broken(space, progs, lims, "astar")
    assert s.makespan_steps == plain.makespan_steps
    assert s.waits_in_motion == 0 == path_cost(s.path, space.step_counts, masks)[1]
    assert s.groups == ((0, 1), (2, 3))
    pair = solve(c, moving=masks[:2])
    assert np.array_equal(s.path[:len(pair.path), :2], pair.path)
    res = make_executable(progs, lims, pairs, s.path)
    assert res.collisions == () and res.held_in_motion == 0
    assert res.brakes == ((), (), (), ())
    assert len(res.sigma) - 1 == s.makespan_steps
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for fr in res.fractions
               for k in ("vel", "acc", "jerk"))


def test_three_linked_units_above_the_tie_break_limit_wait_at_standstill():
    """3 units in one group (robot 1 meets robots 0 and 2) above the n-robot tie-break's
    limit: the schedule waits only at standstill (the plain optimum waits in motion), its
    path is collision-free, and its makespan is the plain optimum's or, when that needs
    waits in motion, longer; the execution needs no stop in motion."""
    from scheduler.tiebreak import path_cost
    from sim.execution.run import TIE_BREAK_MAX_CELLS_ND, solve_tie_broken

    p0, p1, p2 = _program(60, 0.3, 0), _program(0, 0.3, 60), _program(60, 0.3, 0)
    n0, n1, n2 = len(p0.q), len(p1.q), len(p2.q)
    c01 = np.zeros((n0, n1), dtype=bool)
    c01[150:200, 0:n1 - 80] = True  # robot 0 may enter 150..199 once robot 1 passed n1 - 81
    c12 = np.zeros((n1, n2), dtype=bool)
    c12[0:n1 - 120, 170:210] = True  # robot 2 may enter 170..209 once robot 1 passed n1 - 121
    pairs = {(0, 1): c01, (1, 2): c12, (0, 2): np.zeros((n0, n2), bool)}
    progs, lims = [p0, p1, p2], [LIM] * 3
    space = CoordinationSpace((n0, n1, n2), pairs)
    assert space.n_cells > TIE_BREAK_MAX_CELLS_ND
    masks = moving_masks(progs, lims)
    plain = solve(space, "astar")
    assert path_cost(plain.path, space.step_counts, masks)[1] > 0  # the plain one does
    s = solve_tie_broken(space, progs, lims, "astar")
    assert s.feasible and s.makespan_steps >= plain.makespan_steps
    assert s.waits_in_motion == 0 == path_cost(s.path, space.step_counts, masks)[1]
    assert s.algo.startswith("astar waits at standstill")
    res = make_executable(progs, lims, pairs, s.path)
    assert res.collisions == () and res.held_in_motion == 0
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for fr in res.fractions
               for k in ("vel", "acc", "jerk"))


def test_urscript_numbers_from_repr_are_numpy_positional():
    """The URScript writer's numbers, made from each value's ``repr`` once, are exactly
    ``numpy.format_float_positional(unique=True)`` (the shortest digits), exponents too."""
    from sim.execution.urscript import format_number, positional

    rng = np.random.default_rng(5)
    xs = np.concatenate([rng.standard_normal(3000) * 10.0 ** rng.integers(-12, 8, 3000),
                         [0.0, -0.0, 1.0, -2.0, 1e-5, 1e16, 123456789012345678.0, 0.004 * 3]])
    for x in xs.tolist():
        assert positional(repr(x)) == format_number(x), x
        assert float(positional(repr(x))) == x


def test_review_exits_4_on_a_limit_violation_the_timing_added(tmp_path, capsys):
    """`sim review` reports the executed motion's limit violations from schedule.json: one
    the timing added is a violation (exit 4), one inherited from the program is not."""
    import json

    from sim import rundir
    from sim.cli import main
    from sim.recording.demo import write_demo_run

    run = write_demo_run(tmp_path / "demo", n_steps=(30, 26))
    sched = json.loads((run / "schedule.json").read_text())
    added = {"robot": 0, "kind": "jerk", "fraction": 1.7, "joint": 2, "tick": 12,
             "inherited": False}
    inherited = dict(added, robot=1, fraction=1.2, inherited=True)
    sched.update({"executable_makespan_s": sched["makespan_steps"] * 0.004,
                  "executable_makespan_steps": sched["makespan_steps"], "interlocks": 1,
                  "limit_fractions": {"vel": 0.5, "acc": 0.5, "jerk": 1.7},
                  "limit_violations": [inherited, added], "executed_collisions": 0})
    rundir.write_json(run, rundir.SCHEDULE, sched)
    if "files_sha256" in json.loads((run / "manifest.json").read_text()):
        rundir.update_digests(run, (rundir.SCHEDULE,))
    rrd = tmp_path / "scheduled.rrd"
    assert main(["record", str(run), "--out", str(rrd), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["review", str(rrd), "--json"]) == 4
    review = json.loads(capsys.readouterr().out)
    assert review["executable"]["limit_fractions"]["jerk"] == 1.7
    assert [v["limit"] for v in review["violations"] if v.get("limit")] == [added]


def _early_release_case():
    """3 units in a row, a hand-made collision-free schedule: robot 1 waits at rest (step 59)
    until robot 0 passed 300; robot 2 waits at rest too (step 59) and starts again while
    robot 1 still waits (robot 0 alone moves on in that tick), timed to meet "robot 2 enters
    150 once robot 1 passed 145" without waiting: a hold in the middle of robot 2's start
    ramp. Robot 1 stands on its step long before that tick, so a release tied to robot 1
    lets robot 2 go at once, and it then meets the hold in motion."""
    p0, p1, p2 = _program(0, 0.6, 100), _program(60, 0.4, 60), _program(60, 0.4, 60)
    n0, n1, n2 = len(p0.q), len(p1.q), len(p2.q)
    c01 = np.zeros((n0, n1), dtype=bool)
    c01[0:301, 60:80] = True  # robot 1 may leave its rest once robot 0 passed 300
    c12 = np.zeros((n1, n2), dtype=bool)
    c12[0:146, 150:170] = True  # robot 2 may enter 150..169 once robot 1 passed 145
    pairs = {(0, 1): c01, (0, 2): np.zeros((n0, n2), bool), (1, 2): c12}
    t = np.arange(301 + n1 - 60)
    path = np.stack([np.minimum(t, n0 - 1),
                     np.where(t < 301, np.minimum(t, 59), np.minimum(t - 241, n1 - 1)),
                     np.where(t < 297, np.minimum(t, 59), np.minimum(t - 237, n2 - 1))], axis=1)
    return [p0, p1, p2], pairs, path


def test_standstill_wait_released_at_the_schedules_tick_in_three_units():
    """A standstill wait that its partner's position would release early, before a tight hold
    in motion: the interlocks release it in the schedule's own tick (by the robot that moves
    on then), so the nominal execution is the schedule, no robot stops in motion, every limit
    holds by finite differences of the executed trajectory, and disturbed runs stay
    collision-free without a stop in one tick."""
    from scheduler.interlocks import collisions as grid_collisions

    progs, pairs, path = _early_release_case()
    assert grid_collisions(path.astype(float), pairs) == []
    d = np.diff(path, axis=0)
    e = 296  # robot 2 starts again while robot 1 still waits: only robot 0 moves on
    assert d[e - 1, 2] == 0 and d[e].tolist() == [1, 0, 1] and d[e - 1:e + 1, 1].sum() == 0
    res = make_executable(progs, [LIM] * 3, pairs, path)
    # robot 2's wait is released by robot 0 (the robot that moves on in that tick), not by
    # its partner robot 1, which stands on its step from tick 59 on
    assert (2, 60, 0, e) in res.interlocks
    assert res.held_in_motion == 0 and res.brakes == ((), (), ())
    assert res.collisions == ()
    assert np.array_equal(res.sigma, path.astype(float))  # the schedule's own timing
    for r, (prog, q) in enumerate(zip(progs, res.q, strict=True)):
        assert np.array_equal(q, joint_positions(prog.q, path[:, r]))
        fr = limit_fractions(q, LIM)  # finite differences at 4 ms
        assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for k in ("vel", "acc", "jerk")), fr
    rng = np.random.default_rng(5)
    for i in range(30):
        sig, held = simulate(res.plans, res.interlocks, start_delay_ticks=rng.integers(0, 300, 3),
                             slowdowns=rng.uniform(0, 0.3, (3, 10)), slow_len=100,
                             pause_prob=0.01, pause_ticks=100, seed=i, brakes=res.variants)
        assert check_collisions(sig, pairs) == [], i
        assert held == 0, i
        assert (sig[-1] == np.array([len(p.q) for p in progs]) - 1).all()


def test_restart_no_partner_times_is_aligned_to_a_move_one_does():
    """Robot 0 starts again one tick after robot 1 arrived at the step it waits on, in a move
    where robot 1 stands still: no interlock on robot 1's steps tells that move from the one
    before, so the raw schedule executes a tick early (both robots). ``align_restarts``
    moves the restart one tick earlier (collision-free, same ends, no longer), and the
    nominal execution is then exactly the aligned schedule."""
    from scheduler.interlocks import (
        align_restarts,
        unaccompanied_restarts,
    )
    from scheduler.interlocks import collisions as grid_collisions

    pa, pb = _program(60, 0.4, 60), _program(0, 0.0, 299)
    na, nb, h = len(pa.q), len(pb.q), 100
    c = np.zeros((na, nb), dtype=bool)
    c[60:80, 0:h] = True  # robot 0 may leave its rest once robot 1 reached h
    c[0:71, h + 1:h + 20] = True  # robot 1 may go on from h once robot 0 passed 70
    t = np.arange(h + 1 + na - 60)
    path = np.stack([np.where(t <= h, np.minimum(t, 59), np.minimum(t - h + 59, na - 1)),
                     np.where(t <= h + 11, np.minimum(t, h), np.minimum(t - 11, nb - 1))],
                    axis=1)
    pairs = {(0, 1): c}
    progs, lims = [pa, pb], [LIM, LIM]
    still = [~m for m in moving_masks(progs, lims)]
    assert grid_collisions(path.astype(float), pairs) == []
    assert unaccompanied_restarts(path, pairs, still) == [(0, h)]
    raw, _ = simulate([base_plan(p.q, p.phase, LIM) for p in progs],
                      compile_interlocks(path, pairs, still))
    assert not (len(raw) == len(path) and np.array_equal(raw, path.astype(float)))
    aligned = align_restarts(path, pairs, still)
    assert grid_collisions(aligned.astype(float), pairs) == []
    assert (aligned[-1] == path[-1]).all() and len(aligned) <= len(path)
    assert unaccompanied_restarts(aligned, pairs, still) == []
    assert aligned[h, 0] == 60 and path[h, 0] == 59  # one tick earlier
    res = make_executable(progs, lims, pairs, path)
    assert np.array_equal(res.sigma, aligned.astype(float))
    assert res.held_in_motion == 0 and res.collisions == ()
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for fr in res.fractions
               for k in ("vel", "acc", "jerk"))
    assert np.array_equal(align_restarts(aligned, pairs, still), aligned)  # a fixed point


def test_four_linked_units_wait_released_two_partners_away():
    """4 units in a row (0-1-2-3), a hand-made schedule: robots 1 and 2 wait at rest for the
    robot before them, robot 3 waits at rest too and starts again while both still wait
    (only robot 0 moves on), timed to meet "robot 3 enters 150 once robot 2 passed 135"
    without waiting. Its wait is released by robot 0, two partners away; the nominal
    execution is the schedule, within the limits, no stop in motion."""
    p0 = _program(0, 0.6, 100)
    p1, p2, p3 = (_program(60, 0.4, 60) for _ in range(3))
    n0, n = len(p0.q), len(p1.q)
    c01 = np.zeros((n0, n), dtype=bool)
    c01[0:301, 60:80] = True  # robot 1 may leave its rest once robot 0 passed 300
    c12 = np.zeros((n, n), dtype=bool)
    c12[0:71, 60:80] = True  # robot 2 may leave its rest once robot 1 passed 70
    c23 = np.zeros((n, n), dtype=bool)
    c23[0:136, 150:170] = True  # robot 3 may enter 150..169 once robot 2 passed 135
    free0, free = np.zeros((n0, n), dtype=bool), np.zeros((n, n), dtype=bool)
    pairs = {(0, 1): c01, (0, 2): free0, (0, 3): free0, (1, 2): c12, (1, 3): free,
             (2, 3): c23}
    t = np.arange(312 + n - 60)

    def waits_then_goes(enter_tick):  # at rest on 59 until it enters 60 at enter_tick
        return np.where(t < enter_tick, np.minimum(t, 59), np.minimum(t - enter_tick + 60, n - 1))

    path = np.stack([np.minimum(t, n0 - 1), waits_then_goes(301), waits_then_goes(312),
                     waits_then_goes(298)], axis=1)
    from scheduler.interlocks import collisions as grid_collisions

    assert grid_collisions(path.astype(float), pairs) == []
    assert np.diff(path, axis=0)[297].tolist() == [1, 0, 0, 1]  # robot 3 goes on alone
    res = make_executable([p0, p1, p2, p3], [LIM] * 4, pairs, path)
    assert (3, 60, 0, 297) in res.interlocks
    assert np.array_equal(res.sigma, path.astype(float))
    assert res.held_in_motion == 0 and res.collisions == ()
    assert all(fr[k]["fraction"] <= 1.0 + 1e-6 for fr in res.fractions
               for k in ("vel", "acc", "jerk"))
