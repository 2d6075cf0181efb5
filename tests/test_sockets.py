"""Services we start listen on the loopback interface only: a local Ray and rerun's viewer.

Each test lists the listening TCP sockets of this process and every process it started
(psutil) while the service runs, and fails on any bind that is not a loopback address.
"""

from __future__ import annotations

import ipaddress
import os

import psutil
import pytest


def _listening(root: psutil.Process) -> list[tuple[int, str, str, int]]:
    """``(pid, name, ip, port)`` of every listening TCP socket of ``root`` and its children."""
    out = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            conns = proc.net_connections(kind="inet")
            name = proc.name()
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN:
                out.append((proc.pid, name, c.laddr.ip, c.laddr.port))
    return out


def _is_loopback(ip: str) -> bool:
    addr = ipaddress.ip_address(ip.split("%", maxsplit=1)[0])
    mapped = getattr(addr, "ipv4_mapped", None)
    return (mapped or addr).is_loopback


def test_local_ray_listens_on_loopback_only():
    """GCS, raylet, workers and agents of `--executor ray`'s local Ray bind to loopback."""
    ray = pytest.importorskip("ray")
    from sim.collision.executors import start_local_ray

    assert not ray.is_initialized()
    start_local_ray(1)
    try:
        @ray.remote
        class Probe:
            def pid(self) -> int:
                return os.getpid()

        probe = Probe.remote()
        worker_pid = ray.get(probe.pid.remote())
        sockets = _listening(psutil.Process())
        assert any(pid == worker_pid for pid, *_ in sockets)  # the worker was listed too
        assert any("gcs_server" in name for _, name, *_ in sockets)
        wide = [s for s in sockets if not _is_loopback(s[2])]
        assert not wide, f"non-loopback listeners: {wide}"
    finally:
        ray.shutdown()


def test_screenshot_viewer_listens_on_loopback_only(tmp_path):
    """`sim review --screenshot`'s headless rerun viewer binds to 127.0.0.1."""
    from sim.recording.review import spawn_loopback_viewer, stop_viewer, vulkan_icd_files

    if not vulkan_icd_files():
        pytest.skip("no Vulkan driver (apt-get install mesa-vulkan-drivers)")
    process, viewer = spawn_loopback_viewer(60.0)
    try:
        assert viewer.url.startswith("rerun+http://127.0.0.1:")
        sockets = _listening(psutil.Process(process.pid))
        assert sockets, "the viewer listens on no TCP port"
        wide = [s for s in sockets if not _is_loopback(s[2])]
        assert not wide, f"non-loopback listeners: {wide}"
    finally:
        stop_viewer(process)
