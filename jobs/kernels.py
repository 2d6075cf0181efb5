"""The numba kernels of the programs stage, compiled once before planning starts.

On a fresh numba cache the IK, FK and collision-screening kernels take seconds of CPU to
compile, and :func:`jobs.plan_programs` plans every second unit in a forked child: compiled
lazily, each process compiled every kernel itself. :func:`compile_kernels` compiles them
before that fork (so the child inherits them), and splits the work over two processes: a
forked helper compiles the FK and collision kernels into numba's disk cache while this
process compiles the IK kernels, then this process loads the helper's from the cache. With a
warm cache every step is a cache load (tenths of a second).
"""

from __future__ import annotations

HELPER_TIMEOUT_S = 300.0  # a compile takes well under a minute even on a loaded machine
_COMPILED: set[str] = set()  # "done" once per process (a forked child inherits it)


def _fk_and_collide(unit) -> None:
    from robots.kinematics import compile_fk_kernels

    from .collide import compile_collide_kernels

    compile_fk_kernels(unit)
    compile_collide_kernels(unit)


def planning_kernels() -> tuple:
    """The numba dispatchers that :func:`compile_kernels` compiles and Python calls (their
    callees are compiled into them)."""
    from robots.ik import ik_kernels
    from robots.kinematics import fk_kernels

    from .collide import collide_kernels

    return ik_kernels() + fk_kernels() + collide_kernels()


def compile_kernels(unit, parallel: bool = True) -> None:
    """Compile (or load from numba's cache) every numba kernel that planning ``unit``-like
    units runs (any unit of a preset: the argument types are the same), at most once per
    process; ``parallel``: the FK and collision kernels in a forked helper at the same time
    (Linux; where it fails, they are compiled here)."""
    if _COMPILED:
        return
    import multiprocessing

    from numba.core.config import DISABLE_JIT

    from robots.ik import compile_ik_kernels

    helper = None
    if parallel and not DISABLE_JIT and "fork" in multiprocessing.get_all_start_methods():
        helper = multiprocessing.get_context("fork").Process(
            target=_fk_and_collide, args=(unit,), daemon=True)
        helper.start()
    compile_ik_kernels(unit)
    if helper is not None:
        helper.join(timeout=HELPER_TIMEOUT_S)
        if helper.is_alive():  # stuck (e.g. a lock held at the fork): compile here instead
            helper.terminate()
            helper.join()
    _fk_and_collide(unit)  # loads what the helper cached, or compiles what it did not
    _COMPILED.add("done")
