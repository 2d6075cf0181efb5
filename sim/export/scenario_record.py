"""One exported scenario as plain arrays: matrices, wait masks, the expert schedule, baselines.

A :class:`ScenarioRecord` is what every dataset format stores per scenario, and what the
per-scenario cache file (``scenarios/<scenario_id>.npz``) holds, so that an interrupted export
resumes without recomputing finished scenarios. The expert path is the exact optimum of the
scheduler's ``dp`` solver; the baselines are the two schedules a cell runs without
coordination: one robot after the other (sequential) and all robots started together without
ever waiting (the pure diagonal).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.files import atomic_write_bytes, npz_bytes

from .errors import DatasetFileError

RECORD_VERSION = 1


@dataclass(frozen=True, eq=False)
class ScenarioRecord:
    """One scenario of the dataset (plain arrays; steps are 4 ms samples).

    ``matrices[p]``: ``bool (n_a, n_b)`` for robot pair ``pairs[p] = (a, b)``, True = robot a at
    its step i and robot b at its step j come closer than the clearance. ``can_wait[k]``:
    ``bool (n_k,)``, False where robot k may not pause (during layup). ``expert_path``:
    ``int32 (S, k)``, the optimal monotone schedule from ``(0, ..)`` to ``(n_0 - 1, ..)``;
    its makespan is ``S - 1`` steps. ``between_steps_safe[p]``: the clearance covers both
    robots' largest motion between two steps, so no collision can hide between samples
    (empty when unknown).
    """

    scenario_id: str
    index: int
    config_json: str
    step_counts: tuple[int, ...]
    pairs: tuple[tuple[int, int], ...]
    matrices: tuple[np.ndarray, ...]
    can_wait: tuple[np.ndarray, ...]
    expert_path: np.ndarray
    makespan_steps: int
    weighted_cost: int
    sequential_makespan_steps: int
    sequential_free: bool
    diagonal_makespan_steps: int
    diagonal_free: bool
    between_steps_safe: tuple[bool, ...] = ()

    def outcome_fields(self) -> dict:
        """The schedule's figures and the between-step flags, as plain JSON-able values (the
        same keys in every format)."""
        return {
            "makespan_steps": self.makespan_steps,
            "weighted_cost": self.weighted_cost,
            "sequential_makespan_steps": self.sequential_makespan_steps,
            "sequential_free": self.sequential_free,
            "diagonal_makespan_steps": self.diagonal_makespan_steps,
            "diagonal_free": self.diagonal_free,
            "between_steps_safe": list(self.between_steps_safe),
        }

    @property
    def n_robots(self) -> int:
        """Number of robots k."""
        return len(self.step_counts)

    @property
    def config(self) -> dict:
        """The scenario's config (parsed ``config_json``)."""
        return json.loads(self.config_json)

    @property
    def collision_fractions(self) -> tuple[float, ...]:
        """Share of colliding cells of each pair matrix."""
        return tuple(float(m.mean()) for m in self.matrices)

    def pair_matrices(self) -> dict[tuple[int, int], np.ndarray]:
        """``{(a, b): bool (n_a, n_b)}`` as the scheduler's ``CoordinationSpace`` takes it."""
        return dict(zip(self.pairs, self.matrices, strict=True))

    def same_bits(self, other: ScenarioRecord) -> bool:
        """True when both records hold exactly the same data."""
        scalars = ("scenario_id", "index", "config_json", "step_counts", "pairs",
                   "makespan_steps", "weighted_cost", "sequential_makespan_steps",
                   "sequential_free", "diagonal_makespan_steps", "diagonal_free",
                   "between_steps_safe")
        if any(getattr(self, s) != getattr(other, s) for s in scalars):
            return False
        arrays = [*zip(self.matrices, other.matrices, strict=True),
                  *zip(self.can_wait, other.can_wait, strict=True),
                  (self.expert_path, other.expert_path)]
        return all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in arrays)


def path_collides(path: np.ndarray, pairs, matrices) -> bool:
    """True when any state of ``path (S, k)`` is a collision of some pair."""
    return any(bool(m[path[:, a], path[:, b]].any())
               for (a, b), m in zip(pairs, matrices, strict=True))


def make_scenario_record(
    scenario_id: str,
    index: int,
    config: dict,
    step_counts: tuple[int, ...],
    pair_matrices: dict[tuple[int, int], np.ndarray],
    can_wait: tuple[np.ndarray, ...],
    between_steps_safe: tuple[bool, ...] = (),
) -> ScenarioRecord:
    """Solve the scenario exactly (``scheduler.solve(..., algo="dp")``) and build its record.

    Raises ``scheduler.NoScheduleError`` when no collision-free schedule exists.
    """
    from scheduler import CoordinationSpace, solve

    counts = tuple(int(n) for n in step_counts)
    pairs = tuple(sorted(pair_matrices))
    matrices = tuple(np.ascontiguousarray(pair_matrices[p], dtype=np.bool_) for p in pairs)
    waits = tuple(np.ascontiguousarray(w, dtype=np.bool_) for w in can_wait)
    space = CoordinationSpace(counts, dict(zip(pairs, matrices, strict=True)), waits)
    schedule = solve(space, algo="dp")
    return ScenarioRecord(
        scenario_id=scenario_id,
        index=int(index),
        config_json=json.dumps(config, sort_keys=True, separators=(",", ":")),
        step_counts=counts,
        pairs=pairs,
        matrices=matrices,
        can_wait=waits,
        expert_path=np.ascontiguousarray(schedule.path, dtype=np.int32),
        makespan_steps=int(schedule.makespan_steps),
        weighted_cost=int(schedule.weighted_cost),
        sequential_makespan_steps=int(schedule.sequential_steps),
        sequential_free=bool(schedule.sequential_free),
        # all robots start together and never wait: the longest program sets the makespan
        diagonal_makespan_steps=int(max(counts) - 1),
        diagonal_free=bool(schedule.diagonal_free),
        between_steps_safe=tuple(bool(x) for x in between_steps_safe),
    )


# ---------------------------------------------------------------------------------------------
# per-scenario cache file: a bit-reproducible .npz, written atomically once a scenario is done
# ---------------------------------------------------------------------------------------------
def _scenario_record_arrays(record: ScenarioRecord) -> dict[str, np.ndarray]:
    meta = {
        "record_version": RECORD_VERSION,
        "scenario_id": record.scenario_id,
        "index": record.index,
        "config_json": record.config_json,
        "step_counts": list(record.step_counts),
        "pairs": [list(p) for p in record.pairs],
        **record.outcome_fields(),
    }
    arrays = {"meta_json": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), np.uint8),
              "expert_path": record.expert_path}
    for (a, b), m in zip(record.pairs, record.matrices, strict=True):
        arrays[f"collision_{a}_{b}"] = m
    for r, w in enumerate(record.can_wait):
        arrays[f"can_wait_{r}"] = w
    return arrays


def scenario_record_to_npz_bytes(record: ScenarioRecord) -> bytes:
    """The record as ``.npz`` bytes (same record -> same bytes)."""
    return npz_bytes(_scenario_record_arrays(record))


def save_scenario_record(record: ScenarioRecord, path: str | Path) -> Path:
    """Write the record's cache file atomically."""
    return atomic_write_bytes(path, scenario_record_to_npz_bytes(record))


def scenario_record_from_arrays(arrays: dict[str, np.ndarray], where: str) -> ScenarioRecord:
    """Rebuild a record from its arrays, checking shapes; ``DatasetFileError`` naming ``where``."""
    try:
        meta = json.loads(bytes(np.asarray(arrays["meta_json"], dtype=np.uint8)).decode())
        if meta.get("record_version") != RECORD_VERSION:
            raise DatasetFileError(
                f"{where}: record version {meta.get('record_version')} is not "
                f"{RECORD_VERSION}; delete it and re-run the export"
            )
        counts = tuple(int(n) for n in meta["step_counts"])
        pairs = tuple((int(a), int(b)) for a, b in meta["pairs"])
        matrices = tuple(np.asarray(arrays[f"collision_{a}_{b}"]) for a, b in pairs)
        waits = tuple(np.asarray(arrays[f"can_wait_{r}"]) for r in range(len(counts)))
        path = np.asarray(arrays["expert_path"])
    except (KeyError, ValueError, TypeError, UnicodeDecodeError) as exc:
        raise DatasetFileError(f"{where}: not a scenario record ({exc!r})") from None
    for (a, b), m in zip(pairs, matrices, strict=True):
        if m.dtype != np.bool_ or m.shape != (counts[a], counts[b]):
            raise DatasetFileError(f"{where}: collision_{a}_{b} has shape {m.shape} "
                                   f"dtype {m.dtype}, expected bool {(counts[a], counts[b])}")
    for r, w in enumerate(waits):
        if w.dtype != np.bool_ or w.shape != (counts[r],):
            raise DatasetFileError(f"{where}: can_wait_{r} is {w.dtype} {w.shape}, "
                                   f"expected bool ({counts[r]},)")
    if path.dtype != np.int32 or path.ndim != 2 or path.shape[1] != len(counts):
        raise DatasetFileError(f"{where}: expert_path is {path.dtype} {path.shape}, "
                               f"expected int32 (S, {len(counts)})")
    return ScenarioRecord(
        scenario_id=str(meta["scenario_id"]),
        index=int(meta["index"]),
        config_json=str(meta["config_json"]),
        step_counts=counts,
        pairs=pairs,
        matrices=matrices,
        can_wait=waits,
        expert_path=path,
        makespan_steps=int(meta["makespan_steps"]),
        weighted_cost=int(meta["weighted_cost"]),
        sequential_makespan_steps=int(meta["sequential_makespan_steps"]),
        sequential_free=bool(meta["sequential_free"]),
        diagonal_makespan_steps=int(meta["diagonal_makespan_steps"]),
        diagonal_free=bool(meta["diagonal_free"]),
        between_steps_safe=tuple(bool(x) for x in meta.get("between_steps_safe", ())),
    )


def load_scenario_record(path: str | Path) -> ScenarioRecord:
    """Load a per-scenario cache file (untrusted: no pickle, shapes checked)."""
    from robots.files import load_npz

    try:
        arrays = load_npz(path, required=("meta_json", "expert_path"))
    except DatasetFileError:
        raise
    except Exception as exc:  # robots.files raises InputFileError; keep our error type
        raise DatasetFileError(str(exc)) from None
    return scenario_record_from_arrays(arrays, str(path))


def scenario_record_from_npz_bytes(data: bytes, where: str = "<bytes>") -> ScenarioRecord:
    """Rebuild a record from :func:`scenario_record_to_npz_bytes` output."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise DatasetFileError(f"{where}: not a readable record ({exc})") from None
    return scenario_record_from_arrays(arrays, where)
