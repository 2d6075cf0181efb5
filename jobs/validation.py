"""Validation of a program against its unit: limits, FK, self and static collisions."""

from __future__ import annotations

import math

import numpy as np

from .config import JobConfig
from .errors import (
    JointAccelerationError,
    JointJerkError,
    JointJumpError,
    JointLimitError,
    JointVelocityError,
    ProgramError,
    StaticCollisionError,
    UnreachableCourseError,
)
from .frames import rotation_angle
from .obstacles import CONTACT_LINKS, collision_bodies
from .parts import Part
from .phases import IDLE, PHASES, TRANSIT
from .program import Program
from .timing import DT_S

# Numerical slack of the step checks: the limits are physical, the samples exact.
_LIMIT_TOL = 1e-6
_IK_POS_TOL_M = 0.5e-3
_IK_ROT_TOL_RAD = math.radians(0.5)


def validate_program(unit, program: Program, cell_model=None, part: Part | None = None,
                     config: JobConfig | None = None) -> None:
    """Raise the first problem of ``program`` for ``unit`` (robot, job and step named).

    Checks: finite values, joint limits, joint jumps (> 5x the velocity limit in one step),
    velocity, acceleration and jerk between steps (finite differences over 2, 3 and 4
    samples; the jerk limit is ``config.jerk_per_acc`` x the acceleration limit), FK of
    ``q`` against ``T_world_tcp`` (0.5 mm / 0.5 deg) and, given ``cell_model``,
    self-collision and collision with the static cell and ``part`` (the roller may touch the
    part and the mould while in contact).
    """
    from robots.kinematics import fk_tcp

    cfg = JobConfig() if config is None else config
    q = program.q
    robot = unit.name

    def job_at(step):
        return int(program.job_id[min(max(step, 0), len(q) - 1)])

    if not np.all(np.isfinite(q)):
        step = int(np.argwhere(~np.isfinite(q))[0, 0])
        raise ProgramError("joint positions contain NaN/inf", robot=robot, job=job_at(step),
                           step=step)
    low = q < unit.lower - _LIMIT_TOL
    high = q > unit.upper + _LIMIT_TOL
    if low.any() or high.any():
        step, j = np.argwhere(low | high)[0]
        raise JointLimitError(
            f"joint {unit.joint_names[j]} = {q[step, j]:.4f} outside "
            f"[{unit.lower[j]:.4f}, {unit.upper[j]:.4f}]", robot=robot, job=job_at(step),
            step=int(step))
    if len(q) > 1:
        v = np.diff(q, axis=0) / DT_S
        ratio = np.abs(v) / unit.vel_limit
        if ratio.max() > 5.0:
            step, j = np.argwhere(ratio > 5.0)[0]
            raise JointJumpError(
                f"joint {unit.joint_names[j]} jumps by {q[step + 1, j] - q[step, j]:+.4f} in one "
                f"4 ms step (an IK branch flip?)", robot=robot, job=job_at(step + 1),
                step=int(step + 1))
        if ratio.max() > 1.0 + _LIMIT_TOL:
            step, j = np.argwhere(ratio > 1.0 + _LIMIT_TOL)[0]
            raise JointVelocityError(
                f"joint {unit.joint_names[j]} velocity {v[step, j]:+.3f} exceeds its limit "
                f"{unit.vel_limit[j]:.3f}", robot=robot, job=job_at(step + 1),
                step=int(step + 1))
    if len(q) > 2:
        a = np.diff(q, 2, axis=0) / DT_S**2
        ratio = np.abs(a) / unit.acc_limit
        if ratio.max() > 1.0 + 1e-3:
            step, j = np.argwhere(ratio > 1.0 + 1e-3)[0]
            raise JointAccelerationError(
                f"joint {unit.joint_names[j]} acceleration {a[step, j]:+.2f} exceeds its limit "
                f"{unit.acc_limit[j]:.2f}", robot=robot, job=job_at(step + 2),
                step=int(step + 2))
    if len(q) > 3:
        jerk_limit = unit.acc_limit * cfg.jerk_per_acc
        jerk = np.diff(q, 3, axis=0) / DT_S**3
        ratio = np.abs(jerk) / jerk_limit
        if ratio.max() > 1.0 + 1e-3:
            step, j = np.argwhere(ratio > 1.0 + 1e-3)[0]
            raise JointJerkError(
                f"joint {unit.joint_names[j]} jerk {jerk[step, j]:+.1f} exceeds its limit "
                f"{jerk_limit[j]:.1f} (acceleration limit x jerk_per_acc "
                f"{cfg.jerk_per_acc:g}); soften the S-curve ramps (JobConfig "
                f"layup_jerk_mps3 / approach_jerk_mps3 / lin_jerk_mps3)", robot=robot,
                job=job_at(step + 3), step=int(step + 3))
    T_fk = fk_tcp(unit, q)
    pos_err = np.linalg.norm(T_fk[:, :3, 3] - program.T_world_tcp[:, :3, 3], axis=1)
    rot_err = rotation_angle(T_fk[:, :3, :3], program.T_world_tcp[:, :3, :3])
    bad = (pos_err > _IK_POS_TOL_M) | (rot_err > _IK_ROT_TOL_RAD)
    if bad.any():
        step = int(np.flatnonzero(bad)[0])
        raise UnreachableCourseError(
            f"FK of q misses the planned TCP pose by {pos_err[step] * 1e3:.2f} mm / "
            f"{math.degrees(rot_err[step]):.2f} deg", robot=robot, job=job_at(step), step=step)
    if cell_model is None or not cfg.check_collisions:
        return
    from .collide import first_collision

    if part is None:
        bodies = tuple(cell_model.static_bodies)
    else:
        bodies = collision_bodies(cell_model, part)
    contact = program.phase != TRANSIT
    contact &= program.phase != IDLE
    # transits every stride-th step, the slow contact phases (1.2 mm per step) every 4th
    # stride, plus both ends of every phase run
    change = np.flatnonzero(np.diff(program.phase) != 0)
    every = np.arange(0, len(q), cfg.collision_stride)
    slow = contact[every] & (every % (4 * cfg.collision_stride) != 0)
    steps = np.unique(np.r_[every[~slow], change, change + 1, len(q) - 1])
    contact_bodies = frozenset(b.name for b in bodies if b.name.startswith("part:")
                               or b.name == "mould")
    hit = first_collision(unit, q, bodies, steps=steps, contact=contact,
                          contact_links=CONTACT_LINKS, contact_bodies=contact_bodies,
                          clearance_m=cfg.clearance_m)
    if hit is not None:
        raise StaticCollisionError(
            f"{hit.mesh_a} hits {hit.mesh_b} during {PHASES[program.phase[hit.step]]}",
            robot=robot, job=job_at(hit.step), step=hit.step)
