"""`sim export`: draw scenarios, compute them on a process pool or Ray, write the dataset.

Layout of an export folder::

    manifest.json          schema, counts, sha256 of every shard, the export config
    stats.json             dataset statistics (also printed)
    timing.json            how long it took (kept out of the manifest: not bit-stable)
    shards/shard-NNNNN.parquet | .h5
    minari/                MINARI_DATASETS_PATH for the offline-RL datasets
    scenarios/<id>.npz     finished scenarios (the resume cache); <id>.rejected.json for
                           draws without a schedule or with an unreachable pose;
                           <id>.episodes-<kind>.npz the scenario's expert episodes (by the
                           worker that computed it; gathered into minari/ by the driver)
    layouts/               clearances_per_layout > 1: each layout's shared geometry
                           (<layout_id>.npz, links/<sha256>.npz, marker <layout_id>.json)

Work runs on the one executor layer (:mod:`sim.executors`: serial, spawned process pool, Ray).
A worker computes a scenario and writes its file and the scenario's expert episodes itself.
As soon as a shard's scenarios are known (every lower draw decided), a worker writes that whole
shard (every format, from the scenario files) and returns the manifest entries, while the
other workers go on computing scenarios; the driver only merges the entries and appends each
final scenario's episodes, in dataset order, to the Minari datasets it builds aside (so its
work overlaps the workers' instead of following it, whatever the shard size).

Scenario ``i`` is a pure function of ``(distribution, seed, i)``; the dataset holds the first
``count`` distinct, feasible scenarios in index order, whatever the executor, the number of
workers or the order in which they finish, so the local pool and Ray write the same bits.
A re-run reuses every finished scenario file (keyed by the scenario hash) and only computes the
missing ones.

With ``clearances_per_layout`` K > 1 the unit of work stays one scenario: a layout task plans
a layout once and writes what its scenarios share to ``layouts/``; each scenario is then a
task of its own that reads it back on any worker, so K scenarios of one layout spread over
the workers. A layout's draws go in order of clearance; a draw without a schedule rejects the
layout's larger clearances unseen (a larger clearance only adds collisions).
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from robots.files import atomic_write_bytes, atomic_write_json, package_versions

from . import formats
from .errors import DatasetFileError, ExportConfigError
from .minari_export import MinariGatherer
from .scenario_record import (
    ScenarioRecord,
    load_scenario_record,
    scenario_record_to_npz_bytes,
)
from .scenarios import (
    Scenario,
    ScenarioDistribution,
    default_max_draws,
    iter_distinct,
    layout_id,
)
from .stats import dataset_stats

EXECUTORS = ("local", "ray", "serial")
SCENARIO_DIR = "scenarios"
#: planned layouts (``clearances_per_layout`` > 1): ``<layout_id>.npz`` (link poses, wait
#: masks), ``links/<sha256>.npz`` (link trees) and the marker ``<layout_id>.json``
LAYOUT_DIR = "layouts"
#: per-shard expert episode files of :func:`shard_task` when it is given Minari kinds (the
#: export itself gathers ``minari/`` from the per-scenario episode files in ``scenarios/``)
MINARI_EPISODES = "minari_episodes"


@dataclass(frozen=True)
class ExportConfig:
    """Everything `sim export` needs; ``bits_key()`` is what determines the dataset's bits."""

    count: int
    seed: int = 0
    distribution: ScenarioDistribution = field(default_factory=ScenarioDistribution)
    formats: tuple[str, ...] = ("parquet",)
    shard_size: int = 100
    minari: tuple[str, ...] = ("source40", "egocentric")
    method: str = "fast"
    executor: str = "local"
    workers: int | None = None
    address: str | None = None
    max_draws: int | None = None

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ExportConfigError(f"--count {self.count}: must be >= 1")
        if not self.formats or any(f not in formats.FORMATS for f in self.formats):
            raise ExportConfigError(f"--format {self.formats}: choose from "
                                    f"{', '.join(formats.FORMATS)} or both")
        if self.shard_size < 1:
            raise ExportConfigError(f"--shard-size {self.shard_size}: must be >= 1")
        if self.executor not in EXECUTORS:
            raise ExportConfigError(f"--executor {self.executor!r}: choose {', '.join(EXECUTORS)}")
        if self.workers is not None and self.workers < 1:
            raise ExportConfigError(f"--workers {self.workers}: must be >= 1")
        from .minari_export import MINARI_KINDS

        bad = [m for m in self.minari if m not in MINARI_KINDS]
        if bad:
            raise ExportConfigError(f"--minari {bad}: choose from {', '.join(MINARI_KINDS)}")

    def bits_key(self) -> dict:
        """The fields that change the dataset (not where or how fast it is computed)."""
        d = json.loads(json.dumps(dataclasses.asdict(self)))
        for k in ("executor", "workers", "address"):
            d.pop(k)
        d["distribution"] = self.distribution.to_json()
        return d


class ExportResult(NamedTuple):
    """What :func:`export_dataset` produced."""

    out_dir: Path
    manifest: dict
    stats: dict
    computed: int
    reused: int
    duplicates: int
    rejected: int
    seconds: float


# ---------------------------------------------------------------------------------------------
# one scenario (runs in a worker process)
# ---------------------------------------------------------------------------------------------
def _rejections():
    from jobs import JobError
    from robots.errors import UnreachableError
    from scheduler.errors import NoScheduleError

    from .errors import ScenarioRejected

    return ScenarioRejected, UnreachableError, JobError, NoScheduleError


def _scenario_of(data: dict) -> Scenario:
    return Scenario(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def compute_task(task: dict, planned: tuple | None = None) -> tuple[int, str, str, bool]:
    """Worker entry for one scenario draw: computes it and writes its own file.

    ``task``: ``{"index", "scenario" (JSON), "method", "out"}``, optionally ``"minari"`` (the
    Minari kinds) and ``"seed"``, and ``"layout"`` (a layout id) when :func:`layout_task`
    planned the scenario's layout already: its geometry is then read from ``layouts/`` (or
    this worker's memory) instead of planned again. Writes ``scenarios/<id>.npz`` (the
    scenario record) and its expert episodes ``scenarios/<id>.episodes-<kind>.npz``, or
    ``scenarios/<id>.rejected.json``, atomically, and returns ``(index, "ok" | "rejected",
    reason, monotone)``, ``monotone`` True when the draw was rejected for a reason that every
    larger clearance shares (no collision-free schedule, or a start or goal state in
    collision); only plain data crosses the process boundary, so the same function runs in
    the local pool and on Ray. ``planned``: the
    layout's ``(cell_model, programs)``, given directly.
    """
    from .geometry import scenario_arrays
    from .scenario_record import make_scenario_record

    scenario = _scenario_of(task["scenario"])
    sid = scenario.scenario_id
    try:
        geometry = None
        if planned is None and "layout" in task:
            geometry = layout_geometry_of(Path(task["out"]), task["layout"], scenario)
        counts, pair_matrices, can_wait, safe = scenario_arrays(
            scenario, method=task["method"], planned=planned, geometry=geometry)
        record = make_scenario_record(sid, task["index"], scenario.to_json(),
                                      counts, pair_matrices, can_wait, safe)
    except _rejections() as exc:
        from scheduler.errors import NoScheduleError

        from .errors import EndpointCollision

        monotone = isinstance(exc, NoScheduleError | EndpointCollision)
        return (*_reject(task, sid, f"{type(exc).__name__}: {exc}"), monotone)
    atomic_write_bytes(Path(task["out"]) / SCENARIO_DIR / f"{sid}.npz",
                       scenario_record_to_npz_bytes(record))
    if task.get("minari"):
        # the scenario's expert episodes too, here (in parallel over the workers) rather than
        # in its shard's task, which then only concatenates them
        from .minari_export import write_scenario_episodes

        write_scenario_episodes(record, Path(task["out"]) / SCENARIO_DIR, task["minari"],
                                task.get("seed", 0))
    return task["index"], "ok", "", False


def _reject(task: dict, sid: str, reason: str) -> tuple[int, str, str]:
    atomic_write_json(Path(task["out"]) / SCENARIO_DIR / f"{sid}.rejected.json",
                      {"index": task["index"], "scenario_id": sid, "reason": reason})
    return task["index"], "rejected", reason


# ---------------------------------------------------------------------------------------------
# layouts planned once (clearances_per_layout > 1): a layout task, then one task per scenario
# ---------------------------------------------------------------------------------------------
#: this worker's layouts, ``layout id -> LayoutGeometry`` (a few, newest last)
_GEOMETRY: dict[str, object] = {}
_GEOMETRY_MAX = 4
#: this worker's link trees read from ``layouts/links/``, by sha256 of their file
_LINKS: dict[str, object] = {}


def _remember(lid: str, geometry):
    _GEOMETRY.pop(lid, None)
    _GEOMETRY[lid] = geometry
    while len(_GEOMETRY) > _GEOMETRY_MAX:
        _GEOMETRY.pop(next(iter(_GEOMETRY)))
    return geometry


def _layout_marker(out: Path, lid: str) -> Path:
    return out / LAYOUT_DIR / f"{lid}.json"


def _read_marker(out: Path, lid: str) -> dict | None:
    try:
        marker = json.loads(_layout_marker(out, lid).read_text())
    except (OSError, ValueError):
        return None  # missing or damaged: planned again
    if not isinstance(marker, dict) or marker.get("layout_id") != lid \
            or marker.get("status") not in ("ok", "rejected"):
        return None
    return marker


def layout_state(out: Path, lid: str) -> tuple[str, str]:
    """``("ok" | "rejected" | "missing", reason)`` of a layout in ``layouts/`` (the marker is
    written last, so a layout without one is missing, whatever else is there)."""
    marker = _read_marker(out, lid)
    if marker is None:
        return "missing", ""
    return marker["status"], str(marker.get("reason", ""))


def layout_task(task: dict) -> tuple[str, str, str]:
    """Worker entry for one layout: plans its cell and programs once and writes what every
    scenario of the layout shares, whatever its clearance (:class:`~.geometry.LayoutGeometry`:
    the link poses of the kept steps, the wait masks; the link trees in
    ``layouts/links/<sha256>.npz``), then the marker ``layouts/<layout_id>.json`` with every
    file's sha256 (``status`` ok, or rejected with the planner's reason). ``task``:
    ``{"layout", "scenario" (JSON of any scenario of the layout), "out"}``; returns ``(layout
    id, "ok" | "rejected", reason)``. The scenario tasks of the layout (:func:`compute_task`
    with ``"layout"``) read it back, on any worker."""
    import hashlib
    import tempfile

    from .geometry import (
        geometry_npz_bytes,
        layout_geometry,
        linkset_npz_bytes,
        scenario_programs,
    )

    out, lid = Path(task["out"]), task["layout"]
    scenario = _scenario_of(task["scenario"])
    try:
        with tempfile.TemporaryDirectory(prefix="fibresim_export_") as work:
            cell_model, programs = scenario_programs(scenario, work)
        geometry = layout_geometry(scenario, cell_model, programs)
    except _rejections() as exc:
        reason = f"{type(exc).__name__}: {exc}"
        atomic_write_json(_layout_marker(out, lid), {"layout_id": lid, "status": "rejected",
                                                     "reason": reason})
        return lid, "rejected", reason
    links = []
    for linkset in geometry.links:
        data = linkset_npz_bytes(linkset)
        sha = hashlib.sha256(data).hexdigest()
        path = out / LAYOUT_DIR / "links" / f"{sha}.npz"
        if not path.is_file():
            atomic_write_bytes(path, data)
        _LINKS[sha] = linkset
        links.append(sha)
    data = geometry_npz_bytes(geometry)
    atomic_write_bytes(out / LAYOUT_DIR / f"{lid}.npz", data)
    _remember(lid, geometry)
    atomic_write_json(_layout_marker(out, lid), {
        "layout_id": lid, "status": "ok", "geometry_sha256": hashlib.sha256(data).hexdigest(),
        "links_sha256": links})
    return lid, "ok", ""


def _sha_checked(path: Path, sha: str) -> Path:
    import hashlib

    if hashlib.sha256(path.read_bytes()).hexdigest() != sha:
        raise DatasetFileError(f"{path}: sha256 differs from its layout marker")
    return path


def layout_geometry_of(out: Path, lid: str, scenario: Scenario):
    """The :class:`~.geometry.LayoutGeometry` of a planned layout: from this worker's memory,
    else from ``layouts/`` (every file checked against the marker's sha256); a missing or
    damaged file is planned again here (the same arrays: planning is deterministic)."""
    import tempfile

    from robots.errors import InputFileError

    from .geometry import layout_geometry, load_geometry, load_linkset, scenario_programs

    if lid in _GEOMETRY:
        return _remember(lid, _GEOMETRY[lid])
    marker = _read_marker(out, lid)
    try:
        if marker is None or marker["status"] != "ok":
            raise DatasetFileError(f"layout {lid}: no usable marker")
        links = []
        for sha in marker["links_sha256"]:
            if sha not in _LINKS:
                _LINKS[sha] = load_linkset(_sha_checked(out / LAYOUT_DIR / "links" /
                                                        f"{sha}.npz", sha))
            links.append(_LINKS[sha])
        geometry = load_geometry(_sha_checked(out / LAYOUT_DIR / f"{lid}.npz",
                                              marker["geometry_sha256"]), tuple(links))
    except (DatasetFileError, InputFileError, OSError, KeyError, TypeError, ValueError):
        with tempfile.TemporaryDirectory(prefix="fibresim_export_") as work:
            cell_model, programs = scenario_programs(scenario, work)
        geometry = layout_geometry(scenario, cell_model, programs)
    return _remember(lid, geometry)


def _stat_row(record: ScenarioRecord) -> dict:
    """What :func:`dataset_stats` reads of a scenario record, as plain data."""
    return {"step_counts": list(record.step_counts),
            "shapes": [list(m.shape) for m in record.matrices],
            "collision_fractions": list(record.collision_fractions),
            "makespan_steps": record.makespan_steps,
            "sequential_makespan_steps": record.sequential_makespan_steps,
            "diagonal_makespan_steps": record.diagonal_makespan_steps,
            "config": {k: record.config[k] for k in ("part", "step_stride") if k in record.config},
            "n_robots": record.n_robots, "diagonal_free": record.diagonal_free,
            "sequential_free": record.sequential_free}


class _StatRecord(NamedTuple):
    """A stand-in scenario record for :func:`dataset_stats` (matrix shapes, no cells)."""

    step_counts: tuple
    matrices: tuple
    collision_fractions: tuple
    makespan_steps: int
    sequential_makespan_steps: int
    diagonal_makespan_steps: int
    config: dict
    n_robots: int
    diagonal_free: bool
    sequential_free: bool

    @classmethod
    def of(cls, row: dict) -> _StatRecord:
        import numpy as np

        mats = tuple(np.broadcast_to(np.False_, tuple(s)) for s in row["shapes"])
        return cls(tuple(row["step_counts"]), mats, tuple(row["collision_fractions"]),
                   row["makespan_steps"], row["sequential_makespan_steps"],
                   row["diagonal_makespan_steps"], row["config"], row["n_robots"],
                   row["diagonal_free"], row["sequential_free"])


def shard_task(task: dict) -> dict:
    """Worker entry for one shard: reads its scenario files, writes the shard in every format
    and, for the Minari kinds given (none in :func:`export_dataset`, whose scenario tasks write
    each scenario's episodes), the shard's expert episodes; returns its manifest entries.

    ``task``: ``{"out", "shard", "scenario_ids", "formats", "minari", "seed"}``. Returns
    ``{"shard", "shards": [entry per format], "stats_rows": [...], "minari": {kind: info}}``.
    """
    from .minari_export import write_shard_episodes

    out = Path(task["out"])
    records = [load_scenario_record(out / SCENARIO_DIR / f"{sid}.npz")
               for sid in task["scenario_ids"]]
    shards = [formats.write_shard(records, out, task["shard"], fmt).to_json()
              for fmt in task["formats"]]
    minari = write_shard_episodes(records, out / MINARI_EPISODES, task["shard"],
                                  task["minari"], task["seed"], out / SCENARIO_DIR)
    return {"shard": task["shard"], "shards": shards,
            "stats_rows": [_stat_row(r) for r in records], "minari": minari}


def episodes_task(task: dict) -> str:
    """Worker entry for the expert episodes of a finished scenario whose episode files are
    missing (a scenario reused from an earlier run, or other Minari kinds): ``task``:
    ``{"out", "scenario_id", "minari", "seed"}``; writes them as :func:`compute_task` does and
    returns the scenario id."""
    from .minari_export import write_scenario_episodes

    out = Path(task["out"])
    record = load_scenario_record(out / SCENARIO_DIR / f"{task['scenario_id']}.npz")
    write_scenario_episodes(record, out / SCENARIO_DIR, task["minari"], task["seed"])
    return task["scenario_id"]


def _task_result(task: dict):
    if "shard" in task:
        return shard_task(task)
    if task.get("kind") == "layout":
        return layout_task(task)
    if task.get("kind") == "episodes":
        return episodes_task(task)
    return compute_task(task)


def _cpu_s() -> float:
    """CPU seconds of this process and its waited children (the planner's forked child)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _run_task(task: dict) -> tuple:
    """The pool's one function: a scenario, layout, episodes or shard task; returns ``(result,
    wall s, CPU s)`` (the CPU with the task's forked children, on any executor)."""
    t0, c0 = time.perf_counter(), _cpu_s()
    result = _task_result(task)
    return result, time.perf_counter() - t0, _cpu_s() - c0


# ---------------------------------------------------------------------------------------------
# the export
# ---------------------------------------------------------------------------------------------
def _check_out_dir(out_dir: Path, config: ExportConfig) -> None:
    path = out_dir / "export_config.json"
    if not path.exists():
        return
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        raise DatasetFileError(f"{path}: unreadable; delete the export folder or choose "
                               "another --out") from None
    new = json.loads(json.dumps(config.bits_key()))
    # what the finished scenarios depend on must match; the count, formats, shard size and
    # Minari kinds may change (the dataset files are rewritten from the scenarios every run)
    keys = ("seed", "distribution", "method", "max_draws")
    old = {k: old.get(k) for k in keys}
    new = {k: new.get(k) for k in keys}
    if old != new:
        changed = sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))
        raise ExportConfigError(
            f"{out_dir} holds an export with different settings ({', '.join(changed)}); "
            "choose another --out or delete that folder"
        )


def _cached(out_dir: Path, scenario_id: str, index: int) -> str:
    """``ok`` (a valid scenario file), ``rejected`` or ``missing`` (damaged files removed)."""
    done = out_dir / SCENARIO_DIR / f"{scenario_id}.npz"
    if done.is_file():
        try:
            record = load_scenario_record(done)
        except DatasetFileError:
            done.unlink()  # a damaged cache file is recomputed, not trusted
            return "missing"
        if record.scenario_id == scenario_id and record.index == index:
            return "ok"
        done.unlink()
        return "missing"
    if (out_dir / SCENARIO_DIR / f"{scenario_id}.rejected.json").is_file():
        return "rejected"
    return "missing"


def export_dataset(config: ExportConfig, out_dir: str | os.PathLike,
                   progress: bool = True) -> ExportResult:
    """Compute (or reuse) ``config.count`` scenarios and write shards, Minari and manifest.

    Workers compute scenarios and write their files; then each worker writes whole shards
    (every format) and the shards' expert episodes; the driver only merges their manifest
    entries (and gathers the episodes into the Minari datasets).
    """
    from tqdm import tqdm

    from sim.executors import ExecutorError, TaskPool

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_out_dir(out, config)
    atomic_write_json(out / "export_config.json", config.bits_key())
    (out / SCENARIO_DIR).mkdir(exist_ok=True)

    t0 = time.perf_counter()
    counter = {"duplicates": 0}
    accepted: dict[int, str] = {}
    computed = reused = rejected = 0
    limit = config.max_draws if config.max_draws is not None else default_max_draws(config.count)
    draws = iter_distinct(config.distribution, config.seed, limit, counter)
    exhausted = False
    pool: TaskPool | None = None
    workers = config.workers or max(1, min(os.cpu_count() or 1, 8))
    # draws in index order while undecided ("?"), then "ok" or "rejected"; `final` holds the
    # accepted ids before the first undecided draw: those are the dataset's first scenarios
    # whatever finishes later, so their shards are written while the rest is computed
    order: deque[list] = deque()
    status: dict[int, str] = {}
    sid_of: dict[int, str] = {}
    final: list[str] = []
    shard_results: dict[int, dict] = {}
    n_shards = -(-config.count // config.shard_size)
    submitted_shards = 0
    undecided = 0  # scenario tasks in flight
    gatherer = MinariGatherer(out / "minari", out / MINARI_EPISODES, config.minari)
    # each scenario task writes its scenario's expert episodes; the driver appends them to the
    # Minari datasets scenario by scenario in dataset order, as soon as a scenario is final
    # (so little is left after the last scenario, whatever the shard size)
    episodes_ready: set[str] = set()
    gathered = 0
    busy_s = busy_cpu = 0.0  # the workers' seconds in tasks (wall, CPU with their children)
    # clearances_per_layout > 1: a layout is planned once by a layout task; its draws wait
    # for it here, then go as one task each (any worker reads the layout's geometry back),
    # in order of clearance, one at a time per layout unless a worker would idle: a larger
    # clearance only adds collisions, so once a draw has no schedule (or collides at its start
    # or goal), every draw of the layout with a clearance at least as large is rejected without
    # computing it (the same draws as computing each: what the dataset holds does not change)
    grouped = config.distribution.clearances_per_layout > 1
    layouts: dict[str, tuple[str, str]] = {}  # layout id -> (state, reason), "?" in flight
    waiting: dict[str, list[dict]] = {}  # draws of a layout not yet submitted
    busy: dict[str, int] = {}  # layout -> its draws in flight
    blocked: dict[str, tuple[float, int]] = {}  # layout -> (clearance, draw) without schedule
    flying: dict[int, tuple[str, float]] = {}  # draw in flight -> (layout, clearance)

    def submit_scenario(item: dict) -> None:
        if "layout" in item:
            flying[item["index"]] = (item["layout"], item["scenario"]["clearance_m"])
        get_pool().submit((item["index"], item["scenario_id"]),
                          {"index": item["index"], "scenario": item["scenario"],
                           "method": config.method, "out": str(out),
                           "minari": list(config.minari), "seed": config.seed,
                           **({"layout": item["layout"]} if "layout" in item else {})})

    def reject_draw(item: dict, reason: str) -> None:
        nonlocal undecided, rejected
        _reject({"index": item["index"], "out": str(out)}, item["scenario_id"], reason)
        status[item["index"]] = "rejected"
        undecided -= 1
        rejected += 1

    def pump(lid: str) -> None:
        """Decide what can be decided of layout ``lid``'s waiting draws; submit the one with
        the smallest clearance when none of the layout is in flight, and more while a worker
        would otherwise idle."""
        state, reason = layouts[lid]
        if state == "?":
            return
        items = waiting.pop(lid, [])
        if state != "ok":
            for item in items:
                reject_draw(item, reason)
            return
        if lid in blocked:
            limit, index = blocked[lid]
            for item in [it for it in items if it["scenario"]["clearance_m"] >= limit]:
                items.remove(item)
                reject_draw(item, f"NoScheduleError: draw {index} of the same layout has no "
                            f"schedule at clearance {limit} m, and a larger clearance only "
                            "adds collisions")
        items.sort(key=lambda it: (it["scenario"]["clearance_m"], it["index"]))
        while items and (not busy.get(lid) or len(get_pool()) < get_pool().workers):
            submit_scenario(items.pop(0))
            busy[lid] = busy.get(lid, 0) + 1
        if items:
            waiting[lid] = items

    def get_pool() -> TaskPool:
        nonlocal pool
        if pool is None:
            pool = TaskPool(config.executor, _run_task, workers, config.address)
        return pool

    def submit_ready_shards() -> None:
        """Submit every shard whose scenarios are now known (all lower draws decided)."""
        nonlocal submitted_shards
        while order and status[order[0][0]] != "?":
            index, sid = order.popleft()
            if status[index] == "ok" and len(final) < config.count:
                final.append(sid)
        while submitted_shards < n_shards:
            s = submitted_shards
            chunk = final[s * config.shard_size:(s + 1) * config.shard_size]
            if len(chunk) < min(config.shard_size, config.count - s * config.shard_size):
                return
            get_pool().submit((s, "shard"), {"out": str(out), "shard": s, "scenario_ids": chunk,
                                             "formats": list(config.formats),
                                             "minari": [], "seed": config.seed})
            submitted_shards += 1

    def gather_ready() -> None:
        """Append the episodes of every final scenario, in order, up to the first one whose
        episode files are not written yet."""
        nonlocal gathered
        from robots.errors import InputFileError

        from .minari_export import scenario_episodes_path

        while config.minari and gathered < min(len(final), config.count) \
                and final[gathered] in episodes_ready:
            sid = final[gathered]
            paths = {kind: scenario_episodes_path(out / SCENARIO_DIR, sid, kind)
                     for kind in config.minari}
            try:
                gatherer.append_files(paths)
            except (InputFileError, DatasetFileError):  # damaged since: written again here
                episodes_task({"out": str(out), "scenario_id": sid,
                               "minari": list(config.minari), "seed": config.seed})
                gatherer.append_files(paths)
            gathered += 1

    def episodes_of_reused(sid: str) -> None:
        """A reused scenario's episodes: ready when every kind's file is there, else a task."""
        from .minari_export import scenario_episodes_path

        if all(scenario_episodes_path(out / SCENARIO_DIR, sid, kind).is_file()
               for kind in config.minari):
            episodes_ready.add(sid)
        else:
            get_pool().submit((sid, "episodes"), {"kind": "episodes", "out": str(out),
                                                  "scenario_id": sid,
                                                  "minari": list(config.minari),
                                                  "seed": config.seed})

    def take_shard(s: int, result: dict) -> None:
        """Keep a shard's manifest entries."""
        shard_results[s] = result

    bar = tqdm(total=config.count, unit="scenario", desc="sim export", disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    interrupted = True
    try:
        while len(accepted) < config.count or len(shard_results) < n_shards \
                or (config.minari and gathered < config.count):
            # keep the pool busy with the next draws, but never ask for more than needed
            while not exhausted and len(accepted) + undecided < config.count \
                    and (pool is None or len(pool) < pool.capacity):
                try:
                    index, scenario = next(draws)
                except StopIteration:
                    exhausted = True
                    break
                state = _cached(out, scenario.scenario_id, index)
                order.append([index, scenario.scenario_id])
                sid_of[index] = scenario.scenario_id
                if state == "ok":
                    accepted[index] = scenario.scenario_id
                    status[index] = "ok"
                    reused += 1
                    if config.minari:
                        episodes_of_reused(scenario.scenario_id)
                    bar.update(1)
                elif state == "rejected":
                    status[index] = "rejected"
                    rejected += 1
                else:
                    status[index] = "?"
                    undecided += 1
                    item = {"index": index, "scenario_id": scenario.scenario_id,
                            "scenario": scenario.to_json()}
                    if not grouped:
                        submit_scenario(item)
                        continue
                    lid = item["layout"] = layout_id(scenario)
                    if lid not in layouts:
                        state = layout_state(out, lid)
                        layouts[lid] = state if state[0] != "missing" else ("?", "")
                        if state[0] == "missing":
                            get_pool().submit((lid, "layout"), {"kind": "layout", "layout": lid,
                                                                "scenario": item["scenario"],
                                                                "out": str(out)})
                    waiting.setdefault(lid, []).append(item)
                    pump(lid)
            submit_ready_shards()
            gather_ready()
            if pool is None or len(pool) == 0:
                if len(accepted) < config.count and exhausted:
                    raise ExportConfigError(
                        f"scenario distribution: only {len(accepted)} distinct feasible "
                        f"scenarios in {limit} draws "
                        f"(asked for {config.count}; {counter['duplicates']} duplicates, "
                        f"{rejected} rejected); widen the distribution"
                    )
                continue
            key, (result, task_s, task_cpu) = pool.next_result()
            busy_s += task_s
            busy_cpu += task_cpu
            if key[1] == "shard":
                take_shard(key[0], result)
                continue
            if key[1] == "episodes":
                episodes_ready.add(key[0])
                continue
            if key[1] == "layout":
                layouts[key[0]] = (result[1], result[2])
                pump(key[0])
                continue
            index, outcome, _, monotone = result
            undecided -= 1
            if index in flying:
                lid, clearance = flying.pop(index)
                busy[lid] -= 1
                if monotone and (lid not in blocked or clearance < blocked[lid][0]):
                    blocked[lid] = (clearance, index)
                pump(lid)
                for other in list(waiting):  # a worker is free: keep it busy
                    pump(other)
            if outcome == "ok":
                accepted[index] = sid_of[index]
                status[index] = "ok"
                episodes_ready.add(sid_of[index])
                computed += 1
                bar.update(1)
            else:
                status[index] = "rejected"
                rejected += 1
            bar.set_postfix(computed=computed, reused=reused, rejected=rejected, refresh=False)
        interrupted = False
    except ExecutorError as exc:
        raise ExecutorError(f"sim export: {exc}") from None
    finally:
        bar.close()
        if pool is not None:
            pool.close(interrupted)
        if interrupted:
            gatherer.abort()

    ids = final[: config.count]
    manifest, stats = merge_shards(out, [shard_results[s] for s in range(n_shards)], ids,
                                   config, counter["duplicates"], rejected, gatherer.finish())
    seconds = time.perf_counter() - t0
    n_workers = pool.workers if pool is not None else 0
    atomic_write_json(out / "timing.json", {
        "computed": computed, "reused": reused, "seconds": round(seconds, 3),
        "scenarios_per_minute": round(60 * computed / seconds, 3) if computed else None,
        "executor": config.executor, "workers": n_workers,
        # the workers' time inside tasks: busy share of workers x seconds, and their CPU
        # seconds (with the planner's forked children), on every executor
        "worker_busy_share": round(busy_s / (n_workers * seconds), 3) if n_workers else None,
        "worker_cpu_s": round(busy_cpu, 3),
    })
    return ExportResult(out, manifest, stats, computed, reused, counter["duplicates"],
                        rejected, seconds)


def merge_shards(out: Path, results: list[dict], ids: list[str], config: ExportConfig,
                 duplicates: int, rejected: int, minari_info: dict | None = None
                 ) -> tuple[dict, dict]:
    """The driver's part: the shards' manifest entries (by format, then shard), stale shards
    removed, stats and manifest; the Minari datasets gathered from the shards' episodes unless
    ``minari_info`` says they already are (:class:`~.minari_export.MinariGatherer`)."""
    from .minari_export import gather_minari

    shards = [entry for fmt in config.formats for r in results for entry in r["shards"]
              if entry["format"] == fmt]
    wanted = {e["path"] for e in shards}
    for stale in (out / formats.SHARD_DIR).glob("shard-*"):
        if f"{formats.SHARD_DIR}/{stale.name}" not in wanted:
            stale.unlink()
    if minari_info is None:
        minari_info = gather_minari(out / "minari", out / MINARI_EPISODES,
                                    [r["shard"] for r in results], config.minari)
    rows = [row for r in results for row in r["stats_rows"]]
    stats = dataset_stats([_StatRecord.of(row) for row in rows])
    atomic_write_json(out / "stats.json", stats)
    manifest = _manifest(config, shards, ids, rows, minari_info, stats, duplicates, rejected)
    formats.write_manifest(out, manifest)
    return manifest, stats


def _manifest(config: ExportConfig, shards: list[dict], ids: list[str], rows: list[dict],
              minari_info: dict, stats: dict, duplicates: int, rejected: int) -> dict:
    parts: dict[str, int] = {}
    for row in rows:
        part = str(row["config"].get("part", ""))
        parts[part] = parts.get(part, 0) + 1
    return {
        "format": formats.FORMAT_NAME,
        "format_version": formats.FORMAT_VERSION,
        "created_by": "fibresim sim export",
        "config": config.bits_key(),
        "formats": list(config.formats),
        "counts": {"scenarios": len(ids), "shards": len(shards),
                   "parts": dict(sorted(parts.items())), "duplicates_skipped": duplicates,
                   "rejected": rejected},
        "schema": formats.schema_json(),
        "shards": shards,
        "scenario_ids": list(ids),
        "minari": minari_info,
        "stats": stats,
        "package_versions": package_versions(),
    }


def write_dataset(out: Path, records: list[ScenarioRecord], config: ExportConfig,
                  duplicates: int, rejected: int) -> tuple[dict, dict]:
    """Shards of every format, the Minari datasets, ``stats.json`` and ``manifest.json`` of
    records in memory, in this process (the same files as the per-worker shards)."""
    from .minari_export import write_minari

    shards = []
    for fmt in config.formats:
        for s, start in enumerate(range(0, len(records), config.shard_size)):
            shards.append(formats.write_shard(records[start:start + config.shard_size], out, s,
                                              fmt).to_json())
    wanted = {e["path"] for e in shards}
    for stale in (out / formats.SHARD_DIR).glob("shard-*"):
        if f"{formats.SHARD_DIR}/{stale.name}" not in wanted:
            stale.unlink()
    minari_info = write_minari(records, out / "minari", config.minari, seed=config.seed)
    stats = dataset_stats(records)
    atomic_write_json(out / "stats.json", stats)
    rows = [_stat_row(r) for r in records]
    manifest = _manifest(config, shards, [r.scenario_id for r in records], rows, minari_info,
                         stats, duplicates, rejected)
    formats.write_manifest(out, manifest)
    return manifest, stats
