"""Robot programs: joint trajectories sampled every 4 ms, each step labelled.

``plan_programs(cell_model, part, plybook, config, seed)`` turns a part and a ply book into
one :class:`Program` per unit of the cell:

1. Courses of the selected plies (:mod:`jobs.courses`). On a double-sided mould, units on
   the other rail lay the same part mirrored onto their face.
2. Assignment of courses to units: units on one rail share the part's span in zones that
   meet in the middle (``assignment="zones"``: equal spanwise widths; ``"balanced"``:
   contiguous spanwise groups of about equal course length). That middle is where the units
   can collide. Courses are cut at the zone boundaries. Each unit's carriage is kept on its
   side of the boundary (half a carriage plus ``rail_keepout_m``, so carriages on one rail
   never touch or pass), the arm reaches across; ``rail_keepout_m=None`` lets the carriage
   follow the head (then carriages overlap in the middle and the units must take turns).
3. Selection and order: by default ``courses_per_unit`` courses per unit, taken every
   ``course_stride`` courses from the zone boundary outwards, laid outside-in so that the
   units arrive at the shared boundary together (a real scheduling problem: left alone they
   would collide there). ``full_ply=True`` takes every course of the selected plies.
4. Each course is a job: approach (lower along the surface normal by
   ``approach_height_m``), layup (the course at ``speed_mps`` with ramps), retract (lift
   off). Between jobs a time-optimal jerk-limited joint-space transit computed with Ruckig
   under the unit's velocity / acceleration limits; where that would touch the part, the
   mould or the unit itself, the head backs off in a straight line, crosses in a straight
   line (or via a pose above the middle) and comes down again. The program starts at the
   first approach point and ends by backing off and running the carriage ``park_shift_m``
   away from the zone boundary. Each course is laid in the direction (and with the tool
   roll, one turn either way) that gives the quickest collision-free transit.
5. IK along every Cartesian step with ``robots.solve_ik`` seeded step to step (the rail is
   the redundant axis; jobs chooses its smooth trajectory inside the unit's zone).
6. Validation (:func:`validate_program`): FK reproduces the planned TCP pose, joint limits,
   joint jumps, velocity and acceleration limits between steps, self-collision and
   collision with the static cell and the part (the roller may touch the part and the mould
   during approach, layup and retract). Errors name robot, job and step.

``seed`` only matters for ``order="shuffle"``; the same inputs give bit-identical programs.
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import asdict, dataclass

import numpy as np

from robots.errors import ConfigError, UnreachableError
from robots.files import atomic_save_npz, load_npz

from .courses import Course, plan_ply_courses
from .errors import (
    CourseError,
    JointJumpError,
    JointLimitError,
    JointVelocityError,
    ProgramError,
    StaticCollisionError,
    UnreachableCourseError,
)
from .parts import Part, place_on_mould
from .plies import PlyBook
from .timing import DT_S, speed_profile

PHASES = ("idle", "approach", "layup", "retract", "transit")
IDLE, APPROACH, LAYUP, RETRACT, TRANSIT = range(5)
NO_JOB = -1

ASSIGNMENTS = ("zones", "balanced")
ORDERS = ("outside_in", "inside_out", "shuffle")
ENDS = ("park", "home", "stay")
STARTS = ("first_course", "home")
CONTACT_LINKS = frozenset({"afp_roller"})

# Numerical slack of the step checks: the limits are physical, the samples exact.
_LIMIT_TOL = 1e-6
_IK_POS_TOL_M = 0.5e-3
_IK_ROT_TOL_RAD = math.radians(0.5)


@dataclass(frozen=True)
class JobConfig:
    """How jobs are planned (speeds in m/s, accelerations in m/s^2, lengths in m).

    ``plies``: indices into the ply book that are laid (in order). ``courses_per_unit``:
    courses per unit when not ``full_ply`` (None: all), taken every ``course_stride``
    courses from the zone boundary. ``assignment``: ``zones`` | ``balanced``; ``order``:
    ``outside_in`` | ``inside_out`` | ``shuffle``. ``start``: ``first_course`` (the program
    starts at the first approach point) | ``home``; ``end``: ``park`` (back off
    ``park_lift_m``, then run the carriage ``park_shift_m`` away from the zone boundary) |
    ``home`` | ``stay``.
    ``rail_keepout_m``: gap kept between the carriages of one rail (each stays on its side
    of the zone boundary; None: the carriage follows the head). ``keepout_fallback``: if a
    rail's units cannot lay their courses that way (reach, IK branch, self-collision), plan
    that rail with carriages following the heads (they then take turns in the middle).
    ``max_tilt_deg``: courses are cut to where the surface normal is within this angle of
    the part's layup direction (its frame's z; the side the units face), and at the zone
    boundaries. ``accel_mps2`` (layup ramps) stays below the rail's 1 m/s^2 so the carriage
    can follow spanwise courses.
    ``jerk_per_acc``: transit jerk limit = acc limit x this [1/s]; ``transit_vel_scale`` /
    ``transit_acc_scale`` use a fraction of the unit's limits. ``collision_stride``: static
    and self collisions are checked every this many steps (and at both ends of each phase)
    with ``clearance_m``.
    """

    speed_mps: float = 0.3
    accel_mps2: float = 0.8
    approach_height_m: float = 0.03
    approach_speed_mps: float = 0.25
    approach_accel_mps2: float = 1.5
    plies: tuple[int, ...] = (0,)
    courses_per_unit: int | None = 2
    course_stride: int = 2
    boundary_margin_m: float = 0.0
    boundary_gap_m: float = 0.0
    full_ply: bool = False
    assignment: str = "zones"
    order: str = "outside_in"
    start: str = "first_course"
    end: str = "park"
    park_shift_m: float = 0.3
    park_lift_m: float = 0.1
    rail_keepout_m: float | None = 0.05
    keepout_fallback: bool = True
    rail_smoothing_s: float = 0.1
    transit_vel_scale: float = 1.0
    transit_acc_scale: float = 1.0
    jerk_per_acc: float = 10.0
    lin_speed_mps: float = 0.6
    lin_accel_mps2: float = 1.0
    min_course_length_m: float = 0.1
    max_tilt_deg: float = 60.0
    course_step_m: float = 0.005
    validate: bool = True
    check_collisions: bool = True
    collision_stride: int = 5
    clearance_m: float = 0.0

    def __post_init__(self):
        def bad(field_name, why):
            raise ConfigError(f"JobConfig.{field_name} = {getattr(self, field_name)!r}: {why}")

        for name in ("speed_mps", "accel_mps2", "approach_height_m", "approach_speed_mps",
                     "approach_accel_mps2", "jerk_per_acc", "course_step_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "must be a positive number")
        if self.speed_mps > 2.0:
            bad("speed_mps", "layup speeds above 2 m/s are not plausible")
        for name in ("transit_vel_scale", "transit_acc_scale"):
            if not 0 < getattr(self, name) <= 1:
                bad(name, "must be in (0, 1]")
        if self.assignment not in ASSIGNMENTS:
            bad("assignment", f"use one of {ASSIGNMENTS}")
        if self.order not in ORDERS:
            bad("order", f"use one of {ORDERS}")
        if self.end not in ENDS:
            bad("end", f"use one of {ENDS}")
        if self.start not in STARTS:
            bad("start", f"use one of {STARTS}")
        if not self.plies or any(int(p) != p or p < 0 for p in self.plies):
            bad("plies", "must be a non-empty tuple of ply indices")
        object.__setattr__(self, "plies", tuple(int(p) for p in self.plies))
        if self.courses_per_unit is not None and self.courses_per_unit < 1:
            bad("courses_per_unit", "must be >= 1 or None")
        if self.course_stride < 1:
            bad("course_stride", "must be >= 1")
        if self.collision_stride < 1:
            bad("collision_stride", "must be >= 1")
        for name in ("clearance_m", "park_shift_m", "max_tilt_deg", "rail_smoothing_s"):
            if not getattr(self, name) >= 0:
                bad(name, "must be >= 0")
        if self.rail_keepout_m is not None and not self.rail_keepout_m >= 0:
            bad("rail_keepout_m", "must be None (the carriage follows the head) or >= 0")

    def to_dict(self) -> dict:
        """Plain-JSON form (for manifests)."""
        d = asdict(self)
        d["plies"] = list(self.plies)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> JobConfig:
        """Inverse of :meth:`to_dict`; unknown keys are a :class:`ConfigError`."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"JobConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        values = dict(data)
        if "plies" in values:
            values["plies"] = tuple(values["plies"])
        return cls(**values)


@dataclass(frozen=True, eq=False)
class Program:
    """One robot's program, sampled every ``DT_S`` = 4 ms.

    ``t (T,)`` s, ``q (T, 7)`` joint positions in ``joint_names`` order [m | rad],
    ``T_world_tcp (T, 4, 4)`` the planned TCP pose (FK of ``q`` within 0.5 mm / 0.5 deg),
    ``job_id (T,) int32`` (the course being worked or approached; -1 outside any job),
    ``phase (T,) int8`` (index into :data:`PHASES`), ``can_wait (T,) bool`` (False during
    layup: the head must not stop on the part). ``jobs (J, 3) int32`` lists the robot's
    jobs in order as ``[job_id, ply_index, course_index]``.
    """

    robot: str
    t: np.ndarray
    q: np.ndarray
    T_world_tcp: np.ndarray
    job_id: np.ndarray
    phase: np.ndarray
    can_wait: np.ndarray
    joint_names: tuple[str, ...]
    jobs: np.ndarray

    def __post_init__(self):
        n = len(self.t)
        shapes = {"q": (n, len(self.joint_names)), "T_world_tcp": (n, 4, 4), "job_id": (n,),
                  "phase": (n,), "can_wait": (n,)}
        for key, shape in shapes.items():
            if np.shape(getattr(self, key)) != shape:
                raise ProgramError(f"{key} has shape {np.shape(getattr(self, key))}, expected "
                                   f"{shape}", robot=self.robot)

    @property
    def n_steps(self) -> int:
        """Number of 4 ms steps ``T``."""
        return len(self.t)

    @property
    def duration_s(self) -> float:
        """Programme duration in seconds (``(T - 1) * dt``)."""
        return float(self.t[-1]) if len(self.t) else 0.0

    def phase_steps(self) -> dict[str, int]:
        """Number of steps spent in each phase."""
        counts = np.bincount(self.phase, minlength=len(PHASES))
        return {name: int(c) for name, c in zip(PHASES, counts, strict=True)}


def save_program(program: Program, path) -> None:
    """Write ``program`` as a bit-reproducible ``.npz`` (atomic)."""
    atomic_save_npz(path, {
        "t": program.t, "q": program.q, "T_world_tcp": program.T_world_tcp,
        "job_id": program.job_id.astype(np.int32), "phase": program.phase.astype(np.int8),
        "can_wait": program.can_wait.astype(bool),
        "joint_names": np.array(program.joint_names, dtype=np.str_),
        "robot": np.array(program.robot, dtype=np.str_),
        "jobs": program.jobs.astype(np.int32).reshape(-1, 3),
        "phases": np.array(PHASES, dtype=np.str_),
    })


_PROGRAM_KEYS = ("t", "q", "T_world_tcp", "job_id", "phase", "can_wait", "joint_names")


def load_program(path) -> Program:
    """Read a program written by :func:`save_program` (untrusted file: no pickle)."""
    from robots.errors import InputFileError

    data = load_npz(path, required=_PROGRAM_KEYS)
    try:
        names = tuple(str(s) for s in data["joint_names"].tolist())
        robot = str(data["robot"]) if "robot" in data else "robot"
        phase = data["phase"].astype(np.int8)
        if phase.size and (phase.min() < 0 or phase.max() >= len(PHASES)):
            raise InputFileError(f"{path}: phase codes outside 0..{len(PHASES) - 1}")
        jobs = data.get("jobs", np.zeros((0, 3), np.int32)).astype(np.int32).reshape(-1, 3)
        return Program(robot, data["t"].astype(float), data["q"].astype(float),
                       data["T_world_tcp"].astype(float), data["job_id"].astype(np.int32),
                       phase, data["can_wait"].astype(bool), names, jobs)
    except ProgramError as exc:
        raise InputFileError(f"{path}: inconsistent program ({exc})") from None
    except (ValueError, TypeError) as exc:
        raise InputFileError(f"{path}: malformed program arrays ({exc})") from None


# ----------------------------------------------------------------------------- geometry

def tcp_frames(p: np.ndarray, n: np.ndarray, t: np.ndarray) -> np.ndarray:
    """TCP poses ``(N, 4, 4)`` on the surface: ``z`` = -normal (compaction into the part),
    ``x`` = layup direction, ``y = z x x`` (the roller axis), origin on the surface."""
    z = -n
    x = t - np.einsum("ij,ij->i", t, z)[:, None] * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    T = np.zeros((len(p), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, p
    T[:, 3, 3] = 1.0
    return T


def _job_poses(course: Course, cfg: JobConfig, approach_scale: float = 1.0,
               ramp_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Cartesian TCP poses of approach + layup + retract ``(N, 4, 4)`` and phase codes.

    ``approach_scale`` (<= 1) slows the approach and retract (speed and acceleration),
    ``ramp_scale`` (<= 1) softens the layup's start and stop ramps (the cruise speed stays).
    """
    s = speed_profile(course.length_m, cfg.speed_mps, cfg.accel_mps2 * ramp_scale)
    p, n, t = course.frames_at(s)
    layup = tcp_frames(p, n, t)
    h = speed_profile(cfg.approach_height_m, cfg.approach_speed_mps * approach_scale,
                      cfg.approach_accel_mps2 * approach_scale)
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


# ----------------------------------------------------------------------------- assignment

@dataclass(frozen=True)
class _Group:
    """Units on one rail working one part (its courses)."""

    unit_indices: tuple[int, ...]  # sorted by home rail position
    part: Part


def _rail_axis(unit) -> tuple[np.ndarray, np.ndarray]:
    chain = unit.chain
    origin = chain.T_prev_joint[0][:3, 3]
    direction = chain.T_prev_joint[0][:3, :3] @ chain.axis[0]
    return origin, direction / np.linalg.norm(direction)


def _groups(cell_model, part: Part) -> list[_Group]:
    cell = cell_model.config
    by_rail: dict[str, list[int]] = {}
    for i, unit in enumerate(cell_model.units):
        by_rail.setdefault(unit.rail_name, []).append(i)
    groups = []
    for on_rail in by_rail.values():
        indices = sorted(on_rail, key=lambda i: cell_model.units[i].home_q[0])
        unit_part = part
        if part.mould_side != 0:
            side = cell.unit_side(indices[0])
            if side != part.mould_side:
                unit_part = place_on_mould(part, side, cell.mould)
        groups.append(_Group(tuple(indices), unit_part))
    return groups


def cell_parts(cell_model, part: Part) -> tuple[Part, ...]:
    """The parts the cell's units lay: ``part`` and, on a double-sided mould with units on
    both rails, its mirror image on the other face (what :func:`plan_programs` uses; show
    and collision-check all of them)."""
    out: list[Part] = []
    for group in _groups(cell_model, part):
        if not any(g is group.part for g in out):
            out.append(group.part)
    return tuple(out)


def _split_zones(x: np.ndarray, lengths: np.ndarray, n_units: int, mode: str,
                 x_lo: float, x_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Zone of each course ``(C,)`` and zone boundaries ``(n_units + 1,)`` along the rail."""
    if mode == "zones" or len(x) < n_units:
        bounds = np.linspace(x_lo, x_hi, n_units + 1)
    else:  # balanced: contiguous groups of about equal total length
        order = np.argsort(x, kind="stable")
        cum = np.cumsum(lengths[order])
        bounds = [x_lo]
        for k in range(1, n_units):
            # the cut whose left share is nearest to k / n of the total
            j = int(np.argmin(np.abs(cum[:-1] - cum[-1] * k / n_units)))
            bounds.append(0.5 * (x[order[j]] + x[order[j + 1]]))
        bounds.append(x_hi)
        bounds = np.asarray(bounds)
    zone = np.clip(np.searchsorted(bounds, x, side="right") - 1, 0, n_units - 1)
    return zone, bounds


def _cut_courses(courses: list[Course], part: Part, cfg: JobConfig, origin: np.ndarray,
                 direction: np.ndarray, inner_bounds) -> list[Course]:
    """Course pieces inside the layup window (normal within ``max_tilt_deg`` of the part's
    layup direction) and on one side of every zone boundary; pieces shorter than
    ``min_course_length_m`` are dropped."""
    axis = part.T_world_part[:3, 2]
    cos_max = math.cos(math.radians(cfg.max_tilt_deg))
    out = []
    for c in courses:
        ok = c.n @ axis >= cos_max
        x = (c.p - origin) @ direction
        side = np.searchsorted(np.asarray(inner_bounds, dtype=float), x)
        label = np.where(ok, side, -1)
        cuts = np.flatnonzero(np.diff(label) != 0) + 1
        for run in np.split(np.arange(len(label)), cuts):
            if label[run[0]] < 0 or len(run) < 2:
                continue
            piece = c.piece(int(run[0]), int(run[-1]))
            if piece.length_m >= cfg.min_course_length_m:
                out.append(piece)
    return out


def _select(courses: list[tuple[int, Course]], boundary_x: list[float], cfg: JobConfig,
            x_of, rng) -> list[tuple[int, Course]]:
    """Pick and order one unit's courses: ``[(job_id, course), ...]``."""
    if not courses:
        return []
    def dist(c):
        return min(abs(x_of(c[1]) - b) for b in boundary_x)
    near_first = sorted(courses, key=lambda c: (dist(c), c[0]))
    if not cfg.full_ply and cfg.courses_per_unit is not None:
        if boundary_x:
            near_first = [c for c in near_first if dist(c) >= cfg.boundary_margin_m] or near_first
        away = [c for c in near_first if dist(c) >= cfg.boundary_gap_m]
        near_first = (away or near_first)[::cfg.course_stride][:cfg.courses_per_unit]
    if cfg.order == "outside_in":
        chosen = near_first[::-1]
    elif cfg.order == "inside_out":
        chosen = near_first
    else:
        chosen = [near_first[i] for i in rng.permutation(len(near_first))]
    # plies in book order: a later ply is laid only after the earlier one
    return sorted(chosen, key=lambda c: cfg.plies.index(c[1].ply_index))


# ----------------------------------------------------------------------------- motion

def _ruckig_transit(unit, q0: np.ndarray, q1: np.ndarray, cfg: JobConfig) -> np.ndarray:
    """Time-optimal jerk-limited joint move ``q0 -> q1`` sampled at 4 ms, ``(N, 7)``,
    starting and ending at rest; includes ``q0`` and ``q1``."""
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
    vmax = unit.vel_limit * cfg.transit_vel_scale
    amax = unit.acc_limit * cfg.transit_acc_scale
    inp.max_velocity = vmax.tolist()
    inp.max_acceleration = amax.tolist()
    inp.max_jerk = (amax * cfg.jerk_per_acc).tolist()
    inp.duration_discretization = ruckig.DurationDiscretization.Discrete
    traj = ruckig.Trajectory(dof)
    result = otg.calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise ProgramError(f"Ruckig could not plan the transit ({result})", robot=unit.name)
    n = int(round(traj.duration / DT_S))
    out = np.empty((n + 1, dof))
    for k in range(n + 1):
        out[k] = traj.at_time(k * DT_S)[0]
    out[0], out[-1] = q0, q1
    return out


def _smooth(x: np.ndarray, sigma_steps: float) -> np.ndarray:
    if sigma_steps <= 0 or len(x) < 3:
        return x
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_steps, mode="nearest")


def _rail_track(unit, poses: np.ndarray, lo: float, hi: float, cfg: JobConfig) -> np.ndarray:
    """Smooth rail positions ``(N,)`` for Cartesian poses: square to the TCP, in the zone."""
    origin, direction = _rail_axis(unit)
    s = (poses[:, :3, 3] - origin) @ direction + unit.config.rail_lead_m
    target = np.clip(s, lo, hi)
    return np.clip(_smooth(target, cfg.rail_smoothing_s / DT_S), lo, hi)


def _ik(unit, poses, q_seed, rail, job: int, step0: int) -> np.ndarray:
    from robots.ik import solve_ik

    try:
        return solve_ik(unit, poses, q_seed, rail_m=rail)
    except UnreachableError as exc:
        m = re.search(r"at step (\d+) of", str(exc))
        step = step0 + int(m.group(1)) if m else step0
        raise UnreachableCourseError(
            f"course pose not reachable ({exc}); move the part closer to the rail, assign the "
            "course to another unit or drop it", robot=unit.name, job=job, step=step) from None


class _Builder:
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


def _job_collides(unit, q: np.ndarray, phase: np.ndarray, cfg: JobConfig, bodies) -> bool:
    """Whether the approach-layup-retract joints ``q`` hit the unit itself or the cell
    (roller contact with the part and mould allowed), checked every few steps."""
    from .collide import first_collision

    if not cfg.check_collisions:
        return False
    steps = np.unique(np.r_[np.arange(0, len(q), 4 * cfg.collision_stride), len(q) - 1])
    names = frozenset(b.name for b in bodies if b.name.startswith("part:") or b.name == "mould")
    hit = first_collision(unit, q, bodies, steps=steps, contact=np.ones(len(q), dtype=bool),
                          contact_links=CONTACT_LINKS, contact_bodies=names,
                          clearance_m=cfg.clearance_m)
    return hit is not None


def _transit_collides(unit, path, cfg: JobConfig, bodies) -> bool:
    from .collide import first_collision

    if not cfg.check_collisions or not bodies:
        return False
    steps = np.unique(np.r_[np.arange(0, len(path), cfg.collision_stride), len(path) - 1])
    hit = first_collision(unit, path, bodies, steps=steps,
                          contact=np.zeros(len(path), dtype=bool), clearance_m=cfg.clearance_m)
    return hit is not None


def _cartesian_lift(unit, q0: np.ndarray, height_m: float, cfg: JobConfig, job: int,
                    step0: int) -> np.ndarray:
    """Joint path ``(N, 7)`` that moves the TCP from ``q0`` straight back along its tool
    axis by ``height_m`` (approach speed profile, rail fixed)."""
    from robots.kinematics import fk_tcp

    T0 = fk_tcp(unit, q0)
    scale = 1.0
    for _ in range(4):
        h = speed_profile(height_m, cfg.approach_speed_mps * scale,
                          cfg.approach_accel_mps2 * scale)
        poses = np.repeat(T0[None], len(h), axis=0)
        poses[:, :3, 3] = T0[:3, 3] - h[:, None] * T0[:3, 2]
        q = _ik(unit, poses, q0, np.full(len(h), q0[0]), job, step0)
        q[0] = q0
        worst = _acc_ratio(unit, q)
        if worst <= 0.95 or scale <= 0.25:
            break
        scale = max(0.25, scale * 0.9 / worst)
    return q


def _acc_ratio(unit, q: np.ndarray) -> float:
    """Largest |joint acceleration| / limit along ``q (N, 7)`` (finite differences)."""
    if len(q) < 3:
        return 0.0
    return float((np.abs(np.diff(q, 2, axis=0)) / DT_S**2 / unit.acc_limit).max())


def _plan_transit(unit, q0, q1, cfg: JobConfig, bodies, lift0: bool, lift1: bool, job: int,
                  step0: int, direct: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """Transit ``q0 -> q1`` (``(N, 7)``, both included) and whether it is collision-free.

    First the direct Ruckig move; if that hits the cell, the part or the unit itself, the
    head first backs off the surface in a straight line along its tool axis (``lift0``),
    moves in joint space, and comes down in a straight line to ``q1`` (``lift1``), for
    growing heights.
    """
    if direct is None:
        direct = _ruckig_transit(unit, q0, q1, cfg)
    if not _transit_collides(unit, direct, cfg, bodies):
        return direct, True
    if not (lift0 or lift1):
        return direct, False
    for height in (0.05, 0.1, 0.2, 0.35):
        try:
            up = _cartesian_lift(unit, q0, height, cfg, job, step0) if lift0 else q0[None]
            down = (_cartesian_lift(unit, q1, height, cfg, job, step0)[::-1] if lift1
                    else q1[None])
        except UnreachableCourseError:
            continue
        # a straight line of the head between the lifted poses (an industrial LIN move)
        line = _linear_move(unit, up[-1], down[0], cfg, job, step0)
        if line is not None:
            path = np.concatenate([up, line[1:], down[1:]])
            if not _transit_collides(unit, path, cfg, bodies):
                return path, True
        middle = _ruckig_transit(unit, up[-1], down[0], cfg)
        path = np.concatenate([up, middle[1:], down[1:]])
        if not _transit_collides(unit, path, cfg, bodies):
            return path, True
        # over a convex part the joint-space move can still sag onto it: pass through a
        # pose above the middle of the two lifted poses, backed off by the same height
        via = _via_pose(unit, up[-1], down[0], height)
        try:
            q_via = _ik(unit, via[None], up[-1], 0.5 * (up[-1][0] + down[0][0]), job, step0)[0]
        except UnreachableCourseError:
            continue
        a = _ruckig_transit(unit, up[-1], q_via, cfg)
        c = _ruckig_transit(unit, q_via, down[0], cfg)
        path = np.concatenate([up, a[1:], c[1:], down[1:]])
        if not _transit_collides(unit, path, cfg, bodies):
            return path, True
    return direct, False  # validation names the collision


def _linear_move(unit, qa: np.ndarray, qb: np.ndarray, cfg: JobConfig, job: int,
                 step0: int) -> np.ndarray | None:
    """Joint path ``(N, 7)`` moving the TCP on a straight line from its pose at ``qa`` to
    that at ``qb`` (orientation slerped, rail linear), ramped, slowed down until within the
    joint limits; None if the IK lands on another branch than ``qb`` or limits stay broken.
    """
    from scipy.spatial.transform import Rotation, Slerp

    from robots.kinematics import fk_tcp

    Ta, Tb = fk_tcp(unit, qa), fk_tcp(unit, qb)
    dist = float(np.linalg.norm(Tb[:3, 3] - Ta[:3, 3]))
    angle = float(_rotation_angle(Ta[None, :3, :3], Tb[None, :3, :3])[0])
    length = max(dist, 0.3 * angle, 1e-6)  # 0.3 m of travel per radian of head turn
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([Ta[:3, :3], Tb[:3, :3]])))
    scale = 1.0
    for _ in range(4):
        lam = speed_profile(length, cfg.lin_speed_mps * scale, cfg.lin_accel_mps2 * scale)
        lam = lam / length
        poses = np.repeat(Ta[None], len(lam), axis=0)
        poses[:, :3, 3] = Ta[:3, 3] + lam[:, None] * (Tb[:3, 3] - Ta[:3, 3])
        poses[:, :3, :3] = slerp(lam).as_matrix()
        rail = qa[0] + lam * (qb[0] - qa[0])
        try:
            q = _ik(unit, poses, qa, rail, job, step0)
        except UnreachableCourseError:
            return None
        if np.abs(q[-1] - qb).max() > 1e-3:
            return None  # ended on another IK branch than the target joints
        q[0], q[-1] = qa, qb
        vel = (np.abs(np.diff(q, axis=0)) / DT_S / unit.vel_limit).max()
        worst = max(_acc_ratio(unit, q), vel)
        if worst <= 0.95:
            return q
        scale *= 0.9 / worst
    return None


def _via_pose(unit, qa: np.ndarray, qb: np.ndarray, height_m: float) -> np.ndarray:
    """TCP pose ``(4, 4)`` midway between the poses at ``qa`` and ``qb``, backed off along
    their mean tool axis by ``height_m``, oriented as at ``qa``."""
    from robots.kinematics import fk_tcp

    Ta, Tb = fk_tcp(unit, qa), fk_tcp(unit, qb)
    axis = Ta[:3, 2] + Tb[:3, 2]
    axis /= max(np.linalg.norm(axis), 1e-9)
    T = Ta.copy()
    T[:3, 3] = 0.5 * (Ta[:3, 3] + Tb[:3, 3]) - height_m * axis
    return T


def _solve_job(unit, course: Course, q_seed, rail_lo, rail_hi, cfg: JobConfig, job_id: int,
               step0: int):
    """Poses, phases and IK joints of one job. Where a joint would exceed its acceleration
    limit, the approach / retract are slowed and the layup ramps softened (the layup cruise
    speed is kept), up to 4 times; what remains is left for validation to name."""
    # Seed the tool roll near the middle of its range: the solution then has a turn of
    # margin either way (the caller may add a full turn for a shorter transit).
    q_seed = np.array(q_seed, dtype=float)
    q_seed[-1] = (q_seed[-1] + np.pi) % (2 * np.pi) - np.pi
    lift_scale = ramp_scale = 1.0
    for _ in range(5):
        poses, phase = _job_poses(course, cfg, lift_scale, ramp_scale)
        rail = _rail_track(unit, poses, rail_lo, rail_hi, cfg)
        q = _ik(unit, poses, q_seed, rail, job_id, step0)
        jump = np.abs(np.diff(q, axis=0)) > 5.0 * unit.vel_limit * DT_S
        if jump.any() or np.abs(q[:, 0] - rail).max() > 1e-6:
            step = int(np.argwhere(jump)[0, 0]) + 1 if jump.any() else 0
            raise UnreachableCourseError(
                "the course is reachable only by switching IK branch (or moving the carriage "
                "out of its zone) on the way", robot=unit.name, job=job_id, step=step0 + step)
        acc = (np.abs(np.diff(q, 2, axis=0)) / DT_S**2 / unit.acc_limit).max(axis=1)
        mid = phase[1:-1]
        lift = (mid == APPROACH) | (mid == RETRACT)
        worst_lift = float(acc[lift].max()) if lift.any() else 0.0
        worst_lay = float(acc[mid == LAYUP].max()) if (mid == LAYUP).any() else 0.0
        done = True
        if worst_lift > 0.95 and lift_scale > 0.25:
            lift_scale = max(0.25, lift_scale * 0.9 / worst_lift)
            done = False
        if worst_lay > 0.95 and ramp_scale > 0.25:
            ramp_scale = max(0.25, ramp_scale * 0.9 / worst_lay)
            done = False
        if done:
            break
    return poses, phase, q


def _plan_unit(unit, jobs: list[tuple[int, Course]], rail_lo: float, rail_hi: float,
               outward: float, cfg: JobConfig, bodies) -> Program:
    from robots.kinematics import fk_tcp

    b = _Builder(unit)
    q_cur = unit.home_q.copy()
    q_cur[0] = float(np.clip(q_cur[0], rail_lo, rail_hi))
    on_part = False  # the head is just above the part (after a retract)
    if cfg.start == "home":
        b.add(q_cur[None], None, NO_JOB, IDLE, drop_first=False)
    tcp_now = fk_tcp(unit, q_cur)[:3, 3]
    for job_id, planned in jobs:
        # Lay the course in the direction with the quicker collision-free transit from the
        # current pose (reversing a course turns the head half a turn about its axis). The
        # tool roll (last joint) may also reach the same pose one turn either way, which
        # changes the way the head turns (and whether its creel sweeps past the forearm).
        first = b.n == 0 and cfg.start == "first_course"
        candidates = []  # (transit steps, poses, phase, q_job, transit or None)
        seeds = [q_cur, unit.home_q.copy()]  # continue, or restart from the home branch
        seeds[1][0] = q_cur[0]
        solutions, error = [], None
        for course in (planned, planned.reversed()):
            for seed in seeds:
                try:
                    solutions.append((course, *_solve_job(unit, course, seed, rail_lo, rail_hi,
                                                          cfg, job_id, b.n)))
                except UnreachableCourseError as exc:
                    error = error or exc
        if not solutions:
            raise error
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
                direct = _ruckig_transit(unit, q_cur, q_job[0], cfg)
                candidates.append((len(direct), poses, phase, q_job, direct))
        candidates.sort(key=lambda c: c[0])
        # quickest candidate whose job is free of self / static collisions (roller contact
        # allowed) and whose direct transit is free; checked lazily, in that order
        chosen, blocked = None, []
        for cand in candidates:
            if _job_collides(unit, cand[3], cand[2], cfg, bodies):
                continue
            if first or not _transit_collides(unit, cand[4], cfg, bodies):
                chosen = cand
                break
            blocked.append(cand)
        if chosen is None and not first:
            # lift off the surface on the way, for each job-clean candidate in turn
            for cand in blocked or candidates[:1]:
                transit, ok = _plan_transit(unit, q_cur, cand[3][0], cfg, bodies, on_part,
                                            True, job_id, b.n, direct=cand[4])
                if ok or chosen is None:
                    chosen = (*cand[:4], transit)
                if ok:
                    break
        if chosen is None:
            chosen = candidates[0]
        _, poses, phase, q_job, transit = chosen
        if transit is not None:
            b.add(transit, None, job_id, TRANSIT, drop_first=True)
        b.add(q_job, poses, job_id, phase, drop_first=b.n > 0)
        q_cur = q_job[-1].copy()
        tcp_now = poses[-1, :3, 3]
        on_part = True
    if b.n == 0:
        b.add(q_cur[None], None, NO_JOB, IDLE, drop_first=False)
    if cfg.end == "park" and jobs:
        transit = _park(unit, q_cur, outward, cfg, bodies, b.n)
        b.add(transit, None, NO_JOB, TRANSIT, drop_first=True)
    elif cfg.end == "home" and jobs:
        q_end = unit.home_q.copy()
        transit, _ = _plan_transit(unit, q_cur, q_end, cfg, bodies, on_part, False, NO_JOB,
                                   b.n)
        b.add(transit, None, NO_JOB, TRANSIT, drop_first=True)
    return b.program([[j, c.ply_index, c.index] for j, c in jobs])


def _park(unit, q_cur: np.ndarray, outward: float, cfg: JobConfig, bodies,
          step0: int) -> np.ndarray:
    """Leave the part: back the head off by ``park_lift_m`` in a straight line (or stay at
    the retract height), then run the carriage ``park_shift_m`` away from the neighbours
    with the arm still; if that is blocked, the arm's home pose at the shifted rail
    position instead."""
    rail = float(np.clip(q_cur[0] + outward * cfg.park_shift_m, unit.lower[0], unit.upper[0]))
    for lift in (cfg.park_lift_m, 0.0):  # backed off, or at the retract height
        try:
            up = (_cartesian_lift(unit, q_cur, lift, cfg, NO_JOB, step0) if lift > 0
                  else q_cur[None])
        except UnreachableCourseError:
            continue
        q_end = up[-1].copy()
        q_end[0] = rail
        path = np.concatenate([up, _ruckig_transit(unit, up[-1], q_end, cfg)[1:]])
        if not _transit_collides(unit, path, cfg, bodies):
            return path
    q_end = unit.home_q.copy()
    q_end[0] = rail
    return _plan_transit(unit, q_cur, q_end, cfg, bodies, True, False, NO_JOB, step0)[0]


def _collision_bodies(cell_model, part: Part):
    """The cell's static bodies plus the part's mesh (one body per part object, so its FCL
    model is built once)."""
    from robots.model import MeshBody

    tiles = part.__dict__.get("_mesh_tiles")
    if tiles is None:
        # tiles (about 0.5 m square) so that box culling skips most of a large part
        v, f = part.vertices_world, part.faces
        centre = v[f].mean(axis=1)
        lo, hi = centre.min(axis=0), centre.max(axis=0)
        n_bins = np.maximum(1, np.ceil((hi - lo) / 0.5)).astype(int)
        key = np.minimum(((centre - lo) / np.maximum(hi - lo, 1e-9) * n_bins).astype(int),
                         n_bins - 1)
        flat = np.ravel_multi_index(key.T, n_bins)
        tiles = []
        for k in np.unique(flat):
            faces = f[flat == k]
            used, inverse = np.unique(faces, return_inverse=True)
            tiles.append(MeshBody(f"part:{part.name}", v[used], inverse.reshape(-1, 3)))
        tiles = tuple(tiles)
        part.__dict__["_mesh_tiles"] = tiles
    return tuple(cell_model.static_bodies) + tiles


def _plan_group(cell_model, group: _Group, units, courses, zone, bounds, x_of,
                cfg: JobConfig, rng, bodies) -> dict[int, Program]:
    """Programs of the units of one rail: ``{unit index: Program}``."""
    out = {}
    for k, (ui, unit) in enumerate(zip(group.unit_indices, units, strict=True)):
        # courses nearest the neighbours' zones first; a unit alone on its rail works
        # near its home position
        inner = [float(bounds[j]) for j in (k, k + 1) if 0 < j < len(units)]
        if not inner:
            inner = [float(unit.home_q[0])]
        mine = [courses[i] for i in np.flatnonzero(zone == k)]
        jobs = _select(mine, inner, cfg, x_of, rng)
        lo, hi = float(unit.lower[0]), float(unit.upper[0])
        if cfg.rail_keepout_m is not None:
            half = unit.config.carriage_size_m[0] / 2 + cfg.rail_keepout_m
            lo = lo if k == 0 else max(lo, bounds[k] + half)
            hi = hi if k == len(units) - 1 else min(hi, bounds[k + 1] - half)
        if lo > hi:
            raise ConfigError(f"unit {unit.name!r}: its rail zone [{bounds[k]:.2f}, "
                              f"{bounds[k + 1]:.2f}] m is shorter than its carriage")
        outward = 0.0
        if len(units) > 1:
            outward = -1.0 if k == 0 else (1.0 if k == len(units) - 1 else 0.0)
        program = _plan_unit(unit, jobs, lo, hi, outward, cfg, bodies)
        if cfg.validate:
            validate_program(unit, program, cell_model, group.part, cfg)
        out[ui] = program
    return out


def plan_programs(cell_model, part: Part, plybook: PlyBook, config: JobConfig | None = None,
                  seed: int = 0) -> tuple[Program, ...]:
    """One validated :class:`Program` per unit of ``cell_model`` (robot order).

    Raises :class:`~jobs.errors.ProgramError` subclasses naming robot, job and step.
    """
    cfg = JobConfig() if config is None else config
    if not isinstance(plybook, PlyBook):
        raise ConfigError(f"plybook must be a PlyBook, got {type(plybook).__name__}")
    for p in cfg.plies:
        if p >= len(plybook):
            raise ConfigError(f"JobConfig.plies: ply index {p} is not in the ply book "
                              f"({len(plybook)} plies)")
    rng = np.random.default_rng(seed)
    programs: dict[int, Program] = {}
    next_job = 0
    for group in _groups(cell_model, part):
        units = [cell_model.units[i] for i in group.unit_indices]
        bodies = _collision_bodies(cell_model, group.part)
        origin, direction = _rail_axis(units[0])
        def x_of(course, origin=origin, direction=direction):
            return float((course.centroid - origin) @ direction)
        planned: list[Course] = []
        for ply_index in cfg.plies:
            planned.extend(plan_ply_courses(group.part, plybook[ply_index],
                                            ply_index=ply_index, step_m=cfg.course_step_m,
                                            min_length_m=cfg.min_course_length_m))
        xs = np.array([x_of(c) for c in planned])
        lengths = np.array([c.length_m for c in planned])
        v = group.part.vertices_world
        span = (v - origin) @ direction
        _, bounds = _split_zones(xs, lengths, len(units), cfg.assignment,
                                 float(span.min()), float(span.max()))
        # cut courses where they leave the layup window and at the zone boundaries
        pieces = _cut_courses(planned, group.part, cfg, origin, direction, bounds[1:-1])
        if not pieces:
            raise CourseError(f"part {group.part.name!r}: no course piece of at least "
                              f"{cfg.min_course_length_m} m lies within "
                              f"{cfg.max_tilt_deg} deg of the part's layup direction")
        courses = [(next_job + i, c) for i, c in enumerate(pieces)]
        next_job += len(pieces)
        xs = np.array([x_of(c) for _, c in courses])
        zone = np.clip(np.searchsorted(bounds, xs, side="right") - 1, 0, len(units) - 1)
        state = rng.bit_generator.state  # a fallback replans with the same draws
        try:
            programs.update(_plan_group(cell_model, group, units, courses, zone, bounds,
                                        x_of, cfg, rng, bodies))
        except ProgramError:
            if cfg.rail_keepout_m is None or not cfg.keepout_fallback:
                raise
            rng.bit_generator.state = state
            follow = dataclasses.replace(cfg, rail_keepout_m=None)
            programs.update(_plan_group(cell_model, group, units, courses, zone, bounds,
                                        x_of, follow, rng, bodies))
    return tuple(programs[i] for i in range(len(cell_model.units)))


# ----------------------------------------------------------------------------- validation

def _rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    c = (np.einsum("nij,nij->n", Ra, Rb) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def validate_program(unit, program: Program, cell_model=None, part: Part | None = None,
                     config: JobConfig | None = None) -> None:
    """Raise the first problem of ``program`` for ``unit`` (robot, job and step named).

    Checks: finite values, joint limits, joint jumps (> 5x the velocity limit in one step),
    velocity and acceleration between steps, FK of ``q`` against ``T_world_tcp``
    (0.5 mm / 0.5 deg) and, given ``cell_model``, self-collision and collision with the
    static cell and ``part`` (the roller may touch the part and the mould while in contact).
    """
    from robots.kinematics import fk_tcp

    cfg = JobConfig() if config is None else config
    q = program.q
    robot = unit.name

    def job_at(step):
        return int(program.job_id[min(max(step, 0), len(q) - 1)])

    if not np.all(np.isfinite(q)):
        step = int(np.argwhere(~np.isfinite(q))[0, 0])
        raise ProgramError("joint positions contain NaN/inf", robot=robot, job=job_at(step),
                           step=step)
    low = q < unit.lower - _LIMIT_TOL
    high = q > unit.upper + _LIMIT_TOL
    if low.any() or high.any():
        step, j = np.argwhere(low | high)[0]
        raise JointLimitError(
            f"joint {unit.joint_names[j]} = {q[step, j]:.4f} outside "
            f"[{unit.lower[j]:.4f}, {unit.upper[j]:.4f}]", robot=robot, job=job_at(step),
            step=int(step))
    if len(q) > 1:
        v = np.diff(q, axis=0) / DT_S
        ratio = np.abs(v) / unit.vel_limit
        if ratio.max() > 5.0:
            step, j = np.argwhere(ratio > 5.0)[0]
            raise JointJumpError(
                f"joint {unit.joint_names[j]} jumps by {q[step + 1, j] - q[step, j]:+.4f} in one "
                f"4 ms step (an IK branch flip?)", robot=robot, job=job_at(step + 1),
                step=int(step + 1))
        if ratio.max() > 1.0 + _LIMIT_TOL:
            step, j = np.argwhere(ratio > 1.0 + _LIMIT_TOL)[0]
            raise JointVelocityError(
                f"joint {unit.joint_names[j]} velocity {v[step, j]:+.3f} exceeds its limit "
                f"{unit.vel_limit[j]:.3f}", robot=robot, job=job_at(step + 1),
                step=int(step + 1))
    if len(q) > 2:
        a = np.diff(q, 2, axis=0) / DT_S**2
        ratio = np.abs(a) / unit.acc_limit
        if ratio.max() > 1.0 + 1e-3:
            step, j = np.argwhere(ratio > 1.0 + 1e-3)[0]
            raise JointVelocityError(
                f"joint {unit.joint_names[j]} acceleration {a[step, j]:+.2f} exceeds its limit "
                f"{unit.acc_limit[j]:.2f}", robot=robot, job=job_at(step + 2),
                step=int(step + 2))
    T_fk = fk_tcp(unit, q)
    pos_err = np.linalg.norm(T_fk[:, :3, 3] - program.T_world_tcp[:, :3, 3], axis=1)
    rot_err = _rotation_angle(T_fk[:, :3, :3], program.T_world_tcp[:, :3, :3])
    bad = (pos_err > _IK_POS_TOL_M) | (rot_err > _IK_ROT_TOL_RAD)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        raise UnreachableCourseError(
            f"FK of q misses the planned TCP pose by {pos_err[step] * 1e3:.2f} mm / "
            f"{math.degrees(rot_err[step]):.2f} deg", robot=robot, job=job_at(step), step=step)
    if cell_model is None or not cfg.check_collisions:
        return
    from .collide import first_collision

    if part is None:
        bodies = tuple(cell_model.static_bodies)
    else:
        bodies = _collision_bodies(cell_model, part)
    contact = program.phase != TRANSIT
    contact &= program.phase != IDLE
    # transits every stride-th step, the slow contact phases (1.2 mm per step) every 4th
    # stride, plus both ends of every phase run
    change = np.flatnonzero(np.diff(program.phase) != 0)
    every = np.arange(0, len(q), cfg.collision_stride)
    slow = contact[every] & (every % (4 * cfg.collision_stride) != 0)
    steps = np.unique(np.r_[every[~slow], change, change + 1, len(q) - 1])
    contact_bodies = frozenset(b.name for b in bodies if b.name.startswith("part:")
                               or b.name == "mould")
    hit = first_collision(unit, q, bodies, steps=steps, contact=contact,
                          contact_links=CONTACT_LINKS, contact_bodies=contact_bodies,
                          clearance_m=cfg.clearance_m)
    if hit is not None:
        raise StaticCollisionError(
            f"{hit.mesh_a} hits {hit.mesh_b} during {PHASES[program.phase[hit.step]]}",
            robot=robot, job=job_at(hit.step), step=hit.step)
