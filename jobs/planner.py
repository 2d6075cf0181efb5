"""``plan_programs``: the part's courses -> one validated :class:`Program` per unit.

Robot programs are joint trajectories sampled every 4 ms, each step labelled.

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
6. Validation (:func:`jobs.validation.validate_program`): FK reproduces the planned
   TCP pose, joint limits, joint jumps, velocity and acceleration limits between steps,
   self-collision and collision with the static cell and the part (the roller may touch
   the part and the mould during approach, layup and retract). Errors name robot, job and step.

``seed`` only matters for ``order="shuffle"``; the same inputs give bit-identical programs.

Modules: :mod:`jobs.config` (JobConfig), :mod:`jobs.program` (Program and its npz),
:mod:`jobs.assignment` (steps 2-3), :mod:`jobs.unit_plan` and :mod:`jobs.motion` (steps
4-5), :mod:`jobs.obstacles` (what moves are checked against), :mod:`jobs.validation` (6).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from robots.errors import ConfigError

from .assignment import (
    RailGroup,
    cut_courses,
    rail_axis,
    rail_groups,
    select_courses,
    split_zones,
)
from .config import JobConfig
from .courses import Course, plan_ply_courses
from .errors import CourseError, ProgramError, UnreachableCourseError
from .obstacles import collision_bodies
from .parts import Part
from .plies import PlyBook
from .program import Program, save_program
from .unit_plan import plan_unit
from .validation import validate_program


def plan_group(cell_model, group: RailGroup, units, courses, zone, bounds, x_of,
                cfg: JobConfig, rng, bodies, unreachable=None) -> dict[int, Program]:
    """Programs of the units of one rail: ``{unit index: Program}``.

    A course that its zone's unit cannot reach (no IK branch within its rail zone) is
    handed to a neighbour on the rail (laid last by it, next to the shared boundary). If
    neither reaches it, its own unit lays it (last) with its carriage let into the
    neighbour's side of the keep-out by the least of :data:`BOUNDARY_REACH_M` that works,
    for that job only (the carriages may then meet: real collision cells, the neighbour
    waits). What no unit of the rail reaches is recorded in ``unreachable`` as ``(robot,
    ply index, course index, job id, reason)``, or, without that list, raises the first
    unit's :class:`UnreachableCourseError`.
    """
    plans = []  # per unit on the rail: (jobs, rail lo, rail hi, outward)
    for k, unit in enumerate(units):
        # courses nearest the neighbours' zones first; a unit alone on its rail works
        # near its home position
        inner = [float(bounds[j]) for j in (k, k + 1) if 0 < j < len(units)]
        if not inner:
            inner = [float(unit.home_q[0])]
        mine = [courses[i] for i in np.flatnonzero(zone == k)]
        jobs = select_courses(mine, inner, cfg, x_of, rng)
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
        elif group.facing_bases_m is not None:
            # alone on a rail that shares the part with others (the fuselage layout): park
            # beyond an end of the part, the first half of the rails at -x, the rest at +x
            outward = -1.0 if 2 * group.facing_index < len(group.facing_bases_m) else 1.0
        plans.append((jobs, lo, hi, outward))
    job_rails: list[dict] = [{} for _ in units]  # per unit: {job id: (rail lo, hi)}
    programs, missed = plan_units(units, plans, cfg, bodies)
    course_of = dict(courses)
    left = []
    for k, local in enumerate(missed):
        for item in local:
            job_id = item[3]
            for nb in (k - 1, k + 1):
                if not 0 <= nb < len(units):
                    continue
                jobs, lo, hi, outward = plans[nb]
                extra = [*jobs, (job_id, course_of[job_id])]
                trial: list = []
                program = plan_unit(units[nb], extra, lo, hi, outward, cfg, bodies, trial,
                                    job_rails[nb])
                if not any(t[3] == job_id for t in trial):
                    plans[nb] = (extra, lo, hi, outward)
                    programs[nb] = program
                    break
            else:
                if not _lay_with_carriage_in(units, k, plans, job_rails, programs, job_id,
                                             course_of[job_id], cfg, bodies):
                    left.append(item)
    for k in _first_poses_in_contact(units, programs, cfg):
        jobs, lo, hi, outward = plans[k]
        missed_home: list = []
        program = plan_unit(units[k], jobs, lo, hi, outward, cfg, bodies, missed_home,
                            job_rails[k], from_home=True)
        if not missed_home:  # from home, every course it laid is still laid
            programs[k] = program
    if left and unreachable is None:
        robot, ply, course, job, reason = left[0]
        raise UnreachableCourseError(
            f"ply {ply} course {course} is out of reach of every unit on the rail "
            f"({reason})", robot=robot, job=job)
    if unreachable is not None:
        unreachable.extend(left)
    out = {}
    for ui, unit, program in zip(group.unit_indices, units, programs, strict=True):
        if cfg.validate:
            validate_program(unit, program, cell_model, group.part, cfg)
        out[ui] = program
    return out


def plan_units(units, plans, cfg: JobConfig, bodies) -> tuple[list[Program], list[list]]:
    """``plan_unit`` of every unit of one rail with its plan ``(jobs, rail lo, rail hi,
    outward)``: ``(programs, missed courses per unit)``, as planning them one after the other
    gives. The odd-numbered units are planned in one forked child process while this
    process plans the even-numbered ones (two cores: a whole part's two programs in about
    half the time). The child hands each program back as :func:`save_program`'s ``.npz``
    (every array exactly) and its missed courses as JSON; a unit whose child result is
    missing (the child failed, e.g. with a :class:`ProgramError`) is planned again here, so
    errors are raised here, as without the child. Without ``fork`` (not on Linux) or with
    one unit, every unit is planned here."""
    import multiprocessing
    import tempfile
    from pathlib import Path

    def plan(k: int):
        jobs, lo, hi, outward = plans[k]
        local: list = []
        return plan_unit(units[k], jobs, lo, hi, outward, cfg, bodies, local), local

    results: dict[int, tuple[Program, list]] = {}
    later = list(range(1, len(units), 2))
    if not later or "fork" not in multiprocessing.get_all_start_methods():
        results = {k: plan(k) for k in range(len(units))}
        return [results[k][0] for k in range(len(units))], [results[k][1]
                                                            for k in range(len(units))]
    import json

    from robots.files import atomic_write_text

    from .program import load_program

    with tempfile.TemporaryDirectory(prefix="fibresim-plan-") as tmp:
        folder = Path(tmp)

        def child() -> None:
            for k in later:
                program, local = plan(k)
                save_program(program, folder / f"unit{k}.npz")
                atomic_write_text(folder / f"unit{k}.json", json.dumps(
                    [[x if isinstance(x, str) else int(x) for x in item] for item in local]))

        proc = multiprocessing.get_context("fork").Process(target=child, daemon=True)
        proc.start()
        for k in range(0, len(units), 2):
            try:
                results[k] = plan(k)
            except BaseException:
                proc.terminate()
                proc.join()
                for j in later:  # the error an earlier unit raises comes first, as serially
                    if j < k:
                        plan(j)
                raise
        proc.join()
        for k in later:
            npz, missed_json = folder / f"unit{k}.npz", folder / f"unit{k}.json"
            if npz.is_file() and missed_json.is_file():
                local = [tuple(item) for item in json.loads(missed_json.read_text())]
                results[k] = (load_program(npz), local)
            else:  # the child stopped (an error): plan here, raising what it raised
                results[k] = plan(k)
    return [results[k][0] for k in range(len(units))], [results[k][1] for k in range(len(units))]


def _first_poses_in_contact(units, programs, cfg: JobConfig) -> list[int]:
    """Units (indices on the rail) to start from home instead: the later unit of each pair
    of neighbours whose first poses come within ``cfg.clearance_m``, at least 20 mm (FCL;
    then the start state itself collides and no schedule exists, e.g. both heads above the
    courses next to their shared zone boundary)."""
    from .clearance import first_poses_touch

    return [k + 1 for k in range(len(units) - 1)
            if first_poses_touch(units[k], programs[k].q[0], units[k + 1],
                                 programs[k + 1].q[0], max(cfg.clearance_m, 0.02))]


BOUNDARY_REACH_M = (0.2, 0.35, 0.5)  # how far a carriage may enter for a boundary course


def _lay_with_carriage_in(units, k, plans, job_rails, programs, job_id, course, cfg,
                          bodies) -> bool:
    """Unit ``k`` lays ``course`` last with its rail limit for that job widened towards its
    neighbours by the least of :data:`BOUNDARY_REACH_M` that reaches it; True if laid."""
    jobs, lo, hi, outward = plans[k]
    unit = units[k]
    for extra_m in BOUNDARY_REACH_M:
        lo_j = lo if k == 0 else max(float(unit.lower[0]), lo - extra_m)
        hi_j = hi if k == len(units) - 1 else min(float(unit.upper[0]), hi + extra_m)
        rails = {**job_rails[k], job_id: (lo_j, hi_j)}
        trial: list = []
        extra = [*(j for j in jobs if j[0] != job_id), (job_id, course)]  # laid last
        program = plan_unit(unit, extra, lo, hi, outward, cfg, bodies, trial, rails)
        if not any(t[3] == job_id for t in trial):
            plans[k] = (extra, lo, hi, outward)
            job_rails[k] = rails
            programs[k] = program
            return True
    return False


def plan_programs(cell_model, part: Part, plybook: PlyBook, config: JobConfig | None = None,
                  seed: int = 0, unreachable: list | None = None) -> tuple[Program, ...]:
    """One validated :class:`Program` per unit of ``cell_model`` (robot order).

    Raises :class:`~jobs.errors.ProgramError` subclasses naming robot, job and step. Given
    a list ``unreachable``, a course that its unit cannot reach is left out instead and
    recorded there as ``(robot, ply index, course index, job id, reason)``.
    """
    cfg = JobConfig() if config is None else config
    if "optimised" in (cfg.assignment, cfg.order):
        raise ConfigError("JobConfig assignment/order 'optimised' is chosen by the job-level "
                          "planner (sim generate, sim.planning), not by jobs.plan_programs")
    if not isinstance(plybook, PlyBook):
        raise ConfigError(f"plybook must be a PlyBook, got {type(plybook).__name__}")
    for p in cfg.plies:
        if p >= len(plybook):
            raise ConfigError(f"JobConfig.plies: ply index {p} is not in the ply book "
                              f"({len(plybook)} plies)")
    from .kernels import compile_kernels

    compile_kernels(cell_model.units[0])  # before the forked child of plan_units: inherited
    rng = np.random.default_rng(seed)
    programs: dict[int, Program] = {}
    next_job = 0
    for group in rail_groups(cell_model, part):
        units = [cell_model.units[i] for i in group.unit_indices]
        bodies = collision_bodies(cell_model, group.part)
        origin, direction = rail_axis(units[0])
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
        _, bounds = split_zones(xs, lengths, len(units), cfg.assignment,
                                 float(span.min()), float(span.max()))
        # cut courses where they leave the layup window and at the zone boundaries
        pieces = cut_courses(planned, group.part, cfg, origin, direction, bounds[1:-1],
                             group)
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
            found: list = []
            programs.update(plan_group(cell_model, group, units, courses, zone, bounds,
                                        x_of, cfg, rng, bodies,
                                        None if unreachable is None else found))
        except ProgramError:
            if cfg.rail_keepout_m is None or not cfg.keepout_fallback:
                raise
            rng.bit_generator.state = state
            follow = dataclasses.replace(cfg, rail_keepout_m=None)
            found = []
            programs.update(plan_group(cell_model, group, units, courses, zone, bounds,
                                        x_of, follow, rng, bodies,
                                        None if unreachable is None else found))
        if unreachable is not None:
            unreachable.extend(found)
    return tuple(programs[i] for i in range(len(cell_model.units)))
