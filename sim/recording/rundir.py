"""Read what a recording needs from a run directory (written by `sim generate`).

Layout read here (ARCHITECTURE.md):

- ``manifest.json``: ``dt_s`` (default 0.004), ``clearance_m`` (required), ``seed`` (default
  0), optionally ``name``; each looked up at the top level, then under ``config`` or
  ``bits_key``. The robot count is the number of ``programs/robot{k}.npz``.
- ``robots/robot{k}.urdf``: self-contained, placed in the world.
- ``programs/robot{k}.npz``: ``q (T, 7)``, ``joint_names (7,)``, ``phase (T,) int8`` (codes
  of ``jobs.PHASES``), ``can_wait (T,)``, ``T_world_tcp (T, 4, 4)``; ``t``, ``job_id`` optional.
- ``collision/pair_{a}_{b}.npy``: bool ``(T_a, T_b)``, True = closer than the clearance.
- ``schedule.json``: ``path`` (list of index lists), ``makespan_steps``, ``sequential_steps``.
- optional ``static/{name}.stl`` (rails, mould, part) and ``courses.npz`` (``course_{i}``
  ``(N, 3)`` world-frame polylines of the ply courses).

Everything is untrusted: no pickle, no path escaping the run directory, clear errors.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.errors import InputFileError
from robots.files import load_npy, load_npz, safe_join

from .timewarp import validate_path

# jobs.PHASES; repeated here so that reading a recording does not import jobs.
PHASES = ("idle", "approach", "layup", "retract", "transit")
_PROGRAM_KEYS = ("q", "joint_names", "phase", "can_wait", "T_world_tcp")


@dataclass(frozen=True)
class Program:
    """One robot's program: ``q (T, J)`` [rad | m], ``joint_names (J,)``, ``phase (T,) int8``,
    ``can_wait (T,) bool``, ``T_world_tcp (T, 4, 4)``."""

    q: np.ndarray
    joint_names: tuple[str, ...]
    phase: np.ndarray
    can_wait: np.ndarray
    T_world_tcp: np.ndarray


@dataclass(frozen=True)
class RunInputs:
    """The parts of a run directory that a recording shows."""

    run_dir: Path
    name: str
    seed: int
    dt_s: float
    clearance_m: float
    urdf_paths: tuple[Path, ...]
    programs: tuple[Program, ...]
    pair_matrices: dict[tuple[int, int], np.ndarray]
    schedule_path: np.ndarray | None  # int64 (S, k) states
    makespan_steps: int | None
    sequential_steps: int | None
    static_meshes: tuple[tuple[str, Path], ...]
    courses: tuple[np.ndarray, ...]

    @property
    def step_counts(self) -> tuple[int, ...]:
        return tuple(int(p.q.shape[0]) for p in self.programs)


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise InputFileError(f"{path}: file not found; is this a run directory written by "
                             "`sim generate`?")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputFileError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputFileError(f"{path}: expected a JSON object")
    return data


def _number(data: dict, key: str, where: Path, default: float | None = None) -> float:
    """``data[key]``, else ``data["config"][key]`` / ``data["bits_key"][key]``, else default."""
    value = data.get(key)
    for nested in ("config", "bits_key"):
        if value is None and isinstance(data.get(nested), dict):
            value = data[nested].get(key)
    value = default if value is None else value
    if value is None:
        raise InputFileError(f"{where}: missing {key!r}")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputFileError(f"{where}: {key!r} must be a finite number, got {value!r}")
    return float(value)


def _load_program(path: Path) -> Program:
    arrays = load_npz(path, required=_PROGRAM_KEYS)
    q = np.asarray(arrays["q"], dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 1 or not np.all(np.isfinite(q)):
        raise InputFileError(f"{path}: q must be a finite (T, J) array, got shape {q.shape}")
    n = q.shape[0]
    names = tuple(str(s) for s in np.asarray(arrays["joint_names"]).reshape(-1))
    if len(names) != q.shape[1]:
        raise InputFileError(f"{path}: {len(names)} joint_names for {q.shape[1]} q columns")
    phase = np.asarray(arrays["phase"]).astype(np.int8).reshape(-1)
    can_wait = np.asarray(arrays["can_wait"]).astype(bool).reshape(-1)
    tcp = np.asarray(arrays["T_world_tcp"], dtype=np.float64)
    for key, arr, shape in (("phase", phase, (n,)), ("can_wait", can_wait, (n,)),
                            ("T_world_tcp", tcp, (n, 4, 4))):
        if arr.shape != shape:
            raise InputFileError(f"{path}: {key} has shape {arr.shape}, expected {shape}")
    if phase.size and (phase.min() < 0 or phase.max() >= len(PHASES)):
        raise InputFileError(f"{path}: phase codes must lie in 0..{len(PHASES) - 1} {PHASES}")
    return Program(q, names, phase, can_wait, tcp)


def load_run_inputs(run_dir: str | Path, need_schedule: bool = True) -> RunInputs:
    """Load and check everything a recording needs; :class:`InputFileError` names the file."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputFileError(f"{run_dir}: run directory not found")
    manifest_path = safe_join(run_dir, "manifest.json")
    manifest = _read_json(manifest_path)
    dt_s = _number(manifest, "dt_s", manifest_path, 0.004)
    clearance_m = _number(manifest, "clearance_m", manifest_path)
    seed = int(_number(manifest, "seed", manifest_path, 0))
    name = str(manifest.get("name", run_dir.resolve().name))

    program_dir = safe_join(run_dir, "programs")
    indices = sorted(int(m.group(1)) for p in (program_dir.glob("robot*.npz")
                                               if program_dir.is_dir() else [])
                     if (m := re.fullmatch(r"robot(\d+)\.npz", p.name)))
    if len(indices) < 2 or indices != list(range(len(indices))):
        raise InputFileError(
            f"{program_dir}: expected programs robot0.npz .. robot{{k-1}}.npz for k >= 2 "
            f"robots, found {['robot%d.npz' % i for i in indices]}")
    programs = tuple(_load_program(safe_join(run_dir, f"programs/robot{k}.npz"))
                     for k in indices)
    urdfs = tuple(safe_join(run_dir, f"robots/robot{k}.urdf") for k in indices)
    for path in urdfs:
        if not path.is_file():
            raise InputFileError(f"{path}: robot URDF not found")
    counts = tuple(p.q.shape[0] for p in programs)

    pairs: dict[tuple[int, int], np.ndarray] = {}
    for a in indices:
        for b in indices[a + 1:]:
            path = safe_join(run_dir, f"collision/pair_{a}_{b}.npy")
            matrix = load_npy(path)
            if matrix.shape != (counts[a], counts[b]):
                raise InputFileError(
                    f"{path}: shape {matrix.shape} does not match the programs' step counts "
                    f"({counts[a]}, {counts[b]})")
            pairs[(a, b)] = matrix.astype(bool, copy=False)

    schedule_file = safe_join(run_dir, "schedule.json")
    path = makespan = sequential = None
    if schedule_file.is_file() or need_schedule:
        schedule = _read_json(schedule_file)
        if "path" not in schedule:
            raise InputFileError(f"{schedule_file}: missing 'path'")
        path = validate_path(schedule["path"], counts, where=str(schedule_file))
        makespan = int(_number(schedule, "makespan_steps", schedule_file, path.shape[0] - 1))
        if makespan != path.shape[0] - 1:
            raise InputFileError(f"{schedule_file}: makespan_steps {makespan} but the path has "
                                 f"{path.shape[0] - 1} moves")
        sequential = int(_number(schedule, "sequential_steps", schedule_file,
                                 sum(n - 1 for n in counts)))

    static_dir = safe_join(run_dir, "static")
    static = tuple((p.stem, safe_join(run_dir, f"static/{p.name}"))
                   for p in sorted(static_dir.glob("*.stl"))) if static_dir.is_dir() else ()
    courses: tuple[np.ndarray, ...] = ()
    courses_file = safe_join(run_dir, "courses.npz")
    if courses_file.is_file():
        arrays = load_npz(courses_file)
        keys = sorted((k for k in arrays if re.fullmatch(r"course_\d+", k)),
                      key=lambda k: int(k.split("_")[1]))
        courses = tuple(np.asarray(arrays[k], dtype=np.float64) for k in keys)
        for key, c in zip(keys, courses, strict=True):
            if c.ndim != 2 or c.shape[1] != 3:
                raise InputFileError(f"{courses_file}: {key} must be (N, 3), got {c.shape}")
    return RunInputs(run_dir, name, seed, dt_s, clearance_m, urdfs, programs, pairs, path,
                     makespan, sequential, static, courses)
