"""Where tiles run: in this process, on a local process pool, or on a Ray cluster.

A thin use of the one executor layer (:mod:`sim.executors`): every executor runs the same
:class:`~sim.collision.tiles.TileWorker` on the same tiles, so the bits do not depend on the
executor. Each worker receives the problem as plain arrays once (the pool's initializer, run in
every worker process or Ray actor) and builds its FCL objects once. Results come back
bit-packed and are handed to ``on_done`` in the parent as soon as each task finishes, so an
interruption loses no finished task.

On a pool, tiles travel in chunks (one task computes several tiles), in a fixed
pseudo-random order (:func:`dispatch_order`) with chunks that shrink towards the end
(:func:`tile_chunks`): one task per tile cost the parent about as much as the median tile
costs a worker (0.3 ms), and the costly tiles (near misses, a few percent of the tiles
holding most of the time) cluster where the robots meet, which in grid order came last.
Neither changes a bit: every tile is computed by the same worker code on its own.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from sim.executors import (
    EXECUTORS,
    ExecutorError,
    TaskPool,
    default_workers,
    init_ray,
    ray_loopback_only,
)

from .tiles import PairProblem, Tile, TileWorker

__all__ = ["EXECUTORS", "ExecutorError", "default_workers", "dispatch_order", "ray_loopback_only",
           "run_local", "run_ray", "run_serial", "start_local_ray", "tile_chunks"]

CHUNKS_PER_WORKER = 8  # a new chunk takes about 1/(8 workers) of the tiles still to hand out
MAX_CHUNK_TILES = 64
_WORKER: TileWorker | None = None


def dispatch_order(tiles: Sequence[Tile], seed: int = 0) -> list[Tile]:
    """``tiles`` in a fixed pseudo-random order (the same for the same tiles): costly tiles
    spread over the whole run, so chunks cost about the same and none is left for the end."""
    perm = np.random.default_rng(seed).permutation(len(tiles))
    return [tiles[k] for k in perm]


def tile_chunks(tiles: Sequence[Tile], workers: int) -> Iterator[tuple[Tile, ...]]:
    """Consecutive chunks of ``tiles`` (guided sizes): ``remaining / (CHUNKS_PER_WORKER *
    workers)`` tiles each, at most :data:`MAX_CHUNK_TILES`, down to single tiles at the end,
    so that the workers finish together within about one tile."""
    i = 0
    while i < len(tiles):
        size = max(1, min(MAX_CHUNK_TILES, (len(tiles) - i) // (CHUNKS_PER_WORKER * workers)))
        yield tuple(tiles[i:i + size])
        i += size


def _init_worker(problem: PairProblem) -> None:
    global _WORKER  # noqa: PLW0603 - one worker object per worker process, by design
    _WORKER = TileWorker(problem)


def _run_tiles(tiles: tuple) -> list[np.ndarray]:
    """The bit-packed tiles of a chunk (plain tuples), in order."""
    assert _WORKER is not None
    return [_WORKER.compute(Tile(*t)) for t in tiles]


def _init_worker_from_files(problem: PairProblem, path_a: str, path_b: str) -> None:
    """:func:`_init_worker` with the poses read from the ``.npy`` files the parent wrote."""
    _init_worker(dataclasses.replace(problem, T_a=np.load(path_a, allow_pickle=False),
                                     T_b=np.load(path_b, allow_pickle=False)))


def _run(kind: str, problem: PairProblem, tiles: Sequence[Tile],
         on_done: Callable[[Tile, np.ndarray], None], workers: int | None,
         address: str | None = None) -> None:
    if kind == "local" or (kind == "ray" and workers):
        workers = min(workers or default_workers(), len(tiles))
    if kind != "local":
        _run_pool(kind, tiles, on_done, workers, address, _init_worker, (problem,))
        return
    # A spawned worker gets its initializer's arguments pickled through a pipe, one worker
    # after the other: the poses of a whole ply (about 120 MB) took seconds per worker.
    # They go through one temporary .npy file per robot instead (read from the page cache).
    with tempfile.TemporaryDirectory(prefix="fibresim-poses-") as tmp:
        paths = []
        for name, T in (("T_a", problem.T_a), ("T_b", problem.T_b)):
            paths.append(str(Path(tmp) / f"{name}.npy"))
            np.save(paths[-1], T, allow_pickle=False)
        light = dataclasses.replace(problem, T_a=problem.T_a[:0], T_b=problem.T_b[:0])
        _run_pool(kind, tiles, on_done, workers, address, _init_worker_from_files,
                  (light, *paths))


def _run_pool(kind: str, tiles: Sequence[Tile],
              on_done: Callable[[Tile, np.ndarray], None], workers: int | None,
              address: str | None, initializer, initargs: tuple) -> None:
    pool = TaskPool(kind, _run_tiles, workers, address, initializer=initializer,
                    initargs=initargs)
    if kind == "serial":  # one tile per task, in grid order: on_done after every tile
        chunks: Iterator[tuple[Tile, ...]] = ((t,) for t in tiles)
    else:
        chunks = tile_chunks(dispatch_order(tiles), pool.workers)
    interrupted = True
    try:
        for chunk, results in pool.map_unordered(
                (chunk, tuple(tuple(t) for t in chunk)) for chunk in chunks):
            for tile, bits in zip(chunk, results, strict=True):
                on_done(Tile(*tile), bits)
        interrupted = False
    except ExecutorError as exc:
        raise ExecutorError(f"collision tiles: {exc}") from None
    finally:
        pool.close(interrupted)


def run_serial(problem: PairProblem, tiles: Sequence[Tile],
               on_done: Callable[[Tile, np.ndarray], None]) -> None:
    _run("serial", problem, tiles, on_done, 1)


def run_local(problem: PairProblem, tiles: Sequence[Tile],
              on_done: Callable[[Tile, np.ndarray], None], workers: int | None = None) -> None:
    """A spawned process pool (no locks or threads inherited) over all cores."""
    _run("local", problem, tiles, on_done, workers)


def start_local_ray(num_cpus: int | None = None) -> None:
    """Start a private local Ray listening on 127.0.0.1 only, without the dashboard
    (:func:`sim.executors.init_ray`, the one place Ray starts)."""
    init_ray(None, num_cpus)


def run_ray(problem: PairProblem, tiles: Sequence[Tile],
            on_done: Callable[[Tile, np.ndarray], None], workers: int | None = None,
            address: str | None = None) -> None:
    """Tiles on Ray actors. Connects to ``address`` if given, else to the running Ray, else
    starts a local one (and shuts it down at the end)."""
    _run("ray", problem, tiles, on_done, workers, address)
