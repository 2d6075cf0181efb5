"""Speed profiles along a path, sampled every ``dt_s`` (4 ms): layup, approach and retract.

A move of ``length_m`` starts and ends at rest and cruises at ``speed_mps``. Its ramps are
raised-cosine velocity blends (continuous acceleration, peak ``accel_mps2``), so the head
never sees an acceleration step. The sampled profile ends exactly at ``length_m`` on a
sample: the continuous profile of duration ``T`` is stretched to ``ceil(T / dt) * dt``, which
lowers the cruise speed by less than ``dt / T`` (under 0.2 % for a 2 s course).
"""

from __future__ import annotations

import numpy as np

from robots.clock import DT_S
from robots.errors import ConfigError


def _check(name: str, value: float, lo: float, hi: float) -> None:
    if not (np.isfinite(value) and lo < value <= hi):
        raise ConfigError(f"speed profile: {name} = {value} must be in ({lo}, {hi}]")


def profile_duration_s(length_m: float, speed_mps: float, accel_mps2: float) -> float:
    """Duration in seconds of the continuous (unsampled) profile."""
    if length_m <= 0:
        return 0.0
    ramp_t = np.pi * speed_mps / (2.0 * accel_mps2)
    ramp_d = speed_mps * ramp_t / 2.0
    if 2.0 * ramp_d <= length_m:
        return 2.0 * ramp_t + (length_m - 2.0 * ramp_d) / speed_mps
    v = np.sqrt(2.0 * accel_mps2 * length_m / np.pi)  # never reaches the cruise speed
    return 2.0 * (np.pi * v / (2.0 * accel_mps2))


def _position(t: np.ndarray, length_m: float, v: float, ramp_t: float) -> np.ndarray:
    """Arc length at times ``t`` of a raised-cosine ramp / cruise / ramp profile."""
    total = 2.0 * ramp_t + (length_m - v * ramp_t) / v
    s = np.empty_like(t)
    up = t < ramp_t
    down = t > total - ramp_t
    mid = ~(up | down)
    w = np.pi / ramp_t
    tu = t[up]
    s[up] = 0.5 * v * (tu - np.sin(w * tu) / w)
    s[mid] = 0.5 * v * ramp_t + v * (t[mid] - ramp_t)
    td = total - t[down]
    s[down] = length_m - 0.5 * v * (td - np.sin(w * td) / w)
    return s


def speed_profile(
    length_m: float,
    speed_mps: float = 0.3,
    accel_mps2: float = 1.0,
    dt_s: float = DT_S,
) -> np.ndarray:
    """Arc lengths ``s (N,)`` in metres at times ``0, dt, ..., (N - 1) dt``.

    ``s[0] = 0`` and ``s[-1] = length_m`` exactly; the head is at rest at both ends.
    A zero length gives ``[0.0]``.
    """
    _check("speed_mps", speed_mps, 0.0, 10.0)
    _check("accel_mps2", accel_mps2, 0.0, 100.0)
    _check("dt_s", dt_s, 0.0, 1.0)
    if not np.isfinite(length_m) or length_m < 0:
        raise ConfigError(f"speed profile: length_m = {length_m} must be >= 0")
    if length_m == 0:
        return np.zeros(1)
    ramp_t = np.pi * speed_mps / (2.0 * accel_mps2)
    v = speed_mps
    if speed_mps * ramp_t > length_m:  # short move: a pure ramp up and down
        v = np.sqrt(2.0 * accel_mps2 * length_m / np.pi)
        ramp_t = np.pi * v / (2.0 * accel_mps2)
    total = 2.0 * ramp_t + (length_m - v * ramp_t) / v
    n_steps = max(1, int(np.ceil(total / dt_s - 1e-9)))
    t = np.arange(n_steps + 1) * dt_s * (total / (n_steps * dt_s))
    s = _position(t, length_m, v, ramp_t)
    s[0], s[-1] = 0.0, length_m
    return np.clip(s, 0.0, length_m)


def layup_time_s(length_m: float, speed_mps: float = 0.3, accel_mps2: float = 1.0,
                 dt_s: float = DT_S) -> float:
    """Sampled duration in seconds of :func:`speed_profile` (a multiple of ``dt_s``)."""
    return (len(speed_profile(length_m, speed_mps, accel_mps2, dt_s)) - 1) * dt_s
