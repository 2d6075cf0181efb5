"""The one executor layer: tasks in this process, on a local process pool, or on Ray.

Collision tiles (:mod:`sim.collision.matrix`) and export scenarios and shards
(:mod:`sim.export.runner`) both run through :class:`TaskPool`: a module-level function
``fn(arg)`` applied to plain-data arguments, with an optional per-worker ``initializer`` that
builds heavy state once per worker process (the collision side's FCL objects). The local pool is
spawned (workers inherit no engine state: PyBullet clients, Ray); on Ray each worker is an actor
that runs the initializer in its own process, so the same functions run everywhere and the bits
never depend on the executor. Results are handed back as each task finishes, so an interruption
loses no finished work.

Ray is started or joined in one place, :func:`init_ray`: a private local instance listens on
127.0.0.1 only, without the dashboard.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from robots.errors import FibreSimError

EXECUTORS = ("serial", "local", "ray")


class ExecutorError(FibreSimError):
    """A worker process or the Ray cluster failed; finished work is kept."""


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _project_root() -> str:
    return str(Path(__file__).resolve().parents[1])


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


def init_ray(address: str | None = None, workers: int | None = None) -> bool:
    """Make sure Ray is initialised; True when this call started or joined it (the caller then
    shuts it down).

    ``address`` (``ray://host:10001`` or ``host:6379``) joins a running cluster, whose workers
    must have this project installed. Without it a private local head is started that listens
    on 127.0.0.1 only, with ``workers`` CPUs, no dashboard and a small object store; its workers
    find this project through ``PYTHONPATH`` even when it is not installed.
    """
    import ray

    if ray.is_initialized():
        return False
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
        return True
    pythonpath = os.pathsep.join(p for p in (_project_root(), os.environ.get("PYTHONPATH"))
                                 if p)
    os.environ["PYTHONPATH"] = pythonpath  # the raylet's workers inherit it too
    ray_loopback_only()
    ray.init(
        address="local",
        num_cpus=workers or default_workers(),
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        object_store_memory=256 * 2**20,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": {"PYTHONPATH": pythonpath}},
    )
    return True


def _noop() -> None:
    return None


class _RayWorker:
    """One Ray actor: runs the pool's initializer once in its process, then tasks."""

    def __init__(self, initializer: Callable[..., None], initargs: tuple) -> None:
        initializer(*initargs)

    def run(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        return fn(arg)


class TaskPool:
    """Submit ``fn(arg)`` tasks under a key, collect ``(key, result)`` as they finish.

    ``kind``: ``serial`` (this process, in submission order), ``local`` (a spawned process
    pool of ``workers``) or ``ray`` (``workers`` actors on the Ray of :func:`init_ray`, by
    default all the cluster's CPUs). ``initializer(*initargs)`` runs once per worker (in this
    process for ``serial``). Keep at most :attr:`capacity` tasks in flight for small memory.
    """

    def __init__(self, kind: str, fn: Callable[[Any], Any], workers: int | None = None,
                 address: str | None = None, initializer: Callable[..., None] | None = None,
                 initargs: tuple = ()) -> None:
        if kind not in EXECUTORS:
            raise ExecutorError(f"executor {kind!r}: choose from {', '.join(EXECUTORS)}")
        self.kind = kind
        self.fn = fn
        self._initializer = initializer or _noop
        self._initargs = initargs
        self._pending: dict[Any, Any] = {}  # future / ref -> key
        self._order: dict[Any, int] = {}
        self._serial: list[tuple[Any, Any]] = []
        self._submitted = 0
        self._ray_started = False
        if kind == "serial":
            self.workers = 1
            self._initializer(*self._initargs)
        elif kind == "local":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.workers = max(1, workers or default_workers())
            self._pool = ProcessPoolExecutor(self.workers,
                                             mp_context=multiprocessing.get_context("spawn"),
                                             initializer=self._initializer,
                                             initargs=self._initargs)
        else:
            import ray

            self._ray_started = init_ray(address, workers)
            try:
                self.workers = max(1, workers or int(ray.cluster_resources().get("CPU", 1)))
                actor_cls = ray.remote(num_cpus=1)(_RayWorker)
                args_ref = ray.put(self._initargs)
                self._actors = [actor_cls.remote(self._initializer, args_ref)
                                for _ in range(self.workers)]
                self._load = [0] * self.workers
                self._actor_of: dict[Any, int] = {}
            except BaseException:
                self.close(interrupted=True)
                raise

    @property
    def capacity(self) -> int:
        """How many tasks to keep in flight (two per worker)."""
        return 1 if self.kind == "serial" else 2 * self.workers

    def __len__(self) -> int:
        return len(self._serial) + len(self._pending)

    def submit(self, key: Any, arg: Any) -> None:
        """Queue ``fn(arg)``; its result comes back under ``key``."""
        self._submitted += 1
        if self.kind == "serial":
            self._serial.append((key, arg))
            return
        if self.kind == "local":
            future = self._pool.submit(self.fn, arg)
        else:
            a = min(range(self.workers), key=self._load.__getitem__)
            future = self._actors[a].run.remote(self.fn, arg)
            self._load[a] += 1
            self._actor_of[future] = a
        self._pending[future] = key
        self._order[future] = self._submitted

    def next_result(self) -> tuple[Any, Any]:
        """Block until a task has finished: ``(key, result)`` (the earliest submitted among
        those finished). A worker's exception is raised here; a dead worker gives
        :class:`ExecutorError`."""
        if self.kind == "serial":
            key, arg = self._serial.pop(0)
            return key, self.fn(arg)
        if self.kind == "local":
            from concurrent.futures import FIRST_COMPLETED, wait
            from concurrent.futures.process import BrokenProcessPool

            done, _ = wait(list(self._pending), return_when=FIRST_COMPLETED)
            future = min(done, key=self._order.__getitem__)
            key = self._pending.pop(future)
            del self._order[future]
            try:
                return key, future.result()
            except BrokenProcessPool:
                raise ExecutorError("a worker process died (killed or out of memory); "
                                    "finished work is kept: run again to resume") from None
        import ray

        ready, _ = ray.wait(list(self._pending), num_returns=1)
        ref = ready[0]
        key = self._pending.pop(ref)
        del self._order[ref]
        self._load[self._actor_of.pop(ref)] -= 1
        try:
            return key, ray.get(ref)
        except ray.exceptions.RayTaskError as exc:
            raise exc.as_instanceof_cause() from None
        except ray.exceptions.RayError as exc:
            raise ExecutorError(f"a Ray worker failed ({type(exc).__name__}); finished work "
                                "is kept: run again to resume") from None

    def map_unordered(self, items: Iterable[tuple[Any, Any]]):
        """Yield ``(key, result)`` of every ``(key, arg)`` item, at most :attr:`capacity` in
        flight."""
        queue = iter(items)
        exhausted = False
        while True:
            while not exhausted and len(self) < self.capacity:
                try:
                    key, arg = next(queue)
                except StopIteration:
                    exhausted = True
                    break
                self.submit(key, arg)
            if not len(self):
                return
            yield self.next_result()

    def close(self, interrupted: bool = False) -> None:
        """Stop the workers (and a Ray this pool started); on an interrupt, do not wait for
        running tasks (their results are lost, finished ones were handed back)."""
        if self.kind == "local":
            self._pool.shutdown(wait=not interrupted, cancel_futures=True)
        elif self.kind == "ray":
            import ray

            if ray.is_initialized():
                for ref in self._pending:
                    try:
                        ray.cancel(ref)
                    except Exception:  # noqa: BLE001 - best effort: the actors are killed next
                        pass
                for actor in getattr(self, "_actors", []):
                    ray.kill(actor)
                if self._ray_started:
                    ray.shutdown()
        self._pending.clear()
        self._order.clear()
        self._serial.clear()

    def __enter__(self) -> TaskPool:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(interrupted=exc_type is not None)
