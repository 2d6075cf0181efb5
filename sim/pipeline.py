"""The `sim generate` pipeline: cell -> programs -> pairwise collision matrices -> schedule.

Every stage writes its outputs atomically into the run directory; the collision stage keeps
per-tile checkpoints, so an interrupted run resumes where it stopped. A run directory records
its config in ``manifest.json`` (with a sha256 of the cell's contents, not only its path);
re-running the same config in it reuses finished work, and a different config in the same
directory is refused (it would mix two runs). A finished pair matrix is reused only when the
digest of everything it depends on (link meshes, poses from the programs, clearance, method,
the versions of the packages that shape the bits) matches the one recorded beside its tiles
(``checkpoints/pair_{a}_{b}/resume.json``, with the matrix file's sha256), never through a
symlink; otherwise it is recomputed. One process at a time writes a run directory (an
exclusive lock on ``.lock``); work above a limit is refused before it starts unless forced.

The run directory's layout is :mod:`sim.rundir`'s: every file is written through it.

Run directory layout (see ARCHITECTURE.md): ``manifest.json``, ``cell.toml``,
``robots/robot{k}.urdf``, ``programs/robot{k}.npz``, ``collision/pair_{a}_{b}.npy``,
``schedule.json``, ``static/*.stl``, ``courses.npz``, ``recordings/*.rrd``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from robots import DT_S
from robots.errors import ConfigError, FibreSimError
from robots.files import package_versions, run_dir_lock, sha256_file

from . import rundir
from .rundir import MANIFEST, SCHEDULE, TIMINGS, pair_key

# Packages whose versions change a collision matrix's bits (part of each pair's resume key).
BITS_PACKAGES = ("numpy", "numba", "pybullet", "python-fcl", "yourdfpy", "trimesh",
                 "example-robot-data", "ruckig", "fibresim")
# Work estimate: matrix cells per second on this 2-core machine (README figures), and the
# longest estimated collision stage a run starts without --force (FIBRESIM_MAX_WORK_S).
CELLS_PER_S = {"fast": 5e6, "brute": 471.0}  # fast: a third of the whole ply's 15 M/s
MAX_SECONDS_WITHOUT_FORCE = 3600.0
# 3 or more units: a pair matrix above this many cells is computed and kept as bit-packed
# tiles (scheduler.TiledMatrix, 1 bit per cell), not as a dense bool array (1 byte per
# cell): the 4-unit half-shell's whole ply has six pairs of ~1.8 G cells (11 GB dense).
N_UNIT_TILED_CELLS = 1 << 27


def max_work_s() -> float:
    """The work limit [s] (``FIBRESIM_MAX_WORK_S``, default :data:`MAX_SECONDS_WITHOUT_FORCE`)."""
    import os

    try:
        return float(os.environ.get("FIBRESIM_MAX_WORK_S") or MAX_SECONDS_WITHOUT_FORCE)
    except ValueError:
        return MAX_SECONDS_WITHOUT_FORCE


class WorkTooLargeError(FibreSimError):
    """The estimated work exceeds the limit; ``--force`` runs it anyway."""



# The default job is the whole ply on 2-unit cells; elsewhere it is still the quick demo
# (2 courses per unit): with 3-4 units on the upright mould each rail lays the whole ply on
# its face (twice the 2-unit work plus the cross-rail pairs: minutes over the 3-min floor on
# 2 cores), and the fuselage parts and the one_rail / fuselage layouts chain 3-4 units into
# one group. `--full-ply` lays the whole ply there too.
DEMO_DEFAULT_PARTS = ("fuselage", "fuselage_half")
DEMO_DEFAULT_LAYOUTS = ("one_rail", "fuselage")


def default_full_ply(robots: int, part: str, layout: str, job_options: dict) -> bool:
    """The default job of `sim generate`: every course of the selected plies (ply 0 unless
    ``--plies``) with 2 units, unless a course count is given (``--courses N`` or ``--job
    courses_per_unit=N``: the quick demo) or the part or layout is one of
    :data:`DEMO_DEFAULT_PARTS` / :data:`DEMO_DEFAULT_LAYOUTS`; 2 courses per unit otherwise."""
    if "courses_per_unit" in job_options:
        return False
    return robots == 2 and part not in DEMO_DEFAULT_PARTS and layout not in DEMO_DEFAULT_LAYOUTS


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines a run's bits (saved as ``manifest.json["config"]``)."""

    robots: int = 2
    layout: str = "upright"  # robots.LAYOUTS: which preset cell (without cell_toml)
    part: str = "wingcover"
    seed: int = 0
    clearance_m: float = 0.01
    method: str = "fast"  # "fast" | "brute"
    executor: str = "local"  # "local" | "ray" | "serial"
    address: str | None = None
    workers: int | None = None
    cell_toml: str | None = None
    # every course of the selected plies; None: the default job (:func:`default_full_ply`)
    full_ply: bool | None = None
    dense: bool = False
    record: bool = True
    # JobConfig overrides as (field, value) pairs, e.g. (("speed_mps", 0.5),).
    job_options: tuple[tuple[str, object], ...] = ()
    force: bool = False  # start even when the work estimate is above the limit

    def __post_init__(self) -> None:
        object.__setattr__(self, "job_options",
                           tuple((str(k), v) for k, v in dict(self.job_options).items()))
        if self.full_ply is None:
            object.__setattr__(self, "full_ply", default_full_ply(
                self.robots, self.part, self.layout, dict(self.job_options)))
        if not 2 <= self.robots <= 4 and self.cell_toml is None:
            raise ConfigError(f"--robots {self.robots}: presets exist for 2, 3 and 4 units")
        from robots.config import LAYOUTS

        if self.layout not in LAYOUTS:
            raise ConfigError(f"--layout {self.layout!r}: choose one of {', '.join(LAYOUTS)}")
        if self.clearance_m < 0:
            raise ConfigError(f"--clearance {self.clearance_m}: must be >= 0 metres")
        if self.method not in ("fast", "brute"):
            raise ConfigError(f"--method {self.method!r}: choose fast or brute")
        if self.executor not in ("local", "ray", "serial"):
            raise ConfigError(f"--executor {self.executor!r}: choose local, ray or serial")

    def bits_key(self) -> dict:
        """The fields that change the outputs (not where or how fast they are computed)."""
        d = dataclasses.asdict(self)
        d["job_options"] = {k: v for k, v in self.job_options}
        for k in ("executor", "address", "workers", "record", "dense", "force"):
            d.pop(k)
        return d


class RunResult(NamedTuple):
    """What `generate_run` produced."""

    run_dir: Path
    manifest: dict
    schedule: dict
    timings_s: dict


def default_run_dir(config: GenerateConfig) -> Path:
    """``runs/<part>-<N>r`` (the part's file stem for a mesh file)."""
    suffix = "" if config.layout == "upright" else f"-{config.layout}"
    return Path("runs") / f"{Path(config.part).stem}-{config.robots}r{suffix}"


def _sha256_json(obj) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def run_key(config: GenerateConfig, cell) -> dict:
    """``config.bits_key()`` with the cell file's path replaced by a sha256 of the cell's
    contents (and a mesh part file's path by its bytes' sha256): what a resume compares."""
    from robots.cell_toml import cell_to_dict

    key = config.bits_key()
    key.pop("cell_toml")
    key.pop("layout")  # the cell counts by its contents
    key["cell_sha256"] = _sha256_json(cell_to_dict(cell))
    part = Path(config.part)
    if part.suffix and part.is_file():
        key["part_sha256"] = sha256_file(part)
    return json.loads(json.dumps(key))


def _check_run_dir(run_dir: Path, key: dict) -> None:
    old_key = rundir.read_bits_key(run_dir)
    if old_key is not None and old_key != key:
        differ = sorted(k for k in set(old_key) | set(key)
                        if not isinstance(old_key, dict) or old_key.get(k) != key.get(k))
        raise ConfigError(
            f"{run_dir} holds a run with a different config (differs in {differ}; the cell "
            "counts by its contents); choose another --out or delete that directory"
        )


def _same_file(a: str | Path, b: Path) -> bool:
    try:
        return b.exists() and Path(a).resolve().samefile(b)
    except OSError:
        return False


def check_work(config: GenerateConfig, names, steps, todo_pairs, skips=None) -> None:
    """Refuse (unless ``config.force``) when the collision matrices still to compute would
    take longer than :func:`max_work_s` at the measured rate (tiles left out by the ply
    barriers, ``skips[(a, b)]``, do not count)."""
    from scheduler.tiled import tile_cells
    from sim.collision.matrix import DEFAULT_TILE

    def todo_cells(a, b) -> int:
        skip = (skips or {}).get((a, b))
        if skip is None:
            return steps[a] * steps[b]
        return int((tile_cells((steps[a], steps[b]), DEFAULT_TILE) * ~skip).sum())

    cells = sum(todo_cells(a, b) for a, b in todo_pairs)
    seconds = cells / CELLS_PER_S[config.method]
    if seconds <= max_work_s() or config.force or not todo_pairs:
        return
    biggest = max(todo_pairs, key=lambda ab: steps[ab[0]] * steps[ab[1]])
    a, b = biggest
    raise WorkTooLargeError(
        f"collision matrices: {cells / 1e9:.2f} G cells to compute (largest {names[a]} x "
        f"{names[b]}: {steps[a]} x {steps[b]} steps), about {seconds / 3600:.1f} h with method "
        f"{config.method} at ~{CELLS_PER_S[config.method]:.0f} cells/s on two cores (limit "
        f"{max_work_s():.0f} s); shorten "
        "the programs (e.g. faster rail_vel_m_s or --job speed_mps), or pass --force to run "
        "it anyway")


def _stage(progress: bool, text: str) -> float:
    if progress:
        print(f"[sim generate] {text}", flush=True)
    return time.perf_counter()


def _write_static(run_dir: Path, cell_model, part) -> list[str]:
    """Static geometry for viewers: rails, mould and the part surface as STL (world frame)."""
    import trimesh

    from jobs import cell_parts

    names = []
    bodies = [(b.name, b.vertices, b.faces) for b in cell_model.static_bodies]
    for k, placed in enumerate(cell_parts(cell_model, part)):
        bodies.append(("part" if k == 0 else f"part_{k}", placed.vertices_world, placed.faces))
    for name, vertices, faces in bodies:
        mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False)
        rundir.write_static(run_dir, name, mesh.export(file_type="stl"))
        names.append(name)
    return names


def _pair_digest(config: GenerateConfig, links_a, T_a, links_b, T_b,
                 skip_tiles: np.ndarray | None = None) -> str:
    """sha256 of everything a pair matrix depends on: geometry and poses (the tile digest),
    clearance, method, the versions of :data:`BITS_PACKAGES` and, for a tiled pair, which
    tiles the ply barriers leave out."""
    import hashlib

    from sim.collision.tiles import PairProblem

    problem = PairProblem(links_a, np.ascontiguousarray(T_a, dtype=np.float64), links_b,
                          np.ascontiguousarray(T_b, dtype=np.float64),
                          float(config.clearance_m), config.method)
    key = {"format": "fibresim-pair/1", "problem": problem.digest(),
           "clearance_m": float(config.clearance_m), "method": config.method,
           "versions": package_versions(BITS_PACKAGES)}
    if skip_tiles is not None:
        key["skipped_tiles"] = [list(skip_tiles.shape), hashlib.sha256(
            np.packbits(skip_tiles.reshape(-1)).tobytes()).hexdigest()]
    return _sha256_json(key)


def skipped_tiles(steps, barriers, a: int, b: int) -> np.ndarray | None:
    """The tiles of pair ``(a, b)`` that the collision stage leaves out: those every cell of
    which a ply barrier blocks (``scheduler.barrier_tiles``); None when there is none (the
    pair is then computed and stored whole, as a single-ply job's). With 3 or more units, a
    pair above :data:`N_UNIT_TILED_CELLS` cells gets an all-False mask: every tile is
    computed, and the pair is kept as tiles (1 bit per cell)."""
    from scheduler import barrier_tiles
    from sim.collision.matrix import DEFAULT_TILE

    skip = barrier_tiles((steps[a], steps[b]), barriers, a, b, DEFAULT_TILE)
    if skip.any() or (len(steps) > 2 and steps[a] * steps[b] > N_UNIT_TILED_CELLS):
        return skip
    return None


SWEPT_APART_MARGIN_M = 1e-6  # beyond the clearance: far wider than the boxes' rounding


def swept_boxes(links, T_world_link: np.ndarray) -> np.ndarray:
    """``(L, 2, 3)`` per link the world axis-aligned box [m] (min, max corner) around its
    oriented box (which contains its vertices) posed at every step of ``T_world_link
    (T, L, 4, 4)``: it contains every triangle of the link at every step. A posed box with
    axes ``M = R A`` and half sizes ``h`` spans ``centre +- |M| h`` along the world axes
    (its extreme corners); one (3T, 3) x (3, 3) product per link."""
    n = len(T_world_link)
    out = np.empty((links.n_links, 2, 3))
    for link in range(links.n_links):
        T = T_world_link[:, link]
        R = np.ascontiguousarray(T[:, :3, :3]).reshape(3 * n, 3)
        centre = (R @ links.obb_centre[link]).reshape(n, 3) + T[:, :3, 3]
        extent = np.abs(R @ links.obb_axes[link]) @ links.obb_half[link]
        extent = extent.reshape(n, 3)
        out[link, 0] = (centre - extent).min(axis=0)
        out[link, 1] = (centre + extent).max(axis=0)
    return out


def swept_apart(box_a: np.ndarray, box_b: np.ndarray, clearance_m: float) -> bool:
    """True when no link of robot a at any of its steps comes within ``clearance_m`` of any
    link of robot b at any of its steps, certified by their swept boxes ``(L, 2, 3)``
    (:func:`swept_boxes`): for every link pair some axis separates the boxes by more than
    the clearance (plus :data:`SWEPT_APART_MARGIN_M`). The pair matrix is then all False,
    bit for bit what the tile computation gives, at the cost of one pass over each robot's
    poses (the half-shell's side unit against the far units: ~1 s per unit instead of ~35 s
    of tiles per pair). False says nothing: the matrix is then computed."""
    gap = np.maximum(box_b[None, :, 0] - box_a[:, None, 1],
                     box_a[:, None, 0] - box_b[None, :, 1]).max(axis=-1)  # (L_a, L_b)
    return bool((gap > clearance_m + SWEPT_APART_MARGIN_M).all())


def _free_matrix(shape: tuple[int, int], skip: np.ndarray | None):
    """The all-False pair matrix of ``shape``: as tiles (1 bit per cell, the barrier's
    tiles not stored) where ``skip`` is given, else dense."""
    if skip is None:
        return np.zeros(shape, dtype=bool)
    from scheduler.tiled import TiledMatrix, stored_offsets
    from sim.collision.matrix import DEFAULT_TILE

    offsets, nbytes = stored_offsets(shape, DEFAULT_TILE, ~skip)
    return TiledMatrix(shape, DEFAULT_TILE, offsets, np.zeros(nbytes, dtype=np.uint8))


class _FileDigests:
    """sha256 of large files just written (the pair matrices: 1.4 GB for a whole ply), each
    computed once on a background thread (hashlib releases the GIL) while the next stages run;
    ``then(digest)`` runs on that thread when a digest is ready."""

    def __init__(self) -> None:
        from concurrent.futures import ThreadPoolExecutor

        self._pool = ThreadPoolExecutor(1, thread_name_prefix="sha256")
        self._futures: dict = {}

    def add(self, relative: str, path: Path, then=None) -> None:
        def digest() -> str:
            out = sha256_file(path)
            if then is not None:
                then(out)
            return out

        self._futures[relative] = self._pool.submit(digest)

    def known(self) -> dict[str, str]:
        """``{relative path: sha256}`` of every file added (waits for them)."""
        return {rel: f.result() for rel, f in self._futures.items()}


def _collision_stage(run_dir: Path, config: GenerateConfig, cell_model, programs,
                     progress: bool, hashes: _FileDigests, known: dict | None = None,
                     barriers=()):
    """Every pairwise collision matrix (tile-checkpointed under ``checkpoints/``) and each
    robot's largest per-step motion bound [m]. ``known``: pair matrices already made (the
    job-level planner composes them from its piece-pair blocks, bit-identical to a fresh
    computation) are written as they are. The matrices' digests (and with them their resume
    records) are left to ``hashes``. ``barriers``: the ply barriers; tiles wholly inside
    the cells they block are not computed (:func:`skipped_tiles`) and such a pair is a
    :class:`scheduler.TiledMatrix` (stored as ``pair_{a}_{b}.tiles.npz``)."""
    import warnings

    from robots import fk_links
    from sim.collision import BetweenStepsWarning, collision_matrix, prepare_links, step_motion

    n = len(programs)
    poses = [fk_links(unit, prog.q) for unit, prog in zip(cell_model.units, programs)]
    links = [prepare_links(unit.collision_links, unit.name) for unit in cell_model.units]
    steps = [len(p.t) for p in programs]
    matrices, digests, todo, skips = {}, {}, [], {}
    apart: set[tuple[int, int]] = set()
    boxes: dict[int, np.ndarray] = {}

    def box(k: int) -> np.ndarray:
        if k not in boxes:
            boxes[k] = swept_boxes(links[k], poses[k])
        return boxes[k]

    for a in range(n):
        for b in range(a + 1, n):
            skips[(a, b)] = None if known and (a, b) in known else \
                skipped_tiles(steps, barriers, a, b)
            digests[(a, b)] = _pair_digest(config, links[a], poses[a], links[b], poses[b],
                                           skips[(a, b)])
            if known and (a, b) in known:
                out = rundir.write_pair_matrix(run_dir, a, b, known[(a, b)])
                hashes.add(rundir.pair_file(a, b), out,
                           then=lambda sha, a=a, b=b: rundir.write_resume_record(
                               run_dir, a, b, digests[(a, b)], sha))
                matrices[(a, b)] = known[(a, b)]
                continue
            m = rundir.reusable_pair_matrix(run_dir, a, b, digests[(a, b)],
                                            (steps[a], steps[b]))
            # never within the clearance: all False without a tile (n units only, so that
            # a 2-unit run's files stay as they were)
            if n > 2 and swept_apart(box(a), box(b), config.clearance_m):
                apart.add((a, b))
            if m is not None:
                matrices[(a, b)] = m
            elif (a, b) in apart:
                m = _free_matrix((steps[a], steps[b]), skips[(a, b)])
                out = rundir.write_pair_matrix(run_dir, a, b, m)
                hashes.add(rundir.stored_pair_file(run_dir, a, b), out,
                           then=lambda sha, a=a, b=b: rundir.write_resume_record(
                               run_dir, a, b, digests[(a, b)], sha))
                matrices[(a, b)] = m
            else:
                todo.append((a, b))
    check_work(config, [u.name for u in cell_model.units], steps, todo, skips)
    for a, b in todo:
        ckpt = rundir.checkpoint_dir(run_dir, a, b)
        record = rundir.resume_record(run_dir, a, b)
        # Tiles made for other inputs (another clearance, cell or version) are forgotten.
        restart = ckpt.exists() and (record is None
                                     or record.get("key") != digests[(a, b)])
        rundir.write_resume_record(run_dir, a, b, digests[(a, b)], None)
        with warnings.catch_warnings():
            # The between-step report goes into the manifest and the summary instead.
            warnings.simplefilter("ignore", BetweenStepsWarning)
            m = collision_matrix(
                links[a], poses[a], links[b], poses[b], clearance_m=config.clearance_m,
                method=config.method, executor=config.executor,
                ray_address=config.address, workers=config.workers,
                checkpoint_dir=ckpt, restart=restart,
                progress=progress, names=(cell_model.units[a].name,
                                          cell_model.units[b].name),
                skip_tiles=skips[(a, b)],
            )
        out = rundir.write_pair_matrix(run_dir, a, b, m)
        hashes.add(rundir.stored_pair_file(run_dir, a, b), out,
                   then=lambda sha, a=a, b=b: rundir.write_resume_record(
                       run_dir, a, b, digests[(a, b)], sha))
        matrices[(a, b)] = m
    bounds = [step_motion(links[k], poses[k]) for k in range(n)]
    return matrices, bounds, digests, apart


def _write_courses(run_dir: Path, programs) -> int:
    """The laid fibre paths (TCP positions during layup, per robot and job) as polylines."""
    from jobs import PHASES

    layup = PHASES.index("layup")
    arrays = {}
    for k, prog in enumerate(programs):
        on = prog.phase == layup
        for job in np.unique(prog.job_id[on]):
            pts = prog.T_world_tcp[on & (prog.job_id == job), :3, 3]
            arrays[f"course_{len(arrays)}"] = pts[:: 5] if len(pts) > 10 else pts
            arrays[f"robot_of_course_{len(arrays) - 1}"] = np.array(k)
    rundir.write_courses(run_dir, arrays)
    return sum(1 for key in arrays if key.startswith("course_"))


def generate_run(config: GenerateConfig, out_dir: str | Path | None = None,
                 progress: bool = True) -> RunResult:
    """Run the whole pipeline into ``out_dir`` (default ``runs/<part>-<N>r``), holding the
    run directory's lock (a second writer is refused with :class:`RunDirBusyError`)."""
    run_dir = Path(out_dir) if out_dir is not None else default_run_dir(config)
    run_dir.mkdir(parents=True, exist_ok=True)
    run_dir = run_dir.resolve()
    with run_dir_lock(run_dir, "sim generate"):
        return _generate_locked(config, run_dir, progress)


def _generate_locked(config: GenerateConfig, run_dir: Path, progress: bool) -> RunResult:
    import jobs
    import robots
    import scheduler

    timings: dict[str, float] = {}
    t0 = _stage(progress, f"cell: {config.robots} units -> {run_dir}")
    if config.cell_toml is not None:
        cell = robots.load_cell_toml(config.cell_toml)
    else:
        cell = robots.preset_cell(config.robots, config.layout)
    key = run_key(config, cell)
    _check_run_dir(run_dir, key)
    cell_copy = run_dir / rundir.CELL_TOML
    # The user's own cell file may be the run's cell.toml: never rewrite a user's input.
    if config.cell_toml is None or not _same_file(config.cell_toml, cell_copy):
        robots.save_cell_toml(cell, cell_copy)
    cell_model = robots.build_cell(cell, run_dir / rundir.ROBOTS_DIR)
    timings["cell_s"] = time.perf_counter() - t0

    t0 = _stage(progress, f"programs: part {config.part!r}")
    part = jobs.make_part(config.part)
    job_config = jobs.JobConfig.from_dict({"full_ply": config.full_ply,
                                           **dict(config.job_options)})
    plybook = jobs.default_plybook()
    unreachable: list = []
    known: dict = {}
    if "optimised" in (job_config.assignment, job_config.order):
        from sim.planning.run import optimised_programs

        programs, known = optimised_programs(
            cell_model, part, plybook, job_config, config.clearance_m,
            run_dir / "planning", seed=config.seed, workers=config.workers,
            executor=config.executor, progress=progress)
    else:
        programs = jobs.plan_programs(cell_model, part, plybook, job_config, seed=config.seed,
                                      unreachable=unreachable)
    for robot, ply, course, job, reason in unreachable:
        if progress:
            print(f"[sim generate] warning: {robot} cannot reach ply {ply} course {course} "
                  f"(job {job}); left out: {reason}", flush=True)
    conflicts = jobs.clearance_conflicts(cell_model, programs,
                                         clearance_m=max(0.02, 2 * config.clearance_m))
    for conflict in conflicts:
        if progress:
            print(f"[sim generate] warning: {conflict.sentence()}; a schedule may not exist",
                  flush=True)
    for k, prog in enumerate(programs):
        rundir.write_program(run_dir, k, prog)
    static_names = _write_static(run_dir, cell_model, part)
    _write_courses(run_dir, programs)
    timings["programs_s"] = time.perf_counter() - t0

    steps = tuple(len(p.t) for p in programs)
    t0 = _stage(progress, f"collision matrices: steps {steps}, clearance "
                f"{config.clearance_m} m, method {config.method}, executor {config.executor}")
    hashes = _FileDigests()
    # plies in order across units (jobs.barriers): the tiles wholly inside the cells they
    # block are not computed, and their cells are added to the pair matrices to schedule
    barriers = jobs.ply_barriers(programs, job_config.plies)
    matrices, bounds, digests, apart = _collision_stage(run_dir, config, cell_model, programs,
                                                 progress, hashes, known, barriers)
    timings["collision_s"] = time.perf_counter() - t0

    if config.dense:
        space_dense = scheduler.CoordinationSpace(
            steps, _dense_if_small(matrices, len(steps))).dense()
        rundir.write_dense(run_dir, space_dense)

    t0 = _stage(progress, "schedule")
    # tiled pairs are scheduled dense when small (as `sim schedule` reads them), else tiled
    sched_matrices = scheduler.with_barriers(
        steps, _dense_if_small(matrices, len(steps)), barriers)
    tiled = [k for k, m in sched_matrices.items() if isinstance(m, scheduler.TiledMatrix)]
    space = scheduler.CoordinationSpace(steps, sched_matrices,
                                        tuple(p.can_wait for p in programs))
    algo = "dp" if len(steps) == 2 else "astar"
    from sim.execution.run import (
        TILED_TIE_BREAK_NOTE,
        executable_stage,
        limits_of,
        solve_tie_broken,
    )

    limits = limits_of(cell_model.units, job_config.jerk_per_acc)
    if tiled and len(steps) == 2:
        # a whole part: the plain optimum (dp_tiled, ~4 s CPU); the tie-break's pass over
        # the same band costs about 10x (`sim schedule RUN --executable` runs it)
        schedule = scheduler.solve(space, algo, allow_infeasible=True)
    else:
        schedule = solve_tie_broken(space, programs, limits, algo)
    sched_json = schedule.to_json()
    timings["solve_s"] = sched_json["solve_seconds"]
    # Wall-clock figures live in timings.json, so that the same config gives the same bytes.
    sched_json["solve_seconds"] = None
    if tiled:
        sched_json["tiled_pairs"] = [pair_key(a, b) for a, b in tiled]
        if schedule.waits_in_motion is None:  # the tie-break did not run
            sched_json["tie_break_skipped"] = TILED_TIE_BREAK_NOTE
    if schedule.feasible:  # timed trajectories, interlocks, controller CSVs (sim.execution)
        fields, seconds = executable_stage(
            run_dir, programs, cell_model.units, limits, sched_matrices, schedule.path,
            schedule.makespan_steps)
        sched_json.update(fields)
        timings.update(seconds)  # executable_s: the whole stage, files included
    rundir.write_json(run_dir, SCHEDULE, sched_json)
    timings["schedule_s"] = time.perf_counter() - t0

    layup = _layup_report(cell, cell_model, part, plybook, job_config, programs, sched_json,
                          unreachable, conflicts, barriers)
    manifest = _manifest(run_dir, config, key, digests, job_config, cell, steps, matrices,
                         bounds, sched_json, static_names, layup, hashes.known(), apart)
    rundir.write_json(run_dir, MANIFEST, manifest)
    rundir.write_json(run_dir, TIMINGS, _rounded(timings))

    if config.record:
        # With no collision-free schedule, record the unscheduled motion: it shows the
        # collision that blocks every schedule.
        mode = "scheduled" if sched_json["feasible"] else "unscheduled"
        t0 = _stage(progress, f"recording ({mode})")
        from sim.recording import record_run

        record_run(run_dir, rundir.recording_file(run_dir, mode), mode=mode)
        timings["record_s"] = time.perf_counter() - t0
        manifest = _manifest(run_dir, config, key, digests, job_config, cell, steps,
                             matrices, bounds, sched_json, static_names, layup, hashes.known(),
                             apart)
        rundir.write_json(run_dir, MANIFEST, manifest)
        rundir.write_json(run_dir, TIMINGS, _rounded(timings))
    if not sched_json["feasible"]:
        far = sched_json["farthest_state"]
        where = ("even the start state, every robot at its step 0, collides" if far is None
                 else f"the farthest reachable state is {far} of step counts {list(steps)}")
        where += _blocking_contacts(cell_model, programs, matrices, far)
        raise scheduler.NoScheduleError(
            f"{run_dir}: the programs admit no collision-free schedule ({where}); "
            "the matrices, programs and manifest are kept: inspect them with `sim schedule "
            f"{run_dir} --json`, or change the jobs (e.g. --job start=home) or the clearance"
        )
    return RunResult(run_dir, manifest, sched_json, _rounded(timings))


def _dense_if_small(matrices: dict, n_robots: int = 2) -> dict:
    """Tiled pair matrices of at most ``rundir.DENSE_READ_CELLS`` cells (3 or more units: of
    at most :data:`N_UNIT_TILED_CELLS`, so that six pairs stay bit-packed) as dense bool
    arrays (tiles not computed read True), the rest as they are."""
    from scheduler import TiledMatrix

    limit = rundir.DENSE_READ_CELLS if n_robots <= 2 else N_UNIT_TILED_CELLS
    out = {}
    for key, m in matrices.items():
        small = isinstance(m, TiledMatrix) and m.shape[0] * m.shape[1] <= limit
        out[key] = m.dense(rundir.DENSE_READ_CELLS) if small else m
    return out


def _pair_stats(matrix) -> dict:
    """``shape`` and ``collision_fraction`` of a pair matrix; a tiled one also says how it is
    stored: the fraction is over the computed cells (tiles not computed are True by a ply
    barrier's rule, not by geometry)."""
    from scheduler import TiledMatrix

    if not isinstance(matrix, TiledMatrix):
        return {"shape": list(matrix.shape), "collision_fraction": float(matrix.mean())}
    computed = matrix.stored_cells()
    return {"shape": list(matrix.shape),
            "collision_fraction": matrix.true_stored_cells() / max(1, computed),
            "storage": "tiles", "tile": matrix.tile,
            "computed_cells": computed,
            "skipped_cells": matrix.shape[0] * matrix.shape[1] - computed,
            "skipped_rule": "every cell of a skipped tile is blocked by a ply barrier "
                            "(jobs.barriers); it reads True by that rule, not by geometry"}


def _blocking_contacts(cell_model, programs, matrices, far) -> str:
    """At the blocking state ``far``: which units, at which steps, with which links in
    contact block every move onward (FCL distances at those steps)."""
    from robots.collision import unit_pair_distance

    state = [0] * len(programs) if far is None else list(far)
    moves = ((0, 0),) if far is None else ((1, 0), (0, 1), (1, 1))  # the start, or onward
    blocks = []
    for (a, b), m in sorted(matrices.items()):
        for da, db in moves:
            i = min(state[a] + da, m.shape[0] - 1)
            j = min(state[b] + db, m.shape[1] - 1)
            if m[i, j]:
                d = unit_pair_distance(cell_model.units[a], programs[a].q[i],
                                       cell_model.units[b], programs[b].q[j])
                blocks.append(f"{cell_model.units[a].name} at its step {i} and "
                              f"{cell_model.units[b].name} at its step {j} "
                              f"({d.body_a} and {d.body_b}, {d.distance_m * 1e3:.1f} mm apart)")
                break
    return ("; in contact there: " + "; ".join(blocks)) if blocks else ""


def _layup_report(cell, cell_model, part, plybook, job_config, programs, sched: dict,
                  unreachable, conflicts, barriers=()) -> dict:
    """Per ply and in total: courses laid vs planned, area covered vs the ply's area, layup
    time (summed over units) vs the schedule's time span of the ply. Plies are laid in ply
    order by each unit (its jobs are sorted by ply)."""
    import jobs

    layup = jobs.PHASES.index("layup")
    n_sides = len(jobs.cell_parts(cell_model, part))
    path = np.asarray(sched["path"], dtype=np.int64) if sched["feasible"] else None
    plies = []
    for p in job_config.plies:
        ply = plybook[p]
        planned = jobs.plan_ply_courses(part, ply, ply_index=p, step_m=job_config.course_step_m,
                                        min_length_m=job_config.min_course_length_m)
        laid = set()
        length_m = 0.0
        layup_steps = 0
        first, last = None, None
        for k, prog in enumerate(programs):
            ids = prog.jobs[prog.jobs[:, 1] == p]
            side = cell.unit_side(k)
            laid.update((side, int(c)) for c in ids[:, 2])
            on = (prog.phase == layup) & np.isin(prog.job_id, ids[:, 0])
            layup_steps += int(on.sum())
            for job in ids[:, 0]:
                pts = prog.T_world_tcp[(prog.phase == layup) & (prog.job_id == job), :3, 3]
                length_m += float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())
            busy = np.flatnonzero(np.isin(prog.job_id, ids[:, 0]))
            if path is not None and busy.size:
                at = np.flatnonzero((path[:, k] >= busy[0]) & (path[:, k] <= busy[-1]))
                if at.size:
                    first = at[0] if first is None else min(first, at[0])
                    last = at[-1] if last is None else max(last, at[-1])
        tri = np.asarray(part.vertices)[np.asarray(part.faces)]
        area = 0.5 * float(np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0],
                                                    tri[:, 2] - tri[:, 0]), axis=1).sum())
        area *= n_sides
        plies.append({
            "ply": p, "angle_deg": ply.angle_deg,
            "courses_planned": len(planned) * n_sides, "courses_laid": len(laid),
            "area_covered_m2": length_m * ply.band_width_m,
            "ply_area_m2": area,
            "layup_time_s": layup_steps * DT_S,
            "makespan_s": None if first is None else (last - first) * DT_S,
        })
    total = {key: sum(x[key] for x in plies)
             for key in ("courses_planned", "courses_laid", "area_covered_m2", "layup_time_s")}
    total["ply_area_m2"] = sum(x["ply_area_m2"] for x in plies)
    total["makespan_s"] = sched["seconds"] if sched["feasible"] else None
    return {
        "ply_order": ("each unit lays its courses ply by ply in ply-book order; across "
                      "units a ply barrier (jobs.barriers): no unit begins the approach of "
                      "a course of ply k+1 before every unit has retracted from its last "
                      "course of the plies before"),
        "barriers": [list(b) for b in barriers],
        "plies": plies, "total": total,
        "unreachable_courses": [{"robot": r, "ply": p, "course": c, "job": j, "reason": why}
                                for r, p, c, j, why in unreachable],
        "clearance_conflicts": [c.sentence() for c in conflicts],
    }


def _rounded(timings: dict[str, float]) -> dict[str, float]:
    return {k: round(float(v), 4) for k, v in timings.items()}


def _manifest(run_dir: Path, config: GenerateConfig, key: dict, digests: dict, job_config,
              cell, steps, matrices, bounds, sched: dict, static_names, layup: dict,
              known_sha256: dict[str, str], apart=frozenset()) -> dict:
    pairs = {}
    for (a, b), m in sorted(matrices.items()):
        ma = float(bounds[a].max()) if len(bounds[a]) else 0.0
        mb = float(bounds[b].max()) if len(bounds[b]) else 0.0
        combined = ma + mb
        pairs[pair_key(a, b)] = {
            **_pair_stats(m),
            "max_step_motion_m": [ma, mb],
            "between_step_safe": bool(config.clearance_m >= combined),
            "inputs_sha256": digests[(a, b)],
        }
        if (a, b) in apart:  # all False by the swept-box certificate, no tile computed
            pairs[pair_key(a, b)]["swept_apart"] = True
    files = {rel: known_sha256.get(rel) or sha256_file(path)
             for rel, path in rundir.output_files(run_dir)}
    return {
        "format": "fibresim-run/1",
        "config": dataclasses.asdict(config),
        "job_config": job_config.to_dict(),
        "bits_key": key,
        "seed": config.seed,
        "cell_preset": cell.name,
        "versions": package_versions(),
        "dt_s": DT_S,
        "clearance_m": config.clearance_m,
        "robots": len(steps),
        "step_counts": list(steps),
        "pairs": pairs,
        "makespans": {
            "optimal_steps": sched["makespan_steps"],
            "sequential_steps": sched["sequential_steps"],
            "pure_parallel_free": sched["diagonal_free"],
            "optimal_seconds": sched["seconds"],
            "saving_vs_sequential": (
                None if not sched["feasible"]
                else 1.0 - sched["makespan_steps"] / max(1, sched["sequential_steps"])
            ),
        },
        "layup": layup,
        "static": list(static_names),
        "files_sha256": files,
    }


def summary_lines(result: RunResult) -> list[str]:
    """Human summary of a finished run."""
    m = result.manifest
    mk = m["makespans"]
    lines = [f"run directory: {result.run_dir}",
             f"robots: {m['robots']}, steps per robot: {m['step_counts']} "
             f"({', '.join(f'{n * DT_S:.2f} s' for n in m['step_counts'])})"]
    for name, p in m["pairs"].items():
        lines.append(f"{name}: {p['shape'][0]} x {p['shape'][1]}, "
                     f"{100 * p['collision_fraction']:.1f} % collision cells")
        if p.get("swept_apart"):
            lines.append("  swept apart: no link of one unit at any step comes within the "
                         "clearance of the other's at any step (no tile computed)")
        elif p.get("storage") == "tiles":
            total = p["computed_cells"] + p["skipped_cells"]
            lines.append(f"  tiled: {p['computed_cells'] / 1e9:.2f} G of {total / 1e9:.2f} G "
                         "cells computed (the rest lies inside the ply barriers)")
        if not p["between_step_safe"]:
            lines.append(f"  warning: clearance {m['clearance_m']} m is below the two robots' "
                         f"combined per-step motion {sum(p['max_step_motion_m']):.4f} m; a "
                         "collision between steps could be missed (raise --clearance)")
    if result.schedule["feasible"]:
        best = "optimal" if result.schedule.get("optimal", True) else "best found"
        lines.append(f"{best} makespan: {mk['optimal_steps']} steps "
                     f"({mk['optimal_seconds']:.3f} s)"
                     f"; sequential {mk['sequential_steps']} steps "
                     f"({100 * mk['saving_vs_sequential']:.1f} % saved); pure parallel "
                     f"{'free' if mk['pure_parallel_free'] else 'collides'}")
        if result.schedule.get("optimal") is False:
            lines.append(f"  not proven optimal (the exact search ran out of its budget): "
                         f"lower bound {result.schedule['lower_bound_steps']} steps, gap <= "
                         f"{100 * result.schedule['gap']:.2f} %")
    else:
        lines.append(f"no collision-free schedule; farthest state "
                     f"{result.schedule['farthest_state']}")
    for note in ("tie_break_skipped", "executable_skipped"):  # (the latter: older runs)
        if result.schedule.get(note):
            lines.append(f"note: {result.schedule[note]}")
    layup = m.get("layup", {})
    for ply in layup.get("plies", []):
        span = "-" if ply["makespan_s"] is None else f"{ply['makespan_s']:.1f} s"
        lines.append(f"ply {ply['ply']} ({ply['angle_deg']:g} deg): {ply['courses_laid']} of "
                     f"{ply['courses_planned']} courses, {ply['area_covered_m2']:.2f} of "
                     f"{ply['ply_area_m2']:.2f} m^2, layup {ply['layup_time_s']:.1f} s "
                     f"(all units), spans {span} of the schedule")
    for course in layup.get("unreachable_courses", []):
        lines.append(f"unreachable: ply {course['ply']} course {course['course']} for "
                     f"{course['robot']}: {course['reason']}")
    for sentence in layup.get("clearance_conflicts", []):
        lines.append(f"clearance: {sentence}")
    lines.append("timings [s]: "
                 + ", ".join(f"{k} {v:.2f}" for k, v in result.timings_s.items()))
    return lines
