"""Errors raised by ``jobs``: every message names the robot, job (course) and step it is about.

All derive from :class:`robots.errors.FibreSimError`, so the CLI prints them without a
traceback. Validation errors keep the location as attributes (``robot``, ``job``, ``step``)
for callers that want to react programmatically.
"""

from __future__ import annotations

from robots.errors import ConfigError, FibreSimError, InputFileError, UnreachableError


class JobError(FibreSimError):
    """Base of the errors about parts, plies, courses and programs."""


class PartError(ConfigError):
    """A part specification is invalid (unknown name, bad dimensions, bad orientation)."""


class PartFileError(InputFileError):
    """A user part mesh file is missing, unreadable, empty or of an unsupported kind."""


class CourseError(JobError):
    """A ply produces no usable course on the part (band too wide, part too small...)."""


class ProgramError(JobError):
    """A robot program is invalid; the message names robot, job and step.

    ``robot`` is the unit name, ``job`` the course id (or -1 for moves that belong to no
    course), ``step`` the 4 ms step index in the robot's program (or -1 if not known yet).
    """

    def __init__(self, message: str, *, robot: str = "?", job: int = -1, step: int = -1):
        where = f"robot {robot!r}, job {job}, step {step}"
        super().__init__(f"{where}: {message}")
        self.robot = robot
        self.job = job
        self.step = step


class UnreachableCourseError(ProgramError, UnreachableError):
    """A course (or its approach / retract pose) is out of reach of the robot it was given."""


class JointLimitError(ProgramError):
    """A joint position leaves the joint's [lower, upper] range."""


class JointVelocityError(ProgramError):
    """The joint velocity between two 4 ms steps exceeds the unit's limit."""


class JointAccelerationError(ProgramError):
    """The joint acceleration over three 4 ms steps exceeds the unit's limit."""


class JointJerkError(ProgramError):
    """The joint jerk over four 4 ms steps exceeds the unit's jerk limit (the acceleration
    limit x ``JobConfig.jerk_per_acc``)."""


class JointJumpError(ProgramError):
    """A joint jumps between two steps (an IK branch flip), far beyond its velocity limit."""


class StaticCollisionError(ProgramError):
    """The robot hits itself or the static cell (rail, mould, part away from the roller)."""
