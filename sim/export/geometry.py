"""Scenario -> collision matrices. DEVELOPMENT STAND-IN (replaced by real geometry)."""

from __future__ import annotations

import numpy as np


def scenario_arrays(scenario, method: str = "fast"):
    """``(step_counts, {(0, 1): bool (n0, n1)}, can_wait)`` of a scenario."""
    from scheduler import reallike_matrix

    rng = np.random.default_rng(int(scenario.scenario_id[:8], 16))
    n0, n1 = (int(x) for x in rng.integers(60, 200, size=2))
    m = reallike_matrix(rng, n0, n1)
    return (n0, n1), {(0, 1): m}, (np.ones(n0, bool), np.ones(n1, bool))
