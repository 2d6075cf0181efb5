"""Scenario distributions: seeded, index-independent draws, hashes that dedup, clear errors."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sim.export.errors import ExportConfigError
from sim.export.scenarios import (
    ScenarioDistribution,
    draw_scenario,
    load_distribution,
    scenario_hash,
    unique_scenarios,
)


@given(seed=st.integers(0, 2**31 - 1), index=st.integers(0, 10_000))
def test_draws_are_seeded_and_within_bounds(seed, index):
    """A draw is a pure function of (seed, index) and respects every bound of the distribution."""
    d = ScenarioDistribution(parts=("coupon", "wingcover"), clearance_m=(0.01, 0.02),
                             layup_speed_m_s=(0.1, 0.2), rail_inset_m=(-0.1, 0.1),
                             plies=(1, 3))
    s = draw_scenario(d, seed, index)
    assert s == draw_scenario(d, seed, index)
    assert s.part in d.parts and set(s.arm_models) <= set(d.arm_models)
    assert 1 <= len(s.ply_angles_deg) <= 3 and set(s.ply_angles_deg) <= set(d.ply_angles_deg)
    assert 0.01 <= s.clearance_m <= 0.02 and 0.1 <= s.layup_speed_m_s <= 0.2
    assert all(-0.1 <= x <= 0.1 for x in s.rail_insets_m) and len(s.rail_insets_m) == 2
    assert s.scenario_id == scenario_hash(s) and len(s.scenario_id) == 64


def test_hash_identifies_scenarios_and_dedup_skips_repeats():
    """Equal scenarios hash equal; a narrow distribution yields only its distinct scenarios."""
    narrow = ScenarioDistribution(parts=("coupon",), arm_models=("ur10",),
                                  ply_angles_deg=(0.0, 90.0), course_assignments=("zones",),
                                  course_orders=("outside_in",), course_strides=(5,),
                                  layup_speed_m_s=(0.2, 0.2), clearance_m=(0.01, 0.01),
                                  rail_inset_m=(0.0, 0.0), starts=("home",))
    got = unique_scenarios(narrow, seed=3, count=2)
    assert len({s.scenario_id for _, s in got}) == 2
    assert {s.ply_angles_deg for _, s in got} == {(0.0,), (90.0,)}
    with pytest.raises(ExportConfigError, match="only 2 distinct scenarios"):
        unique_scenarios(narrow, seed=3, count=3)
    a, b = draw_scenario(narrow, 1, 0), draw_scenario(narrow, 2, 5)
    assert (a == b) == (a.scenario_id == b.scenario_id)


def test_more_scenarios_extend_the_same_draws():
    """Asking for more scenarios keeps the first ones (scenario i depends on i only)."""
    d = ScenarioDistribution()
    first = unique_scenarios(d, 7, 4)
    assert unique_scenarios(d, 7, 9)[:4] == first


@pytest.mark.parametrize("kwargs, match", [
    ({"robots": 5}, "robots = 5"),
    ({"arm_models": ("kuka",)}, "arm_models"),
    ({"clearance_m": (0.03, 0.01)}, "clearance_m"),
    ({"parts": ()}, "parts is empty"),
    ({"courses_per_robot": 0}, "courses_per_robot"),
])
def test_bad_distribution_is_refused(kwargs, match):
    """Invalid distributions raise ExportConfigError naming the field."""
    with pytest.raises(ExportConfigError, match=match):
        ScenarioDistribution(**kwargs)


def test_distribution_from_toml(tmp_path):
    """A TOML file sets fields, overrides win, unknown keys are refused by name."""
    path = tmp_path / "d.toml"
    path.write_text('[distribution]\nparts = ["coupon"]\nclearance_m = [0.01, 0.02]\n')
    d = load_distribution(path, {"robots": 3})
    assert d.parts == ("coupon",) and d.clearance_m == (0.01, 0.02) and d.robots == 3
    path.write_text('clearence_m = [0.01, 0.02]\n')
    with pytest.raises(ExportConfigError, match="unknown key.*clearence_m"):
        load_distribution(path)
