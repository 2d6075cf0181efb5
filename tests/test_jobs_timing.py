"""Speed profiles at 4 ms: jerk-limited S-curves, cruise speed, exact end points."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jobs import speed_profile
from jobs.timing import profile_duration_s, s_curve
from robots.errors import ConfigError


@settings(max_examples=300, deadline=None, derandomize=True)
@given(length=st.floats(0.001, 6.0), speed=st.floats(0.05, 1.0), accel=st.floats(0.2, 5.0),
       jerk_per_acc=st.floats(1.0, 40.0))
def test_profile_limits_and_end_points(length, speed, accel, jerk_per_acc):
    """Starts at 0, ends exactly at the length, monotone; finite differences never above the
    speed, acceleration or jerk limit."""
    jerk = accel * jerk_per_acc
    s = speed_profile(length, speed, accel, jerk_mps3=jerk)
    assert s[0] == 0.0 and s[-1] == length
    v = np.diff(s) / 0.004
    assert v.min() >= 0 and v.max() <= speed * (1 + 1e-9)
    a = np.diff(v) / 0.004
    assert len(a) == 0 or np.abs(a).max() <= accel * (1 + 1e-6)
    j = np.diff(a) / 0.004
    assert len(j) == 0 or np.abs(j).max() <= jerk * (1 + 1e-6)


def test_profile_starts_and_ends_without_acceleration():
    """The head is at rest with zero acceleration at both ends: the first and last jerk
    windows are within the jerk limit, so moves joined end to end stay within it too."""
    s = speed_profile(0.5, 0.3, 0.8, jerk_mps3=5.0)
    joined = np.concatenate([np.zeros(5), s, s[-1] + s[1:], np.full(5, 2 * s[-1])])
    j = np.diff(joined, 3) / 0.004**3
    assert np.abs(j).max() <= 5.0 * (1 + 1e-6)


def test_known_s_curve_segments():
    """Known answer: 0.3 m/s, 0.8 m/s^2, 8 m/s^3 gives jerk phases of a / j = 0.1 s and a
    constant-acceleration phase of v / a - a / j = 0.275 s; a short move peaks lower."""
    c = s_curve(1.2, 0.3, 0.8, 8.0)
    assert c.t_j == pytest.approx(0.1) and c.t_a == pytest.approx(0.275)
    assert c.t_v == pytest.approx((1.2 - 0.3 * (0.2 + 0.275)) / 0.3)
    assert c.duration_s == pytest.approx(1.2 / 0.3 + 0.3 / 0.8 + 0.8 / 8.0)
    short = s_curve(0.01, 0.3, 0.8, 8.0)  # never reaches 0.3 m/s nor 0.8 m/s^2
    assert short.t_v == 0 and short.t_a == 0 and short.v_peak < 0.3
    assert 2 * short.v_peak * short.t_j == pytest.approx(0.01)


def test_cruise_speed_within_one_percent():
    """A 1.2 m course at 0.3 m/s cruises within 1 % of 0.3 m/s after the ramps, and the
    sampled duration is the continuous one rounded up to a step."""
    s = speed_profile(1.2, 0.3, 1.0, jerk_mps3=5.0)
    v = np.diff(s) / 0.004
    c = s_curve(1.2, 0.3, 1.0, 5.0)
    ramp_steps = int(np.ceil((2 * c.t_j + c.t_a) / 0.004))
    cruise = v[ramp_steps + 1: -ramp_steps - 1]
    assert len(cruise) > 500 and np.abs(cruise / 0.3 - 1).max() < 0.01
    assert len(s) - 1 == int(np.ceil(profile_duration_s(1.2, 0.3, 1.0, 5.0) / 0.004 - 1e-9))


def test_bad_profile_arguments():
    """Non-positive speeds or jerks or negative lengths are ConfigErrors."""
    with pytest.raises(ConfigError, match="speed_mps"):
        speed_profile(1.0, 0.0)
    with pytest.raises(ConfigError, match="jerk_mps3"):
        speed_profile(1.0, 0.3, 1.0, jerk_mps3=0.0)
    with pytest.raises(ConfigError, match="length_m"):
        speed_profile(-1.0)
    assert speed_profile(0.0).tolist() == [0.0]
