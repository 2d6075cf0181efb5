"""jobs.unit_plan helpers: IK noise spikes removed within the jerk limit, nothing else moved."""

from __future__ import annotations

import numpy as np

from jobs.unit_plan import despike

LIMIT = np.full(7, 40.0)  # rad/s^3, the UR10's 4 rad/s^2 x jerk_per_acc 10


def _smooth(n: int = 400) -> np.ndarray:
    t = np.arange(n) * 0.004
    return np.stack([0.2 * np.sin(0.5 * t + k) for k in range(7)], axis=1)


def test_a_micro_radian_spike_is_removed_and_the_rest_kept():
    """One sample off by 2 urad breaks the 4 ms jerk limit; despike puts it back on the
    cubic of its neighbours and leaves samples away from it untouched."""
    q = _smooth()
    spiked = q.copy()
    spiked[200, 3] += 2e-6
    ratio = np.abs(np.diff(spiked, 3, axis=0)) / 0.004**3 / LIMIT
    assert ratio.max() > 1.0
    out = despike(spiked, LIMIT)
    assert (np.abs(np.diff(out, 3, axis=0)) / 0.004**3 / LIMIT).max() <= 1.0
    assert np.abs(out - q).max() < 1e-6
    far = np.r_[0:195, 206:len(q)]
    assert np.array_equal(out[far], spiked[far])


def test_within_the_limit_comes_back_unchanged():
    """A trajectory inside the jerk limit is returned as the same array."""
    q = _smooth()
    assert despike(q, LIMIT) is q
