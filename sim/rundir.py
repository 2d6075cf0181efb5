"""The run directory: the only module that knows its layout, and its only reader and writer.

Layout (written by `sim generate`, read by `sim schedule`, `sim audit`, `sim record`):

- ``manifest.json``: ``format``, ``config``, ``bits_key``, ``seed``, ``dt_s``, ``clearance_m``,
  ``robots``, ``step_counts``, ``pairs``, ``makespans``, ``files_sha256``; a reader looks each
  number up at the top level, then under ``config`` or ``bits_key``. ``timings.json``: wall
  clock figures (kept apart so that the same config gives the same bytes).
- ``cell.toml``; ``robots/robot{k}.urdf``: self-contained, placed in the world.
- ``programs/robot{k}.npz``: :func:`jobs.save_program` files (:class:`jobs.Program`).
- ``collision/pair_{a}_{b}.npy``: bool ``(T_a, T_b)``, True = closer than the clearance;
  optional ``collision/dense.npy``; per-tile checkpoints under ``checkpoints/pair_{a}_{b}/``.
  A pair whose ply barriers block whole tiles (multi-ply jobs) is stored instead as
  ``collision/pair_{a}_{b}.tiles.npz`` (:data:`TILES_FORMAT`): ``shape``, ``tile``,
  ``offsets int64 (R, C)`` (byte offset of each computed tile in ``bits``, -1 for a tile
  not computed), ``bits uint8`` (each computed tile ``np.packbits`` of its row-major
  cells) and ``bits_sha256``. A tile not computed lies wholly inside the cells the ply
  barriers block (:func:`scheduler.barrier_tiles`): its cells read True *by rule*, not
  by geometry (no collision check was run there). :func:`load_pair_matrix` reads either.
- ``schedule.json``: :meth:`scheduler.Schedule.to_json` (``path``, ``makespan_steps``, ...).
- ``static/{name}.stl`` (rails, mould, part) and ``courses.npz`` (``course_{i}`` ``(N, 3)``
  world-frame polylines of the laid courses, ``robot_of_course_{i}``).
- ``recordings/{mode}.rrd``.

Every file is untrusted when read: no pickle, no path escaping the run directory (every read
goes through :func:`run_file`), clear :class:`~robots.errors.InputFileError` messages that
name the file. Writes are atomic (:mod:`robots.files`), so the same config gives the same bytes.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots.errors import InputFileError
from robots.files import (
    atomic_save_npy,
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    load_npy,
    load_npz,
    refuse_symlinks,
    safe_join,
    sha256_file,
    verify_run_dir,
)

MANIFEST = "manifest.json"
TIMINGS = "timings.json"
SCHEDULE = "schedule.json"
CELL_TOML = "cell.toml"
COURSES = "courses.npz"
DENSE = "collision/dense.npy"
ROBOTS_DIR = "robots"
CHECKPOINTS_DIR = "checkpoints"
LOCK = ".lock"  # robots.files.run_dir_lock: one writer at a time
_PAIR = re.compile(r"^pair_(\d+)_(\d+)(\.npy|\.tiles\.npz)$")
TILES_FORMAT = "fibresim-pair-tiles/1"
# Tiled pairs up to this many cells are read as dense bool matrices (1 byte per cell), so
# every reader (schedule, record, audit, review) works on them unchanged; larger ones stay
# tiled (scheduler.TiledMatrix: dp solves them and the executable stage reads them tile by
# tile; the tie-break does not run on them).
DENSE_READ_CELLS = 1 << 30
_PROGRAM = re.compile(r"^robot(\d+)\.npz$")


# ----------------------------------------------------------------------------- names

def pair_key(a: int, b: int) -> str:
    """``pair_{a}_{b}``: the name of a pair's matrix, checkpoint folder and manifest entry."""
    return f"pair_{a}_{b}"


def program_file(k: int) -> str:
    """Relative path of robot ``k``'s program."""
    return f"programs/robot{k}.npz"


def urdf_file(k: int) -> str:
    """Relative path of robot ``k``'s placed URDF."""
    return f"{ROBOTS_DIR}/robot{k}.urdf"


def pair_file(a: int, b: int) -> str:
    """Relative path of the collision matrix of robots ``a < b``."""
    return f"collision/{pair_key(a, b)}.npy"


def pair_tiles_file(a: int, b: int) -> str:
    """Relative path of the tiled collision matrix of robots ``a < b`` (multi-ply jobs)."""
    return f"collision/{pair_key(a, b)}.tiles.npz"


def checkpoint_dir(run_dir: Path, a: int, b: int) -> Path:
    """Tile checkpoints of the pair ``(a, b)``."""
    return Path(run_dir) / CHECKPOINTS_DIR / pair_key(a, b)


def recording_file(run_dir: Path, mode: str) -> Path:
    """Where `sim generate` writes the recording of ``mode``."""
    return Path(run_dir) / "recordings" / f"{mode}.rrd"


def run_file(run_dir: str | Path, relative: str) -> Path:
    """``run_dir / relative``, refused when it (or a symlink in it) escapes the run directory.

    Every read of a run-directory file goes through here."""
    return safe_join(run_dir, relative)


def is_run_dir(path: str | Path) -> bool:
    """Whether ``path`` looks like a run directory (a folder with ``collision/``)."""
    p = Path(path)
    return p.is_dir() and (p / "collision").is_dir()


# ----------------------------------------------------------------------------- writing

def write_program(run_dir: Path, k: int, program) -> Path:
    """Write robot ``k``'s :class:`jobs.Program` (bit-reproducible ``.npz``)."""
    from jobs import save_program

    path = Path(run_dir) / program_file(k)
    save_program(program, path)
    return path


def write_pair_matrix(run_dir: Path, a: int, b: int, matrix) -> Path:
    """Write the bool ``(T_a, T_b)`` collision matrix of robots ``a < b`` (a
    :class:`scheduler.TiledMatrix` as ``pair_{a}_{b}.tiles.npz``; the other format's file of
    the pair, if any, is removed)."""
    import hashlib

    from scheduler import TiledMatrix

    run_dir = Path(run_dir)
    if isinstance(matrix, TiledMatrix):
        out = atomic_save_npz(run_dir / pair_tiles_file(a, b), {
            "format": np.array(TILES_FORMAT),
            "shape": np.asarray(matrix.shape, dtype=np.int64),
            "tile": np.asarray(matrix.tile, dtype=np.int64),
            "offsets": matrix.offsets,
            "bits": matrix.bits,
            "bits_sha256": np.frombuffer(hashlib.sha256(matrix.bits.tobytes()).digest(),
                                         dtype=np.uint8),
        })
        other = run_dir / pair_file(a, b)
    else:
        out = atomic_save_npy(run_dir / pair_file(a, b), matrix)
        other = run_dir / pair_tiles_file(a, b)
    if other.is_file() and not other.is_symlink():
        other.unlink()
    return out


def stored_pair_file(run_dir: str | Path, a: int, b: int) -> str:
    """The relative path under which pair ``(a, b)``'s matrix is stored (``.npy``, else the
    ``.tiles.npz``; the ``.npy`` name when neither exists)."""
    tiles = pair_tiles_file(a, b)
    return tiles if (Path(run_dir) / tiles).is_file() and not \
        (Path(run_dir) / pair_file(a, b)).is_file() else pair_file(a, b)


def write_dense(run_dir: Path, tensor: np.ndarray) -> Path:
    """Write the dense n-D collision tensor."""
    return atomic_save_npy(Path(run_dir) / DENSE, tensor)


def write_json(run_dir: Path, relative: str, obj) -> Path:
    """Write ``manifest.json``, ``timings.json`` or ``schedule.json`` (atomic)."""
    if relative not in (MANIFEST, TIMINGS, SCHEDULE):
        raise ValueError(f"{relative!r} is not a JSON file of the run-directory layout")
    return atomic_write_json(Path(run_dir) / relative, obj)


def write_static(run_dir: Path, name: str, stl_bytes: bytes) -> Path:
    """Write one static body (world frame) as ``static/{name}.stl``."""
    return atomic_write_bytes(Path(run_dir) / "static" / f"{name}.stl", stl_bytes)


def write_courses(run_dir: Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write ``courses.npz`` (``course_{i}`` polylines and ``robot_of_course_{i}``)."""
    return atomic_save_npz(Path(run_dir) / COURSES, arrays)


def output_files(run_dir: Path) -> list[tuple[str, Path]]:
    """Every result file (relative posix name, path) that the manifest's digests cover: all
    but the manifest, the timings, the lock and the checkpoints, sorted by name."""
    run_dir = Path(run_dir)
    out = []
    for path in sorted(run_dir.rglob("*")):
        rel = path.relative_to(run_dir).as_posix()
        if (path.is_file() and rel not in (MANIFEST, TIMINGS, LOCK)
                and not rel.startswith(f"{CHECKPOINTS_DIR}/")):
            out.append((rel, path))
    return out


def update_digests(run_dir: Path, relatives: list[str] | tuple[str, ...],
                   prefixes: tuple[str, ...] = ()) -> Path:
    """Rewrite ``manifest.json`` (atomically) with fresh ``files_sha256`` entries for the
    files a later command rewrote: the names in ``relatives`` and every output file under
    ``prefixes`` (entries of vanished files under them are dropped). Other entries are kept
    as they are, so a file changed by anyone else still reads as tampered. Call it after
    :func:`verify` passed and the new files are written, under the run-directory lock."""
    run_dir = Path(run_dir)
    manifest = read_json(run_dir, MANIFEST)
    files = manifest.get("files_sha256")
    if not isinstance(files, dict):
        raise InputFileError(f"{run_dir / MANIFEST}: files_sha256 must be an object")
    files = {k: v for k, v in files.items() if not str(k).startswith(prefixes)} \
        if prefixes else dict(files)
    wanted = set(relatives)
    for rel, path in output_files(run_dir):
        if rel in wanted or (prefixes and rel.startswith(prefixes)):
            files[rel] = sha256_file(path)
    missing = wanted - {rel for rel, _ in output_files(run_dir)}
    if missing:
        raise InputFileError(f"{run_dir}: cannot record digests of missing files "
                             f"{sorted(missing)}")
    manifest["files_sha256"] = dict(sorted(files.items()))
    return write_json(run_dir, MANIFEST, manifest)


# ----------------------------------------------------------------------------- reading

def read_json(run_dir: str | Path, relative: str) -> dict:
    """A JSON object of the run directory (:class:`InputFileError` naming the file)."""
    path = run_file(run_dir, relative)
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


def manifest_number(data: dict, key: str, where: Path | str,
                    default: float | None = None) -> float:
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


def robot_indices(run_dir: str | Path) -> list[int]:
    """``[0, .., k-1]`` from ``programs/robot{k}.npz``; refused unless k >= 2 and gapless."""
    program_dir = run_file(run_dir, "programs")
    indices = sorted(int(m.group(1)) for p in (program_dir.glob("robot*.npz")
                                               if program_dir.is_dir() else [])
                     if (m := _PROGRAM.fullmatch(p.name)))
    if len(indices) < 2 or indices != list(range(len(indices))):
        raise InputFileError(
            f"{program_dir}: expected programs robot0.npz .. robot{{k-1}}.npz for k >= 2 "
            f"robots, found {['robot%d.npz' % i for i in indices]}")
    return indices


def load_run_program(run_dir: str | Path, k: int):
    """Robot ``k``'s :class:`jobs.Program`, checked (finite ``q``, at least one step)."""
    from jobs import load_program

    path = run_file(run_dir, program_file(k))
    if not path.is_file():
        raise InputFileError(f"{path}: file not found")
    program = load_program(path)
    if program.q.shape[0] < 1 or not np.all(np.isfinite(program.q)):
        raise InputFileError(f"{path}: q must be a finite (T, J) array with T >= 1, got shape "
                             f"{program.q.shape}")
    return program


def urdf_path(run_dir: str | Path, k: int) -> Path:
    """Robot ``k``'s placed URDF, checked to exist and validated before any engine reads it:
    one tree (PyBullet crashes on some malformed ones), every mesh inside the run directory
    or a known robot-description package (a recording never embeds another file)."""
    from robots.urdf_io import check_urdf_file

    path = run_file(run_dir, urdf_file(k))
    if not path.is_file():
        raise InputFileError(f"{path}: robot URDF not found")
    check_urdf_file(path, allowed_roots=(Path(run_dir).resolve(),))
    return path


def verify(run_dir: str | Path) -> None:
    """Check the files against the manifest's ``files_sha256`` (recordings excluded: later
    commands rewrite them); :class:`robots.files.TamperedFilesError` names changed files."""
    verify_run_dir(run_dir)


def pair_indices(run_dir: str | Path) -> list[tuple[int, int]]:
    """The ``(a, b)`` of every ``collision/pair_{a}_{b}.npy``, sorted."""
    collision_dir = run_file(run_dir, "collision")
    if not collision_dir.is_dir():
        raise InputFileError(f"{Path(run_dir)}: not a run directory (no collision/ folder); run "
                             "`sim generate` first")
    pairs = sorted({(int(m.group(1)), int(m.group(2))) for p in collision_dir.iterdir()
                    if (m := _PAIR.match(p.name))})
    if not pairs:
        raise InputFileError(f"{collision_dir}: no pair_{{a}}_{{b}}.npy (or .tiles.npz) "
                             "collision matrices")
    for a, b in pairs:
        if a >= b:
            raise InputFileError(f"{collision_dir / pair_file(a, b)}: expected a < b in "
                                 "pair_{a}_{b}.npy")
    return pairs


def load_pair_tiles(run_dir: str | Path, a: int, b: int):
    """The :class:`scheduler.TiledMatrix` of ``collision/pair_{a}_{b}.tiles.npz`` (format,
    layout and the bits' sha256 checked; :class:`InputFileError` naming the file)."""
    import hashlib

    from scheduler import SchedulerError, TiledMatrix

    path = run_file(run_dir, pair_tiles_file(a, b))
    arrays = load_npz(path, required=("format", "shape", "tile", "offsets", "bits",
                                      "bits_sha256"))
    if arrays["format"].dtype.kind != "U" or str(arrays["format"]) != TILES_FORMAT:
        raise InputFileError(f"{path}: format {arrays['format']!r}, expected {TILES_FORMAT}")
    bits = arrays["bits"]
    if bits.dtype != np.uint8 or bits.ndim != 1 or arrays["offsets"].dtype != np.int64 \
            or arrays["shape"].shape != (2,) or arrays["tile"].shape != ():
        raise InputFileError(f"{path}: bits must be 1-D uint8, offsets int64, shape (2,) and "
                             "tile a scalar")
    if hashlib.sha256(bits.tobytes()).digest() != arrays["bits_sha256"].tobytes():
        raise InputFileError(f"{path}: the tiles' bits fail their checksum; run `sim "
                             "generate` again into a fresh directory")
    try:
        return TiledMatrix(tuple(int(x) for x in arrays["shape"]), int(arrays["tile"]),
                           arrays["offsets"], bits)
    except SchedulerError as exc:
        raise InputFileError(f"{path}: {exc}") from None


def load_pair_computed(run_dir: str | Path, a: int, b: int) -> np.ndarray | None:
    """``bool (T_a, T_b)``: the cells of pair ``(a, b)`` a collision check computed (None: all
    of them, a plain ``.npy`` matrix); the others are True by a ply barrier's rule."""
    if stored_pair_file(run_dir, a, b) == pair_file(a, b):
        return None
    return load_pair_tiles(run_dir, a, b).computed_mask(DENSE_READ_CELLS)


def load_pair_matrix(run_dir: str | Path, a: int, b: int,
                     shape: tuple[int, int] | None = None,
                     dense_max_cells: int | None = None):
    """The bool ``(T_a, T_b)`` matrix of robots ``a < b``, checked against ``shape``. A tiled
    pair comes dense (tiles not computed read True) up to ``dense_max_cells`` cells (default
    :data:`DENSE_READ_CELLS`), as a :class:`scheduler.TiledMatrix` above."""
    if dense_max_cells is None:
        dense_max_cells = DENSE_READ_CELLS
    if stored_pair_file(run_dir, a, b) != pair_file(a, b):
        tiled = load_pair_tiles(run_dir, a, b)
        where = run_file(run_dir, pair_tiles_file(a, b))
        if shape is not None and tiled.shape != tuple(shape):
            raise InputFileError(f"{where}: shape {tiled.shape} does not match the programs' "
                                 f"step counts {tuple(shape)}")
        cells = tiled.shape[0] * tiled.shape[1]
        return tiled.dense(cells) if cells <= dense_max_cells else tiled
    path = run_file(run_dir, pair_file(a, b))
    matrix = load_npy(path)
    if matrix.dtype != np.bool_ or matrix.ndim != 2:
        raise InputFileError(f"{path}: expected a 2-D bool matrix, got {matrix.dtype} "
                             f"{matrix.shape}")
    if shape is not None and matrix.shape != tuple(shape):
        raise InputFileError(f"{path}: shape {matrix.shape} does not match the programs' step "
                             f"counts {tuple(shape)}")
    return matrix


def resume_record(run_dir: Path, a: int, b: int) -> dict | None:
    """``checkpoints/pair_{a}_{b}/resume.json`` (``key``, ``matrix_sha256``), None if absent or
    unreadable; a symlink on the way is refused."""
    path = refuse_symlinks(run_dir, f"{CHECKPOINTS_DIR}/{pair_key(a, b)}/resume.json")
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_resume_record(run_dir: Path, a: int, b: int, key: str,
                        matrix_sha256: str | None) -> Path:
    """Record the input digest ``key`` of pair ``(a, b)`` (and its finished matrix's sha256)."""
    ckpt = refuse_symlinks(run_dir, f"{CHECKPOINTS_DIR}/{pair_key(a, b)}")
    return atomic_write_json(ckpt / "resume.json", {"key": key, "matrix_sha256": matrix_sha256})


def reusable_pair_matrix(run_dir: Path, a: int, b: int, key: str,
                         shape: tuple[int, int]) -> np.ndarray | None:
    """The finished matrix of pair ``(a, b)`` when its resume record names ``key`` and the
    file's bytes (a regular file, no symlink) match the recorded sha256; else None. A tiled
    pair comes as its :class:`scheduler.TiledMatrix`."""
    relative = stored_pair_file(run_dir, a, b)
    out = refuse_symlinks(run_dir, relative)
    record = resume_record(run_dir, a, b)
    if (record is None or record.get("key") != key or not out.is_file()
            or record.get("matrix_sha256") != sha256_file(out)):
        return None
    if relative != pair_file(a, b):
        m = load_pair_tiles(run_dir, a, b)
        return m if m.shape == tuple(shape) else None
    m = load_npy(out)
    return m if m.dtype == bool and m.shape == tuple(shape) else None


def read_bits_key(run_dir: Path) -> dict | None:
    """The ``bits_key`` of an earlier run in ``run_dir`` (None when there is no manifest)."""
    path = Path(run_dir) / MANIFEST
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())["bits_key"]
    except (OSError, ValueError, KeyError, TypeError):
        raise InputFileError(
            f"{path}: unreadable manifest; delete the run directory or choose --out"
        ) from None


def read_clearance_m(run_dir: str | Path) -> float:
    """The manifest's ``clearance_m``."""
    manifest = read_json(run_dir, MANIFEST)
    return manifest_number(manifest, "clearance_m", run_file(run_dir, MANIFEST))


@dataclass(frozen=True)
class RunArrays:
    """What a scheduler needs of a run: step counts, pair matrices, wait masks (plain arrays)."""

    step_counts: tuple[int, ...]
    pair_matrices: dict[tuple[int, int], np.ndarray]
    can_wait: tuple[np.ndarray, ...]


def load_run_arrays(run_dir: str | Path) -> RunArrays:
    """Step counts and wait masks from the programs, and every pair matrix (shapes checked)
    with the ply barriers' blocked cells (:func:`with_ply_barriers`)."""
    run_dir = Path(run_dir).resolve()
    verify(run_dir)
    pairs = pair_indices(run_dir)
    indices = robot_indices(run_dir)
    programs = [load_run_program(run_dir, k) for k in indices]
    counts = tuple(p.n_steps for p in programs)
    matrices = {}
    for a, b in pairs:
        if b >= len(counts):
            raise InputFileError(f"{run_file(run_dir, pair_file(a, b))}: no program of robot {b}"
                                 f" ({len(counts)} programs)")
        matrices[(a, b)] = load_pair_matrix(run_dir, a, b, (counts[a], counts[b]))
    matrices = with_ply_barriers(run_dir, programs, counts, matrices)
    return RunArrays(counts, matrices, tuple(p.can_wait for p in programs))


def with_ply_barriers(run_dir: Path, programs, counts, matrices: dict) -> dict:
    """The pair matrices with the ply barriers' cells blocked (:func:`jobs.ply_barriers` on
    the programs, plies in the order of the manifest's ``job_config.plies``), as the
    pipeline scheduled them; the collision files themselves hold geometry only."""
    from jobs import ply_barriers
    from scheduler import with_barriers

    manifest_path = run_file(run_dir, MANIFEST)
    plies = None
    if manifest_path.is_file():
        job_config = read_json(run_dir, MANIFEST).get("job_config")
        if isinstance(job_config, dict) and isinstance(job_config.get("plies"), list):
            try:
                plies = [int(p) for p in job_config["plies"]]
            except (TypeError, ValueError):
                raise InputFileError(f"{manifest_path}: job_config.plies must be a list of "
                                     "ply indices") from None
    return with_barriers(counts, matrices, ply_barriers(programs, plies))


def load_run_space(run_dir: str | Path):
    """The :class:`scheduler.CoordinationSpace` of a run directory."""
    from scheduler import CoordinationSpace

    arrays = load_run_arrays(run_dir)
    return CoordinationSpace(arrays.step_counts, arrays.pair_matrices, arrays.can_wait)


@dataclass(frozen=True)
class RunInputs:
    """The parts of a run directory that a recording shows (programs are
    :class:`jobs.Program`)."""

    run_dir: Path
    name: str
    seed: int
    dt_s: float
    clearance_m: float
    urdf_paths: tuple[Path, ...]
    programs: tuple
    pair_matrices: dict[tuple[int, int], np.ndarray]
    schedule_path: np.ndarray | None  # int64 (S, k) states
    makespan_steps: int | None
    sequential_steps: int | None
    static_meshes: tuple[tuple[str, Path], ...]
    courses: tuple[np.ndarray, ...]

    @property
    def step_counts(self) -> tuple[int, ...]:
        return tuple(int(p.q.shape[0]) for p in self.programs)


def load_run_inputs(run_dir: str | Path, need_schedule: bool = True) -> RunInputs:
    """Load and check everything a recording needs; :class:`InputFileError` names the file."""
    from sim.recording.timewarp import validate_path

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputFileError(f"{run_dir}: run directory not found")
    verify(run_dir)
    manifest_path = run_file(run_dir, MANIFEST)
    manifest = read_json(run_dir, MANIFEST)
    dt_s = manifest_number(manifest, "dt_s", manifest_path, 0.004)
    clearance_m = manifest_number(manifest, "clearance_m", manifest_path)
    seed = int(manifest_number(manifest, "seed", manifest_path, 0))
    name = str(manifest.get("name", run_dir.resolve().name))

    indices = robot_indices(run_dir)
    programs = tuple(load_run_program(run_dir, k) for k in indices)
    urdfs = tuple(urdf_path(run_dir, k) for k in indices)
    counts = tuple(p.q.shape[0] for p in programs)
    pairs = {(a, b): load_pair_matrix(run_dir, a, b, (counts[a], counts[b]))
             for a in indices for b in indices[a + 1:]}

    schedule_file = run_file(run_dir, SCHEDULE)
    path = makespan = sequential = None
    if schedule_file.is_file() or need_schedule:
        schedule = read_json(run_dir, SCHEDULE)
        if "path" not in schedule:
            raise InputFileError(f"{schedule_file}: missing 'path'")
        path = validate_path(schedule["path"], counts, where=str(schedule_file))
        makespan = int(manifest_number(schedule, "makespan_steps", schedule_file,
                                       path.shape[0] - 1))
        if makespan != path.shape[0] - 1:
            raise InputFileError(f"{schedule_file}: makespan_steps {makespan} but the path has "
                                 f"{path.shape[0] - 1} moves")
        sequential = int(manifest_number(schedule, "sequential_steps", schedule_file,
                                         sum(n - 1 for n in counts)))

    static_dir = run_file(run_dir, "static")
    static = tuple((p.stem, run_file(run_dir, f"static/{p.name}"))
                   for p in sorted(static_dir.glob("*.stl"))) if static_dir.is_dir() else ()
    courses: tuple[np.ndarray, ...] = ()
    courses_file = run_file(run_dir, COURSES)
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
