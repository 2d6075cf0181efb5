"""Errors of the learning side: bad configs, bad matrix datasets, unreadable policy files."""

from __future__ import annotations

from robots.errors import ConfigError, InputFileError


class RLConfigError(ConfigError):
    """A training or environment option is invalid (names the option and the allowed values)."""


class MatrixDatasetError(InputFileError):
    """A matrix dataset (sequence, ``.npz`` or folder of ``.npy``) cannot be used."""


class PolicyFileError(InputFileError):
    """A policy or checkpoint file is missing, corrupt, or of another format or version."""
