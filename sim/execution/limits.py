"""Joint limits of a unit for executed motion, standstill masks and limit fractions.

The jerk limit is the one ``jobs`` plans transits with: ``JobConfig.jerk_per_acc`` x the
acceleration limit. Limit fractions are measured the way a controller would see the motion:
finite differences of the 4 ms samples (backward differences: velocity over one step,
acceleration over two, jerk over three).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

DT_S = 0.004


class JointLimits(NamedTuple):
    """Per-joint limits, each ``(7,)`` in ``[rail, j1..j6]`` order: m/s | rad/s, /s^2, /s^3."""

    vel: np.ndarray
    acc: np.ndarray
    jerk: np.ndarray

    def to_json(self) -> dict:
        return {"vel": self.vel.tolist(), "acc": self.acc.tolist(), "jerk": self.jerk.tolist()}


def unit_limits(unit, jerk_per_acc: float) -> JointLimits:
    """The unit's velocity and acceleration limits and the transit jerk limit."""
    acc = np.asarray(unit.acc_limit, dtype=np.float64)
    return JointLimits(np.asarray(unit.vel_limit, dtype=np.float64), acc,
                       acc * float(jerk_per_acc))


def derivatives(q: np.ndarray, dt_s: float = DT_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Finite-difference velocity ``(T-1, 7)``, acceleration ``(T-2, 7)``, jerk ``(T-3, 7)``."""
    q = np.asarray(q, dtype=np.float64)
    v = np.diff(q, axis=0) / dt_s
    a = np.diff(v, axis=0) / dt_s
    j = np.diff(a, axis=0) / dt_s
    return v, a, j


def limit_fractions(q: np.ndarray, limits: JointLimits, dt_s: float = DT_S) -> dict:
    """Largest ``|velocity|``, ``|acceleration|``, ``|jerk|`` as a fraction of each joint's
    limit (the max over joints and samples), with the joint and sample where it occurs."""
    out = {}
    for name, d, lim in zip(("vel", "acc", "jerk"), derivatives(q, dt_s), limits, strict=True):
        if len(d) == 0:
            out[name] = {"fraction": 0.0, "joint": 0, "step": 0}
            continue
        frac = np.abs(d) / lim[None, :]
        s, jnt = np.unravel_index(int(np.argmax(frac)), frac.shape)
        out[name] = {"fraction": float(frac[s, jnt]), "joint": int(jnt), "step": int(s)}
    return out


def moving_mask(q: np.ndarray, limits: JointLimits, dt_s: float = DT_S) -> np.ndarray:
    """``bool (T,)``: True where the program is in motion at a step, so that a pause there
    would need a brake and a restart. A step counts as standstill when the robot arrives and
    leaves it slowly enough to stop on it within one 4 ms tick inside the jerk limit
    (every joint's speed on both adjacent steps <= half of jerk x dt^2)."""
    q = np.asarray(q, dtype=np.float64)
    n = len(q)
    if n < 2:
        return np.zeros(n, dtype=np.bool_)
    speed = np.abs(np.diff(q, axis=0)) / dt_s  # (T-1, 7)
    fast = (speed > 0.5 * limits.jerk[None, :] * dt_s * dt_s).any(axis=1)
    out = np.zeros(n, dtype=np.bool_)
    out[:-1] |= fast
    out[1:] |= fast
    return out
