"""Connecting to Ray: an existing cluster by address, or a private local instance that listens
on 127.0.0.1 only (:func:`sim.collision.executors.ray_loopback_only`)."""

from __future__ import annotations

import os
from pathlib import Path


def _project_root() -> str:
    return str(Path(__file__).resolve().parents[2])


def ensure_ray(address: str | None, workers: int) -> bool:
    """Make sure Ray is initialised; True when this call did it (the caller shuts it down).

    ``address`` (``ray://host:10001`` or ``host:6379``) joins a running cluster, whose workers
    must have this project installed. Without it a local instance is started, bound to
    127.0.0.1, with ``workers`` CPUs, no dashboard and a small object store; its workers find
    this project through ``PYTHONPATH`` even when it is not installed.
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
    from sim.collision.executors import ray_loopback_only

    ray_loopback_only()
    ray.init(
        num_cpus=workers,
        include_dashboard=False,
        _node_ip_address="127.0.0.1",
        object_store_memory=256 * 2**20,
        log_to_driver=False,
        configure_logging=False,
        runtime_env={"env_vars": {"PYTHONPATH": pythonpath}},
    )
    return True
