"""The programs stage's numba kernels compiled before planning (jobs.compile_kernels)."""

from __future__ import annotations

import numpy as np

import robots
from jobs import JobConfig, default_plybook, make_part, plan_programs
from jobs.kernels import compile_kernels, planning_kernels


def test_compiled_kernels_are_the_ones_planning_calls(tmp_path):
    """After compile_kernels, planning a real course adds no specialisation to any kernel:
    the warm-up passes exactly the argument types of the real calls (one each)."""
    cell = robots.build_cell(robots.preset_cell(2), tmp_path / "cell")
    compile_kernels(cell.units[0], parallel=False)
    before = {k.py_func.__qualname__: len(k.signatures) for k in planning_kernels()}
    assert all(n >= 1 for n in before.values()), before
    cfg = JobConfig(courses_per_unit=1, validate=True)
    programs = plan_programs(cell, make_part("wingcover"), default_plybook(), cfg, seed=0)
    assert all(np.isfinite(p.q).all() for p in programs)
    after = {k.py_func.__qualname__: len(k.signatures) for k in planning_kernels()}
    assert after == before
