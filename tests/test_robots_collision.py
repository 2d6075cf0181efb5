"""FCL checks: known-answer distances, clearance, allowed adjacent contacts, symmetry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robots import build_cell, fk_links, preset_cell, solve_ik
from robots.collision import (
    allowed_self_pairs,
    bodies_distance,
    unit_collisions,
    unit_distance,
    unit_pair_distance,
)


@pytest.fixture(scope="module")
def cell_model(tmp_path_factory):
    return build_cell(preset_cell(4), tmp_path_factory.mktemp("cell4"))


def _mesh(unit, name):
    i = [m.name for m in unit.collision_links].index(name)
    return i, unit.collision_links[i]


def _static(cell_model, name):
    return next(b for b in cell_model.static_bodies if b.name == name)


def test_home_is_free(cell_model):
    """Every unit at home is free of self-collision and of the rails and mould."""
    for unit in cell_model.units:
        assert unit_collisions(unit, unit.home_q, cell_model.static_bodies) == ()


def test_carriages_known_distance(cell_model):
    """Carriages 2.0 m apart on one rail (0.9 m long) are exactly 1.1 m apart."""
    a, b = cell_model.units[0], cell_model.units[1]
    qa, qb = a.home_q.copy(), b.home_q.copy()
    qa[0], qb[0] = -0.5, 1.5
    i, carriage = _mesh(a, "carriage")
    d = bodies_distance([carriage], fk_links(a, qa)[[i]], [carriage], fk_links(b, qb)[[i]])
    assert d.distance_m == pytest.approx(1.1, abs=1e-9)
    whole = unit_pair_distance(a, qa, b, qb)
    assert whole.distance_m <= 1.1 + 1e-9


@given(x=st.floats(-3.0, 0.0), gap=st.floats(0.95, 3.0))
def test_carriage_distance_tracks_rail_gap(cell_model, x, gap):
    """Carriage distance is the rail gap minus the carriage length, for any placement."""
    a, b = cell_model.units[0], cell_model.units[1]
    qa, qb = a.home_q.copy(), b.home_q.copy()
    qa[0], qb[0] = x, x + gap
    i, carriage = _mesh(a, "carriage")
    d = bodies_distance([carriage], fk_links(a, qa)[[i]], [carriage], fk_links(b, qb)[[i]])
    assert d.distance_m == pytest.approx(gap - 0.9, abs=1e-7)


def test_overlapping_carriages_collide(cell_model):
    """Units on one rail closer than a carriage length have zero distance (they cannot pass)."""
    a, b = cell_model.units[0], cell_model.units[1]
    qa, qb = a.home_q.copy(), b.home_q.copy()
    qa[0], qb[0] = 0.0, 0.8
    assert unit_pair_distance(a, qa, b, qb).distance_m == 0.0


def test_units_across_the_mould(cell_model):
    """Units on opposite rails are separated by the mould: distance well above zero and
    symmetric in the argument order."""
    a, c = cell_model.units[0], cell_model.units[3]
    qa, qc = a.home_q.copy(), c.home_q.copy()
    qa[0] = qc[0] = 0.0
    d_ac = unit_pair_distance(a, qa, c, qc)
    d_ca = unit_pair_distance(c, qc, a, qa)
    assert d_ac.distance_m == pytest.approx(d_ca.distance_m, abs=1e-9)
    # Both TCPs 0.25 m off their faces of a 0.25 m mould: the rollers are 0.75 m apart at most.
    assert 0.5 < d_ac.distance_m <= 0.75 + 1e-6


def test_carriage_to_mould_stand(cell_model):
    """Carriage front face (y = -0.65) to the stand face (y = -0.3): 0.35 m."""
    unit = cell_model.units[0]
    i, carriage = _mesh(unit, "carriage")
    stand = _static(cell_model, "mould_stand")
    d = bodies_distance([carriage], fk_links(unit, unit.home_q)[[i]], [stand], np.eye(4)[None])
    assert d.distance_m == pytest.approx(0.35, abs=1e-9)


def _face_pose(x, z, y):
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [x, y, z]
    return T


def test_clearance_and_penetration(cell_model):
    """Roller 0.10 m off the mould: free at 0.05 m clearance, reported at 0.12 m; pushed 2 cm
    into the mould it collides."""
    unit = cell_model.units[0]
    face_y = -cell_model.config.mould.size_m[1] / 2
    q = solve_ik(unit, _face_pose(-1.0, 1.6, face_y - 0.10), unit.home_q)
    assert unit_distance(unit, q, cell_model.static_bodies).distance_m == pytest.approx(
        0.10, abs=2e-3)
    assert unit_collisions(unit, q, cell_model.static_bodies, clearance_m=0.05) == ()
    assert ("afp_roller", "mould") in unit_collisions(unit, q, cell_model.static_bodies,
                                                      clearance_m=0.12)
    q_in = solve_ik(unit, _face_pose(-1.0, 1.6, face_y + 0.02), q)
    assert ("afp_roller", "mould") in unit_collisions(unit, q_in, cell_model.static_bodies)


def test_carriage_may_touch_own_rail(cell_model):
    """The carriage rides on its rail (allowed) but another unit's rail is checked."""
    unit = cell_model.units[0]
    assert unit.rail_name == "rail_0"
    rail = _static(cell_model, "rail_0")
    lowered = [rail.transformed(np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.05],
                                          [0, 0, 0, 1.0]]), name=name)
               for name in ("rail_0", "other_rail")]
    hits = unit_collisions(unit, unit.home_q, tuple(lowered))
    assert ("carriage", "other_rail") in hits
    assert all(b != "rail_0" for _, b in hits)


def test_allowed_pairs_are_adjacent(cell_model):
    """Same-body and neighbouring-joint meshes may touch; links two joints apart may not."""
    unit = cell_model.units[0]
    names = [m.name for m in unit.collision_links]
    allowed = {(names[i], names[j]) for i, j in allowed_self_pairs(unit)}
    assert ("carriage", "riser") in allowed
    assert ("upper_arm_link", "forearm_link") in allowed
    assert ("wrist_3_link", "afp_head") in allowed
    assert ("base_link", "upper_arm_link") not in allowed
    assert ("riser", "forearm_link") not in allowed


def test_self_collision_detected(cell_model):
    """Arm hanging straight down into its own carriage is a self-collision; straight up is free."""
    unit = cell_model.units[0]
    down = np.array([0.0, 0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0])  # wrist 1 ends at z = 0.32 m
    hits = unit_collisions(unit, down, ())
    assert ("carriage", "forearm_link") in hits and ("riser", "upper_arm_link") in hits
    up = down.copy()
    up[2] = -math.pi / 2
    assert unit_collisions(unit, up, ()) == ()
