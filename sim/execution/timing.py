"""From a schedule to one timed trajectory per robot at 4 ms, run the way a cell runs it.

Each robot gets a *plan*: its own program as a monotone path parameter ``sigma(tau)`` (program
steps, fractional between samples) over plan ticks ``tau`` of 4 ms. By default ``sigma = tau``
(the program at its planned speed); two things change that:

- rest-to-rest segments outside layup whose own samples exceed a joint limit (finite
  differences at 4 ms) are slowed by one constant factor (velocity scales by c, acceleration
  by c^2, jerk by c^3), so that they come within the limits; layup keeps its planned speed;
- where the schedule makes a robot yield in the middle of a motion, the plan brakes to rest
  at the hold step and restarts: a jerk-limited profile of the path parameter (Ruckig),
  with the parameter's limits taken from the joints' limits over the braking window.

The executed motion is then the interlocked execution of the plans (``simulate``): every
robot advances along its plan as fast as it may and holds where an interlock
(``scheduler.interlocks``) is not yet released. A robot holding at a step where its plan is
not at rest is a yield mid-motion: the plan gets a brake-and-restart there and the execution
is simulated again, until no robot holds in motion. Joint positions are the program's
samples at integer ``sigma`` and a C2 cubic spline of them in between.

Because the interlocks keep every pair's occupied steps (``floor(sigma)``) off the collision
cells under any timing, the executed trajectories are collision-free by construction; they
are re-checked against the matrices at every 4 ms tick and at 1 ms in between.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numba
import numpy as np

from robots.errors import FibreSimError

from .limits import DT_S, JointLimits, derivatives, limit_fractions, moving_mask

LAYUP = 2  # jobs.PHASES.index("layup")


class ExecutionError(FibreSimError):
    """The interlocked execution cannot be completed (exit status 2)."""


class RobotPlan(NamedTuple):
    """``sigma (L,)``: program step reached at each plan tick (non-decreasing, from 0 to
    ``n - 1``); ``at_rest (L,)``: the plan may hold at that tick (the program is at rest or
    the plan has braked there); ``slowed`` segments ``[(first_step, last_step, factor)]``;
    ``brakes``: hold steps where the plan brakes to rest."""

    sigma: np.ndarray
    at_rest: np.ndarray
    slowed: tuple
    brakes: tuple


class Executed(NamedTuple):
    """The interlocked execution: ``sigma (T, k)`` program steps per tick (4 ms), the
    ticks each robot held, and per-robot plans."""

    sigma: np.ndarray
    plans: tuple
    held_in_motion: int
    iterations: int


# ------------------------------------------------------------------------------ plans
def rest_segments(standstill: np.ndarray) -> list[tuple[int, int]]:
    """Maximal ``[first, last]`` step ranges between standstill steps (both ends included)."""
    still = np.flatnonzero(standstill)
    n = len(standstill)
    ends = sorted(set([0, n - 1, *still.tolist()]))
    return [(a, b) for a, b in zip(ends[:-1], ends[1:], strict=True) if b > a + 1
            or (b == a + 1 and not (standstill[a] and standstill[b]))]


def _segment_scale(q: np.ndarray, limits: JointLimits, a: int, b: int) -> float:
    """Constant time scale c <= 1 that brings the segment's samples within the limits."""
    lo, hi = max(0, a - 3), min(len(q), b + 4)
    fr = limit_fractions(q[lo:hi], limits)
    c = min(1.0, 1.0 / max(fr["vel"]["fraction"], 1e-12),
            1.0 / np.sqrt(max(fr["acc"]["fraction"], 1e-12)),
            1.0 / np.cbrt(max(fr["jerk"]["fraction"], 1e-12)))
    return float(c)


def base_plan(q: np.ndarray, phase: np.ndarray, limits: JointLimits, margin: float = 0.995,
              slow_over_limit: bool = False) -> RobotPlan:
    """The program at its planned speed; with ``slow_over_limit``, rest-to-rest segments
    outside layup whose own samples exceed a limit are slowed by one factor each (``margin``
    below the factor that just fits). Off by default: slowing one robot changes the relative
    timing the schedule was made for, so its partners then meet it elsewhere."""
    n = len(q)
    standstill = ~moving_mask(q, limits)
    rate = np.ones(max(n - 1, 0))
    slowed = []
    for a, b in rest_segments(standstill) if slow_over_limit else []:
        if (phase[a:b + 1] == LAYUP).any():
            continue
        c = _segment_scale(q, limits, a, b)
        if c < 1.0:
            c *= margin
            rate[a:b] = c
            slowed.append((a, b, round(c, 4)))
    sigma = _integrate(rate, n)
    at_rest = standstill[np.clip(np.round(sigma).astype(np.int64), 0, n - 1)] & (
        np.abs(sigma - np.round(sigma)) < 1e-9)
    return RobotPlan(sigma, at_rest, tuple(slowed), ())


def _integrate(rate: np.ndarray, n: int) -> np.ndarray:
    """Plan ticks from per-step rates (steps per tick): sigma at every tick, ending at n-1."""
    if n <= 1:
        return np.zeros(1)
    # time at each integer step, then sigma at integer ticks by interpolation
    t_step = np.concatenate([[0.0], np.cumsum(1.0 / rate)])
    ticks = np.arange(int(np.ceil(t_step[-1] - 1e-9)) + 1, dtype=np.float64)
    sigma = np.interp(ticks, t_step, np.arange(n, dtype=np.float64))
    sigma[-1] = n - 1
    return sigma


def _sigma_limits(q: np.ndarray, limits: JointLimits, lo: int, hi: int) -> tuple[float, float]:
    """Acceleration [steps/s^2] and jerk [steps/s^3] limits of the path parameter over
    steps ``lo..hi``, leaving half of each joint's budget to the path's own curvature."""
    seg = q[max(lo, 0):min(hi + 2, len(q))]
    dq = np.abs(np.diff(seg, axis=0)).max(axis=0) + 1e-12  # rad (m) per step
    acc = 0.5 * float(np.min(limits.acc / dq))
    jerk = 0.3 * float(np.min(limits.jerk / dq))
    return acc, jerk


def _brake(v0: float, acc: float, jerk: float):
    """Ruckig velocity-control braking from ``v0`` steps/tick to rest: ``(position(t) in
    steps for t in seconds, duration s, distance steps)``."""
    import ruckig

    otg = ruckig.Ruckig(1)
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position = [0.0]
    inp.current_velocity = [v0 / DT_S]
    inp.current_acceleration = [0.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [v0 / DT_S * 1.0001 + 1e-9]
    inp.max_acceleration = [acc]
    inp.max_jerk = [jerk]
    traj = ruckig.Trajectory(1)
    otg.calculate(inp, traj)
    dur = float(traj.duration)
    dist = float(traj.at_time(dur)[0][0])

    def pos(t: float) -> float:
        return float(traj.at_time(min(max(t, 0.0), dur))[0][0])

    return pos, dur, dist


def _sigma_at(sig: np.ndarray, tau: float) -> float:
    """The plan's progress at fractional plan time ``tau`` (linear between ticks)."""
    return float(np.interp(tau, np.arange(len(sig), dtype=np.float64), sig))


def _tau_at(sig: np.ndarray, value: float) -> float:
    """The first fractional plan time at which the plan reaches ``value``."""
    i = int(np.searchsorted(sig, value, side="left"))
    if i <= 0:
        return 0.0
    if i >= len(sig):
        return float(len(sig) - 1)
    a, b = sig[i - 1], sig[i]
    return float(i - 1 + (value - a) / (b - a)) if b > a else float(i)


class BrakeVariant(NamedTuple):
    """A plan with a brake to rest at ``hold`` and a restart, seen from the plan it was made
    from: it equals that plan up to plan time ``tau_start`` (the latest braking point), is at
    rest at its tick ``rest_tick``, and from its tick ``join_tick`` on it is that plan
    delayed by ``shift`` ticks (fractional)."""

    plan: RobotPlan
    hold: int
    tau_start: float
    rest_tick: int
    join_tick: int
    shift: float


def brake_variant(plan: RobotPlan, q: np.ndarray, limits: JointLimits,
                  hold: int) -> BrakeVariant:
    """The plan with a jerk-limited brake to rest exactly at step ``hold`` and a restart
    from it (the braking profile reversed in time), both on the path parameter, then the
    rest of the plan shifted in time."""
    sig = plan.sigma
    tau_h = _tau_at(sig, hold)
    v0 = max(_sigma_at(sig, tau_h) - _sigma_at(sig, tau_h - 1.0), 1e-3)
    acc, jerk = _sigma_limits(q, limits, hold - int(80 * v0) - 2, hold + int(80 * v0) + 2)
    # the path's own curvature adds to the parameter's acceleration and jerk: measure the
    # braked joints (finite differences, as everywhere) and brake more gently until they
    # are within the limits (or no worse than the plan itself there)
    standstill = ~moving_mask(q, limits)
    for _ in range(8):
        variant = _braked(plan, q, limits, hold, v0, acc, jerk, standstill)
        lo = max(int(np.floor(variant.tau_start)) - 4, 0)
        hi = variant.join_tick + 5
        worst = _window_fraction(q, variant.plan.sigma[lo:hi], limits)
        own = _window_fraction(q, sig[lo:min(hi, len(sig))], limits)
        if worst <= max(1.0, own) + 1e-9:
            break
        acc, jerk = acc * 0.8, jerk * 0.7
    return variant


def _window_fraction(q: np.ndarray, sigma: np.ndarray, limits: JointLimits) -> float:
    """Largest limit fraction (velocity, acceleration, jerk) of ``q`` followed along
    ``sigma``."""
    if len(sigma) < 2:
        return 0.0
    lo = max(int(np.floor(sigma.min())) - 3, 0)
    hi = min(int(np.ceil(sigma.max())) + 4, len(q))
    fr = limit_fractions(joint_positions(q[lo:hi], sigma - lo), limits)
    return max(v["fraction"] for v in fr.values())


def _braked(plan: RobotPlan, q: np.ndarray, limits: JointLimits, hold: int, v0: float,
            acc: float, jerk: float, standstill: np.ndarray | None = None) -> BrakeVariant:
    """:func:`brake_variant` with the path parameter's acceleration and jerk limits
    (``standstill``: ``~moving_mask(q, limits)`` when the caller has it)."""
    sig = plan.sigma
    n = len(q)
    pos, dur, dist = _brake(v0, acc, jerk)
    dist = min(dist, float(hold))
    scale = dist / max(pos(dur), 1e-12)
    dur_t = dur / DT_S
    tau_s = _tau_at(sig, hold - dist)  # the brake starts here (fractional plan time)
    tau_e = _tau_at(sig, min(hold + dist, n - 1.0))
    new = list(sig[:int(np.floor(tau_s)) + 1])
    k = int(np.floor(tau_s)) + 1
    while k - tau_s < dur_t:
        new.append(hold - dist + scale * pos((k - tau_s) * DT_S))
        k += 1
    new.append(float(hold))
    rest_tick = len(new) - 1
    # the restart begins a fraction of a tick late (at rest: harmless) so that the plan it
    # returns to is sampled at its own ticks (program samples, not the spline between them)
    frac = (tau_e - dur_t) % 1.0
    j = 1
    while j - frac < dur_t:  # the restart: the braking profile reversed in time
        new.append(hold + dist - scale * pos(dur - (j - frac) * DT_S))
        j += 1
    join = rest_tick + j
    # then the plan itself, delayed: sampled at its plan times tau_e + (u - dur_t), all at
    # once (one interpolation, not one per tick: that made each brake O(L^2))
    last = len(sig) - 1
    count = max(int(np.ceil(last - (tau_e + ((j - frac) - dur_t)))) + 2, 1)
    u = np.arange(j, j + count, dtype=np.float64) - frac
    tau = np.round(tau_e + (u - dur_t), 9)
    tau = tau[:int(np.searchsorted(tau >= last, True))]  # up to the first at the plan's end
    new.extend(np.interp(tau, np.arange(len(sig), dtype=np.float64), sig).tolist())
    new.append(float(sig[-1]))
    out = np.minimum(np.maximum.accumulate(np.array(new)), n - 1.0)
    if standstill is None:
        standstill = ~moving_mask(q, limits)
    ints = np.abs(out - np.round(out)) < 1e-9
    at_rest = np.zeros(len(out), dtype=bool)
    at_rest[ints] = standstill[np.round(out[ints]).astype(np.int64)]
    at_rest[rest_tick] = True
    braked = RobotPlan(out, at_rest, plan.slowed, (*plan.brakes, int(hold)))
    return BrakeVariant(braked, int(hold), float(tau_s), int(rest_tick), int(join),
                        float(np.round(rest_tick + frac + dur_t - tau_e, 9)))


def add_brake(plan: RobotPlan, q: np.ndarray, limits: JointLimits, hold: int) -> RobotPlan:
    """The plan of :func:`brake_variant`: braked to rest at step ``hold``, restarted."""
    return brake_variant(plan, q, limits, hold).plan


def at_rest_on(plan: RobotPlan, step: int) -> bool:
    """Whether the plan passes program step ``step`` at rest (so it may hold there)."""
    i = int(np.searchsorted(plan.sigma, step - 1e-9))
    return bool(i < len(plan.sigma) and abs(plan.sigma[i] - step) < 1e-9 and plan.at_rest[i])


def interlock_brakes(plans: Sequence[RobotPlan], programs_q: Sequence[np.ndarray],
                     limits: Sequence[JointLimits], interlocks) -> list[BrakeVariant | None]:
    """Per robot and hold step of its interlocks, the brake it takes when its partner's
    signal is not given at the latest braking point: ``[(robot, variant)]`` for the hold
    steps the plan passes in motion (a hold at rest needs none)."""
    out = []
    for r, plan in enumerate(plans):
        holds = sorted({il.enter_step - 1 for il in interlocks if il.waiter == r})
        for hold in holds:
            if hold <= 0 or hold >= len(programs_q[r]) - 1 or at_rest_on(plan, hold):
                continue
            out.append((r, brake_variant(plan, programs_q[r], limits[r], hold)))
    return out


# ------------------------------------------------------------------------------ execution
@numba.njit(cache=True, nogil=True, inline="always")
def _plan_sigma(plans, base, L, tau):  # pragma: no cover - compiled
    i0 = int(tau)
    if i0 + 1 >= L:
        return plans[base + L - 1]
    f = tau - i0
    return (1.0 - f) * plans[base + i0] + f * plans[base + i0 + 1]


@numba.njit(cache=True, nogil=True, inline="always")
def _tau_of(plans, base, L, tau0, value):  # pragma: no cover - compiled
    """First plan time >= tau0 where the plan reaches ``value`` (it never passes it)."""
    lo = int(tau0)
    while lo + 1 < L and plans[base + lo + 1] <= value + 1e-12:
        lo += 1
    if plans[base + lo] < value - 1e-12 and lo + 1 < L:
        a = plans[base + lo]
        b = plans[base + lo + 1]
        return lo + (value - a) / (b - a)
    return float(lo)


@numba.njit(cache=True, nogil=True, inline="always")
def _resting(at_rest, base, L, tau):  # pragma: no cover - compiled
    """The plan is at rest at plan time ``tau``: at its tick, or (a slowed robot between
    ticks) next to a tick at rest, where the program moves less than a standstill step
    (``moving_mask``: both steps next to a standstill step are that slow)."""
    ti = int(tau)
    if at_rest[base + ti]:
        return True
    return tau != ti and ti + 1 < L and at_rest[base + ti + 1]


@numba.njit(cache=True, nogil=True)
def _signals_given(r, hold, sig, il_waiter, il_enter, il_sig, il_passed):  # pragma: no cover
    """Whether every interlock of waiter ``r`` at hold step ``hold`` has its signal."""
    for q in range(il_waiter.shape[0]):
        if il_waiter[q] == r and il_enter[q] == hold + 1 and sig[il_sig[q]] < il_passed[q] + 1:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def _simulate(plans, plan_off, plan_len, at_rest, il_waiter, il_enter, il_sig, il_passed,
              var_robot, var_hold, var_off, var_len, var_tau_s, var_rest, var_join, var_shift,
              cover_off, cover,
              start_delay, slow_seg, slow_len, pause_prob, pause_ticks, seed,
              max_ticks):  # pragma: no cover - compiled
    """Interlocked execution, tick by tick. Returns (sigma (T, k), held-in-motion ticks).

    Each tick every robot proposes to advance its plan time by ``1 - slowdown`` (the
    slowdown of its current segment of ``slow_len`` plan ticks). A robot that reaches the
    latest braking point of one of its interlocks' hold steps (a brake variant ``v``) while
    a signal it needs there is not given brakes: it follows the variant (a jerk-limited
    brake to rest at the hold step), stays at rest there until the signals come, restarts,
    and returns to its plan, delayed. A proposal that still crosses an interlock's enter
    step while the signaller's position at the end of the tick stays below ``passed + 1``
    is cut back to ``enter - 1`` (a hold in motion, counted, where no brake was possible).
    The cuts are repeated until no robot changes (positions only decrease, so this ends; it
    lets robots that the schedule moves together move together). At a tick where its plan
    is at rest a robot pauses with ``pause_prob`` for up to ``pause_ticks`` ticks.
    """
    k = plan_len.shape[0]
    nv = var_robot.shape[0]
    np.random.seed(seed)
    out = np.zeros((max_ticks, k))
    tau = np.zeros(k)
    sig = np.zeros(k)
    ntau = np.zeros(k)
    nsig = np.zeros(k)
    mode = np.full(k, -1, dtype=np.int64)  # -1: the plan itself; v >= 0: brake variant v
    cur_off = plan_off.copy()
    cur_len = plan_len.copy()
    pause_left = np.zeros(k, dtype=np.int64)
    held_moving = 0
    T = 0
    for n in range(max_ticks):
        all_done = True
        for r in range(k):
            L = cur_len[r]
            ntau[r] = tau[r]
            nsig[r] = sig[r]
            if tau[r] < L - 1:
                all_done = False
            else:
                continue
            if n < start_delay[r]:
                continue
            if pause_left[r] > 0:
                pause_left[r] -= 1
                continue
            if pause_prob > 0 and _resting(at_rest, cur_off[r], cur_len[r], tau[r]):
                if np.random.random() < pause_prob:
                    pause_left[r] = np.random.randint(1, pause_ticks + 1)
                    continue
            # the segment's slowdown is that of the plan's own time (a variant's delayed)
            base_tau = tau[r] if mode[r] < 0 else max(tau[r] - var_shift[mode[r]], 0.0)
            seg = int(base_tau) // slow_len
            rate = 1.0 - slow_seg[r, min(seg, slow_seg.shape[1] - 1)]
            step = min(tau[r] + rate, L - 1.0)
            if mode[r] < 0:
                for v in range(nv):
                    if (var_robot[v] == r and tau[r] <= var_tau_s[v] < step
                            and not _signals_given(r, var_hold[v], sig, il_waiter, il_enter,
                                                   il_sig, il_passed)):
                        mode[r] = v  # brake: the variant equals the plan up to tau_s
                        cur_off[r] = var_off[v]
                        cur_len[r] = var_len[v]
                        break
            else:
                m = mode[r]
                rest = float(var_rest[m])
                if tau[r] <= rest < step + 1e-12:
                    # at rest on the hold step until the signals come: its own and those of
                    # the holds whose braking points the restart passes
                    for c in range(cover_off[m], cover_off[m + 1]):
                        if not _signals_given(r, cover[c], sig, il_waiter, il_enter, il_sig,
                                              il_passed):
                            step = rest
                            break
            ntau[r] = step
            nsig[r] = max(sig[r], _plan_sigma(plans, cur_off[r], cur_len[r], step))
        if all_done:
            break
        changed = True
        while changed:
            changed = False
            for q in range(il_waiter.shape[0]):
                r = il_waiter[q]
                e = il_enter[q]
                b = il_sig[q]
                need = il_passed[q] + 1.0
                if not (sig[r] < e <= nsig[r] + 1e-9):
                    continue
                if nsig[b] < need:  # no signal this tick: hold at enter - 1
                    limit = max(e - 1.0, sig[r])
                elif sig[b] < need:
                    # the signal comes within the tick, at fraction lb of it (both move
                    # linearly): cross the enter step no earlier than that
                    lb = (need - sig[b]) / (nsig[b] - sig[b])
                    la = (e - sig[r]) / (nsig[r] - sig[r])
                    if la >= lb - 1e-12:
                        continue
                    limit = sig[r] + (e - sig[r]) / lb
                else:
                    continue
                if limit < nsig[r] - 1e-12:
                    ntau[r] = max(tau[r], _tau_of(plans, cur_off[r], cur_len[r], tau[r],
                                                  limit))
                    nsig[r] = limit
                    changed = True
        for r in range(k):
            if ntau[r] == tau[r] and tau[r] < cur_len[r] - 1 and n >= start_delay[r]:
                if not _resting(at_rest, cur_off[r], cur_len[r], tau[r]) and pause_left[r] == 0:
                    held_moving += 1
            tau[r] = ntau[r]
            sig[r] = nsig[r]
            m = mode[r]
            if m >= 0 and tau[r] >= var_join[m]:  # restarted: back on the plan, delayed
                tau[r] = min(max(tau[r] - var_shift[m], 0.0), plan_len[r] - 1.0)
                mode[r] = -1
                cur_off[r] = plan_off[r]
                cur_len[r] = plan_len[r]
        out[n] = sig
        T = n + 1
    return out[:T], held_moving


def _pack_plans(plans: Sequence[RobotPlan], variants=()):
    """Plans and brake variants in one array: ``(sigma, at_rest, plan offsets, lengths,
    variant arrays)``."""
    seqs = [p.sigma for p in plans] + [v.plan.sigma for _, v in variants]
    rests = [p.at_rest for p in plans] + [v.plan.at_rest for _, v in variants]
    lens = np.array([len(x) for x in seqs], dtype=np.int64)
    off = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
    sig = np.concatenate(seqs).astype(np.float64)
    rest = np.concatenate(rests).astype(np.bool_)
    k = len(plans)
    # per variant, the holds it waits for at rest: its own, and every hold of the same robot
    # whose braking point lies between its own and where the restart is back on the plan
    covers = []
    for r, v in variants:
        back_on = v.join_tick - v.shift
        covers.append([v.hold] + [w.hold for r2, w in variants if r2 == r and w is not v
                                  and v.tau_start <= w.tau_start <= back_on])
    cover_off = np.concatenate([[0], np.cumsum([len(c) for c in covers])]).astype(np.int64)
    var = (np.array([r for r, _ in variants], dtype=np.int64),
           np.array([v.hold for _, v in variants], dtype=np.int64),
           off[k:].copy(), lens[k:].copy(),
           np.array([v.tau_start for _, v in variants], dtype=np.float64),
           np.array([v.rest_tick for _, v in variants], dtype=np.int64),
           np.array([v.join_tick for _, v in variants], dtype=np.int64),
           np.array([v.shift for _, v in variants], dtype=np.float64),
           cover_off, np.array([h for c in covers for h in c], dtype=np.int64))
    return sig, off[:k].copy(), lens[:k].copy(), rest, var


def rest_waits(plans, interlocks, brakes) -> tuple[list, list]:
    """``(synthetic interlocks, the brakes kept)``. Where a brake variant's braking point
    lies before another hold step of the same robot that the plan passes at rest, that
    brake would pass the earlier hold in motion: instead, under a disturbance, the robot
    standing on the earlier hold waits there for the later hold's signals too (synthetic
    interlocks, only in disturbed runs), and once it goes on they are given, so the brake
    is never needed."""
    from scheduler.interlocks import Interlock

    waits, kept = [], []
    for r, v in brakes:
        start = _sigma_at(plans[r].sigma, v.tau_start)
        earlier = [il for il in interlocks if il.waiter == r and start < il.enter_step - 1
                   < v.hold and at_rest_on(plans[r], il.enter_step - 1)]
        if not earlier:
            kept.append((r, v))
            continue
        first = min(il.enter_step for il in earlier)
        waits += [Interlock(r, first, x.signaller, x.passed_step)
                  for x in interlocks if x.waiter == r and x.enter_step == v.hold + 1]
    return sorted(set(waits)), kept


def _pack_interlocks(interlocks):
    il = np.array([[x.waiter, x.enter_step, x.signaller, x.passed_step] for x in interlocks],
                  dtype=np.int64).reshape(-1, 4)
    return il[:, 0].copy(), il[:, 1].copy(), il[:, 2].copy(), il[:, 3].copy()


def simulate(plans: Sequence[RobotPlan], interlocks, *, start_delay_ticks=None,
             slowdowns=None, slow_len: int = 250, pause_prob: float = 0.0,
             pause_ticks: int = 1, seed: int = 0, brakes=()) -> tuple[np.ndarray, int]:
    """Interlocked execution of ``plans``: ``(sigma float (T, k), ticks held in motion)``.

    ``brakes``: ``[(robot, BrakeVariant)]`` (:func:`interlock_brakes`): where a robot would
    have to wait at a hold step it passes in motion, it brakes there within its limits
    instead of stopping in one tick. Disturbances (all optional): ``start_delay_ticks
    (k,)``, ``slowdowns (k, S)`` fractions of plan speed lost per segment of ``slow_len``
    plan ticks, and pauses at the plan's rest ticks (probability per rest tick, up to
    ``pause_ticks`` ticks each).
    """
    k = len(plans)
    waits, brakes = rest_waits(plans, interlocks, brakes)
    sig, off, lens, rest, var = _pack_plans(plans, brakes)
    w, e, s, p = _pack_interlocks(list(interlocks) + waits)
    delay = np.zeros(k, np.int64) if start_delay_ticks is None else np.asarray(
        start_delay_ticks, np.int64)
    slow = np.zeros((k, 1)) if slowdowns is None else np.asarray(slowdowns, np.float64)
    max_ticks = int((lens.sum() + delay.max()) / max(1e-3, 1.0 - float(slow.max()))
                    ) + 10 + int(lens.sum() * pause_ticks * pause_prob * 4) + pause_ticks * 50
    # each brake taken delays its robot by at most its variant's extra ticks
    max_ticks += sum(len(v.plan.sigma) - len(plans[r].sigma) + 2 for r, v in brakes)
    ends = np.array([pl.sigma[-1] for pl in plans])
    for _ in range(8):
        out, held = _simulate(sig, off, lens, rest, w, e, s, p, *var, delay, slow,
                              int(slow_len), float(pause_prob), int(pause_ticks), int(seed),
                              max_ticks)
        if (out[-1] >= ends - 1e-9).all():
            return np.vstack([np.zeros((1, k)), out]), int(held)  # row 0: the start, t = 0
        max_ticks *= 4
    raise ExecutionError(  # pragma: no cover - interlocks of a valid schedule cannot deadlock
        f"interlocked execution did not finish in {max_ticks // 4} ticks: robots stopped at "
        f"steps {out[-1].tolist()} of {ends.tolist()} (deadlocked interlocks?)")


def _held_in_motion(sigma: np.ndarray, plans: Sequence[RobotPlan]) -> list[tuple[int, int]]:
    """``[(robot, step)]`` where the execution holds (progress unchanged over a tick) at a
    step where the plan is not at rest (the first tick of each such hold)."""
    out = []
    for r, plan in enumerate(plans):
        s = sigma[:, r]
        n_end = plan.sigma[-1]
        hold = (np.diff(s) == 0) & (s[1:] < n_end)
        # at rest where sigma is an integer standstill step of the plan
        rest_steps = set(np.round(plan.sigma[plan.at_rest]).astype(np.int64).tolist())
        starts = np.flatnonzero(hold & ~np.concatenate([[False], hold[:-1]]))
        for t in starts:
            v = float(s[t + 1])
            if not (abs(v - round(v)) < 1e-9 and int(round(v)) in rest_steps):
                out.append((r, int(np.floor(v + 1e-9))))
    return out


def execute(programs_q: Sequence[np.ndarray], phases: Sequence[np.ndarray],
            limits: Sequence[JointLimits], interlocks, max_iterations: int = 20) -> Executed:
    """The nominal interlocked execution with brakes inserted where a robot yields in motion."""
    plans = [base_plan(q, ph, lim) for q, ph, lim in zip(programs_q, phases, limits,
                                                          strict=True)]
    it = 0
    while True:
        sigma, _ = simulate(plans, interlocks)
        bad = _held_in_motion(sigma, plans)
        it += 1
        if not bad or it >= max_iterations:
            break
        done_any = False
        for r, step in bad:
            if step + 1 in plans[r].brakes or step in plans[r].brakes:
                continue
            plans[r] = add_brake(plans[r], programs_q[r], limits[r], step)
            done_any = True
        if not done_any:
            break
    return Executed(sigma, tuple(plans), len(_held_in_motion(sigma, plans)), it)


# ------------------------------------------------------------------------------ sampling
def program_spline(q: np.ndarray):
    """The C2 cubic spline through the program's samples ``q (n, 7)`` at integer steps
    (None for fewer than 2 samples), for :func:`joint_positions`."""
    from scipy.interpolate import CubicSpline

    q = np.asarray(q, dtype=np.float64)
    return CubicSpline(np.arange(len(q), dtype=np.float64), q, axis=0) if len(q) >= 2 else None


def joint_positions(q: np.ndarray, sigma: np.ndarray, spline=None) -> np.ndarray:
    """``q (T, 7)`` at fractional program steps ``sigma (T,)``: the samples themselves at
    integer steps, a C2 cubic spline through them in between (``spline``: that of
    :func:`program_spline` of ``q`` when the caller has it)."""
    q = np.asarray(q, dtype=np.float64)
    s = np.asarray(sigma, dtype=np.float64)
    out = np.empty((len(s), q.shape[1]))
    ints = np.abs(s - np.round(s)) < 1e-9
    out[ints] = q[np.round(s[ints]).astype(np.int64)]
    if (~ints).any():
        if len(q) < 2:
            out[~ints] = q[0]
        else:
            spline = program_spline(q) if spline is None else spline
            out[~ints] = spline(s[~ints])
    return out


def check_collisions(sigma: np.ndarray, pair_matrices: Mapping[tuple[int, int], np.ndarray],
                     substeps: int = 4) -> list[tuple[float, int, int, int, int]]:
    """``[(time_s, a, b, step_a, step_b)]``: the executed progress ``sigma (T, k)`` checked at
    every tick and ``substeps`` times in between (1 ms for 4 ms ticks), occupied steps
    ``floor(sigma)`` against the matrices (the first hit per pair)."""
    from scheduler.interlocks import collisions

    s = np.asarray(sigma, dtype=np.float64)
    if len(s) > 1 and substeps > 1:
        frac = np.arange(substeps, dtype=np.float64) / substeps
        fine = (s[:-1, None, :] * (1 - frac[None, :, None]) + s[1:, None, :] * frac[None, :, None])
        fine = np.concatenate([fine.reshape(-1, s.shape[1]), s[-1:]], axis=0)
    else:
        fine, substeps = s, 1
    dt = DT_S / substeps
    return [(t * dt, a, b, ia, ib) for t, a, b, ia, ib in collisions(fine, pair_matrices)]


def derivative_fractions(q: np.ndarray, limits: JointLimits) -> dict:
    """Limit fractions of an executed trajectory (finite differences at 4 ms)."""
    return limit_fractions(q, limits)


__all__ = ["BrakeVariant", "Executed", "RobotPlan", "add_brake", "at_rest_on", "base_plan",
           "brake_variant", "check_collisions", "derivative_fractions", "derivatives",
           "execute", "interlock_brakes", "joint_positions", "program_spline", "rest_segments",
           "rest_waits", "simulate"]
