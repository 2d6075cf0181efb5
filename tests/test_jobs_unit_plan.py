"""jobs.unit_plan helpers: IK noise spikes removed within the jerk limit, nothing else moved."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jobs.unit_plan import despike
from robots.clock import DT_S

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


@settings(max_examples=40, deadline=None, derandomize=True)
@given(v0=st.floats(-0.02, 0.02), v1=st.floats(-0.02, 0.02), n=st.integers(300, 1200))
def test_rest_at_ends_starts_and_ends_at_rest(v0, v1, n):
    """A rail track with a residual slope at either end is blended to rest there (velocity,
    acceleration and jerk zero at both ends), keeps its end values and middle, and moves no
    sample by more than the track's own change over the window."""
    from jobs.motion import rest_at_ends

    t = np.arange(n) * DT_S
    x = 0.3 + v0 * t + (v1 - v0) * t**2 / (2 * t[-1])  # slope v0 at the start, v1 at the end
    w = 75
    y = rest_at_ends(x, w)
    ww = min(w, n // 4)
    assert y[0] == x[0] and y[-1] == x[-1]
    np.testing.assert_array_equal(y[ww:n - ww], x[ww:n - ww])
    for end in (y[:3], y[::-1][:3]):  # at rest: under 1 um/s over the first two steps
        assert np.abs(np.diff(end)).max() / DT_S < 1e-6
    assert ww == w
    assert np.abs(y - x).max() <= np.abs(np.diff(x)).max() * ww + 1e-15
    jerk = np.abs(np.diff(y, 3)) / DT_S**3
    assert jerk.max() < 10.0  # the rail's jerk limit [m/s^3] at these slopes


def test_rail_track_at_the_keepout_stays_within_the_acceleration_limit(tmp_path):
    """A TCP crossing its zone's keep-out edge at 0.3 m/s along the rail gives the clipped
    target a 0.3 m/s velocity kink, which the plain 0.1 s Gaussian turns into
    0.3 / (0.1 sqrt(2 pi)) = 1.2 m/s^2 over the 1 m/s^2 rail limit (the whole part's
    keep-out failure); rail_track widens the smoothing until the track is within the limit
    and the zone, and a track without the kink is the plain smoothing, bit for bit."""
    import robots
    from jobs.assignment import rail_axis
    from jobs.config import JobConfig
    from jobs.motion import rail_track, rest_at_ends, smooth

    unit = robots.build_cell(robots.preset_cell(2), tmp_path / "cell").units[0]
    cfg = JobConfig()
    limit = float(unit.acc_limit[0])
    origin, direction = rail_axis(unit)
    t = np.arange(1500) * DT_S  # 6 s at 0.3 m/s along the rail
    s = float(unit.home_q[0]) - 0.9 + 0.3 * t
    poses = np.tile(np.eye(4), (len(t), 1, 1))
    poses[:, :3, 3] = origin + (s - unit.config.rail_lead_m)[:, None] * direction
    lo, hi = float(s.min()) - 1.0, float(s[750])  # the TCP leaves the zone half-way
    plain = np.clip(smooth(np.clip(s, lo, hi), cfg.rail_smoothing_s / DT_S), lo, hi)
    plain = rest_at_ends(plain, int(round(3 * cfg.rail_smoothing_s / DT_S)))
    plain_peak = np.abs(np.diff(plain, 2)).max() / DT_S**2
    assert plain_peak > 1.15 * limit
    rail = rail_track(unit, poses, lo, hi, cfg)
    assert np.abs(np.diff(rail, 2)).max() / DT_S**2 <= limit
    assert rail.min() >= lo and rail.max() <= hi
    assert rail[-1] == pytest.approx(hi, abs=1e-12)
    slow = s[0] + 0.05 * np.sin(t)  # a gentle track: the plain smoothing, bit for bit
    poses[:, :3, 3] = origin + (slow - unit.config.rail_lead_m)[:, None] * direction
    target = (poses[:, :3, 3] - origin) @ direction + unit.config.rail_lead_m
    ref = rest_at_ends(np.clip(smooth(np.clip(target, lo, hi), cfg.rail_smoothing_s / DT_S),
                               lo, hi), int(round(3 * cfg.rail_smoothing_s / DT_S)))
    np.testing.assert_array_equal(rail_track(unit, poses, lo, hi, cfg), ref)


def test_a_transit_over_the_jerk_limit_at_its_junction_is_softened(tmp_path):
    """A time-optimal Ruckig transit runs at the jerk limit until it comes to rest; a job
    whose first sample is off by IK noise pushes the 4-sample window across the junction
    1 % over the limit (validation would fail it). soften_transit re-plans that transit
    under a fraction of the jerk limit (same end points, junction within the limit) and
    returns a transit whose junctions are within the limit as the same array."""
    import robots
    from jobs.config import JobConfig
    from jobs.motion import ruckig_transit
    from jobs.phases import IDLE, NO_JOB
    from jobs.unit_plan import ProgramBuilder, junction_jerk, soften_transit

    unit = robots.build_cell(robots.preset_cell(2), tmp_path / "cell").units[0]
    cfg = JobConfig()
    q0 = unit.home_q.copy()
    q1 = q0 + np.array([0.0, 0.3, -0.2, 0.4, 0.1, -0.1, 0.2])
    transit = ruckig_transit(unit, q0, q1, cfg)
    b = ProgramBuilder(unit)
    b.add(q0[None], None, NO_JOB, IDLE, drop_first=False)
    head = np.repeat(q1[None], 6, axis=0)
    assert soften_transit(unit, b, transit, head, cfg, ()) is transit
    limit = unit.acc_limit * cfg.jerk_per_acc
    window = np.diff(np.concatenate([transit[-3:], head[1:2]]), 3, axis=0)[0] / DT_S**3
    j = int(np.argmax(np.abs(window) / limit))
    head[1:, j] += np.sign(window[j]) * (1.01 * limit[j] - abs(window[j])) * DT_S**3
    assert junction_jerk(unit, transit[:1], transit, head, cfg) > 1.005
    soft = soften_transit(unit, b, transit, head, cfg, ())
    assert soft is not transit and len(soft) >= len(transit)
    np.testing.assert_array_equal(soft[[0, -1]], transit[[0, -1]])
    assert junction_jerk(unit, transit[:1], soft, head, cfg) <= 1.001
