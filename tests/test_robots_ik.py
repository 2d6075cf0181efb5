"""Inverse kinematics: round trips within 0.5 mm / 0.5 deg, limits, trajectories, reach."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots import (
    UnreachableError,
    build_cell,
    fk_tcp,
    preset_cell,
    solve_ik,
    solve_ik_trajectory,
)
from robots.collision import unit_collisions
from robots.ik import POS_TOL_M, ROT_TOL_RAD, rail_preference


@pytest.fixture(scope="module")
def cell_model(tmp_path_factory):
    return build_cell(preset_cell(2), tmp_path_factory.mktemp("cell2"))


def _errors(T_a, T_b):
    pos = np.linalg.norm(T_a[..., :3, 3] - T_b[..., :3, 3], axis=-1)
    R = np.einsum("...ij,...kj->...ik", T_a[..., :3, :3], T_b[..., :3, :3])
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    return pos, np.arccos(cos)


def face_pose(x, z, angle_rad=0.0, y=-0.145):
    """TCP on the -y mould face: z into the face (+y), x at ``angle_rad`` in the face plane."""
    xa = np.array([math.cos(angle_rad), 0.0, math.sin(angle_rad)])
    za = np.array([0.0, 1.0, 0.0])
    T = np.eye(4)
    T[:3, :3] = np.column_stack([xa, np.cross(za, xa), za])
    T[:3, 3] = [x, y, z]
    return T


def test_round_trip_random_reachable_poses(cell_model):
    """Poses made by FK of random configurations are solved back within the tolerances."""
    unit = cell_model.units[0]
    rng = np.random.default_rng(11)
    for _ in range(30):
        q = unit.home_q + rng.normal(0.0, 0.35, unit.dof)
        q[0] = rng.uniform(-3.0, 3.0)
        q = np.clip(q, unit.lower, unit.upper)
        T = fk_tcp(unit, q)
        q_ik = solve_ik(unit, T, unit.home_q)
        pos, rot = _errors(fk_tcp(unit, q_ik), T)
        assert pos <= POS_TOL_M and rot <= ROT_TOL_RAD
        assert np.all(q_ik >= unit.lower) and np.all(q_ik <= unit.upper)


def test_rail_follows_the_task(cell_model):
    """With the TCP inside the travel, the rail sits at the TCP's x (arm square to the part)."""
    unit = cell_model.units[1]
    for x in (-1.0, 0.5, 2.7):
        q = solve_ik(unit, face_pose(x, 1.4), unit.home_q)
        assert abs(q[0] - x) < 1e-12
    assert np.allclose(rail_preference(unit, face_pose(9.0, 1.4)[None]), unit.upper[0])


def test_explicit_rail_position(cell_model):
    """rail_m overrides the preference and the arm still meets the pose."""
    unit = cell_model.units[0]
    T = face_pose(-2.0, 1.5)
    q = solve_ik(unit, T, unit.home_q, rail_m=-2.2)
    assert q[0] == pytest.approx(-2.2)
    pos, rot = _errors(fk_tcp(unit, q), T)
    assert pos <= POS_TOL_M and rot <= ROT_TOL_RAD


def test_trajectory_is_continuous(cell_model):
    """A 4 ms layup course along the span solves every step, seeded from the previous one."""
    unit = cell_model.units[0]
    xs = np.arange(-3.0, -0.5, 0.5 * 0.004)
    targets = np.stack([face_pose(x, 1.2 + 0.3 * math.sin(x)) for x in xs])
    q0 = solve_ik(unit, targets[0], unit.home_q)
    result = solve_ik_trajectory(unit, targets, q0)
    assert np.array_equal(solve_ik(unit, targets, q0), result.q)
    assert result.q.shape == (len(xs), 7)
    pos, rot = _errors(fk_tcp(unit, result.q), targets)
    assert pos.max() <= POS_TOL_M and rot.max() <= ROT_TOL_RAD
    assert np.allclose(pos, result.pos_err_m, atol=1e-9)
    assert result.restarted_steps.size == 0
    # 1 mm of TCP travel per step: no joint jumps between branches.
    assert np.abs(np.diff(result.q, axis=0)).max() < 0.01


def test_unreachable_pose_names_it(cell_model):
    """A pose beyond the arm's reach raises UnreachableError naming unit, step and position."""
    unit = cell_model.units[0]
    with pytest.raises(UnreachableError, match=r"robot0.*position \[-2\.0, 1\.5, 1\.5\]"):
        solve_ik(unit, face_pose(-2.0, 1.5, y=1.5), unit.home_q)
    targets = np.stack([face_pose(-2.0, 1.5), face_pose(-2.0, 1.5, y=1.5)])
    with pytest.raises(UnreachableError, match="at step 1 of 2"):
        solve_ik(unit, targets, unit.home_q)


def test_bad_shapes_rejected(cell_model):
    """Wrong shapes and NaN poses are configuration errors, not engine tracebacks."""
    from robots import ConfigError

    unit = cell_model.units[0]
    with pytest.raises(ConfigError, match="T_world_tcp"):
        solve_ik(unit, np.eye(3), unit.home_q)
    with pytest.raises(ConfigError, match="NaN"):
        solve_ik(unit, np.full((4, 4), np.nan), unit.home_q)
    with pytest.raises(ConfigError, match="q_seed"):
        solve_ik(unit, face_pose(0, 1.5), np.zeros(6))


def test_refinement_reaches_the_tolerance(cell_model):
    """From a seed, the refined IK lands within 0.5 mm of random reachable poses (what
    PyBullet's own IK alone achieves is not ours to test)."""
    unit = cell_model.units[0]
    rng = np.random.default_rng(5)
    refined = []
    for _ in range(10):
        q = unit.home_q + rng.normal(0.0, 0.3, unit.dof)
        q[0] = unit.home_q[0]
        T = fk_tcp(unit, q)
        refined.append(_errors(fk_tcp(unit, solve_ik(unit, T, unit.home_q)), T)[0])
    assert max(refined) <= POS_TOL_M


@pytest.mark.parametrize("angle_deg", [0, 45, 90, -45])
def test_preset_reaches_whole_chord_without_collision(cell_model, angle_deg):
    """Each unit of the 2-unit preset reaches its half of a 6 m x 2 m part at every ply angle,
    collision-free against itself, its rail and the mould (z 0.6-2.6 m on the -y face)."""
    for unit, x in zip(cell_model.units, (-3.0, 3.0)):
        q_mid = solve_ik(unit, face_pose(x, 1.6, math.radians(angle_deg)), unit.home_q)
        for zs in (np.arange(1.6, 2.601, 0.05), np.arange(1.6, 0.599, -0.05)):
            targets = np.stack([face_pose(x, z, math.radians(angle_deg)) for z in zs])
            for q in solve_ik(unit, targets, q_mid):
                assert unit_collisions(unit, q, cell_model.static_bodies) == ()


def test_far_side_units_reach_their_face(tmp_path):
    """In the 4-unit preset the rail_1 units reach the +y face (poses built from the face
    frame: TCP z = minus the face normal, TCP x = face x) from chord bottom to top."""
    from robots import T_world_mould_face

    model = build_cell(preset_cell(4), tmp_path)
    T_face = T_world_mould_face(model.config.mould, +1)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # x kept, z into the face
    for unit in model.units[2:]:
        assert model.config.unit_side(model.units.index(unit)) == 1
        q = unit.home_q
        for v in (0.0, 0.5, 1.0, -0.5, -1.0):  # metres up the face from its centre
            T_local = np.eye(4)
            T_local[:3, 3] = [unit.home_q[0] * -1.0, v, 0.02]  # face x runs along world -x
            T = T_face @ T_local @ flip
            q = solve_ik(unit, T, q)
            assert abs(q[0] - T[0, 3]) < 1e-9
            assert unit_collisions(unit, q, model.static_bodies) == ()
