"""Program pieces for job-level planning: one job (course) between two fixed poses, a transit
between two jobs, the park move, and the program composed from them.

A *job piece* is one course with its approach and retract, planned from a canonical IK seed
(the unit's home arm pose, carriage at the course start), so it starts at a fixed pose above
the course start and ends at a fixed pose above its end whatever comes before or after it;
each course has one in its own direction and one reversed. With ``start = first_course``
(the default, as in :func:`jobs.plan_unit`) a program begins at its first job's approach
start; with ``start = home`` (or where the two units' first poses touch) a *start piece*
brings the unit from home to its first job. A *transit piece* joins the end pose of one job
to the start pose of another
(a Ruckig move, lifted off the part where the direct move would touch it), a *park piece*
leaves the part after the last job. Consecutive pieces share their joint sample, which
:func:`compose_program` keeps once, so a program made of pieces ``p_0, p_1, ...`` has
``n_0 + sum(n_k - 1)`` steps and the rows of piece ``k > 0`` are its own rows ``1:``.
That is what lets ``sim.planning`` compose a program's collision matrix from per-piece-pair
blocks.

``course_tasks(cell_model, part, plybook, config)`` lists the courses of the selected plies
of each rail group (cut at the default zone boundaries as :func:`jobs.plan_programs` cuts
them), each unit's carriage window and default zone: the input of the job-level planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.errors import ConfigError

from .config import JobConfig
from .courses import Course, plan_ply_courses
from .errors import CourseError, UnreachableCourseError
from .phases import LAYUP, NO_JOB, TRANSIT
from .program import Program
from .timing import DT_S

PIECE_KINDS = ("start", "job", "transit", "park")
PIECES_VERSION = 2  # bump when a piece planner changes, so that stored pieces are replanned


@dataclass(frozen=True, eq=False)
class Piece:
    """One piece of a unit's program, sampled every 4 ms.

    ``q (T, 7)`` [m | rad], ``T_world_tcp (T, 4, 4)``, ``phase (T,) int8`` (codes of
    :data:`jobs.PHASES`); ``kind`` one of :data:`PIECE_KINDS`; ``job_id`` the course of a job
    piece, the destination job of a start or transit move, -1 for a park move; ``clean``:
    free of self and static collisions (a transit that found no clean way is kept, marked unclean).
    """

    unit: str
    kind: str
    job_id: int
    q: np.ndarray
    T_world_tcp: np.ndarray
    phase: np.ndarray
    clean: bool = True

    def __post_init__(self):
        n = len(self.q)
        if self.kind not in PIECE_KINDS:
            raise ConfigError(f"piece kind {self.kind!r}: use one of {PIECE_KINDS}")
        if n < 2 or self.T_world_tcp.shape != (n, 4, 4) or self.phase.shape != (n,):
            raise ConfigError(f"piece of {self.unit!r} ({self.kind}, job {self.job_id}): "
                              f"inconsistent shapes q {self.q.shape}, T_world_tcp "
                              f"{self.T_world_tcp.shape}, phase {self.phase.shape}")

    @property
    def n_steps(self) -> int:
        """Number of 4 ms samples ``T`` (both end poses included)."""
        return len(self.q)


@dataclass(frozen=True, eq=False)
class CourseTasks:
    """The courses one rail group lays and where its units may work.

    ``unit_indices`` (sorted by home rail position), ``courses`` ``[(job_id, Course)]``,
    ``x_m (C,)`` course centroids along the rail, ``bounds_m (U + 1,)`` default zone
    boundaries, ``zone (C,)`` default unit (position in ``unit_indices``) of each course,
    ``rail_windows`` ``[(lo_m, hi_m)]`` per unit: the carriage stays on its side of every zone
    boundary (half a carriage plus ``rail_keepout_m``; the whole rail if that is None), and
    ``outward (U,)`` the park direction of each unit along the rail.
    """

    unit_indices: tuple[int, ...]
    part: object
    courses: tuple[tuple[int, Course], ...]
    x_m: np.ndarray
    bounds_m: np.ndarray
    zone: np.ndarray
    rail_windows: tuple[tuple[float, float], ...]
    outward: tuple[float, ...]


def course_tasks(cell_model, part, plybook, config: JobConfig | None = None
                 ) -> list[CourseTasks]:
    """The planner's input per rail group (see :class:`CourseTasks`), every course of the
    selected plies (``full_ply`` selection), cut at the default zone boundaries."""
    from .assignment import cut_courses, rail_axis, rail_groups, split_zones

    cfg = JobConfig() if config is None else config
    out = []
    next_job = 0
    for group in rail_groups(cell_model, part):
        units = [cell_model.units[i] for i in group.unit_indices]
        origin, direction = rail_axis(units[0])
        planned: list[Course] = []
        for ply_index in cfg.plies:
            if ply_index >= len(plybook):
                raise ConfigError(f"JobConfig.plies: ply index {ply_index} is not in the ply "
                                  f"book ({len(plybook)} plies)")
            planned.extend(plan_ply_courses(group.part, plybook[ply_index],
                                            ply_index=ply_index, step_m=cfg.course_step_m,
                                            min_length_m=cfg.min_course_length_m))
        xs = np.array([float((c.centroid - origin) @ direction) for c in planned])
        lengths = np.array([c.length_m for c in planned])
        span = (group.part.vertices_world - origin) @ direction
        _, bounds = split_zones(xs, lengths, len(units), cfg.assignment, float(span.min()),
                                float(span.max()))
        pieces = cut_courses(planned, group.part, cfg, origin, direction, bounds[1:-1],
                             group)
        if not pieces:
            raise CourseError(f"part {group.part.name!r}: no course piece of at least "
                              f"{cfg.min_course_length_m} m in the layup window")
        courses = tuple((next_job + i, c) for i, c in enumerate(pieces))
        next_job += len(pieces)
        x = np.array([float((c.centroid - origin) @ direction) for _, c in courses])
        zone = np.clip(np.searchsorted(bounds, x, side="right") - 1, 0, len(units) - 1)
        windows, outward = [], []
        for k, unit in enumerate(units):
            lo, hi = float(unit.lower[0]), float(unit.upper[0])
            if cfg.rail_keepout_m is not None:
                half = unit.config.carriage_size_m[0] / 2 + cfg.rail_keepout_m
                lo = lo if k == 0 else max(lo, float(bounds[k]) + half)
                hi = hi if k == len(units) - 1 else min(hi, float(bounds[k + 1]) - half)
            windows.append((lo, hi))
            outward.append(0.0 if len(units) == 1 else
                           (-1.0 if k == 0 else (1.0 if k == len(units) - 1 else 0.0)))
        out.append(CourseTasks(tuple(group.unit_indices), group.part, courses, x, bounds,
                               zone, tuple(windows), tuple(outward)))
    return out


def job_piece(unit, course: Course, job_id: int, cfg: JobConfig, bodies,
              rail_window: tuple[float, float], reverse: bool = False) -> Piece:
    """The job of ``course`` for ``unit``: approach, layup, retract, from the canonical seed,
    laid in the course's own direction (``reverse``: from its end to its start).

    The carriage stays inside ``rail_window`` (m) and the job is free of self / static
    collisions (the roller may touch the part). Raises :class:`UnreachableCourseError` when
    it is not: the course is not within the unit's reach in that direction. Both
    directions are pieces of their own, so that a unit's order can lay its courses back
    and forth as :func:`jobs.plan_unit` does (the next course begins near where the last
    one ended), instead of every transit running back along a whole course.
    """
    from .obstacles import job_collides
    from .unit_plan import solve_job

    lo, hi = rail_window
    c = course.reversed() if reverse else course
    seed = unit.home_q.copy()
    seed[0] = float(np.clip(c.p[0, 0], lo, hi))
    poses, phase, q = solve_job(unit, c, seed, lo, hi, cfg, job_id, 0)
    if job_collides(unit, q, phase, cfg, bodies):
        raise UnreachableCourseError(
            f"the job hits the unit itself or the cell ({'reversed' if reverse else 'own'} "
            "direction)", robot=unit.name, job=job_id, step=0)
    return Piece(unit.name, "job", int(job_id), q, poses, phase.astype(np.int8))


def _fk_piece(unit, kind: str, job_id: int, q: np.ndarray, phase: int, clean: bool) -> Piece:
    from robots.kinematics import fk_tcp

    return Piece(unit.name, kind, int(job_id), q, fk_tcp(unit, q),
                 np.full(len(q), phase, dtype=np.int8), clean)


def transit_piece(unit, start: Piece, end: Piece, cfg: JobConfig, bodies) -> Piece:
    """The transit from the end pose of ``start`` to the start pose of ``end`` (both on the
    part: the head backs off where the direct Ruckig move would touch it)."""
    from .motion import plan_transit

    q, ok = plan_transit(unit, start.q[-1], end.q[0], cfg, bodies, True, True, end.job_id, 0)
    if len(q) < 2:
        q = np.array([start.q[-1], end.q[0]])
    return _fk_piece(unit, "transit", end.job_id, q, TRANSIT, bool(ok))


def start_piece(unit, end: Piece, rail_window: tuple[float, float], cfg: JobConfig,
                bodies) -> Piece:
    """Into the start pose of ``end`` from home, as :func:`jobs.plan_unit` starts a program
    from home: the home arm pose with the carriage clipped into ``rail_window`` (m), then the
    transit of :func:`jobs.motion.plan_transit` (the direct move, else coming down onto the
    approach start in a straight line)."""
    from .motion import plan_transit

    q_home = unit.home_q.copy()
    q_home[0] = float(np.clip(q_home[0], *rail_window))
    q, ok = plan_transit(unit, q_home, end.q[0], cfg, bodies, False, True, end.job_id, 0)
    if len(q) < 2:
        q = np.array([q_home, end.q[0]])
    return _fk_piece(unit, "start", end.job_id, q, TRANSIT, bool(ok))


def park_piece(unit, start: Piece, outward: float, cfg: JobConfig, bodies) -> Piece:
    """Leave the part after ``start`` (:func:`jobs.motion.park`: back off, carriage away)."""
    from .motion import park

    q = park(unit, start.q[-1], outward, cfg, bodies, 0)
    if len(q) < 2:
        q = np.array([start.q[-1], start.q[-1]])
    return _fk_piece(unit, "park", NO_JOB, q, TRANSIT, True)


def compose_program(unit, pieces, jobs) -> Program:
    """The program of ``pieces`` (consecutive ones share their joint sample, kept once).

    ``jobs``: ``[(job_id, ply_index, course_index)]`` in lay order. Raises
    :class:`ConfigError` when two consecutive pieces do not meet.
    """
    if not pieces:
        raise ConfigError(f"unit {unit.name!r}: a program needs at least one piece")
    q, T, job, phase = [], [], [], []
    for k, p in enumerate(pieces):
        if k and np.abs(p.q[0] - pieces[k - 1].q[-1]).max() > 1e-9:
            raise ConfigError(f"unit {unit.name!r}: piece {k} ({p.kind}, job {p.job_id}) does "
                              f"not start where piece {k - 1} ends")
        s = slice(1 if k else 0, None)
        q.append(p.q[s])
        T.append(p.T_world_tcp[s])
        phase.append(p.phase[s])
        job.append(np.full(len(p.q[s]), p.job_id, dtype=np.int32))
    q_all = np.concatenate(q)
    ph = np.concatenate(phase)
    return Program(unit.name, np.arange(len(q_all)) * DT_S, q_all, np.concatenate(T),
                   np.concatenate(job), ph, ph != LAYUP, tuple(unit.joint_names),
                   np.asarray(jobs, np.int32).reshape(-1, 3))
