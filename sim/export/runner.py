"""`sim export`: draw scenarios, compute them on a process pool or Ray, write the dataset.

Layout of an export folder::

    manifest.json          schema, counts, sha256 of every shard, the export config
    stats.json             dataset statistics (also printed)
    timing.json            how long it took (kept out of the manifest: not bit-stable)
    shards/shard-NNNNN.parquet | .h5
    minari/                MINARI_DATASETS_PATH for the offline-RL datasets
    scenarios/<id>.npz     finished scenarios (the resume cache); <id>.rejected.json for
                           draws without a schedule or with an unreachable pose

Scenario ``i`` is a pure function of ``(distribution, seed, i)``; the dataset holds the first
``count`` distinct, feasible scenarios in index order, whatever the executor, the number of
workers or the order in which they finish, so the local pool and Ray write the same bits.
A re-run reuses every finished scenario file (keyed by the scenario hash) and only computes the
missing ones.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

from robots.files import atomic_write_bytes, atomic_write_json, package_versions

from . import formats
from .errors import DatasetFileError, ExportConfigError
from .scenario_record import (
    ScenarioRecord,
    load_scenario_record,
    scenario_record_from_npz_bytes,
    scenario_record_to_npz_bytes,
)
from .scenarios import Scenario, ScenarioDistribution, default_max_draws, iter_distinct
from .stats import dataset_stats

EXECUTORS = ("local", "ray", "serial")
SCENARIO_DIR = "scenarios"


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
def compute_task(task: dict) -> tuple[int, str, bytes]:
    """Worker entry: ``("ok", npz bytes)`` or ``("rejected", reason)`` for one scenario draw.

    ``task``: ``{"index", "scenario" (JSON), "method"}``. Only plain data crosses the process
    boundary, so the same function runs in a local pool and on Ray.
    """
    from jobs import JobError
    from robots.errors import UnreachableError
    from scheduler.errors import NoScheduleError

    from .errors import ScenarioRejected
    from .geometry import scenario_arrays
    from .scenario_record import make_scenario_record

    scenario = Scenario(**{k: tuple(v) if isinstance(v, list) else v
                           for k, v in task["scenario"].items()})
    try:
        counts, pair_matrices, can_wait, safe = scenario_arrays(scenario, method=task["method"])
        record = make_scenario_record(scenario.scenario_id, task["index"], scenario.to_json(),
                                      counts, pair_matrices, can_wait, safe)
    except (ScenarioRejected, UnreachableError, JobError, NoScheduleError) as exc:
        return task["index"], "rejected", f"{type(exc).__name__}: {exc}".encode()
    return task["index"], "ok", scenario_record_to_npz_bytes(record)


class _Pool:
    """Submit tasks and collect results as they finish: serial, process pool or Ray."""

    def __init__(self, executor: str, workers: int | None, address: str | None) -> None:
        self.kind = executor
        self.workers = workers or max(1, min(os.cpu_count() or 1, 8))
        self._pending: dict = {}
        self._ray_started = False
        if executor == "local":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            # spawn: workers must not inherit engine state (PyBullet clients, Ray) by fork
            self._pool = ProcessPoolExecutor(self.workers,
                                             mp_context=multiprocessing.get_context("spawn"))
        elif executor == "ray":
            import ray

            from .ray_executor import ensure_ray

            self._ray_started = ensure_ray(address, self.workers)
            self._remote = ray.remote(compute_task)
        self._serial: list = []

    @property
    def capacity(self) -> int:
        """How many tasks to keep in flight."""
        return 1 if self.kind == "serial" else 2 * self.workers

    def submit(self, task: dict) -> None:
        """Queue one task."""
        if self.kind == "serial":
            self._serial.append(task)
        elif self.kind == "local":
            self._pending[self._pool.submit(compute_task, task)] = task["index"]
        else:
            self._pending[self._remote.remote(task)] = task["index"]

    def __len__(self) -> int:
        return len(self._serial) + len(self._pending)

    def next_result(self) -> tuple[int, str, bytes]:
        """Block until one task has finished; its result."""
        if self.kind == "serial":
            return compute_task(self._serial.pop(0))
        if self.kind == "local":
            from concurrent.futures import FIRST_COMPLETED, wait

            done, _ = wait(list(self._pending), return_when=FIRST_COMPLETED)
            future = min(done, key=lambda f: self._pending[f])
            del self._pending[future]
            return future.result()
        import ray

        ready, _ = ray.wait(list(self._pending), num_returns=1)
        ref = ready[0]
        del self._pending[ref]
        return ray.get(ref)

    def close(self, interrupted: bool = False) -> None:
        """Stop the workers (and a Ray instance this pool started); on an interrupt, do not
        wait for running scenarios (their results are lost, finished ones are kept)."""
        if self.kind == "local":
            self._pool.shutdown(wait=not interrupted, cancel_futures=True)
        elif self.kind == "ray":
            import ray

            for ref in self._pending:
                ray.cancel(ref, force=True)
            if self._ray_started:
                ray.shutdown()
        self._pending.clear()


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


def _cached(out_dir: Path, scenario_id: str, index: int) -> tuple[str, ScenarioRecord | None]:
    done = out_dir / SCENARIO_DIR / f"{scenario_id}.npz"
    if done.is_file():
        try:
            record = load_scenario_record(done)
        except DatasetFileError:
            done.unlink()  # a damaged cache file is recomputed, not trusted
            return "missing", None
        if record.scenario_id == scenario_id and record.index == index:
            return "ok", record
        done.unlink()
        return "missing", None
    if (out_dir / SCENARIO_DIR / f"{scenario_id}.rejected.json").is_file():
        return "rejected", None
    return "missing", None


def export_dataset(config: ExportConfig, out_dir: str | os.PathLike,
                   progress: bool = True) -> ExportResult:
    """Compute (or reuse) ``config.count`` scenarios and write shards, Minari and manifest."""
    from tqdm import tqdm

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _check_out_dir(out, config)
    atomic_write_json(out / "export_config.json", config.bits_key())
    (out / SCENARIO_DIR).mkdir(exist_ok=True)

    t0 = time.perf_counter()
    counter = {"duplicates": 0}
    accepted: dict[int, ScenarioRecord] = {}
    computed = reused = rejected = 0
    limit = config.max_draws if config.max_draws is not None else default_max_draws(config.count)
    draws = iter_distinct(config.distribution, config.seed, limit, counter)
    exhausted = False
    ids: dict[int, str] = {}
    pool: _Pool | None = None
    bar = tqdm(total=config.count, unit="scenario", desc="sim export", disable=not progress,
               dynamic_ncols=True, smoothing=0.1)
    interrupted = True
    try:
        while len(accepted) < config.count:
            # keep the pool busy with the next draws, but never ask for more than needed
            while not exhausted and len(accepted) + (len(pool) if pool else 0) < config.count \
                    and (pool is None or len(pool) < pool.capacity):
                try:
                    index, scenario = next(draws)
                except StopIteration:
                    exhausted = True
                    break
                sid = scenario.scenario_id
                ids[index] = sid
                state, record = _cached(out, sid, index)
                if state == "ok":
                    accepted[index] = record
                    reused += 1
                    bar.update(1)
                elif state == "rejected":
                    rejected += 1
                else:
                    if pool is None:
                        pool = _Pool(config.executor, config.workers, config.address)
                    pool.submit({"index": index, "scenario": scenario.to_json(),
                                 "method": config.method})
            if pool is None or len(pool) == 0:
                if exhausted:
                    raise ExportConfigError(
                        f"scenario distribution: only {len(accepted)} distinct feasible "
                        f"scenarios in {limit} draws "
                        f"(asked for {config.count}; {counter['duplicates']} duplicates, "
                        f"{rejected} rejected); widen the distribution"
                    )
                continue
            index, status, payload = pool.next_result()
            sid = ids[index]
            if status == "ok":
                record = scenario_record_from_npz_bytes(payload, f"scenario {index} ({sid})")
                atomic_write_bytes(out / SCENARIO_DIR / f"{sid}.npz", payload)
                accepted[index] = record
                computed += 1
                bar.update(1)
            else:
                atomic_write_json(out / SCENARIO_DIR / f"{sid}.rejected.json",
                                  {"index": index, "scenario_id": sid,
                                   "reason": payload.decode()})
                rejected += 1
            bar.set_postfix(computed=computed, reused=reused, rejected=rejected, refresh=False)
        interrupted = False
    finally:
        bar.close()
        if pool is not None:
            pool.close(interrupted)

    records = [accepted[i] for i in sorted(accepted)][: config.count]
    manifest, stats = write_dataset(out, records, config, counter["duplicates"], rejected)
    seconds = time.perf_counter() - t0
    atomic_write_json(out / "timing.json", {
        "computed": computed, "reused": reused, "seconds": round(seconds, 3),
        "scenarios_per_minute": round(60 * computed / seconds, 3) if computed else None,
        "executor": config.executor, "workers": pool.workers if pool else 0,
    })
    return ExportResult(out, manifest, stats, computed, reused, counter["duplicates"],
                        rejected, seconds)


def write_dataset(out: Path, records: list[ScenarioRecord], config: ExportConfig,
                  duplicates: int, rejected: int) -> tuple[dict, dict]:
    """Shards of every format, the Minari datasets, ``stats.json`` and ``manifest.json``."""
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
    parts: dict[str, int] = {}
    for r in records:
        part = str(r.config.get("part", ""))
        parts[part] = parts.get(part, 0) + 1
    manifest = {
        "format": formats.FORMAT_NAME,
        "format_version": formats.FORMAT_VERSION,
        "created_by": "fibresim sim export",
        "config": config.bits_key(),
        "formats": list(config.formats),
        "counts": {"scenarios": len(records), "shards": len(shards),
                   "parts": dict(sorted(parts.items())), "duplicates_skipped": duplicates,
                   "rejected": rejected},
        "schema": formats.schema_json(),
        "shards": shards,
        "scenario_ids": [r.scenario_id for r in records],
        "minari": minari_info,
        "stats": stats,
        "package_versions": package_versions(),
    }
    formats.write_manifest(out, manifest)
    return manifest, stats
