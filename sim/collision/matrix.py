"""The public collision core: pairwise collision matrices and the n-robot tensor.

``C[i, j]`` is True when some collision link of robot a at step i and some link of robot b at
step j are closer than ``clearance_m`` (0: touching or intersecting). ``method="brute"`` asks
FCL about every cell (the oracle); ``method="fast"`` (default) gives the same bits, see
:mod:`sim.collision.fast`. The matrix is computed in tiles, on any executor, optionally
checkpointed tile by tile so that an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from .errors import BetweenStepsWarning, CollisionInputError, TensorTooLargeError
from .executors import EXECUTORS, run_local, run_ray, run_serial
from .geometry import LinkSet, check_poses, prepare_links
from .motion_bound import between_steps
from .tiles import METHODS, PairProblem, Tile, tile_grid, unpack_tile

if TYPE_CHECKING:
    from scheduler.tiled import TiledMatrix

DEFAULT_TILE = 512
DENSE_MAX_BYTES = 2 << 30
MIN_CLEARANCE_M = 1e-5


class PackedMatrix(NamedTuple):
    """A bool matrix bit-packed along rows: ``bits (n_a, ceil(n_b / 8)) uint8``."""

    bits: np.ndarray
    shape: tuple[int, int]

    def unpack(self) -> np.ndarray:
        # unpackbits gives 0/1 bytes: viewed as bool without a copy of the whole matrix
        return np.unpackbits(self.bits, axis=1, count=self.shape[1]).view(bool)


def _links(links: Sequence[Any] | LinkSet, robot: str) -> LinkSet:
    return links if isinstance(links, LinkSet) else prepare_links(links, robot)


def _check_options(clearance_m: float, method: str, executor: str | None, tile: int) -> None:
    if not (isinstance(clearance_m, int | float) and math.isfinite(clearance_m)
            and (clearance_m == 0 or clearance_m >= MIN_CLEARANCE_M)):
        raise CollisionInputError(f"clearance_m must be 0 or at least {MIN_CLEARANCE_M} m, "
                                  f"got {clearance_m!r}")
    if method not in METHODS:
        raise CollisionInputError(f"method must be one of {METHODS}, got {method!r}")
    if executor is not None and executor not in EXECUTORS:
        raise CollisionInputError(f"executor must be one of {EXECUTORS} or None, got "
                                  f"{executor!r}")
    if not (isinstance(tile, int) and tile >= 8 and tile % 8 == 0):
        raise CollisionInputError(f"tile must be a positive multiple of 8 steps, got {tile!r}")


def collision_matrix(links_a: Sequence[Any] | LinkSet, T_world_link_a: np.ndarray,
                     links_b: Sequence[Any] | LinkSet, T_world_link_b: np.ndarray,
                     clearance_m: float = 0.01, method: str = "fast",
                     executor: str | None = "local", tile: int = DEFAULT_TILE,
                     checkpoint_dir: str | Path | None = None, progress: bool = True,
                     workers: int | None = None, ray_address: str | None = None,
                     packed: bool = False, restart: bool = False,
                     names: tuple[str, str] = ("robot a", "robot b"),
                     skip_tiles: np.ndarray | None = None,
                     ) -> np.ndarray | PackedMatrix | TiledMatrix:
    """Collision matrix of robot a against robot b.

    ``links_*``: collision meshes (objects with ``vertices (V, 3)`` m, ``faces (F, 3)``, in the
    link mesh frame, e.g. ``UnitModel.collision_links``) or a prepared :class:`LinkSet`;
    ``T_world_link_a (Ta, La, 4, 4)`` world pose of every mesh per step (``robots.fk_links``).
    Returns bool ``(Ta, Tb)`` (or a :class:`PackedMatrix` when ``packed``; memory then stays
    at the bit-packed size). ``executor``: "local" process pool over ``workers`` cores
    (default all), "ray" (``ray_address`` or a private local instance), "serial"/None in
    this process. ``checkpoint_dir``: finished tiles are kept there (in batches written
    every few seconds) and reused on the next call with the same inputs. Warns
    (:class:`BetweenStepsWarning`) when the clearance is smaller than the robots' combined
    per-step motion. ``skip_tiles``: ``bool (R, C)`` over
    the grid of ``tile x tile`` tiles, True for tiles not to compute (every cell of them is
    blocked by rule, e.g. by a ply barrier: ``scheduler.barrier_tiles``); the result is then
    a :class:`scheduler.TiledMatrix` holding the other tiles (skipped ones read True).
    """
    _check_options(clearance_m, method, executor, tile)
    A, B = _links(links_a, names[0]), _links(links_b, names[1])
    TA = check_poses(T_world_link_a, A.n_links, names[0])
    TB = check_poses(T_world_link_b, B.n_links, names[1])
    report = between_steps(A, TA, B, TB, clearance_m)
    if not report.safe:
        warnings.warn(f"{names[0]} vs {names[1]}: {report.message()}", BetweenStepsWarning,
                      stacklevel=2)
    problem = PairProblem(A, TA, B, TB, float(clearance_m), method)
    return _run_problem(problem, executor, tile, checkpoint_dir, progress, workers,
                        ray_address, packed, restart, f"{names[0]} x {names[1]}", skip_tiles)


def _run_problem(problem: PairProblem, executor: str | None, tile: int,
                 checkpoint_dir: str | Path | None, progress: bool, workers: int | None,
                 ray_address: str | None, packed: bool, restart: bool, label: str,
                 skip_tiles: np.ndarray | None = None):
    from tqdm import tqdm

    n_a, n_b = problem.shape
    tiles = tile_grid(n_a, n_b, tile)
    if skip_tiles is not None:
        from scheduler.tiled import TiledMatrix, stored_offsets, tile_grid_shape

        grid = tile_grid_shape((n_a, n_b), tile)
        skip = np.asarray(skip_tiles, dtype=bool)
        if skip.shape != grid:
            raise CollisionInputError(f"skip_tiles must be {grid} (the tile grid), got "
                                      f"{skip.shape}")
        # the result's storage, filled tile by tile (no dense matrix of the whole pair)
        offsets, nbytes = stored_offsets((n_a, n_b), tile, ~skip)
        tiled = TiledMatrix((n_a, n_b), tile, offsets, np.zeros(nbytes, dtype=np.uint8))
        tiles = [t for t in tiles if not skip.reshape(-1)[t.index]]
        cols = grid[1]

        def place(t: Tile, tile_bits: np.ndarray) -> None:
            off = tiled.offsets[t.index // cols, t.index % cols]
            tiled.bits[off:off + tile_bits.size] = tile_bits
    else:
        bits = np.zeros((n_a, (n_b + 7) // 8), dtype=np.uint8)

        def place(t: Tile, tile_bits: np.ndarray) -> None:
            h, w = t.shape
            if w % 8 == 0:  # the row-major packed tile is already its rows, packed
                rows = tile_bits.reshape(h, w // 8)
            else:
                rows = np.packbits(unpack_tile(tile_bits, t.shape), axis=1)
            bits[t.i0:t.i1, t.j0 // 8:t.j0 // 8 + rows.shape[1]] = rows
    checkpoint = None
    if checkpoint_dir is not None:
        from .checkpoint import TileCheckpoint

        checkpoint = TileCheckpoint(checkpoint_dir, problem.digest(), (n_a, n_b), tile,
                                    restart=restart)

    todo = []
    done_cells = 0
    finished = checkpoint.finished(tiles) if checkpoint is not None else {}
    for t in tiles:
        old = finished.get(t.index)
        if old is None:
            todo.append(t)
        else:
            place(t, old)
            done_cells += t.shape[0] * t.shape[1]
    del finished
    total = sum(t.shape[0] * t.shape[1] for t in tiles)
    bar = tqdm(total=total, initial=done_cells, unit="cells", unit_scale=True,
               desc=f"collision {label} ({problem.method})", disable=not progress,
               smoothing=0.1, dynamic_ncols=True)

    def on_done(t: Tile, tile_bits: np.ndarray) -> None:
        if checkpoint is not None:
            checkpoint.save(t, tile_bits)
        place(t, tile_bits)
        bar.update(t.shape[0] * t.shape[1])

    try:
        if todo:
            if executor in (None, "serial") or len(todo) == 1:
                run_serial(problem, todo, on_done)
            else:
                if problem.method == "fast":
                    _compile_once(problem)
                if executor == "local":
                    run_local(problem, todo, on_done, workers)
                else:
                    run_ray(problem, todo, on_done, workers, ray_address)
    finally:
        if checkpoint is not None:  # the tiles finished since the last batch, even on errors
            checkpoint.flush()
        bar.close()
    if skip_tiles is not None:
        return tiled
    result = PackedMatrix(bits, (n_a, n_b))
    return result if packed else result.unpack()


def _compile_once(problem: PairProblem) -> None:
    """Compile (or load) the fast kernels here, on a one-cell problem with the same argument
    types, before the pool starts: the workers then load them from numba's cache instead of
    each compiling them at once (on a fresh clone that took a minute of CPU per worker)."""
    from .tiles import TileWorker

    tiny = PairProblem(problem.links_a, problem.T_a[:1], problem.links_b, problem.T_b[:1],
                       problem.clearance_m, problem.method)
    TileWorker(tiny).compute(Tile(0, 0, 1, 0, 1))


def pair_matrices(links: Sequence[Sequence[Any] | LinkSet],
                  T_world_links: Sequence[np.ndarray], clearance_m: float = 0.01,
                  checkpoint_dir: str | Path | None = None, **options: Any,
                  ) -> dict[tuple[int, int], np.ndarray]:
    """All ``n (n - 1) / 2`` matrices of n robots: ``{(a, b): bool (T_a, T_b)}`` for a < b.
    ``links[k]``, ``T_world_links[k] (T_k, L_k, 4, 4)`` as in :func:`collision_matrix`;
    checkpoints go to ``checkpoint_dir/pair_{a}_{b}``; other options are passed on."""
    if len(links) != len(T_world_links) or len(links) < 2:
        raise CollisionInputError(f"need links and poses for at least 2 robots, got "
                                  f"{len(links)} link sets and {len(T_world_links)} pose arrays")
    prepared = [_links(x, f"robot {k}") for k, x in enumerate(links)]
    out = {}
    for a, b in itertools.combinations(range(len(links)), 2):
        ckpt = None if checkpoint_dir is None else Path(checkpoint_dir) / f"pair_{a}_{b}"
        out[(a, b)] = collision_matrix(prepared[a], T_world_links[a], prepared[b],
                                       T_world_links[b], clearance_m, checkpoint_dir=ckpt,
                                       names=(f"robot {a}", f"robot {b}"), **options)
    return out


def dense_tensor(pairs: Mapping[tuple[int, int], np.ndarray], step_counts: Sequence[int],
                 max_bytes: int = DENSE_MAX_BYTES) -> np.ndarray:
    """The n-robot collision tensor ``bool (T_0, ..., T_{n-1})``: True where any pair collides
    (the OR of the pairwise matrices). Refused with :class:`TensorTooLargeError` when it would
    need more than ``max_bytes``."""
    n = len(step_counts)
    need = math.prod(int(s) for s in step_counts)
    if need > max_bytes:
        raise TensorTooLargeError(
            f"a dense {n}-robot tensor of shape {tuple(step_counts)} needs {need / 2**30:.3g} "
            f"GiB (1 byte per cell), more than the allowed {max_bytes / 2**30:.3g} GiB; use the "
            "pairwise matrices (the schedulers read them directly)")
    out = np.zeros(tuple(int(s) for s in step_counts), dtype=bool)
    for a, b in itertools.combinations(range(n), 2):
        if (a, b) not in pairs:
            raise CollisionInputError(f"dense_tensor: the matrix of pair ({a}, {b}) is missing")
        m = np.asarray(pairs[(a, b)], dtype=bool)
        if m.shape != (step_counts[a], step_counts[b]):
            raise CollisionInputError(f"dense_tensor: pair ({a}, {b}) has shape {m.shape}, "
                                      f"expected {(step_counts[a], step_counts[b])}")
        shape = [1] * n
        shape[a], shape[b] = m.shape
        out |= m.reshape(shape)
    return out
