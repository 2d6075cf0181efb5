"""``sim plan RUN_DIR``: job-level planning of a run's ply into ``RUN_DIR/planning/``.

Reads the run's cell (``cell.toml``), part and job config (``manifest.json``), plans every job
piece of the selected plies' courses for the two units of the rail group, stores the piece-pair
collision blocks (:class:`~sim.planning.store.PieceStore`), optimises the plan and writes:
``planning/store.json``, ``pieces_u{k}.npz``, ``blocks.npz`` (reused by the next run with the
same inputs), ``plan.json`` (optimised and default plans, their exact makespans, sequential,
lower bound, time to the best plan, block statistics), ``programs/robot{k}.npz`` (the
optimised plan's programs) and ``manifest.json`` (sha256 of every file).
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from robots.errors import ConfigError, InputFileError
from robots.files import atomic_write_json, sha256_file


@dataclass(frozen=True)
class PlanConfig:
    """Options of ``sim plan``.

    ``budget_s``: time budget of the search; ``method``: ``auto`` (exact branch and bound up to
    ``exact_max_courses`` courses, else annealing) | ``exact`` | ``anneal``; ``courses``:
    plan only this many courses, those nearest the shared zone boundary (None: all);
    ``course_length_m``: cut every course to this length (None: whole courses; for quick
    small instances); ``max_jump``: consecutive courses of a unit at most this many courses
    apart along the rail (annealing); ``max_evaluations``: stop the annealing after this many
    candidate plans (with it, the same seed gives the same plan whatever the machine, if the
    time budget is not reached first); ``reassign``: the search may give a course to the
    other unit (else it keeps the default zones and searches the orders only);
    ``solve_during_search``: annealing solves each new best exactly at once (else it
    searches on the known blocks' upper bounds and solves its best plan after the budget:
    for whole plies, where new blocks take minutes); ``all_job_pairs``: compute every
    job-pair block before the search (else only the blocks
    that a schedule within the bound of an evaluated plan can reach, see
    :class:`~sim.planning.blockwise.BlockwiseEvaluator`); ``dense_check_cells``: the
    reported plan is re-solved with ``dp`` on its composed matrix when that has at most this
    many cells; ``free_ways``: after the search, each unit's directions and tool-roll turns
    are chosen freely for the best plan's orders (:func:`sim.planning.costs.with_best_ways`,
    least work over the planned pieces; kept when its exact makespan is shorter);
    ``work_model_s``: seconds per round of the CP-SAT work model
    (:func:`sim.planning.costs.planned_bound`: the lower bound over every plan of these
    pieces, and its plan, solved exactly; 0: not run); ``global_bound_s``: seconds per
    CP-SAT solve of :func:`sim.planning.costs.global_bound` (the lower bound over every plan
    of these pieces with any jump between courses; it values every transit first, minutes on
    a whole ply; 0: not run); ``job_options``: JobConfig overrides on top of the run's.
    """

    budget_s: float = 300.0
    seed: int = 0
    method: str = "auto"
    courses: int | None = None
    course_length_m: float | None = None
    max_jump: int = 4
    max_evaluations: int | None = None
    reassign: bool = True
    all_job_pairs: bool = False
    solve_during_search: bool = True
    dense_check_cells: int = 400_000_000
    exact_max_courses: int = 6
    workers: int | None = 2
    executor: str = "local"
    free_ways: bool = True
    work_model_s: float = 0.0
    global_bound_s: float = 0.0
    job_options: tuple[tuple[str, object], ...] = ()

    def __post_init__(self):
        if self.method not in ("auto", "exact", "anneal"):
            raise ConfigError(f"--method {self.method!r}: choose auto, exact or anneal")
        if not self.budget_s > 0:
            raise ConfigError(f"--budget-s {self.budget_s}: must be > 0 seconds")
        if self.courses is not None and self.courses < 2:
            raise ConfigError(f"--courses {self.courses}: need at least 2 (one per unit)")
        if self.course_length_m is not None and not self.course_length_m > 0:
            raise ConfigError(f"--course-length {self.course_length_m}: must be > 0 m")
        if self.max_jump < 1:
            raise ConfigError(f"--max-jump {self.max_jump}: must be >= 1")
        if self.max_evaluations is not None and self.max_evaluations < 1:
            raise ConfigError(f"--max-evaluations {self.max_evaluations}: must be >= 1")


def _read_manifest(run_dir: Path) -> dict:
    path = run_dir / "manifest.json"
    if not path.exists():
        raise InputFileError(f"{run_dir}: no manifest.json; make a run with `sim generate` "
                             "first (`--no-record` is enough)")
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{path}: unreadable manifest ({exc})") from None


def select_tasks(tasks, courses: int | None, course_length_m: float | None):
    """``tasks`` with only the ``courses`` courses nearest the shared zone boundary (about
    half from each zone) and every course cut to ``course_length_m``."""
    chosen = list(range(len(tasks.courses)))
    if courses is not None:
        inner = float(tasks.bounds_m[1])
        by_zone = [sorted((i for i in chosen if tasks.zone[i] == k),
                          key=lambda i: (abs(tasks.x_m[i] - inner), i)) for k in range(2)]
        n0 = min(len(by_zone[0]), (courses + 1) // 2)
        n1 = min(len(by_zone[1]), courses - n0)
        chosen = sorted(by_zone[0][:n0] + by_zone[1][:n1])
    new = []
    for i in chosen:
        job, c = tasks.courses[i]
        if course_length_m is not None and c.length_m > course_length_m:
            last = int(np.searchsorted(c.s_m, course_length_m))
            c = c.piece(0, max(1, min(last, len(c.s_m) - 1)))
        new.append((job, c))
    idx = np.array(chosen, dtype=int)
    return dataclasses.replace(tasks, courses=tuple(new), x_m=tasks.x_m[idx],
                               zone=tasks.zone[idx])


def planning_config(cfg):
    """The job config the planner's pieces are made with: the run's, every course of the
    selected plies (``full_ply``), starting from the default zones and order (the plan
    itself is what the optimiser chooses)."""
    return dataclasses.replace(cfg, full_ply=True, assignment="zones", order="outside_in")


def make_store(cell_model, part, plybook, cfg, clearance_m: float, config: PlanConfig,
               store_dir: Path | None, progress: bool = True):
    """The :class:`PieceStore` of the cell's one two-unit rail (loaded from ``store_dir``
    when it was written for the same inputs)."""
    from jobs.pieces import course_tasks

    from .store import PieceStore

    cfg = planning_config(cfg)
    groups = course_tasks(cell_model, part, plybook, cfg)
    two = [g for g in groups if len(g.unit_indices) == 2]
    if len(groups) != 1 or not two:
        raise ConfigError(f"job-level planning handles one rail with two units; this cell "
                          f"has rail groups of {[len(g.unit_indices) for g in groups]} units: "
                          "use --job assignment=zones (or balanced) and a rule order")
    tasks = select_tasks(two[0], config.courses, config.course_length_m)
    store = PieceStore(cell_model, tasks, cfg, clearance_m, executor=config.executor,
                       workers=config.workers, progress=progress)
    if store_dir is not None:
        store.load(store_dir)
    return store


def open_store(run_dir: str | Path, config: PlanConfig, progress: bool = True):
    """The :class:`PieceStore` of a run (loaded from ``planning/`` when it matches) and the
    temporary cell directory that must outlive it."""
    import jobs
    import robots

    run_dir = Path(run_dir)
    manifest = _read_manifest(run_dir)
    try:
        part_name = manifest["config"]["part"]
        job_dict = dict(manifest["job_config"])
        clearance = float(manifest["clearance_m"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(f"{run_dir / 'manifest.json'}: missing field {exc}") from None
    job_dict.update(dict(config.job_options))
    cfg = jobs.JobConfig.from_dict(job_dict)
    cell = robots.load_cell_toml(run_dir / "cell.toml")
    tmp = tempfile.TemporaryDirectory(prefix="fibresim-plan-")
    cell_model = robots.build_cell(cell, tmp.name)
    store = make_store(cell_model, jobs.make_part(part_name), jobs.default_plybook(), cfg,
                       clearance, config, run_dir / "planning", progress)
    return store, tmp


def plan_figures(store, plan, exact) -> dict:
    """Exact figures of ``plan`` from the block-wise dp: makespan (-1: no schedule), step
    counts of its composed programs, sequential makespan, whether its pieces are clean."""
    from .evaluate import work_steps
    from .optimise import plan_clean

    mk = exact.makespan(plan)
    n0, n1 = (w + 1 for w in work_steps(store, plan))
    return {**plan.to_json(), "makespan_steps": mk, "feasible": mk >= 0,
            "clean": plan_clean(store, plan), "step_counts": [n0, n1],
            "sequential_steps": n0 + n1 - 2}


class Outcome(NamedTuple):
    """What :func:`optimise_store` found: the plan, its figures and the search's."""

    plan: object
    report: dict
    timings: dict


def optimise_store(store, cfg: PlanConfig, progress: bool = True,
                   save_dir: Path | None = None) -> Outcome:
    """The job pieces (and every job-pair block if ``cfg.all_job_pairs``), then the default
    plan, the lower bound and the search; the
    reported plan is checked (every course once, within reach, clean pieces) and, when its
    composed matrix has at most ``cfg.dense_check_cells`` cells, re-solved with ``dp`` on
    that matrix (it must agree with the block-wise dp). ``save_dir``: the store is written
    there after the blocks and after the search."""
    from .blockwise import BlockwiseEvaluator
    from .evaluate import Plan, check_plan, evaluate
    from .optimise import anneal, branch_and_bound, default_plan, lower_bound

    t0 = time.perf_counter()
    all_jobs = sorted(store.courses)
    unreachable = [j for j in all_jobs if not (store.reachable(0, j) or store.reachable(1, j))]
    if unreachable:
        raise ConfigError(f"jobs {unreachable} are out of reach of both units; cut them "
                          "(--course-length) or change the cell")
    if cfg.all_job_pairs:  # every job-pair block first, else only those a schedule reaches
        store.ensure([(f"j{a}", f"j{b}") for a in all_jobs for b in all_jobs
                      if store.reachable(0, a) and store.reachable(1, b)])
    pieces_s = time.perf_counter() - t0
    if save_dir is not None:
        store.save(save_dir)  # the geometry is kept even if the search is interrupted
    exact = BlockwiseEvaluator(store)
    default = default_plan(store)
    t1 = time.perf_counter()
    fig_default = plan_figures(store, default, exact)
    default_s = time.perf_counter() - t1
    bound = lower_bound(store)
    method = cfg.method
    if method == "auto":
        method = "exact" if len(all_jobs) <= cfg.exact_max_courses else "anneal"
    try:
        if method == "exact":
            result = branch_and_bound(store, progress=progress)
        else:
            result = anneal(store, default, budget_s=cfg.budget_s, seed=cfg.seed,
                            max_jump=cfg.max_jump, max_evaluations=cfg.max_evaluations,
                            reassign=cfg.reassign,
                            solve_during_search=cfg.solve_during_search, progress=progress)
        best_plan, best_mk, t_best = result.plan, result.makespan_steps, result.seconds_to_best
        stages = {"search": best_mk}
        t_search = time.perf_counter() - result.seconds
        piece_bound = None
        if cfg.work_model_s > 0 and method == "anneal":
            from .costs import planned_bound

            piece_bound = planned_bound(store, time_limit_s=cfg.work_model_s, hint=best_plan,
                                        progress=progress, max_jump=cfg.max_jump)
            if piece_bound.plan is not None:
                mk = _exact_clean(store, exact, piece_bound.plan, best_mk)
                stages["work_model"] = mk
                if 0 <= mk < best_mk:
                    best_plan, best_mk = piece_bound.plan, mk
                    t_best = time.perf_counter() - t_search
        global_bound = None
        if cfg.global_bound_s > 0:
            from .costs import global_bound as _global_bound

            global_bound = _global_bound(store, time_limit_s=cfg.global_bound_s,
                                         hint=best_plan, progress=progress)
        if cfg.free_ways:
            from .costs import with_best_ways

            for cand in (best_plan, result.plan):
                free = with_best_ways(store, Plan(cand.orders))
                mk = _exact_clean(store, exact, free, best_mk)
                stages.setdefault("free_ways", mk)
                if 0 <= mk < best_mk:
                    best_plan, best_mk = free, mk
                    t_best = time.perf_counter() - t_search
    finally:
        if save_dir is not None:
            store.save(save_dir)
    result = result._replace(plan=best_plan, makespan_steps=best_mk, seconds_to_best=t_best,
                             seconds=time.perf_counter() - t_search)
    check_plan(store, result.plan)
    fig = plan_figures(store, result.plan, exact)
    if not (fig["feasible"] and fig["clean"]):
        raise ConfigError(f"no collision-free plan found (default plan: feasible "
                          f"{fig_default['feasible']}, clean {fig_default['clean']})")
    n0, n1 = fig["step_counts"]
    dense_checked = n0 * n1 <= cfg.dense_check_cells
    if dense_checked:
        dense = evaluate(store, result.plan)
        if not (dense.feasible and dense.makespan_steps == fig["makespan_steps"]):
            raise AssertionError(f"block-wise dp {fig['makespan_steps']} != dense dp "
                                 f"{dense.makespan_steps} on plan {result.plan}")
    report = {
        "units": [u.name for u in store.units],
        "jobs": len(all_jobs),
        "reach": {u.name: [j for j in all_jobs if store.reachable(k, j)]
                  for k, u in enumerate(store.units)},
        "method": method,
        "optimised": {**fig, "dense_checked": dense_checked},
        "default": fig_default,
        "lower_bound": bound._asdict(),
        "piece_bound": None if piece_bound is None else {
            "steps": piece_bound.steps, "model_steps": piece_bound.model_steps,
            "status": piece_bound.status, "rounds": piece_bound.rounds,
            "transits_tabulated": piece_bound.transits, "seconds": round(piece_bound.seconds, 3)},
        "global_bound": None if global_bound is None else {
            "steps": global_bound.steps, "status": global_bound.status,
            "transits_valued": global_bound.transits,
            "arcs_at_jerk_bound": global_bound.model_steps,
            "seconds": round(global_bound.seconds, 3)},
        "stages": stages,
        "search": {"evaluations": result.evaluations,
                   "exact_evaluations": result.exact_evaluations,
                   "history": [[round(t, 3), int(m)] for t, m in result.history]},
        "blocks": {**store.stats.to_json(),
                   "stored": sum(1 for b in store.blocks.values() if b is not None),
                   "single_program_cells": int(n0) * int(n1)},
    }
    timings = {"pieces_and_job_blocks_s": round(pieces_s, 3),
               "default_plan_s": round(default_s, 3),
               "seconds_to_best": round(result.seconds_to_best, 3),
               "search_s": round(result.seconds, 3),
               "total_s": round(time.perf_counter() - t0, 3)}
    return Outcome(result.plan, report, timings)


def _exact_clean(store, exact, plan, than: int | None = None) -> int:
    """Exact block-wise makespan of ``plan``, -1 when it has none or a piece is unclean;
    its longer unit's work (a lower bound) without solving when that is no shorter than
    ``than``."""
    from .evaluate import work_steps
    from .optimise import plan_clean

    if not plan_clean(store, plan):
        return -1
    work = max(work_steps(store, plan))
    if than is not None and work >= than:
        return work
    mk = exact.makespan(plan)
    return mk if mk >= 0 else -1


def plan_run(run_dir: str | Path, config: PlanConfig | None = None,
             progress: bool = True) -> dict:
    """Plan, optimise and write ``RUN_DIR/planning/``; returns the ``plan.json`` object."""
    import jobs

    from .evaluate import programs

    cfg = PlanConfig() if config is None else config
    run_dir = Path(run_dir).resolve()
    out = run_dir / "planning"
    store, tmp = open_store(run_dir, cfg, progress)
    try:
        outcome = optimise_store(store, cfg, progress, save_dir=out)
        progs = programs(store, outcome.plan)
        for k, prog in enumerate(progs):
            jobs.validate_program(store.units[k], prog, store.cell_model, store.tasks.part,
                                  store.cfg)
            jobs.save_program(prog, out / "programs" / f"robot{store.tasks.unit_indices[k]}.npz")
        report = {"format": "fibresim-plan/1",
                  "config": {**dataclasses.asdict(cfg),
                             "job_options": {k: v for k, v in cfg.job_options}},
                  **outcome.report, "dt_s": jobs.DT_S}
        store.save(out)
        atomic_write_json(out / "plan.json", report)
        atomic_write_json(out / "timings.json", outcome.timings)
        files = {p.relative_to(out).as_posix(): sha256_file(p) for p in sorted(out.rglob("*"))
                 if p.is_file() and p.name not in ("manifest.json", "timings.json")}
        atomic_write_json(out / "manifest.json", {"format": "fibresim-planning/1",
                                                  "files_sha256": files})
        report["timings"] = outcome.timings
        return report
    finally:
        tmp.cleanup()


def optimised_programs(cell_model, part, plybook, job_config, clearance_m: float,
                       out_dir: Path, seed: int = 0, workers: int | None = 2,
                       executor: str = "local", progress: bool = True):
    """``sim generate --job assignment=optimised --job order=optimised`` (or ``order``
    alone, keeping the default zones): the programs of the plan the optimiser finds within
    ``job_config.plan_budget_s`` seconds or ``plan_evaluations`` candidates, and their pair
    matrix composed from the piece-pair blocks (bit-identical to a fresh computation).

    Every course of the selected plies when ``full_ply``, else the ``2 x courses_per_unit``
    courses nearest the zone boundary. The programs start and end parked (start and park
    pieces). Writes the store and ``plan.json`` (figures of the optimised and default plans)
    into ``out_dir``. Returns ``(programs in robot order, {(0, 1): bool matrix})``.
    """
    import jobs

    from .evaluate import compose, programs

    if len(cell_model.units) != 2:
        raise ConfigError(f"--job assignment/order=optimised plans one rail with two units; "
                          f"this cell has {len(cell_model.units)}")
    courses = None
    if not job_config.full_ply and job_config.courses_per_unit is not None:
        courses = 2 * job_config.courses_per_unit
    cfg = PlanConfig(budget_s=float(job_config.plan_budget_s),
                     max_evaluations=job_config.plan_evaluations, seed=seed, courses=courses,
                     course_length_m=job_config.plan_course_length_m,
                     reassign=job_config.assignment == "optimised", workers=workers,
                     executor="local" if executor == "local" else "serial",
                     solve_during_search=not job_config.full_ply,
                     dense_check_cells=0)  # the pipeline solves the composed matrix itself
    out_dir = Path(out_dir)
    store = make_store(cell_model, part, plybook, job_config, clearance_m, cfg, out_dir,
                       progress)
    outcome = optimise_store(store, cfg, progress, save_dir=out_dir)
    progs = programs(store, outcome.plan)
    if job_config.validate:
        for k, prog in enumerate(progs):
            jobs.validate_program(store.units[k], prog, cell_model, store.tasks.part,
                                  store.cfg)
    matrix = compose(store, outcome.plan, barriers=False).matrix  # the pipeline adds them
    order = list(store.tasks.unit_indices)
    if order == [1, 0]:
        progs, matrix = progs[::-1], matrix.T.copy()
    atomic_write_json(out_dir / "plan.json", {"format": "fibresim-plan/1",
                                              "config": dataclasses.asdict(cfg),
                                              **outcome.report})
    atomic_write_json(out_dir / "timings.json", outcome.timings)
    return tuple(progs), {(0, 1): matrix}
