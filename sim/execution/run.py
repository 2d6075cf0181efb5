"""Executable coordination of a run: interlocks, timed trajectories, checks and files.

``make_executable`` takes the programs, the units' limits, the pair matrices and a schedule
(ideally the tie-broken one: waits where the robots stand still), compiles the interlocks,
runs the interlocked execution (``sim.execution.timing``), re-checks it against the matrices
at 1 ms and measures every limit fraction by finite differences. ``write_executable`` puts
``executed/robot{k}.npz``, ``interlocks.json`` and the controller CSVs into the run directory
and returns the figures that ``schedule.json`` gains.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .limits import DT_S, JointLimits, limit_fractions, moving_mask, unit_limits
from .timing import (
    check_collisions,
    execute,
    interlock_brakes,
    joint_positions,
    program_spline,
    rest_waits,
)

EXECUTED_DIR = "executed"
INTERLOCKS = "interlocks.json"
CONTROLLER_DIR = "controller"
KINDS = ("vel", "acc", "jerk")
_TOL = 1e-6  # rounding of limits met exactly (Ruckig plans at the limit)


class ExecutableResult(NamedTuple):
    """``sigma (T, k)`` program steps per tick; ``q`` per robot ``(T, 7)``; interlocks;
    limit fractions per robot (executed and the program's own); collisions found at 1 ms;
    the executed ``plans`` and their brake ``variants`` (``[(robot, BrakeVariant)]``, what a
    robot does where it must wait in motion under a disturbance)."""

    sigma: np.ndarray
    q: tuple
    interlocks: tuple
    fractions: tuple
    program_fractions: tuple
    collisions: tuple
    held_in_motion: int
    brakes: tuple
    seconds: float
    plans: tuple = ()
    variants: tuple = ()


def moving_masks(programs, limits: Sequence[JointLimits]) -> tuple[np.ndarray, ...]:
    """The tie-break's masks: True where each robot's program is in motion."""
    return tuple(moving_mask(p.q, lim) for p, lim in zip(programs, limits, strict=True))


def make_executable(programs, limits: Sequence[JointLimits],
                    pair_matrices: Mapping[tuple[int, int], np.ndarray],
                    path: np.ndarray) -> ExecutableResult:
    """Interlocks, executed trajectories and their checks for schedule ``path (S, k)``."""
    from scheduler.interlocks import align_restarts, compile_interlocks

    t0 = time.perf_counter()
    still = [~m for m in moving_masks(programs, limits)]
    # restarts no partner's step can time moved a tick, so that the interlocks release
    # every wait at the schedule's own tick (the nominal execution follows the schedule)
    path = align_restarts(path, pair_matrices, still)
    interlocks = compile_interlocks(path, pair_matrices, still)
    ex = execute([p.q for p in programs], [p.phase for p in programs], limits, interlocks)
    qs = tuple(joint_positions(p.q, ex.sigma[:, r]) for r, p in enumerate(programs))
    # the brakes a robot takes under disturbance where it would wait in motion
    variants = tuple(interlock_brakes(ex.plans, [p.q for p in programs], limits, interlocks))
    seconds = time.perf_counter() - t0
    fr = tuple(limit_fractions(q, lim) for q, lim in zip(qs, limits, strict=True))
    pf = tuple(limit_fractions(p.q, lim) for p, lim in zip(programs, limits, strict=True))
    hits = tuple(check_collisions(ex.sigma, pair_matrices))
    return ExecutableResult(ex.sigma, qs, tuple(interlocks), fr, pf, hits, ex.held_in_motion,
                            tuple(p.brakes for p in ex.plans), seconds, tuple(ex.plans),
                            variants)


def violations(result: ExecutableResult) -> list[dict]:
    """Limit fractions above 1 in the executed motion, each marked ``inherited`` when the
    program itself already exceeds that limit as much (the execution did not add it)."""
    out = []
    for r, (fr, pf) in enumerate(zip(result.fractions, result.program_fractions, strict=True)):
        for kind in KINDS:
            f = fr[kind]["fraction"]
            if f > 1.0 + _TOL:
                out.append({"robot": r, "kind": kind, "fraction": f,
                            "joint": fr[kind]["joint"], "tick": fr[kind]["step"],
                            "inherited": bool(f <= pf[kind]["fraction"] * (1 + 1e-3) + _TOL)})
    return out


def summary(result: ExecutableResult, grid_steps: int) -> dict:
    """The figures ``schedule.json`` gains (all deterministic: no wall-clock values)."""
    ticks = len(result.sigma) - 1
    largest = {kind: max(f[kind]["fraction"] for f in result.fractions) for kind in KINDS}
    return {
        "executable_makespan_s": round(ticks * DT_S, 6),
        "executable_makespan_steps": ticks,
        "executable_over_grid": round(ticks / max(grid_steps, 1) - 1.0, 6),
        "interlocks": len(result.interlocks),
        "limit_fractions": {kind: round(v, 6) for kind, v in largest.items()},
        "limit_fractions_per_robot": [
            {kind: round(f[kind]["fraction"], 6) for kind in KINDS} for f in result.fractions],
        "program_limit_fractions_per_robot": [
            {kind: round(f[kind]["fraction"], 6) for kind in KINDS}
            for f in result.program_fractions],
        "limit_violations": violations(result),
        "executed_collisions": len(result.collisions),
        "held_in_motion_ticks": int(result.held_in_motion),
        "brakes": [list(b) for b in result.brakes],
    }


def write_executable(run_dir: str | Path, programs, units, result: ExecutableResult,
                     limits: Sequence[JointLimits] | None = None) -> None:
    """``executed/robot{k}.npz``, ``interlocks.json``, ``controller/robot{k}.csv`` and, for
    UR10 units given their ``limits``, ``controller/robot{k}.script`` (URScript)."""
    from robots import fk_tcp
    from robots.files import atomic_save_npz, atomic_write_json

    from .export import float_texts, write_controller_csv
    from .urscript import brake_branches, write_urscript

    run_dir = Path(run_dir)
    t = np.arange(len(result.sigma), dtype=np.float64) * DT_S
    # the brakes a controller takes and the waits at rest that replace the others
    waits, kept = rest_waits(result.plans, result.interlocks, result.variants)
    for r, (prog, unit) in enumerate(zip(programs, units, strict=True)):
        step = result.sigma[:, r].astype(np.float64)
        occupied = np.clip(np.floor(step + 1e-9).astype(np.int64), 0, len(prog.phase) - 1)
        q = result.q[r]
        atomic_save_npz(run_dir / EXECUTED_DIR / f"robot{r}.npz", {
            "t": t, "q": q, "T_world_tcp": fk_tcp(unit, q),
            "phase": np.asarray(prog.phase, dtype=np.int8)[occupied], "step": step,
            "joint_names": np.array(prog.joint_names, dtype=np.str_),
        }, compress=False)  # 4 ms float samples: deflate took most of the stage, saved 1/3
        q_text = float_texts(q)  # formatted once for both controller files
        write_controller_csv(run_dir / CONTROLLER_DIR / f"robot{r}.csv", r, t, step, q,
                             tuple(prog.joint_names), result.interlocks, q_text=q_text)
        if limits is not None and "ur10" in str(unit.config.arm_urdf).lower():
            standstill = ~moving_mask(prog.q, limits[r])
            branches = brake_branches(r, step, prog.q, standstill, kept, result.interlocks,
                                      program_spline(prog.q))
            write_urscript(run_dir / CONTROLLER_DIR / f"robot{r}.script", r, step, q,
                           result.interlocks, branches, extra_waits=waits, q_text=q_text)
    atomic_write_json(run_dir / INTERLOCKS, {
        "format": 1,
        "semantics": "robot `waiter` may not enter its step `enter_step` (it holds at "
                     "`hold_step`) until robot `signaller` has passed its step `passed_step`",
        "count": len(result.interlocks),
        "interlocks": [il.to_json() for il in result.interlocks],
    })


def limits_of(units, jerk_per_acc: float) -> tuple[JointLimits, ...]:
    """Every unit's velocity, acceleration and (transit) jerk limits."""
    return tuple(unit_limits(u, jerk_per_acc) for u in units)


def executable_stage(run_dir: str | Path, programs, units, limits, pair_matrices,
                     path: np.ndarray, grid_steps: int) -> tuple[dict, dict]:
    """Compute, check and write the executable coordination of a run: ``(fields for
    schedule.json, wall seconds {"executable_s": the whole stage (interlocks, timing,
    brake variants, limit fractions, the 1 ms re-check, every file written),
    "executable_timing_s": interlocks + timing + brake variants alone})``."""
    t0 = time.perf_counter()
    result = make_executable(programs, limits, pair_matrices, path)
    write_executable(run_dir, programs, units, result, limits)
    fields = summary(result, grid_steps)
    return fields, {"executable_s": time.perf_counter() - t0,
                    "executable_timing_s": result.seconds}


# schedule.json's ``tie_break_skipped`` for tiled pairs (a whole part: 19 G cells)
TILED_TIE_BREAK_NOTE = (
    "the pair matrices are tiled (a whole part): the schedule is dp's exact optimum without "
    "the tie-break, whose pass costs about 10x the plain one there (waits may fall in "
    "motion: the executable stage plans those stops within the limits or reports them); "
    "`sim schedule RUN --executable` re-solves with the tie-break")
TIE_BREAK_MAX_CELLS_ND = 2e7  # the n-robot tie-break (lexicographic A*) is exact but slow


def solve_tie_broken(space, programs, limits, algo: str,
                     max_expansions: int | None = None):
    """The schedule with the tie-break (waits at standstill, fewest switches); the plain
    optimum when the tie-break's tables would not fit; for a group of 3 or more robots
    above ``TIE_BREAK_MAX_CELLS_ND`` cells (3 x 1000 robots: minutes instead of seconds)
    the shortest schedule that waits at standstill only (:func:`_solve_waits_at_standstill`).

    With 3 or more robots the independent groups (``scheduler.groups``) are tie-broken one
    by one, each in its own space (two pairs of 4 units: two 2-D tie-breaks), and merged;
    the merge keeps the optimum (the slowest group's), and every group's waits stay where
    its own tie-break put them (a finished robot waits at its last step).
    ``max_expansions``: the standstill-only search's budget (None: ``scheduler.solve``'s)."""
    if space.n_robots > 2:
        from scheduler.groups import interaction_groups

        groups = interaction_groups(space)
        if len(groups) > 1:
            return _solve_groups_tie_broken(space, groups, programs, limits, algo,
                                            max_expansions)
    return _solve_one_tie_broken(space, programs, limits, algo, max_expansions)


def _solve_one_tie_broken(space, programs, limits, algo: str,
                          max_expansions: int | None = None):
    import scheduler
    from scheduler import SpaceTooLargeError

    if space.n_robots > 2 and space.n_cells > TIE_BREAK_MAX_CELLS_ND:
        return _solve_waits_at_standstill(space, programs, limits, algo, max_expansions)
    try:
        return scheduler.solve(space, algo=algo, allow_infeasible=True,
                               moving=moving_masks(programs, limits))
    except SpaceTooLargeError:
        return scheduler.solve(space, algo=algo, allow_infeasible=True)


def _solve_waits_at_standstill(space, programs, limits, algo: str,
                               max_expansions: int | None = None):
    """A group of 3 or more robots above the n-robot tie-break's limit: the shortest schedule
    whose robots wait only where their programs stand still, solved exactly by the plain
    solver on the space with ``can_wait`` narrowed to the standstill steps (every wait is
    then a stop at rest, which the timing executes within the limits; the plain optimum's
    waits in motion would be stops within one tick). Its makespan may exceed the plain
    optimum's, which ``algo`` then records as ``"<algo> waits at standstill (plain optimum
    N)"``. Where no such schedule exists, the plain optimum (its stops in motion are
    reported as limit violations). Where the standstill-only schedule is not proven optimal
    (the exact search ran out of its budget) and the plain schedule is shorter, both are
    executed (``make_executable``: the plain one brakes where it waits in motion) and the
    one with the shorter executable makespan, without collisions or limit violations of
    its own, is kept."""
    import dataclasses

    import scheduler
    from scheduler.space import CoordinationSpace
    from scheduler.tiebreak import path_cost

    moving = moving_masks(programs, limits)
    still_wait = tuple(np.asarray(w, bool) & ~m
                       for w, m in zip(space.can_wait, moving, strict=True))
    strict = CoordinationSpace(space.step_counts, space.pair_matrices, still_wait)
    budget = {} if max_expansions is None else {"max_expansions": int(max_expansions)}
    sched = scheduler.solve(strict, algo=algo, allow_infeasible=True, **budget)
    plain = scheduler.solve(space, algo=algo, allow_infeasible=True)
    if not sched.feasible:
        return plain
    _, waits, switches = path_cost(sched.path, space.step_counts, moving)
    label = (f"{algo} waits at standstill" if sched.makespan_steps == plain.makespan_steps
             else f"{algo} waits at standstill (plain optimum {plain.makespan_steps})"
             if plain.optimal else f"{algo} waits at standstill (plain schedule "
             f"{plain.makespan_steps}, not proven optimal)")
    out = dataclasses.replace(sched, algo=label, waits_in_motion=int(waits),
                              switches=int(switches),
                              solve_seconds=sched.solve_seconds + plain.solve_seconds)
    if sched.optimal or not plain.feasible or plain.makespan_steps >= sched.makespan_steps:
        return out
    t0 = time.perf_counter()
    ticks_still = executable_ticks(programs, limits, space.pair_matrices, sched.path)
    ticks_plain = executable_ticks(programs, limits, space.pair_matrices, plain.path)
    seconds = out.solve_seconds + time.perf_counter() - t0
    if ticks_plain is None or (ticks_still is not None and ticks_still <= ticks_plain):
        return dataclasses.replace(out, solve_seconds=seconds)
    _, waits, switches = path_cost(plain.path, space.step_counts, moving)
    return dataclasses.replace(
        plain, algo=f"{algo} braked where it waits in motion (executable {ticks_plain} "
        f"ticks; waiting at standstill only: {sched.makespan_steps} steps, executable "
        f"{ticks_still})", waits_in_motion=int(waits), switches=int(switches),
        solve_seconds=seconds)


def executable_ticks(programs, limits, pair_matrices, path) -> int | None:
    """The executable makespan [ticks] of ``path``, or None where its execution collides
    or exceeds a limit that the programs themselves keep."""
    result = make_executable(programs, limits, pair_matrices, path)
    if result.collisions or any(not v["inherited"] for v in violations(result)):
        return None
    return len(result.sigma) - 1


def _solve_groups_tie_broken(space, groups, programs, limits, algo: str,
                             max_expansions: int | None = None):
    """:func:`solve_tie_broken` group by group, merged by ``scheduler.groups.solve_groups``."""
    import dataclasses

    import scheduler
    from scheduler.groups import solve_groups
    from scheduler.schedule import make_schedule
    from scheduler.tiebreak import path_cost

    t0 = time.perf_counter()
    pending = [g for g in groups if len(g) > 1]
    solved = []

    def solve_group(sub):
        robots = pending[len(solved)]
        if sub.step_counts != tuple(space.step_counts[r] for r in robots):  # pragma: no cover
            raise RuntimeError(f"groups solved out of order: {groups}")
        sched = _solve_one_tie_broken(sub, [programs[r] for r in robots],
                                      [limits[r] for r in robots],
                                      "dp" if len(robots) == 2 else algo,
                                      max_expansions)
        solved.append(sched)
        if not sched.feasible:
            return None, sched.visited, sched.farthest_state
        return sched.path, sched.visited, None

    path, visited, far = solve_groups(space, groups, solve_group)
    if path is None:  # the plain solver names the farthest state and the error
        return scheduler.solve(space, algo=algo, allow_infeasible=True)
    sched = make_schedule(space, path, algo=algo, solve_seconds=time.perf_counter() - t0,
                          visited=visited, groups=groups)
    _, waits, switches = path_cost(path, space.step_counts, moving_masks(programs, limits))
    return dataclasses.replace(sched, waits_in_motion=int(waits), switches=int(switches))


def run_executable(run_dir: str | Path, algo: str | None = None) -> dict:
    """``sim schedule RUN_DIR --executable``: re-solve an existing run with the tie-break,
    write ``schedule.json`` (with the executable figures), ``executed/``, ``interlocks.json``
    and ``controller/``, and their digests into the manifest; returns the new
    ``schedule.json`` object."""
    from robots.files import run_dir_lock

    run_dir = Path(run_dir).resolve()
    with run_dir_lock(run_dir, "sim schedule --executable"):
        return _run_executable_locked(run_dir, algo)


def _run_executable_locked(run_dir: Path, algo: str | None) -> dict:
    """:func:`run_executable` under the run-directory lock: reads (verified against the
    manifest), re-solves, writes, then records the new files' digests in the manifest."""
    import tempfile

    import jobs
    import robots
    import scheduler
    from sim import rundir

    arrays = rundir.load_run_arrays(run_dir)  # verifies files_sha256 first
    programs = [rundir.load_run_program(run_dir, k) for k in rundir.robot_indices(run_dir)]
    manifest = rundir.read_json(run_dir, rundir.MANIFEST)
    job = manifest.get("job_config") or manifest.get("config", {}).get("job_config") or {}
    jerk_per_acc = float(job.get("jerk_per_acc", jobs.JobConfig().jerk_per_acc))
    cell = robots.load_cell_toml(rundir.run_file(run_dir, rundir.CELL_TOML))
    with tempfile.TemporaryDirectory(prefix="fibresim-exec-") as tmp:
        units = robots.build_cell(cell, Path(tmp)).units
        limits = limits_of(units, jerk_per_acc)
        space = scheduler.CoordinationSpace(arrays.step_counts, arrays.pair_matrices,
                                            arrays.can_wait)
        algo = algo or ("dp" if space.n_robots == 2 else "astar")
        schedule = solve_tie_broken(space, programs, limits, algo)
        sched_json = schedule.to_json()
        sched_json["solve_seconds"] = None
        tiled = [key for key, m in arrays.pair_matrices.items()
                 if isinstance(m, scheduler.TiledMatrix)]
        if tiled:
            sched_json["tiled_pairs"] = [rundir.pair_key(a, b) for a, b in tiled]
            if schedule.waits_in_motion is None:  # the tie-break did not run
                sched_json["tie_break_skipped"] = TILED_TIE_BREAK_NOTE
        if schedule.feasible:
            fields, _ = executable_stage(run_dir, programs, units, limits,
                                         arrays.pair_matrices, schedule.path,
                                         schedule.makespan_steps)
            sched_json.update(fields)
    rundir.write_json(run_dir, rundir.SCHEDULE, sched_json)
    # Every reader verifies files_sha256: record the digests of what was just rewritten.
    rundir.update_digests(run_dir, (rundir.SCHEDULE,)
                          + ((INTERLOCKS,) if (run_dir / INTERLOCKS).is_file() else ()),
                          prefixes=(f"{EXECUTED_DIR}/", f"{CONTROLLER_DIR}/"))
    return sched_json


def load_executed_steps(run_dir: str | Path, step_counts) -> np.ndarray | None:
    """``int64 (F, k)``: the occupied program step ``floor(step)`` of every robot at every
    4 ms tick of ``executed/robot{k}.npz``, or None when the run has no executed motion."""
    from robots.errors import InputFileError
    from robots.files import load_npz
    from sim import rundir

    files = [rundir.run_file(run_dir, f"{EXECUTED_DIR}/robot{k}.npz")
             for k in range(len(step_counts))]
    if not all(f.is_file() for f in files):
        return None
    cols = []
    for f, n in zip(files, step_counts, strict=True):
        step = np.asarray(load_npz(f, required=("step",))["step"], dtype=np.float64)
        if step.ndim != 1 or not np.isfinite(step).all() or step.min() < 0 or step.max() > n - 1:
            raise InputFileError(f"{f}: 'step' must be finite program steps in [0, {n - 1}]")
        cols.append(step)
    if len({len(c) for c in cols}) != 1:
        raise InputFileError(f"{files[0].parent}: executed files of different lengths")
    return np.floor(np.stack(cols, axis=1) + 1e-9).astype(np.int64)


def executable_meta(run_dir: str | Path) -> dict:
    """The executable figures of ``schedule.json`` for the recording's ``/meta/run``."""
    from sim import rundir

    try:
        sched = rundir.read_json(run_dir, rundir.SCHEDULE)
    except Exception:  # noqa: BLE001 - no schedule: nothing to add
        return {}
    if "executable_makespan_s" not in sched:
        return {}
    keys = ("executable_makespan_s", "executable_makespan_steps", "interlocks",
            "limit_fractions", "limit_violations", "executed_collisions")
    return {"executable": {k: sched[k] for k in keys if k in sched}}
