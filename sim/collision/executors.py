"""Where tiles run: in this process, on a local process pool, or on a Ray cluster.

Every executor runs the same :class:`~sim.collision.tiles.TileWorker` on the same tiles, so
the bits do not depend on the executor. Workers receive the problem as plain arrays once
(pool initializer, Ray actor constructor) and build their FCL objects once. Results come back
bit-packed and are handed to ``on_done`` in the parent as soon as each tile finishes, so an
interruption loses no finished tile.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import numpy as np

from robots.errors import FibreSimError

from .tiles import PairProblem, Tile, TileWorker

EXECUTORS = ("serial", "local", "ray")

_WORKER: TileWorker | None = None


class ExecutorError(FibreSimError):
    """A worker process or the Ray cluster failed; finished tiles are kept."""


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _init_worker(problem: PairProblem) -> None:
    global _WORKER  # noqa: PLW0603 - one worker object per pool process, by design
    _WORKER = TileWorker(problem)


def _run_tile(tile: Tile) -> tuple[Tile, np.ndarray]:
    assert _WORKER is not None
    return tile, _WORKER.compute(tile)


def run_serial(problem: PairProblem, tiles: Sequence[Tile],
               on_done: Callable[[Tile, np.ndarray], None]) -> None:
    worker = TileWorker(problem)
    for tile in tiles:
        on_done(tile, worker.compute(tile))


def run_local(problem: PairProblem, tiles: Sequence[Tile],
              on_done: Callable[[Tile, np.ndarray], None], workers: int | None = None) -> None:
    """A process pool (spawned, so no locks or threads are inherited) over all cores."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    workers = min(workers or default_workers(), len(tiles))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_init_worker, initargs=(problem,))
    try:
        pending = set()
        queue = list(tiles)
        while queue or pending:
            while queue and len(pending) < 2 * workers:  # bounded in flight: small memory
                pending.add(pool.submit(_run_tile, queue.pop(0)))
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                on_done(*future.result())
    except BrokenProcessPool:
        raise ExecutorError("a collision worker process died (killed or out of memory); "
                            "finished tiles are kept: run again to resume") from None
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


class _RayTileActor:
    """Holds one TileWorker (geometry, FCL objects) for the life of the actor."""

    def __init__(self, problem: PairProblem):
        self.worker = TileWorker(problem)

    def compute(self, tile: Tile) -> tuple[Tile, np.ndarray]:
        return tile, self.worker.compute(Tile(*tile))


def ray_loopback_only() -> None:
    """Make the next local Ray instance listen on the loopback interface only.

    Ray replaces ``_node_ip_address="127.0.0.1"`` by the machine's routable address (and then
    the GCS, raylet, workers and agents listen on all interfaces) unless its "cluster" mode
    is off; that switch is read from ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER`` by this process
    (its constant) and by every process Ray starts (the environment they inherit)."""
    from ray._private import ray_constants

    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray_constants.ENABLE_RAY_CLUSTER = False


def start_local_ray(num_cpus: int | None = None) -> None:
    """Start a private local Ray instance listening on 127.0.0.1 only, without the dashboard."""
    import ray

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.environ.get("PYTHONPATH", "")
    if root not in path.split(os.pathsep):  # workers must import `sim` like the driver
        os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (root, path) if p)
    ray_loopback_only()
    ray.init(address="local", num_cpus=num_cpus or default_workers(), include_dashboard=False,
             log_to_driver=False, configure_logging=False, _node_ip_address="127.0.0.1")


def run_ray(problem: PairProblem, tiles: Sequence[Tile],
            on_done: Callable[[Tile, np.ndarray], None], workers: int | None = None,
            address: str | None = None) -> None:
    """Tiles on Ray actors. Connects to ``address`` if given, else to the running Ray, else
    starts a local one (and shuts it down at the end)."""
    import ray

    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        else:
            start_local_ray(workers)
            started = True
    try:
        n_actors = min(workers or int(ray.cluster_resources().get("CPU", 1)), len(tiles))
        actor_cls = ray.remote(num_cpus=1)(_RayTileActor)
        problem_ref = ray.put(problem)
        actors = [actor_cls.remote(problem_ref) for _ in range(max(1, n_actors))]
        queue = list(tiles)
        in_flight: dict = {}
        for actor in actors:
            for _ in range(2):
                if queue:
                    in_flight[actor.compute.remote(tuple(queue.pop(0)))] = actor
        while in_flight:
            done, _ = ray.wait(list(in_flight), num_returns=1)
            for ref in done:
                actor = in_flight.pop(ref)
                try:
                    tile, packed = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    raise ExecutorError(f"a Ray collision worker failed ({type(exc).__name__}); "
                                        "finished tiles are kept: run again to resume") from None
                on_done(Tile(*tile), packed)
                if queue:
                    in_flight[actor.compute.remote(tuple(queue.pop(0)))] = actor
    finally:
        if started:
            ray.shutdown()
