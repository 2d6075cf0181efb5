"""One unit's program from its ordered jobs: approach, layup and retract poses solved by IK,
the quickest collision-free transit between them, and the end move."""

from __future__ import annotations

import numpy as np

from .config import JobConfig
from .courses import Course
from .errors import UnreachableCourseError
from .frames import tcp_frames
from .motion import (
    ik_or_raise,
    jerk_ratio,
    park,
    plan_transit,
    rail_track,
    rescale,
    ruckig_transit,
)
from .obstacles import job_collides, transit_collides
from .phases import APPROACH, IDLE, LAYUP, NO_JOB, RETRACT, TRANSIT
from .program import Program
from .timing import DT_S, speed_profile


def job_poses(course: Course, cfg: JobConfig, approach_scale: float = 1.0,
               ramp_scale: float = 1.0, approach_jerk_scale: float = 1.0,
               ramp_jerk_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Cartesian TCP poses of approach + layup + retract ``(N, 4, 4)`` and phase codes.

    ``approach_scale`` (<= 1) slows the approach and retract (speed, acceleration and
    jerk), ``ramp_scale`` (<= 1) softens the layup's start and stop ramps (acceleration and
    jerk; the cruise speed stays); the ``*_jerk_scale`` (<= 1) lower their jerk further.
    """
    s = speed_profile(course.length_m, cfg.speed_mps, cfg.accel_mps2 * ramp_scale,
                      jerk_mps3=cfg.layup_jerk_mps3 * ramp_scale * ramp_jerk_scale)
    p, n, t = course.frames_at(s)
    layup = tcp_frames(p, n, t)
    h = speed_profile(cfg.approach_height_m, cfg.approach_speed_mps * approach_scale,
                      cfg.approach_accel_mps2 * approach_scale,
                      jerk_mps3=cfg.approach_jerk_mps3 * approach_scale * approach_jerk_scale)
    down = np.repeat(layup[:1], len(h), axis=0)
    down[:, :3, 3] = p[0] + (cfg.approach_height_m - h)[:, None] * n[0]
    up = np.repeat(layup[-1:], len(h), axis=0)
    up[:, :3, 3] = p[-1] + h[:, None] * n[-1]
    # contact samples are shared: approach ends where layup starts, layup ends where retract
    # starts; keep each pose once
    poses = np.concatenate([down[:-1], layup, up[1:]], axis=0)
    phase = np.concatenate([np.full(len(h) - 1, APPROACH), np.full(len(layup), LAYUP),
                            np.full(len(h) - 1, RETRACT)]).astype(np.int8)
    return poses, phase


class ProgramBuilder:
    """Accumulates one unit's program segments."""

    def __init__(self, unit):
        self.unit = unit
        self.q: list[np.ndarray] = []
        self.T: list[np.ndarray | None] = []
        self.job: list[np.ndarray] = []
        self.phase: list[np.ndarray] = []
        self.n = 0

    def add(self, q, T, job, phase, drop_first: bool):
        if drop_first and self.n:
            q = q[1:]
            T = None if T is None else T[1:]
            phase = phase[1:] if np.ndim(phase) else phase
        k = len(q)
        if k == 0:
            return
        self.q.append(q)
        self.T.append(T)
        self.job.append(np.full(k, job, dtype=np.int32))
        self.phase.append(np.broadcast_to(np.asarray(phase, dtype=np.int8), (k,)).copy())
        self.n += k

    @property
    def last_q(self) -> np.ndarray:
        return self.q[-1][-1]

    def program(self, jobs) -> Program:
        from robots.kinematics import fk_tcp

        q = np.concatenate(self.q)
        Ts = [fk_tcp(self.unit, qq) if T is None else T for qq, T in zip(self.q, self.T,
                                                                           strict=True)]
        phase = np.concatenate(self.phase)
        return Program(self.unit.name, np.arange(len(q)) * DT_S, q, np.concatenate(Ts),
                       np.concatenate(self.job), phase, phase != LAYUP,
                       tuple(self.unit.joint_names), np.asarray(jobs, np.int32).reshape(-1, 3))


def solve_job(unit, course: Course, q_seed, rail_lo, rail_hi, cfg: JobConfig, job_id: int,
               step0: int):
    """Poses, phases and IK joints of one job. Where a joint would exceed its acceleration
    or jerk limit, the approach / retract are slowed and the layup ramps softened (the layup
    cruise speed is kept), up to 4 times; what remains is left for validation to name."""
    # Seed the tool roll near the middle of its range: the solution then has a turn of
    # margin either way (the caller may add a full turn for a shorter transit).
    q_seed = np.array(q_seed, dtype=float)
    q_seed[-1] = (q_seed[-1] + np.pi) % (2 * np.pi) - np.pi
    lift_scale = ramp_scale = lift_jerk_scale = ramp_jerk_scale = 1.0
    for _ in range(5):
        poses, phase = job_poses(course, cfg, lift_scale, ramp_scale, lift_jerk_scale,
                                 ramp_jerk_scale)
        rail = rail_track(unit, poses, rail_lo, rail_hi, cfg)
        q = ik_or_raise(unit, poses, q_seed, rail, job_id, step0)
        jump = np.abs(np.diff(q, axis=0)) > 5.0 * unit.vel_limit * DT_S
        if jump.any() or np.abs(q[:, 0] - rail).max() > 1e-6:
            step = int(np.argwhere(jump)[0, 0]) + 1 if jump.any() else 0
            raise UnreachableCourseError(
                "the course is reachable only by switching IK branch (or moving the carriage "
                "out of its zone) on the way", robot=unit.name, job=job_id, step=step0 + step)
        acc = (np.abs(np.diff(q, 2, axis=0)) / DT_S**2 / unit.acc_limit).max(axis=1)
        jerk = (np.abs(np.diff(q, 3, axis=0)) / DT_S**3
                / (unit.acc_limit * cfg.jerk_per_acc)).max(axis=1)
        # each window of samples counts for the phase of its second sample
        lift_acc, lift_jerk = _worst(acc, jerk, phase, (APPROACH, RETRACT))
        lay_acc, lay_jerk = _worst(acc, jerk, phase, (LAYUP,))
        lift_scale, lift_jerk_scale, lift_done = rescale(lift_acc, lift_jerk, lift_scale,
                                                         lift_jerk_scale)
        ramp_scale, ramp_jerk_scale, lay_done = rescale(lay_acc, lay_jerk, ramp_scale,
                                                        ramp_jerk_scale)
        if lift_done and lay_done:
            break
    return poses, phase, despike(q, unit.acc_limit * cfg.jerk_per_acc)


def despike(q: np.ndarray, jerk_limit: np.ndarray, max_passes: int = 20) -> np.ndarray:
    """``q (N, 7)`` with isolated IK noise spikes removed: where a 4-sample jerk exceeds
    ``jerk_limit (7,)`` [rad/s^3 | m/s^3], its two middle samples are re-set on the cubic
    through the two samples either side (a micro-radian correction: IK converges to 0.5 mm,
    while the finite-difference jerk at 4 ms resolves ~1e-6 rad). A ``q`` within the limit
    comes back unchanged (the same array)."""
    ratio = np.abs(np.diff(q, 3, axis=0)) / DT_S**3 / jerk_limit
    if len(q) < 8 or ratio.max() <= 1.0:
        return q
    q = q.copy()
    for _ in range(max_passes):
        ratio = np.abs(np.diff(q, 3, axis=0)) / DT_S**3 / jerk_limit
        s = int(np.argmax(ratio.max(axis=1)))
        if ratio[s].max() <= 1.0:
            break
        s = min(max(s, 1), len(q) - 5)
        t = np.array([s - 1, s, s + 3, s + 4], dtype=float)
        fit = np.polynomial.polynomial.polyfit(t, q[s - 1:s + 5][[0, 1, 4, 5]], 3)
        q[s + 1:s + 3] = np.polynomial.polynomial.polyval(np.array([s + 1.0, s + 2.0]), fit).T
    return q


# Validation's slack on the finite-difference jerk (jobs.validation.validate_program)
_JERK_TOL = 1e-3
TRANSIT_JERK_SCALES = (0.98, 0.95, 0.9)  # softer direct transits for a junction over it


def junction_jerk(unit, tail: np.ndarray, transit: np.ndarray, head: np.ndarray,
                  cfg: JobConfig) -> float:
    """Largest jerk ratio (finite differences over 4 samples, against ``cfg.jerk_per_acc``
    x the acceleration limit) of the windows straddling both ends of ``transit (N, 7)``
    between the program's last samples ``tail (k, 7)`` and the next job's ``head (m, 7)``
    (``transit[0] == tail[-1]``, ``head[0] == transit[-1]``, as the builder joins them)."""
    start = np.concatenate([tail[-3:], transit[1:4]])
    end = np.concatenate([transit[-4:], head[1:4]])
    return max(jerk_ratio(unit, start, cfg), jerk_ratio(unit, end, cfg))


def soften_transit(unit, b: ProgramBuilder, transit: np.ndarray, q_job: np.ndarray,
                   cfg: JobConfig, bodies) -> np.ndarray:
    """``transit``, a direct Ruckig move into ``q_job``, or a softer one where a window
    straddling one of its ends exceeds the jerk limit (beyond validation's slack).

    A time-optimal transit runs at the jerk limit up to the instant it comes to rest, and
    the approach (or retract) on the other side starts with its own jerk plus the IK's
    micro-radian noise: the 4-sample windows across the junction then see a little more
    than either side (on the whole part's keep-out pass an elbow reached 40.3 against
    40 rad/s^3). Such a transit is planned again under :data:`TRANSIT_JERK_SCALES` of the
    jerk limit, the first that is collision-free and within the limit at both junctions;
    if none is, the transit is kept (validation names it). A transit whose junctions are
    within the limit comes back as the same array."""
    tail = np.concatenate(b.q[-3:])[-3:] if b.n else transit[:1]
    if junction_jerk(unit, tail, transit, q_job, cfg) <= 1.0 + _JERK_TOL:
        return transit
    for scale in TRANSIT_JERK_SCALES:
        soft = ruckig_transit(unit, transit[0], transit[-1], cfg, jerk_scale=scale)
        if (junction_jerk(unit, tail, soft, q_job, cfg) <= 1.0 + _JERK_TOL
                and not transit_collides(unit, soft, cfg, bodies)):
            return soft
    return transit


def _worst(acc: np.ndarray, jerk: np.ndarray, phase: np.ndarray, codes) -> tuple[float, float]:
    """Largest acceleration and jerk ratios ``(N - 2,)``, ``(N - 3,)`` over the windows whose
    second sample is in one of the phases ``codes``."""
    a = np.isin(phase[1:-1], codes)
    j = np.isin(phase[1:-2], codes)
    return (float(acc[a].max()) if a.any() else 0.0, float(jerk[j].max()) if j.any() else 0.0)


def continuation_seed(unit, q_from: np.ndarray, T_target: np.ndarray, rail_end_m: float,
                      n_steps: int = 40) -> np.ndarray | None:
    """Joints ``(7,)`` at ``T_target (4, 4)`` on the IK branch of ``q_from``: IK followed
    step by step along the straight TCP line (and rotation slerp) from ``q_from``'s pose
    while the rail runs from ``q_from[0]`` to ``rail_end_m``. None when that line leaves
    the reach or jumps branch."""
    from scipy.spatial.transform import Rotation, Slerp

    from robots.errors import UnreachableError
    from robots.ik import solve_ik
    from robots.kinematics import fk_tcp

    T0 = fk_tcp(unit, q_from)
    s = np.linspace(0.0, 1.0, n_steps)
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T_target[:3, :3]])))(s)
    line = np.repeat(np.eye(4)[None], n_steps, axis=0)
    line[:, :3, :3] = rot.as_matrix()
    line[:, :3, 3] = (1 - s)[:, None] * T0[:3, 3] + s[:, None] * T_target[:3, 3]
    try:
        q = solve_ik(unit, line, q_from, rail_m=(1 - s) * float(q_from[0]) + s * rail_end_m)
    except UnreachableError:
        return None
    if np.any(np.abs(np.diff(q, axis=0)) > 0.5):  # jumped branch on the way
        return None
    return q[-1]


def plan_unit(unit, jobs: list[tuple[int, Course]], rail_lo: float, rail_hi: float,
               outward: float, cfg: JobConfig, bodies,
               unreachable: list | None = None, job_rail: dict | None = None,
               from_home: bool = False) -> Program:
    """``unit``'s program for its ordered ``jobs``. A course that no IK branch of the unit
    reaches raises :class:`UnreachableCourseError`, or, given the list ``unreachable``, is
    left out and recorded there as ``(robot, ply index, course index, job id, reason)``.
    ``job_rail`` ``{job id: (rail lo, rail hi)}`` overrides the rail zone for those jobs.
    ``from_home`` starts the program at the home pose whatever ``cfg.start`` says."""
    from robots.kinematics import fk_tcp

    laid = []

    b = ProgramBuilder(unit)
    q_cur = unit.home_q.copy()
    q_cur[0] = float(np.clip(q_cur[0], rail_lo, rail_hi))
    on_part = False  # the head is just above the part (after a retract)
    # a first job that lets the carriage into the neighbour's keep-out (job_rail) starts
    # from home, in the unit's own zone, so that the units' first poses stay apart
    start_home = (from_home or cfg.start == "home"
                  or bool(jobs and jobs[0][0] in (job_rail or {})))
    if start_home:
        b.add(q_cur[None], None, NO_JOB, IDLE, drop_first=False)
    tcp_now = fk_tcp(unit, q_cur)[:3, 3]
    zone = (rail_lo, rail_hi)
    for job_id, planned in jobs:
        rail_lo, rail_hi = (job_rail or {}).get(job_id, zone)
        # Lay the course in the direction with the quicker collision-free transit from the
        # current pose (reversing a course turns the head half a turn about its axis). The
        # tool roll (last joint) may also reach the same pose one turn either way, which
        # changes the way the head turns (and whether its creel sweeps past the forearm).
        first = b.n == 0 and not start_home
        candidates = []  # (transit steps, poses, phase, q_job, transit or None)
        seeds = [q_cur, unit.home_q.copy()]  # continue, or restart from the home branch
        seeds[1][0] = q_cur[0]
        if len(unit.config.alt_home_arm_q_rad) == 6:  # or from the other home branch
            seeds.append(np.array([q_cur[0], *unit.config.alt_home_arm_q_rad]))
        solutions, error = [], None
        for course in (planned, planned.reversed()):
            for seed in seeds:
                try:
                    solutions.append((course, *solve_job(unit, course, seed, rail_lo, rail_hi,
                                                          cfg, job_id, b.n)))
                except UnreachableCourseError as exc:
                    error = error or exc
        if not solutions:  # the seeds' branches do not hold: follow the TCP from home
            for course in (planned, planned.reversed()):
                first = job_poses(course, cfg)[0][:1]
                seed = continuation_seed(unit, seeds[1], first[0],
                                         float(rail_track(unit, first, rail_lo, rail_hi, cfg)[0]))
                if seed is None:
                    continue
                try:
                    solutions.append((course, *solve_job(unit, course, seed, rail_lo, rail_hi,
                                                          cfg, job_id, b.n)))
                except UnreachableCourseError as exc:
                    error = error or exc
        if not solutions:
            if unreachable is None:
                raise error
            unreachable.append((unit.name, planned.ply_index, planned.index, job_id,
                                str(error)))
            continue
        laid.append((job_id, planned))
        for course, poses, phase, q_ik in solutions:
            if first:
                candidates.append((float(np.linalg.norm(course.p[0] - tcp_now)), poses, phase,
                                   q_ik, None))
                continue
            for turn in (0.0, 2 * np.pi, -2 * np.pi):
                q_job = q_ik.copy()
                q_job[:, -1] += turn
                if turn and (q_job[:, -1].min() < unit.lower[-1]
                             or q_job[:, -1].max() > unit.upper[-1]):
                    continue
                direct = ruckig_transit(unit, q_cur, q_job[0], cfg)
                candidates.append((len(direct), poses, phase, q_job, direct))
        candidates.sort(key=lambda c: c[0])
        # quickest candidate whose job is free of self / static collisions (roller contact
        # allowed) and whose direct transit is free; checked lazily, in that order
        chosen, blocked = None, []
        for cand in candidates:
            if job_collides(unit, cand[3], cand[2], cfg, bodies):
                continue
            if first or not transit_collides(unit, cand[4], cfg, bodies):
                chosen = cand
                break
            blocked.append(cand)
        if chosen is None and not first:
            # lift off the surface on the way, for each job-clean candidate in turn
            for cand in blocked or candidates[:1]:
                transit, ok = plan_transit(unit, q_cur, cand[3][0], cfg, bodies, on_part,
                                            True, job_id, b.n, direct=cand[4])
                if ok or chosen is None:
                    chosen = (*cand[:4], transit)
                if ok:
                    break
        if chosen is None:
            chosen = candidates[0]
        _, poses, phase, q_job, transit = chosen
        if transit is not None and any(transit is c[4] for c in candidates):
            transit = soften_transit(unit, b, transit, q_job, cfg, bodies)
        if transit is not None:
            b.add(transit, None, job_id, TRANSIT, drop_first=True)
        b.add(q_job, poses, job_id, phase, drop_first=b.n > 0)
        q_cur = q_job[-1].copy()
        tcp_now = poses[-1, :3, 3]
        on_part = True
    if b.n == 0:
        b.add(q_cur[None], None, NO_JOB, IDLE, drop_first=False)
    jobs = laid
    if cfg.end == "park" and jobs:
        transit = park(unit, q_cur, outward, cfg, bodies, b.n, 0.5 * sum(zone))
        b.add(transit, None, NO_JOB, TRANSIT, drop_first=True)
    elif cfg.end == "home" and jobs:
        q_end = unit.home_q.copy()
        transit, _ = plan_transit(unit, q_cur, q_end, cfg, bodies, on_part, False, NO_JOB,
                                   b.n)
        b.add(transit, None, NO_JOB, TRANSIT, drop_first=True)
    return b.program([[j, c.ply_index, c.index] for j, c in jobs])
