"""Shared pytest set-up: fixed hypothesis profile, the test scale switch."""

from __future__ import annotations

import os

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
