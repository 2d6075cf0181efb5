"""Shared pytest set-up: fixed hypothesis profile, the test scale switch."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("ci")

# "small" (default, CI) or "full": tests marked slow size themselves by this.
TEST_SCALE = os.environ.get("SIM_TEST_SCALE", "small")
if TEST_SCALE not in ("small", "full"):
    raise pytest.UsageError(f"SIM_TEST_SCALE={TEST_SCALE!r}: choose small (default) or full")


@pytest.fixture
def scale():
    """``scale(small, full)``: the size a ``slow``-marked test runs at (``SIM_TEST_SCALE``)."""
    return lambda small, full: full if TEST_SCALE == "full" else small
