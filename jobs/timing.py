"""Speed profiles along a path, sampled every ``dt_s`` (4 ms): layup, approach and retract.

A move of ``length_m`` starts and ends at rest and cruises at ``speed_mps``. Its ramps are
jerk-limited S-curves (the classic seven-segment profile: jerk ``+j, 0, -j`` up to the
cruise speed and ``-j, 0, +j`` down to rest, with acceleration at most ``accel_mps2`` and
jerk at most ``jerk_mps3``). Position, velocity and acceleration are continuous, and the
head is at rest with zero acceleration at both ends, so moves joined end to end stay
acceleration-continuous. Finite differences of the samples (velocity over one step,
acceleration over two, jerk over three) are averages of the continuous derivatives, so they
stay within the same limits.

The sampled profile ends exactly at ``length_m`` on a sample: the continuous profile of
duration ``T`` is stretched to ``ceil(T / dt) * dt``, which lowers the cruise speed by less
than ``dt / T`` (under 0.2 % for a 2 s course) and the acceleration and jerk further.
A move too short to reach the cruise speed peaks at the highest speed it can reach.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from robots.clock import DT_S
from robots.errors import ConfigError

JERK_PER_ACC = 10.0  # default jerk limit over acceleration limit [1/s]: JobConfig.jerk_per_acc


def _check(name: str, value: float, lo: float, hi: float) -> None:
    if not (np.isfinite(value) and lo < value <= hi):
        raise ConfigError(f"speed profile: {name} = {value} must be in ({lo}, {hi}]")


class SCurve(NamedTuple):
    """A rest-to-rest seven-segment profile: jerk-phase ``t_j``, constant-acceleration
    ``t_a`` and cruise ``t_v`` durations [s], the peak speed [m/s] and acceleration [m/s^2]
    it reaches, and the jerk [m/s^3]."""

    t_j: float
    t_a: float
    t_v: float
    v_peak: float
    a_peak: float
    jerk: float

    @property
    def duration_s(self) -> float:
        return 4.0 * self.t_j + 2.0 * self.t_a + self.t_v


def s_curve(length_m: float, speed_mps: float, accel_mps2: float, jerk_mps3: float) -> SCurve:
    """The time-optimal rest-to-rest S-curve over ``length_m`` within the three limits."""
    v, a, j = float(speed_mps), float(accel_mps2), float(jerk_mps3)
    if length_m <= 0:
        return SCurve(0.0, 0.0, 0.0, 0.0, 0.0, j)

    def ramp(vp: float) -> tuple[float, float, float]:
        """Jerk time, constant-acceleration time and peak acceleration of a ramp 0 -> vp."""
        if vp * j >= a * a:
            return a / j, vp / a - a / j, a
        tj = math.sqrt(vp / j)
        return tj, 0.0, j * tj

    tj, ta, ap = ramp(v)
    ramp_d = v * (2.0 * tj + ta)  # both ramps together: each covers v * T_ramp / 2
    if ramp_d <= length_m:
        return SCurve(tj, ta, (length_m - ramp_d) / v, v, ap, j)
    # the move never reaches the cruise speed: the peak speed whose two ramps cover it
    vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * length_m / a))
    if vp * j < a * a:  # the acceleration limit is not reached either
        vp = (0.5 * length_m * math.sqrt(j)) ** (2.0 / 3.0)
    tj, ta, ap = ramp(vp)
    return SCurve(tj, ta, 0.0, vp, ap, j)


def _first_half(t: np.ndarray, c: SCurve) -> np.ndarray:
    """Arc length at times ``t`` (``0 <= t <= T / 2``) of the profile ``c``."""
    durations = np.array([c.t_j, c.t_a, c.t_j, 0.5 * c.t_v])
    jerks = np.array([c.jerk, 0.0, -c.jerk, 0.0])
    starts = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    s0 = np.zeros(4)
    v0 = np.zeros(4)
    a0 = np.zeros(4)
    for k in range(3):  # the state at the start of each segment, segment by segment
        d, jk = durations[k], jerks[k]
        s0[k + 1] = s0[k] + v0[k] * d + a0[k] * d * d / 2.0 + jk * d**3 / 6.0
        v0[k + 1] = v0[k] + a0[k] * d + jk * d * d / 2.0
        a0[k + 1] = a0[k] + jk * d
    seg = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, 3)
    tau = t - starts[seg]
    return s0[seg] + v0[seg] * tau + a0[seg] * tau**2 / 2.0 + jerks[seg] * tau**3 / 6.0


def profile_duration_s(length_m: float, speed_mps: float, accel_mps2: float,
                       jerk_mps3: float | None = None) -> float:
    """Duration in seconds of the continuous (unsampled) profile."""
    jerk = accel_mps2 * JERK_PER_ACC if jerk_mps3 is None else jerk_mps3
    return s_curve(length_m, speed_mps, accel_mps2, jerk).duration_s


def speed_profile(
    length_m: float,
    speed_mps: float = 0.3,
    accel_mps2: float = 1.0,
    dt_s: float = DT_S,
    jerk_mps3: float | None = None,
) -> np.ndarray:
    """Arc lengths ``s (N,)`` in metres at times ``0, dt, ..., (N - 1) dt``.

    ``jerk_mps3`` defaults to ``accel_mps2 x JERK_PER_ACC``. ``s[0] = 0`` and
    ``s[-1] = length_m`` exactly; the head is at rest (zero acceleration) at both ends.
    A zero length gives ``[0.0]``.
    """
    _check("speed_mps", speed_mps, 0.0, 10.0)
    _check("accel_mps2", accel_mps2, 0.0, 100.0)
    jerk = accel_mps2 * JERK_PER_ACC if jerk_mps3 is None else float(jerk_mps3)
    _check("jerk_mps3", jerk, 0.0, 1e4)
    _check("dt_s", dt_s, 0.0, 1.0)
    if not np.isfinite(length_m) or length_m < 0:
        raise ConfigError(f"speed profile: length_m = {length_m} must be >= 0")
    if length_m == 0:
        return np.zeros(1)
    c = s_curve(length_m, speed_mps, accel_mps2, jerk)
    total = c.duration_s
    n_steps = max(1, int(np.ceil(total / dt_s - 1e-9)))
    t = np.arange(n_steps + 1) * (total / n_steps)
    # the profile is symmetric: the second half mirrors the first, so the end is exact
    half = t <= 0.5 * total
    s = np.empty_like(t)
    s[half] = _first_half(t[half], c)
    s[~half] = length_m - _first_half(total - t[~half], c)
    s[0], s[-1] = 0.0, length_m
    return np.clip(s, 0.0, length_m)


def layup_time_s(length_m: float, speed_mps: float = 0.3, accel_mps2: float = 1.0,
                 dt_s: float = DT_S, jerk_mps3: float | None = None) -> float:
    """Sampled duration in seconds of :func:`speed_profile` (a multiple of ``dt_s``)."""
    return (len(speed_profile(length_m, speed_mps, accel_mps2, dt_s, jerk_mps3)) - 1) * dt_s
