"""Cell configuration: presets, validation, TOML round trip and TOML errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robots import (
    ConfigError,
    InputFileError,
    T_world_mould_face,
    load_cell_toml,
    preset_cell,
    save_cell_toml,
)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_presets_layout(n):
    """Presets have n units; 2 share one rail, 3-4 use two rails on both sides of the mould."""
    cell = preset_cell(n)
    assert len(cell.units) == n
    rails = {u.rail for u in cell.units}
    assert rails == ({"rail_0"} if n == 2 else {"rail_0", "rail_1"})
    ys = [cell.rail(r).y_m for r in rails]
    if n > 2:
        assert min(ys) < cell.mould.centre_m[1] < max(ys)
    sides = {cell.unit_side(k) for k in range(n)}
    assert sides == ({-1} if n == 2 else {-1, 1})


def test_preset_rejects_other_counts():
    """Only 2, 3 and 4 robots have presets."""
    with pytest.raises(ConfigError, match="n_robots"):
        preset_cell(5)


def test_overlapping_units_rejected():
    """Two carriages on one rail overlapping at home is a configuration error."""
    cell = preset_cell(2)
    u0, u1 = cell.units
    with pytest.raises(ConfigError, match="overlap"):
        dataclasses.replace(cell, units=(u0, dataclasses.replace(u1, home_rail_m=-1.8)))


def test_travel_beyond_rail_rejected():
    """Rail travel that would run the carriage off its rail names the unit and the rail."""
    cell = preset_cell(2)
    u0, u1 = cell.units
    with pytest.raises(ConfigError, match="robot0.*rail_0"):
        dataclasses.replace(cell, units=(dataclasses.replace(u0, rail_travel_m=(-4.9, 4.5)), u1))


@pytest.mark.parametrize("n", [2, 3, 4])
def test_toml_round_trip(tmp_path, n):
    """save_cell_toml then load_cell_toml gives an equal cell."""
    cell = preset_cell(n)
    path = save_cell_toml(cell, tmp_path / "cell.toml")
    assert load_cell_toml(path) == cell


@given(home=st.floats(-4.0, -0.6), lead=st.floats(0.5, 4.0), yaw=st.floats(-3.1, 3.1))
def test_toml_round_trip_property(tmp_path_factory, home, lead, yaw):
    """Any valid edited cell survives the TOML round trip exactly."""
    cell = preset_cell(2)
    u0, u1 = cell.units
    u0 = dataclasses.replace(u0, home_rail_m=home, facing_rad=yaw)
    u1 = dataclasses.replace(u1, home_rail_m=min(4.5, home + 0.9 + lead))
    cell = dataclasses.replace(cell, units=(u0, u1))
    path = save_cell_toml(cell, tmp_path_factory.mktemp("toml") / "cell.toml")
    assert load_cell_toml(path) == cell


def test_toml_errors_name_the_key(tmp_path):
    """Unknown keys, wrong types and missing files give clear errors."""
    good = save_cell_toml(preset_cell(2), tmp_path / "good.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(good.replace('arm_urdf = ', 'arm_urdff = ', 1))
    with pytest.raises(ConfigError, match=r"units\[0\].*arm_urdff"):
        load_cell_toml(bad)
    bad.write_text(good.replace("home_rail_m = -2.0", 'home_rail_m = "left"', 1))
    with pytest.raises(ConfigError, match=r"units\[0\]\.home_rail_m.*number"):
        load_cell_toml(bad)
    bad.write_text("name = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_cell_toml(bad)
    with pytest.raises(InputFileError, match="not found"):
        load_cell_toml(tmp_path / "missing.toml")


@pytest.mark.parametrize("side", [-1, 1])
def test_mould_face_frame(side):
    """The face frame sits on the mould face, z outward towards the side's rail, y up."""
    cell = preset_cell(4)
    T = T_world_mould_face(cell.mould, side)
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    assert np.allclose(T[:3, 2], [0.0, side, 0.0])
    assert np.allclose(T[:3, 1], [0.0, 0.0, 1.0])
    assert np.isclose(T[1, 3], side * cell.mould.size_m[1] / 2)
