"""Joint motions between and around jobs: jerk-limited transits (Ruckig), straight lifts
along the tool axis, straight LIN moves of the head, smooth rail tracks, IK along poses, and
the park move at the end of a program."""

from __future__ import annotations

import re

import numpy as np

from robots.errors import UnreachableError

from .assignment import rail_axis
from .config import JobConfig
from .errors import ProgramError, UnreachableCourseError
from .frames import rotation_angle
from .obstacles import transit_collides
from .phases import NO_JOB
from .timing import DT_S, speed_profile

_RUCKIG_MARGIN = 1e-6


def ruckig_transit(unit, q0: np.ndarray, q1: np.ndarray, cfg: JobConfig,
                   jerk_scale: float = 1.0) -> np.ndarray:
    """Time-optimal jerk-limited joint move ``q0 -> q1`` sampled at 4 ms, ``(N, 7)``,
    starting and ending at rest; includes ``q0`` and ``q1``. ``jerk_scale`` (<= 1) plans
    it under that fraction of the jerk limit."""
    import ruckig

    dof = len(q0)
    if np.allclose(q0, q1, atol=1e-12):
        return np.array([q0, q1])
    otg = ruckig.Ruckig(dof, DT_S)
    inp = ruckig.InputParameter(dof)
    inp.current_position = q0.tolist()
    inp.current_velocity = [0.0] * dof
    inp.current_acceleration = [0.0] * dof
    inp.target_position = q1.tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    # Ruckig meets its limits up to rounding (1 + 5e-9 in finite differences): plan a hair
    # below them so that the sampled motion is within them
    vmax = unit.vel_limit * cfg.transit_vel_scale * (1.0 - _RUCKIG_MARGIN)
    amax = unit.acc_limit * cfg.transit_acc_scale * (1.0 - _RUCKIG_MARGIN)
    inp.max_velocity = vmax.tolist()
    inp.max_acceleration = amax.tolist()
    inp.max_jerk = (amax * cfg.jerk_per_acc * jerk_scale).tolist()
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj = ruckig.Trajectory(dof)
    try:
        result = otg.calculate(inp, traj)
    except (ValueError, RuntimeError) as exc:
        # Ruckig refuses limits it cannot work with (e.g. a tiny rail_vel_m_s) by raising.
        raise ProgramError(
            f"Ruckig cannot plan the transit {np.round(q0, 4).tolist()} -> "
            f"{np.round(q1, 4).tolist()} with velocity limits {np.round(vmax, 6).tolist()} "
            f"({exc}); raise the unit's rail_vel_m_s / joint limits or transit_vel_scale",
            robot=unit.name) from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ProgramError(f"Ruckig could not plan the transit ({result})", robot=unit.name)
    n = int(round(traj.duration / DT_S))
    out = np.empty((n + 1, dof))
    for k in range(n + 1):
        out[k] = traj.at_time(k * DT_S)[0]
    out[0], out[-1] = q0, q1
    return out


def smooth(x: np.ndarray, sigma_steps: float) -> np.ndarray:
    if sigma_steps <= 0 or len(x) < 3:
        return x
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_steps, mode="nearest")


# The rail's acceleration target when a track is smoothed more: 5 % under the limit.
_RAIL_ACC_MARGIN = 0.05


def rail_track(unit, poses: np.ndarray, lo: float, hi: float, cfg: JobConfig) -> np.ndarray:
    """Smooth rail positions ``(N,)`` for Cartesian poses: square to the TCP, in the zone,
    within the rail's acceleration limit.

    The target (square to the TCP, clipped to the zone ``[lo, hi]``) is Gaussian-smoothed
    over ``cfg.rail_smoothing_s``. Where the TCP leaves the zone, the clipped target has a
    velocity kink of ``dv`` (up to the layup speed), which the Gaussian turns into a peak
    acceleration of ``dv / (sigma sqrt(2 pi))``: 1.2 m/s^2 for 0.3 m/s at 0.1 s, over a
    1 m/s^2 rail limit, while the layup cruise speed is fixed (the keep-out of a whole part).
    A track over the limit is smoothed again with ``sigma`` widened by the excess (the peak
    scales as ``1 / sigma``), aiming :data:`_RAIL_ACC_MARGIN` under the limit, up to 4
    times; a track within the limit is returned exactly as before (smoothing stays inside
    ``[lo, hi]``: a convex average). What remains is left for validation to name."""
    origin, direction = rail_axis(unit)
    s = (poses[:, :3, 3] - origin) @ direction + unit.config.rail_lead_m
    target = np.clip(s, lo, hi)
    limit = float(unit.acc_limit[0])
    sigma_s = cfg.rail_smoothing_s
    for _ in range(5):
        rail = np.clip(smooth(target, sigma_s / DT_S), lo, hi)
        rail = rest_at_ends(rail, int(round(3 * sigma_s / DT_S)))
        peak = float(np.abs(np.diff(rail, 2)).max()) / DT_S**2 if len(rail) > 2 else 0.0
        if peak <= limit or sigma_s <= 0:
            break
        sigma_s *= peak / (limit * (1.0 - _RAIL_ACC_MARGIN))
    return rail


def rest_at_ends(x: np.ndarray, window_steps: int) -> np.ndarray:
    """``x (N,)`` blended into its end values over ``window_steps`` samples at both ends by
    a septic smoothstep, so that it starts and ends at rest: zero velocity, acceleration and
    jerk (the transits on either side start and end at rest, and a smoothed track keeps a
    small residual slope at its ends). The blend moves each sample towards its end value by
    at most the track's own change over the window (sub-millimetre at the job ends)."""
    n = len(x)
    w = min(window_steps, n // 4)
    if w < 2:
        return x
    u = np.arange(w) / w
    s = u**4 * (35.0 - 84.0 * u + 70.0 * u**2 - 20.0 * u**3)
    out = np.array(x, dtype=float)
    out[:w] = x[0] + (x[:w] - x[0]) * s
    out[n - w:] = x[-1] + (x[n - w:] - x[-1]) * s[::-1]
    return out


def ik_or_raise(unit, poses, q_seed, rail, job: int, step0: int) -> np.ndarray:
    from robots.ik import solve_ik

    try:
        return solve_ik(unit, poses, q_seed, rail_m=rail)
    except UnreachableError as exc:
        m = re.search(r"at step (\d+) of", str(exc))
        step = step0 + int(m.group(1)) if m else step0
        raise UnreachableCourseError(
            f"course pose not reachable ({exc}); move the part closer to the rail, assign the "
            "course to another unit or drop it", robot=unit.name, job=job, step=step) from None


def cartesian_lift(unit, q0: np.ndarray, height_m: float, cfg: JobConfig, job: int,
                    step0: int) -> np.ndarray:
    """Joint path ``(N, 7)`` that moves the TCP from ``q0`` straight back along its tool
    axis by ``height_m`` (approach speed profile, rail fixed)."""
    from robots.kinematics import fk_tcp

    T0 = fk_tcp(unit, q0)
    scale = jerk_scale = 1.0
    for _ in range(5):
        h = speed_profile(height_m, cfg.approach_speed_mps * scale,
                          cfg.approach_accel_mps2 * scale,
                          jerk_mps3=cfg.approach_jerk_mps3 * scale * jerk_scale)
        poses = np.repeat(T0[None], len(h), axis=0)
        poses[:, :3, 3] = T0[:3, 3] - h[:, None] * T0[:3, 2]
        q = ik_or_raise(unit, poses, q0, np.full(len(h), q0[0]), job, step0)
        q[0] = q0
        scale, jerk_scale, done = rescale(acc_ratio(unit, q), jerk_ratio(unit, q, cfg),
                                          scale, jerk_scale)
        if done:
            break
    return q


def rescale(acc: float, jerk: float, scale: float, jerk_scale: float,
            ) -> tuple[float, float, bool]:
    """The next speed / acceleration ``scale`` and extra ``jerk_scale`` of a Cartesian
    profile whose joints reach ``acc`` and ``jerk`` times their limits, and whether the
    profile is done (within 0.95 of both, or slowed as far as it goes: 1/4 each)."""
    done = True
    if acc > 0.95 and scale > 0.25:
        scale, done = max(0.25, scale * 0.9 / acc), False
    if jerk > 0.95 and jerk_scale > 0.25:
        jerk_scale, done = max(0.25, jerk_scale * 0.9 / jerk), False
    return scale, jerk_scale, done


def acc_ratio(unit, q: np.ndarray) -> float:
    """Largest |joint acceleration| / limit along ``q (N, 7)`` (finite differences)."""
    if len(q) < 3:
        return 0.0
    return float((np.abs(np.diff(q, 2, axis=0)) / DT_S**2 / unit.acc_limit).max())


def jerk_ratio(unit, q: np.ndarray, cfg: JobConfig) -> float:
    """Largest |joint jerk| / limit along ``q (N, 7)`` (finite differences over three
    steps; the limit is ``cfg.jerk_per_acc`` x the acceleration limit)."""
    if len(q) < 4:
        return 0.0
    jerk = np.abs(np.diff(q, 3, axis=0)) / DT_S**3
    return float((jerk / (unit.acc_limit * cfg.jerk_per_acc)).max())


def plan_transit(unit, q0, q1, cfg: JobConfig, bodies, lift0: bool, lift1: bool, job: int,
                  step0: int, direct: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """Transit ``q0 -> q1`` (``(N, 7)``, both included) and whether it is collision-free.

    First the direct Ruckig move; if that hits the cell, the part or the unit itself, the
    head first backs off the surface in a straight line along its tool axis (``lift0``),
    moves in joint space, and comes down in a straight line to ``q1`` (``lift1``), for
    growing heights.
    """
    if direct is None:
        direct = ruckig_transit(unit, q0, q1, cfg)
    if not transit_collides(unit, direct, cfg, bodies):
        return direct, True
    if not (lift0 or lift1):
        return direct, False
    for height in (0.05, 0.1, 0.2, 0.35):
        try:
            up = cartesian_lift(unit, q0, height, cfg, job, step0) if lift0 else q0[None]
            down = (cartesian_lift(unit, q1, height, cfg, job, step0)[::-1] if lift1
                    else q1[None])
        except UnreachableCourseError:
            continue
        # a straight line of the head between the lifted poses (an industrial LIN move)
        line = linear_move(unit, up[-1], down[0], cfg, job, step0)
        if line is not None:
            path = np.concatenate([up, line[1:], down[1:]])
            if not transit_collides(unit, path, cfg, bodies):
                return path, True
        middle = ruckig_transit(unit, up[-1], down[0], cfg)
        path = np.concatenate([up, middle[1:], down[1:]])
        if not transit_collides(unit, path, cfg, bodies):
            return path, True
        # over a convex part the joint-space move can still sag onto it: pass through a
        # pose above the middle of the two lifted poses, backed off by the same height
        via = via_pose(unit, up[-1], down[0], height)
        try:
            rail_mid = 0.5 * (up[-1][0] + down[0][0])
            q_via = ik_or_raise(unit, via[None], up[-1], rail_mid, job, step0)[0]
        except UnreachableCourseError:
            continue
        a = ruckig_transit(unit, up[-1], q_via, cfg)
        c = ruckig_transit(unit, q_via, down[0], cfg)
        path = np.concatenate([up, a[1:], c[1:], down[1:]])
        if not transit_collides(unit, path, cfg, bodies):
            return path, True
        # a head turn (tool roll) that would sweep the creel past the forearm: fold the arm
        # into its home pose on the way (rail where it is), where the head turns freely
        for rail in (up[-1][0], down[0][0]):
            q_home = unit.home_q.copy()
            q_home[0] = rail
            a = ruckig_transit(unit, up[-1], q_home, cfg)
            c = ruckig_transit(unit, q_home, down[0], cfg)
            path = np.concatenate([up, a[1:], c[1:], down[1:]])
            if not transit_collides(unit, path, cfg, bodies):
                return path, True
    return direct, False  # validation names the collision


def linear_move(unit, qa: np.ndarray, qb: np.ndarray, cfg: JobConfig, job: int,
                 step0: int) -> np.ndarray | None:
    """Joint path ``(N, 7)`` moving the TCP on a straight line from its pose at ``qa`` to
    that at ``qb`` (orientation slerped, rail linear), ramped, slowed down until within the
    joint limits; None if the IK lands on another branch than ``qb`` or limits stay broken.
    """
    from scipy.spatial.transform import Rotation, Slerp

    from robots.kinematics import fk_tcp

    Ta, Tb = fk_tcp(unit, qa), fk_tcp(unit, qb)
    dist = float(np.linalg.norm(Tb[:3, 3] - Ta[:3, 3]))
    angle = float(rotation_angle(Ta[None, :3, :3], Tb[None, :3, :3])[0])
    length = max(dist, 0.3 * angle, 1e-6)  # 0.3 m of travel per radian of head turn
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]])))
    scale = jerk_scale = 1.0
    for _ in range(5):
        lam = speed_profile(length, cfg.lin_speed_mps * scale, cfg.lin_accel_mps2 * scale,
                            jerk_mps3=cfg.lin_jerk_mps3 * scale * jerk_scale)
        lam = lam / length
        poses = np.repeat(Ta[None], len(lam), axis=0)
        poses[:, :3, 3] = Ta[:3, 3] + lam[:, None] * (Tb[:3, 3] - Ta[:3, 3])
        poses[:, :3, :3] = slerp(lam).as_matrix()
        rail = qa[0] + lam * (qb[0] - qa[0])
        try:
            q = ik_or_raise(unit, poses, qa, rail, job, step0)
        except UnreachableCourseError:
            return None
        if np.abs(q[-1] - qb).max() > 1e-3:
            return None  # ended on another IK branch than the target joints
        q[0], q[-1] = qa, qb
        vel = (np.abs(np.diff(q, axis=0)) / DT_S / unit.vel_limit).max()
        worst, jerk = max(acc_ratio(unit, q), vel), jerk_ratio(unit, q, cfg)
        if worst <= 0.95 and jerk <= 0.95:
            return q
        if worst > 0.95:
            scale *= 0.9 / worst
        if jerk > 0.95:
            jerk_scale *= 0.9 / jerk
    return None


def via_pose(unit, qa: np.ndarray, qb: np.ndarray, height_m: float) -> np.ndarray:
    """TCP pose ``(4, 4)`` midway between the poses at ``qa`` and ``qb``, backed off along
    their mean tool axis by ``height_m``, oriented as at ``qa``."""
    from robots.kinematics import fk_tcp

    Ta, Tb = fk_tcp(unit, qa), fk_tcp(unit, qb)
    axis = Ta[:3, 2] + Tb[:3, 2]
    axis /= max(np.linalg.norm(axis), 1e-9)
    T = Ta.copy()
    T[:3, 3] = 0.5 * (Ta[:3, 3] + Tb[:3, 3]) - height_m * axis
    return T


def park(unit, q_cur: np.ndarray, outward: float, cfg: JobConfig, bodies,
          step0: int, rail_mid_m: float | None = None) -> np.ndarray:
    """Leave the part: back the head off by ``park_lift_m`` in a straight line (or stay at
    the retract height), then run the carriage ``park_shift_m`` away from the neighbours
    (None: to the outer end of its rail travel) with the arm still; if that is blocked, the
    arm's home pose at the shifted rail position instead. A unit between two others
    (``outward == 0``) has no outer end: with ``park_shift_m=None`` it takes its home arm
    pose at ``rail_mid_m``, the middle of its rail zone, as far as it gets from both
    neighbours' zones (or its ``alt_home_arm_q_rad`` branch there, nearer its last pose);
    if neither transit is free, it backs off the part where it is."""
    if cfg.park_shift_m is None and not outward and rail_mid_m is not None:
        # the home arm pose, or the other home branch (``alt_home_arm_q_rad``) where the
        # unit's last job was laid on that branch: the first whose transit is free
        rail = float(np.clip(rail_mid_m, unit.lower[0], unit.upper[0]))
        ends = [unit.home_q.copy()]
        if len(unit.config.alt_home_arm_q_rad) == 6:
            ends.append(np.array([rail, *unit.config.alt_home_arm_q_rad]))
            # the branch nearer the current arm pose first
            ends.sort(key=lambda q: float(np.abs(q[1:] - q_cur[1:]).max()))
        for q_end in ends:
            q_end[0] = rail
            path, ok = plan_transit(unit, q_cur, q_end, cfg, bodies, True, False, NO_JOB,
                                    step0)
            if ok:
                return path
        # neither is free: back off the part where it is (below)
    if cfg.park_shift_m is None:  # out of the neighbours' way: the outer end of the rail
        end = unit.lower[0] if outward < 0 else unit.upper[0]
        rail = float(end) if outward else float(q_cur[0])
    else:
        rail = float(np.clip(q_cur[0] + outward * cfg.park_shift_m, unit.lower[0],
                             unit.upper[0]))
    for lift in (cfg.park_lift_m, 0.0):  # backed off, or at the retract height
        try:
            up = (cartesian_lift(unit, q_cur, lift, cfg, NO_JOB, step0) if lift > 0
                  else q_cur[None])
        except UnreachableCourseError:
            continue
        q_end = up[-1].copy()
        q_end[0] = rail
        path = np.concatenate([up, ruckig_transit(unit, up[-1], q_end, cfg)[1:]])
        if not transit_collides(unit, path, cfg, bodies):
            return path
    q_end = unit.home_q.copy()
    q_end[0] = rail
    return plan_transit(unit, q_cur, q_end, cfg, bodies, True, False, NO_JOB, step0)[0]
