"""Errors of the dataset exporter: bad export settings, corrupt or mismatched dataset files.

All derive from :class:`robots.errors.FibreSimError`, so `sim export` prints one clear message
and exits with the error's ``exit_code`` instead of a traceback.
"""

from __future__ import annotations

from robots.errors import ConfigError, InputFileError


class ExportConfigError(ConfigError):
    """An export setting or scenario distribution is invalid (names the field)."""


class DatasetFileError(InputFileError):
    """A dataset file (shard, manifest, per-scenario cache file) is missing or unreadable."""


class CorruptShardError(DatasetFileError):
    """A shard's bytes do not match the sha256 (or size) recorded in the manifest."""


class ScenarioRejected(ExportConfigError):
    """A drawn scenario makes no coordination problem (no course, start or goal in collision).

    The exporter records the draw as rejected and draws the next one; it never reaches the CLI.
    """


class EndpointCollision(ScenarioRejected):
    """The start or goal state of a drawn scenario is in collision at its clearance (so at
    every larger clearance too)."""
