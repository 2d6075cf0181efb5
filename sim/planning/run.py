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
    apart along the rail (annealing); ``pool_factor``: surrogate pooling; ``job_options``:
    JobConfig overrides on top of the run's.
    """

    budget_s: float = 300.0
    seed: int = 0
    method: str = "auto"
    courses: int | None = None
    course_length_m: float | None = None
    max_jump: int = 4
    pool_factor: int = 8
    exact_max_courses: int = 6
    workers: int | None = 2
    executor: str = "local"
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


def open_store(run_dir: str | Path, config: PlanConfig, progress: bool = True):
    """The :class:`PieceStore` of a run (loaded from ``planning/`` when it matches) and the
    temporary cell directory that must outlive it."""
    import jobs
    import robots
    from jobs.pieces import course_tasks

    from .store import PieceStore

    run_dir = Path(run_dir)
    manifest = _read_manifest(run_dir)
    try:
        part_name = manifest["config"]["part"]
        job_dict = dict(manifest["job_config"])
        clearance = float(manifest["clearance_m"])
    except (KeyError, TypeError, ValueError) as exc:
        raise InputFileError(f"{run_dir / 'manifest.json'}: missing field {exc}") from None
    job_dict.update(dict(config.job_options))
    job_dict["full_ply"] = True
    cfg = jobs.JobConfig.from_dict(job_dict)
    cell = robots.load_cell_toml(run_dir / "cell.toml")
    tmp = tempfile.TemporaryDirectory(prefix="fibresim-plan-")
    cell_model = robots.build_cell(cell, tmp.name)
    groups = course_tasks(cell_model, jobs.make_part(part_name), jobs.default_plybook(), cfg)
    two = [g for g in groups if len(g.unit_indices) == 2]
    if len(groups) != 1 or not two:
        raise ConfigError(f"{run_dir}: job-level planning handles one rail with two units; "
                          f"this cell has rail groups of {[len(g.unit_indices) for g in groups]}")
    tasks = select_tasks(two[0], config.courses, config.course_length_m)
    store = PieceStore(cell_model, tasks, cfg, clearance, executor=config.executor,
                       workers=config.workers, progress=progress)
    store.load(run_dir / "planning")
    return store, tmp


def plan_run(run_dir: str | Path, config: PlanConfig | None = None,
             progress: bool = True) -> dict:
    """Plan, optimise and write ``RUN_DIR/planning/``; returns the ``plan.json`` object."""
    import jobs

    from .evaluate import check_plan, evaluate, programs
    from .optimise import anneal, branch_and_bound, default_plan, lower_bound

    cfg = PlanConfig() if config is None else config
    run_dir = Path(run_dir).resolve()
    out = run_dir / "planning"
    store, tmp = open_store(run_dir, cfg, progress)
    try:
        t0 = time.perf_counter()
        all_jobs = sorted(store.courses)
        unreachable = [j for j in all_jobs
                       if not (store.reachable(0, j) or store.reachable(1, j))]
        if unreachable:
            raise ConfigError(f"jobs {unreachable} are out of reach of both units; cut them "
                              "(--course-length) or change the cell")
        # every job-pair block first (the bulk of the geometry), then the plans
        store.ensure([(f"j{a}", f"j{b}") for a in all_jobs for b in all_jobs
                      if store.reachable(0, a) and store.reachable(1, b)])
        pieces_s = time.perf_counter() - t0
        store.save(out)  # the geometry is kept even if the search is interrupted
        default = default_plan(store)
        ev_default = evaluate(store, default)
        bound = lower_bound(store)
        method = cfg.method
        if method == "auto":
            method = "exact" if len(all_jobs) <= cfg.exact_max_courses else "anneal"
        try:
            if method == "exact":
                result = branch_and_bound(store, progress=progress)
            else:
                result = anneal(store, default, budget_s=cfg.budget_s, seed=cfg.seed,
                                max_jump=cfg.max_jump, pool_factor=cfg.pool_factor,
                                progress=progress)
        finally:
            store.save(out)
        best = evaluate(store, result.plan)  # re-solved exactly and checked
        check_plan(store, result.plan)
        if not (best.feasible and best.clean):
            raise ConfigError(f"{run_dir}: no collision-free plan found (default plan: "
                              f"feasible {ev_default.feasible}, clean {ev_default.clean})")
        progs = programs(store, result.plan)
        for k, prog in enumerate(progs):
            jobs.validate_program(store.units[k], prog, store.cell_model, store.tasks.part,
                                  store.cfg)
            jobs.save_program(prog, out / "programs" / f"robot{store.tasks.unit_indices[k]}.npz")
        n0, n1 = best.step_counts
        report = {
            "format": "fibresim-plan/1",
            "config": {**dataclasses.asdict(cfg),
                       "job_options": {k: v for k, v in cfg.job_options}},
            "units": [u.name for u in store.units],
            "jobs": len(all_jobs),
            "reach": {u.name: [j for j in all_jobs if store.reachable(k, j)]
                      for k, u in enumerate(store.units)},
            "method": method,
            "optimised": {**result.plan.to_json(), "makespan_steps": best.makespan_steps,
                          "step_counts": [n0, n1], "sequential_steps": best.sequential_steps},
            "default": {**default.to_json(), "makespan_steps": ev_default.makespan_steps,
                        "feasible": ev_default.feasible, "clean": ev_default.clean,
                        "step_counts": list(ev_default.step_counts),
                        "sequential_steps": ev_default.sequential_steps},
            "lower_bound": bound._asdict(),
            "search": {"evaluations": result.evaluations,
                       "exact_evaluations": result.exact_evaluations,
                       "history": [[round(t, 3), int(m)] for t, m in result.history]},
            "blocks": {**store.stats.to_json(),
                       "stored": sum(1 for b in store.blocks.values() if b is not None),
                       "single_program_cells": int(n0) * int(n1)},
            "dt_s": jobs.DT_S,
        }
        timings = {"pieces_and_job_blocks_s": round(pieces_s, 3),
                   "seconds_to_best": round(result.seconds_to_best, 3),
                   "search_s": round(result.seconds, 3),
                   "total_s": round(time.perf_counter() - t0, 3)}
        store.save(out)
        atomic_write_json(out / "plan.json", report)
        atomic_write_json(out / "timings.json", timings)
        files = {p.relative_to(out).as_posix(): sha256_file(p) for p in sorted(out.rglob("*"))
                 if p.is_file() and p.name not in ("manifest.json", "timings.json")}
        atomic_write_json(out / "manifest.json", {"format": "fibresim-planning/1",
                                                  "files_sha256": files})
        report["timings"] = timings
        return report
    finally:
        tmp.cleanup()
