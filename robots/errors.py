"""The project's one error hierarchy.

Every error the project raises on bad input derives from :class:`FibreSimError`. The message
names what was wrong and where (robot, job, step, file) and, where it helps, what to do. The
CLI prints the message and exits with the error's ``exit_code`` instead of a traceback.

It lives in ``robots`` because that package sits at the start of the data flow
(robots -> jobs -> sim -> scheduler) and imports nothing of ours, so every other package may
import it without an arrow pointing backwards.
"""

from __future__ import annotations


class FibreSimError(Exception):
    """Base of every error this project raises on purpose. ``exit_code`` is the CLI status."""

    exit_code: int = 2


class ConfigError(FibreSimError):
    """A configuration value or file is invalid (names the field and the file)."""


class InputFileError(FibreSimError):
    """A file handed to us is missing, corrupt, of the wrong kind or escapes the run directory."""


class RobotModelError(FibreSimError):
    """A robot description (URDF, mesh, joint layout) cannot be loaded or is inconsistent."""


class UnreachableError(FibreSimError):
    """A TCP pose cannot be reached within the IK tolerances and joint limits."""
