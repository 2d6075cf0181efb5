"""How jobs are planned: :class:`JobConfig` (speeds, ramps, selection, order, ends)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from robots.errors import ConfigError

ASSIGNMENTS = ("zones", "balanced", "optimised")
ORDERS = ("outside_in", "inside_out", "shuffle", "optimised")
PLANNING_FIELDS = ("plan_budget_s", "plan_evaluations")  # the job-level search's options
ENDS = ("park", "home", "stay")
STARTS = ("first_course", "home")


@dataclass(frozen=True)
class JobConfig:
    """How jobs are planned (speeds in m/s, accelerations in m/s^2, lengths in m).

    ``plies``: indices into the ply book that are laid (in order). ``courses_per_unit``:
    courses per unit when not ``full_ply`` (None: all), taken every ``course_stride``
    courses from the zone boundary. ``assignment``: ``zones`` | ``balanced`` |
    ``optimised``; ``order``: ``outside_in`` | ``inside_out`` | ``shuffle`` | ``optimised``
    (``optimised``: the job-level planner of ``sim.planning`` chooses the order, and with
    ``assignment=optimised`` also which unit lays each course, within ``plan_budget_s``
    seconds or ``plan_evaluations`` candidate plans, every course cut to
    ``plan_course_length_m`` if given, for quick small instances; ``sim generate`` runs it,
    not :func:`jobs.plan_programs`). ``start``: ``first_course`` (the program
    starts at the first approach point) | ``home``; ``end``: ``park`` (back off
    ``park_lift_m``, then run the carriage ``park_shift_m`` away from the zone boundary;
    ``park_shift_m=None``, the default: to the outer end of its rail travel, out of the
    neighbours' way, see :func:`jobs.clearance_conflicts`) |
    ``home`` | ``stay``.
    ``rail_keepout_m``: gap kept between the carriages of one rail (each stays on its side
    of the zone boundary; None: the carriage follows the head). ``keepout_fallback``: if a
    rail's units cannot lay their courses that way (reach, IK branch, self-collision), plan
    that rail with carriages following the heads (they then take turns in the middle).
    ``max_tilt_deg``: courses are cut to where the surface normal is within this angle of
    the part's layup direction (its frame's z; the side the units face), and at the zone
    boundaries. ``accel_mps2`` (layup ramps) stays below the rail's 1 m/s^2 so the carriage
    can follow spanwise courses.
    ``layup_jerk_mps3``, ``approach_jerk_mps3``, ``lin_jerk_mps3``: jerk of the S-curve
    ramps [m/s^3] of the layup, the approach / retract / lifts and the LIN moves (lowered
    per job where a joint would exceed its jerk limit).
    ``jerk_per_acc``: joint jerk limit = acc limit x this [1/s] (transits, validation);
    ``transit_vel_scale`` / ``transit_acc_scale`` use a fraction of the unit's limits.
    ``collision_stride``: static and self collisions are checked every this many steps (and
    at both ends of each phase) with ``clearance_m``.
    """

    speed_mps: float = 0.3
    accel_mps2: float = 0.8
    approach_height_m: float = 0.03
    approach_speed_mps: float = 0.25
    approach_accel_mps2: float = 1.5
    layup_jerk_mps3: float = 5.0
    approach_jerk_mps3: float = 18.0
    lin_jerk_mps3: float = 6.0
    plies: tuple[int, ...] = (0,)
    courses_per_unit: int | None = 2
    course_stride: int = 2
    boundary_margin_m: float = 0.0
    boundary_gap_m: float = 0.0
    full_ply: bool = False
    assignment: str = "zones"
    order: str = "outside_in"
    start: str = "first_course"
    end: str = "park"
    park_shift_m: float | None = None
    park_lift_m: float = 0.1
    rail_keepout_m: float | None = 0.05
    keepout_fallback: bool = True
    rail_smoothing_s: float = 0.1
    transit_vel_scale: float = 1.0
    transit_acc_scale: float = 1.0
    jerk_per_acc: float = 10.0
    lin_speed_mps: float = 0.6
    lin_accel_mps2: float = 1.0
    min_course_length_m: float = 0.1
    max_tilt_deg: float = 60.0
    course_step_m: float = 0.005
    validate: bool = True
    check_collisions: bool = True
    collision_stride: int = 5
    clearance_m: float = 0.0
    plan_budget_s: float = 300.0
    plan_evaluations: int | None = None
    plan_course_length_m: float | None = None

    def __post_init__(self):
        def bad(field_name, why):
            raise ConfigError(f"JobConfig.{field_name} = {getattr(self, field_name)!r}: {why}")

        for name in ("speed_mps", "accel_mps2", "approach_height_m", "approach_speed_mps",
                     "approach_accel_mps2", "jerk_per_acc", "course_step_m",
                     "layup_jerk_mps3", "approach_jerk_mps3", "lin_jerk_mps3"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "must be a positive number")
        if self.speed_mps > 2.0:
            bad("speed_mps", "layup speeds above 2 m/s are not plausible")
        for name in ("transit_vel_scale", "transit_acc_scale"):
            if not 0 < getattr(self, name) <= 1:
                bad(name, "must be in (0, 1]")
        if self.assignment not in ASSIGNMENTS:
            bad("assignment", f"use one of {ASSIGNMENTS}")
        if self.order not in ORDERS:
            bad("order", f"use one of {ORDERS}")
        if self.assignment == "optimised" and self.order != "optimised":
            bad("assignment", "an optimised assignment comes with its optimised order: add "
                "--job order=optimised")
        if not (isinstance(self.plan_budget_s, (int, float)) and self.plan_budget_s > 0):
            bad("plan_budget_s", "must be a positive number of seconds")
        if self.plan_evaluations is not None and self.plan_evaluations < 1:
            bad("plan_evaluations", "must be None or >= 1")
        if self.plan_course_length_m is not None and not self.plan_course_length_m > 0:
            bad("plan_course_length_m", "must be None or > 0 m")
        if self.end not in ENDS:
            bad("end", f"use one of {ENDS}")
        if self.start not in STARTS:
            bad("start", f"use one of {STARTS}")
        if not self.plies or any(int(p) != p or p < 0 for p in self.plies):
            bad("plies", "must be a non-empty tuple of ply indices")
        object.__setattr__(self, "plies", tuple(int(p) for p in self.plies))
        if self.courses_per_unit is not None and self.courses_per_unit < 1:
            bad("courses_per_unit", "must be >= 1 or None")
        if self.course_stride < 1:
            bad("course_stride", "must be >= 1")
        if self.collision_stride < 1:
            bad("collision_stride", "must be >= 1")
        if self.park_shift_m is not None and not self.park_shift_m >= 0:
            bad("park_shift_m", "must be None (to the end of the rail travel) or >= 0")
        for name in ("clearance_m", "max_tilt_deg", "rail_smoothing_s"):
            if not getattr(self, name) >= 0:
                bad(name, "must be >= 0")
        if self.rail_keepout_m is not None and not self.rail_keepout_m >= 0:
            bad("rail_keepout_m", "must be None (the carriage follows the head) or >= 0")

    def to_dict(self) -> dict:
        """Plain-JSON form (for manifests)."""
        d = asdict(self)
        d["plies"] = list(self.plies)
        return d

    @classmethod
    def from_dict(cls, data: dict) -> JobConfig:
        """Inverse of :meth:`to_dict`; unknown keys are a :class:`ConfigError`."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"JobConfig: unknown field(s) {unknown}; known: {sorted(known)}")
        values = dict(data)
        if "plies" in values:
            values["plies"] = tuple(values["plies"])
        return cls(**values)
