"""Errors of the collision core (all derive from the project's :class:`FibreSimError`)."""

from __future__ import annotations

from robots.errors import ConfigError, InputFileError


class CollisionInputError(ConfigError):
    """Geometry or pose arrays handed to the collision core have the wrong shape or values."""


class CheckpointError(InputFileError):
    """A tile checkpoint does not belong to these inputs or is corrupt."""


class TensorTooLargeError(ConfigError):
    """A dense n-robot collision tensor would need more memory than allowed."""


class BetweenStepsWarning(UserWarning):
    """The clearance is smaller than the two robots' combined motion in one step."""
