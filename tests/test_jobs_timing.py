"""Speed profiles at 4 ms: cruise speed, ramps, exact end points."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from jobs import speed_profile
from robots.errors import ConfigError


@given(length=st.floats(0.001, 6.0), speed=st.floats(0.05, 1.0), accel=st.floats(0.2, 5.0))
def test_profile_limits_and_end_points(length, speed, accel):
    """Starts at 0, ends exactly at the length, monotone, never above speed or acceleration."""
    s = speed_profile(length, speed, accel)
    assert s[0] == 0.0 and s[-1] == length
    v = np.diff(s) / 0.004
    assert v.min() >= 0 and v.max() <= speed * (1 + 1e-9)
    a = np.diff(v) / 0.004
    assert np.abs(a).max() <= accel * 1.01 + 1e-6


def test_cruise_speed_within_one_percent():
    """A 1.2 m course at 0.3 m/s cruises within 1 % of 0.3 m/s after the ramps."""
    s = speed_profile(1.2, 0.3, 1.0)
    v = np.diff(s) / 0.004
    ramp_steps = int(np.ceil(np.pi * 0.3 / 2.0 / 0.004))
    cruise = v[ramp_steps + 1: -ramp_steps - 1]
    assert np.abs(cruise / 0.3 - 1).max() < 0.01
    assert len(s) - 1 == pytest.approx((1.2 / 0.3 + np.pi * 0.3 / 2) / 0.004, abs=1)


def test_bad_profile_arguments():
    """Non-positive speeds or negative lengths are ConfigErrors."""
    with pytest.raises(ConfigError, match="speed_mps"):
        speed_profile(1.0, 0.0)
    with pytest.raises(ConfigError, match="length_m"):
        speed_profile(-1.0)
    assert speed_profile(0.0).tolist() == [0.0]
