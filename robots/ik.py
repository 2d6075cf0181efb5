"""Inverse kinematics of a layup unit with the rail as the redundant axis.

Redundancy resolution: the rail follows the task. For every TCP pose the carriage is put at
the TCP's position along the rail (plus the unit's optional lead ``rail_lead_m``, clipped to
the travel), so the arm works square to the part, well inside its reach; the 6 arm joints are
then solved exactly. Only if that fails is the rail freed (7-joint solve from there).

Solver: damped least squares (Levenberg-Marquardt) on our own FK and geometric Jacobian,
compiled with numba, seeded from ``q_seed`` (for a trajectory: from the previous step), run to
1e-7 m / 1e-6 rad, far inside the contract's 0.5 mm / 0.5 deg. When the seeded solve does not
converge (a cold start far from the answer) PyBullet's ``calculateInverseKinematics`` (DIRECT
client, visual shapes ignored, null-space form with the joint limits and the seed as rest
pose) provides a new start, which is then refined the same way. Joint limits are respected
throughout (every iterate is clipped into them). A pose that no start reaches raises
:class:`~robots.errors.UnreachableError` naming the unit, the step and the pose.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numba
import numpy as np

from ._kernels import _fk
from .errors import ConfigError, UnreachableError
from .model import UnitModel

POS_TOL_M = 0.5e-3
ROT_TOL_RAD = math.radians(0.5)
_POS_GOAL_M = 1e-7
_ROT_GOAL_RAD = 1e-6


class IKResult(NamedTuple):
    """Trajectory IK: ``q (T, 7)``, errors ``pos_err_m (T,)`` and ``rot_err_rad (T,)``.

    ``restarted_steps (R,) int``: steps the seeded solve could not follow and that were solved
    from a fresh start (PyBullet, home, or with the rail freed); the joint path may jump there.
    """

    q: np.ndarray
    pos_err_m: np.ndarray
    rot_err_rad: np.ndarray
    restarted_steps: np.ndarray


@numba.njit(cache=True)
def _pose_error(target, tcp, err):
    """err[:3] = position error, err[3:] = rotation vector of R_target R_tcp^T (world)."""
    for i in range(3):
        err[i] = target[i, 3] - tcp[i, 3]
    R = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            R[i, j] = target[i, 0] * tcp[j, 0] + target[i, 1] * tcp[j, 1] + target[i, 2] * tcp[j, 2]
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    cos_a = min(1.0, max(-1.0, (tr - 1.0) / 2.0))
    angle = math.acos(cos_a)
    vx, vy, vz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    s = math.sqrt(vx * vx + vy * vy + vz * vz)
    if s > 1e-9:
        f = angle / s
        err[3], err[4], err[5] = vx * f, vy * f, vz * f
    elif cos_a > 0.0:
        err[3], err[4], err[5] = vx / 2.0, vy / 2.0, vz / 2.0
    else:
        # Half-turn: the axis from the diagonal of R = 2 a a^T - I.
        ax = math.sqrt(max(0.0, (R[0, 0] + 1.0) / 2.0))
        ay = math.sqrt(max(0.0, (R[1, 1] + 1.0) / 2.0))
        az = math.sqrt(max(0.0, (R[2, 2] + 1.0) / 2.0))
        if ax >= ay and ax >= az:
            ay = math.copysign(ay, R[0, 1])
            az = math.copysign(az, R[0, 2])
        elif ay >= az:
            ax = math.copysign(ax, R[0, 1])
            az = math.copysign(az, R[1, 2])
        else:
            ax = math.copysign(ax, R[0, 2])
            ay = math.copysign(ay, R[1, 2])
        n = math.sqrt(ax * ax + ay * ay + az * az)
        err[3], err[4], err[5] = math.pi * ax / n, math.pi * ay / n, math.pi * az / n


@numba.njit(cache=True)
def _dls(T_prev, axis, is_prismatic, T_frame_tcp, target, q, lower, upper, free, max_iter,
         pos_goal, rot_goal):
    """Damped least squares in place on ``q (7,)``; returns (pos_err, rot_err, iterations)."""
    n = q.shape[0]
    frames = np.empty((n, 4, 4))
    tcp = np.empty((4, 4))
    err = np.empty(6)
    J = np.zeros((6, n))
    A = np.empty((6, 6))
    dq = np.empty(n)
    pos_err, rot_err = 1e9, 1e9
    it = 0
    for it in range(max_iter + 1):
        _fk(T_prev, axis, is_prismatic, T_frame_tcp, q, frames, tcp)
        _pose_error(target, tcp, err)
        pos_err = math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
        rot_err = math.sqrt(err[3] ** 2 + err[4] ** 2 + err[5] ** 2)
        if (pos_err <= pos_goal and rot_err <= rot_goal) or it == max_iter:
            break
        for k in range(n):
            for r in range(6):
                J[r, k] = 0.0
            if not free[k]:
                continue
            F = frames[k]
            zx = F[0, 0] * axis[k, 0] + F[0, 1] * axis[k, 1] + F[0, 2] * axis[k, 2]
            zy = F[1, 0] * axis[k, 0] + F[1, 1] * axis[k, 1] + F[1, 2] * axis[k, 2]
            zz = F[2, 0] * axis[k, 0] + F[2, 1] * axis[k, 1] + F[2, 2] * axis[k, 2]
            if is_prismatic[k]:
                J[0, k], J[1, k], J[2, k] = zx, zy, zz
            else:
                dx, dy, dz = tcp[0, 3] - F[0, 3], tcp[1, 3] - F[1, 3], tcp[2, 3] - F[2, 3]
                J[0, k] = zy * dz - zz * dy
                J[1, k] = zz * dx - zx * dz
                J[2, k] = zx * dy - zy * dx
                J[3, k], J[4, k], J[5, k] = zx, zy, zz
        e2 = pos_err * pos_err + rot_err * rot_err
        lam2 = 2.5e-3 * min(1.0, e2 / 0.01) + 1e-12
        for r in range(6):
            for c in range(6):
                s = 0.0
                for k in range(n):
                    s += J[r, k] * J[c, k]
                A[r, c] = s
            A[r, r] += lam2
        y = np.linalg.solve(A, err)
        step_max = 0.0
        for k in range(n):
            s = 0.0
            for r in range(6):
                s += J[r, k] * y[r]
            dq[k] = s
            step_max = max(step_max, abs(s))
        scale = 0.4 / step_max if step_max > 0.4 else 1.0
        for k in range(n):
            q[k] = min(upper[k], max(lower[k], q[k] + scale * dq[k]))
    return pos_err, rot_err, it


@numba.njit(cache=True)
def _dls_trajectory(T_prev, axis, is_prismatic, T_frame_tcp, targets, rail_pref, q_seed, lower,
                    upper, max_iter, pos_goal, rot_goal, pos_tol, rot_tol, start, q_out,
                    pos_out, rot_out):
    """Solve steps ``start..`` seeding each from the previous; returns the first failed step
    (or ``len(targets)``). Each step: rail at ``rail_pref``, arm solved (6 joints)."""
    n = q_seed.shape[0]
    free = np.ones(n, dtype=np.bool_)
    free[0] = False
    q = np.empty(n)
    for k in range(n):
        q[k] = q_seed[k]
    for t in range(start, targets.shape[0]):
        q[0] = rail_pref[t]
        pe, re, _ = _dls(T_prev, axis, is_prismatic, T_frame_tcp, targets[t], q, lower, upper,
                         free, max_iter, pos_goal, rot_goal)
        if pe > pos_tol or re > rot_tol:
            return t
        for k in range(n):
            q_out[t, k] = q[k]
        pos_out[t] = pe
        rot_out[t] = re
    return targets.shape[0]


def ik_kernels() -> tuple:
    """The numba dispatchers that :func:`compile_ik_kernels` compiles (their callees are
    compiled into them)."""
    return (_dls, _dls_trajectory)


def compile_ik_kernels(unit: UnitModel) -> None:
    """Compile (or load from numba's disk cache) the IK kernels for exactly the argument
    types :func:`solve_ik_trajectory` passes for ``unit``, solving nothing (zero steps, zero
    iterations), so that a later solve or a forked child starts with them in memory."""
    arrays = _chain_arrays(unit)
    q = unit.home_q.astype(np.float64)
    free = np.ones(unit.dof, dtype=np.bool_)
    _dls(*arrays, np.eye(4), q.copy(), unit.lower, unit.upper, free, 0, _POS_GOAL_M,
         _ROT_GOAL_RAD)
    _dls_trajectory(*arrays, np.empty((0, 4, 4)), np.empty(0), q, unit.lower, unit.upper, 12,
                    _POS_GOAL_M, _ROT_GOAL_RAD, POS_TOL_M, ROT_TOL_RAD, 0,
                    np.empty((0, unit.dof)), np.empty(0), np.empty(0))


def rail_preference(unit: UnitModel, T_world_tcp: np.ndarray) -> np.ndarray:
    """Preferred rail position for each TCP pose ``(T, 4, 4) -> (T,)`` [m].

    The TCP's coordinate along the rail axis plus ``unit.config``'s lead (0 by default), clipped
    to the rail travel: the arm base stays square to the TCP.
    """
    chain = unit.chain
    origin = chain.T_prev_joint[0][:3, 3]
    direction = chain.T_prev_joint[0][:3, :3] @ chain.axis[0]
    s = (T_world_tcp[:, :3, 3] - origin) @ direction
    return np.clip(s + unit.config.rail_lead_m, unit.lower[0], unit.upper[0])


def _chain_arrays(unit: UnitModel):
    c = unit.chain
    if c.tcp_frame != unit.dof - 1:
        raise ConfigError(f"unit {unit.name!r}: the TCP must move with the last joint")
    return (np.ascontiguousarray(c.T_prev_joint), np.ascontiguousarray(c.axis),
            np.ascontiguousarray(c.is_prismatic), np.ascontiguousarray(c.T_frame_tcp))


_PYBULLET_UNITS: dict[str, object] = {}


def _pybullet_unit(unit: UnitModel):
    """One DIRECT PyBullet client per unit URDF per process, loaded on first use."""
    from .engines import load_pybullet

    key = str(unit.urdf_path)
    if key not in _PYBULLET_UNITS:
        _PYBULLET_UNITS[key] = load_pybullet(unit)
    return _PYBULLET_UNITS[key]


def pybullet_ik(unit: UnitModel, T_world_tcp: np.ndarray, q_seed: np.ndarray,
                rail_m: float | None = None, iterations: int = 200) -> np.ndarray:
    """PyBullet's null-space IK for one pose, started at ``q_seed`` (rail locked to ``rail_m``).

    Returns ``q (7,)`` (unrefined: typically millimetres off; see :func:`solve_ik`).
    """
    import pybullet as pb

    pbu = _pybullet_unit(unit)
    q_seed = np.asarray(q_seed, dtype=float)
    pbu.set_q(q_seed)
    lower, upper = unit.lower.copy(), unit.upper.copy()
    if rail_m is not None:
        lower[0] = upper[0] = rail_m
    quat = _quat_xyzw(T_world_tcp[:3, :3])
    sol = pb.calculateInverseKinematics(
        pbu.body, pbu.tcp_index, T_world_tcp[:3, 3].tolist(), quat,
        lowerLimits=lower.tolist(), upperLimits=upper.tolist(),
        jointRanges=(upper - lower + 1e-6).tolist(), restPoses=q_seed.tolist(),
        maxNumIterations=iterations, residualThreshold=1e-6, physicsClientId=pbu.client)
    return np.clip(np.asarray(sol[:unit.dof], dtype=float), unit.lower, unit.upper)


def _quat_xyzw(R: np.ndarray) -> list[float]:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_quat().tolist()


def _describe_pose(T: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():  # gimbal lock only makes the angles non-unique
        warnings.simplefilter("ignore")
        rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)
    return (f"position {np.round(T[:3, 3], 4).tolist()} m, rpy "
            f"{np.round(rpy, 2).tolist()} deg")


def _solve_one(unit, arrays, target, q_start, rail, max_iter):
    """Harder solve of one pose: from the seed, then PyBullet's answer, then home; each start
    first with the rail at ``rail``, then with the rail free. Returns (q, pos_err, rot_err, ok).
    """
    free_arm = np.ones(unit.dof, dtype=np.bool_)
    free_arm[0] = False
    free_all = np.ones(unit.dof, dtype=np.bool_)
    best = None
    starts = (lambda: q_start, lambda: pybullet_ik(unit, target, q_start, rail_m=rail),
              lambda: unit.home_q)
    for start in starts:
        q_start_k = np.array(start(), dtype=float)
        q_start_k[0] = rail
        for free in (free_arm, free_all):
            q = q_start_k.copy()  # each attempt from the start, not from a diverged iterate
            pe, re, _ = _dls(*arrays, target, q, unit.lower, unit.upper, free, max_iter,
                             _POS_GOAL_M, _ROT_GOAL_RAD)
            if pe <= POS_TOL_M and re <= ROT_TOL_RAD:
                return q, pe, re, True
            if best is None or pe + re < best[1] + best[2]:
                best = (q.copy(), pe, re)
    return (*best, False)


def solve_ik(unit: UnitModel, T_world_tcp, q_seed=None, *, rail_m=None,
             max_iter: int = 50) -> np.ndarray:
    """Joint positions that put the TCP at ``T_world_tcp``.

    ``T_world_tcp (4, 4)`` -> ``q (7,)``; ``(T, 4, 4)`` -> ``q (T, 7)``, each step seeded from
    the previous one (the first from ``q_seed``, default ``unit.home_q``). ``rail_m`` (scalar
    or ``(T,)``) overrides the rail position that :func:`rail_preference` would choose. Every
    returned step meets 0.5 mm / 0.5 deg and the joint limits; otherwise
    :class:`UnreachableError` names the step and the pose. :func:`solve_ik_trajectory` also
    returns the residual errors.
    """
    result = solve_ik_trajectory(unit, T_world_tcp, q_seed, rail_m=rail_m, max_iter=max_iter)
    return result.q


def solve_ik_trajectory(unit: UnitModel, T_world_tcp, q_seed=None, *, rail_m=None,
                        max_iter: int = 50) -> IKResult:
    """:func:`solve_ik` returning :class:`IKResult` (``q``, ``pos_err_m``, ``rot_err_rad``),
    shaped ``(7,)`` / scalars for one pose and ``(T, 7)`` / ``(T,)`` for a trajectory."""
    T = np.asarray(T_world_tcp, dtype=np.float64)
    single = T.ndim == 2
    targets = np.ascontiguousarray(T[None] if single else T)
    if targets.ndim != 3 or targets.shape[1:] != (4, 4):
        raise ConfigError(f"unit {unit.name!r}: T_world_tcp must be (4, 4) or (T, 4, 4), got "
                          f"{T.shape}")
    if not np.all(np.isfinite(targets)):
        raise ConfigError(f"unit {unit.name!r}: T_world_tcp contains NaN or inf")
    q_seed = unit.home_q.copy() if q_seed is None else np.array(q_seed, dtype=np.float64)
    if q_seed.shape != (unit.dof,):
        raise ConfigError(f"unit {unit.name!r}: q_seed must be ({unit.dof},), got {q_seed.shape}")
    q_seed = np.clip(q_seed, unit.lower, unit.upper)
    n = len(targets)
    if rail_m is None:
        rail = rail_preference(unit, targets)
    else:
        rail = np.clip(np.broadcast_to(np.asarray(rail_m, dtype=float), (n,)), unit.lower[0],
                       unit.upper[0]).copy()
    arrays = _chain_arrays(unit)
    q_out = np.empty((n, unit.dof))
    pos_out = np.empty(n)
    rot_out = np.empty(n)
    start, q_prev = 0, q_seed
    restarted = []
    while start < n:
        stop = _dls_trajectory(*arrays, targets, rail, q_prev, unit.lower, unit.upper, 12,
                               _POS_GOAL_M, _ROT_GOAL_RAD, POS_TOL_M, ROT_TOL_RAD, start, q_out,
                               pos_out, rot_out)
        if stop == n:
            break
        # The quick seeded solve failed at step ``stop``: try harder there.
        q_prev = q_out[stop - 1] if stop > 0 else q_seed
        q, pe, re, ok = _solve_one(unit, arrays, targets[stop], q_prev, rail[stop], max_iter)
        if not ok:
            step = "" if single else f" at step {stop} of {n}"
            raise UnreachableError(
                f"unit {unit.name!r}: TCP pose {_describe_pose(targets[stop])}{step} is not "
                f"reachable within {POS_TOL_M * 1e3:.1f} mm / {math.degrees(ROT_TOL_RAD):.1f} "
                f"deg and the joint limits (best: {pe * 1e3:.2f} mm, {math.degrees(re):.2f} "
                f"deg); move the part closer to the rail or change the orientation")
        q_out[stop], pos_out[stop], rot_out[stop] = q, pe, re
        restarted.append(stop)
        q_prev, start = q, stop + 1
    restarted_steps = np.array(restarted, dtype=np.int64)
    if single:
        return IKResult(q_out[0], float(pos_out[0]), float(rot_out[0]), restarted_steps)
    return IKResult(q_out, pos_out, rot_out, restarted_steps)
