"""Forward kinematics: our numpy FK agrees with PyBullet and yourdfpy; Jacobian vs differences."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robots import build_cell, fk_links, fk_tcp, jacobian_tcp, preset_cell
from robots.engines import load_pybullet, load_yourdfpy
from robots.kinematics import fk_links_numpy
from robots.urdf_io import read_urdf_robot


@pytest.fixture(scope="module")
def cell_model(tmp_path_factory):
    return build_cell(preset_cell(4), tmp_path_factory.mktemp("cell4"))


def _random_q(unit, rng, n):
    return rng.uniform(unit.lower, unit.upper, size=(n, unit.dof))


def _collision_origins(unit):
    """(link name, collision origin) of each collision mesh, in ``collision_links`` order."""
    robot = read_urdf_robot(unit.urdf_path)
    by_name = {link.name: link for link in robot.links}
    out = []
    for mesh in unit.collision_links:
        link = by_name[mesh.link]
        coll = next(c for c in link.collisions if (c.name or link.name) == mesh.name)
        out.append((link.name, np.eye(4) if coll.origin is None else coll.origin))
    return out


@pytest.mark.parametrize("unit_index", [0, 3])
def test_fk_matches_pybullet(cell_model, unit_index):
    """Every collision mesh pose and the TCP agree with PyBullet to < 1e-6 m (20 random q)."""
    import pybullet as pb

    unit = cell_model.units[unit_index]
    q = _random_q(unit, np.random.default_rng(unit_index), 20)
    ours, tcp = fk_links(unit, q), fk_tcp(unit, q)
    pbu = load_pybullet(unit)
    try:
        index = pbu.link_indices()
        origins = _collision_origins(unit)
        for t in range(len(q)):
            pbu.set_q(q[t])
            for m, (link, origin) in enumerate(origins):
                T_pb = pbu.link_pose(index[link]) @ origin
                assert np.abs(T_pb[:3, 3] - ours[t, m, :3, 3]).max() < 1e-6
                assert np.abs(T_pb[:3, :3] - ours[t, m, :3, :3]).max() < 1e-6
            assert np.abs(pbu.link_pose(pbu.tcp_index) - tcp[t]).max() < 1e-6
    finally:
        pb.disconnect(pbu.client)


def test_fk_matches_yourdfpy(cell_model):
    """Every collision mesh pose agrees with yourdfpy's scene graph to < 1e-9 m."""
    unit = cell_model.units[1]
    q = _random_q(unit, np.random.default_rng(7), 20)
    ours = fk_links(unit, q)
    urdf = load_yourdfpy(unit)
    origins = _collision_origins(unit)
    for t in range(len(q)):
        urdf.update_cfg(dict(zip(unit.joint_names, q[t])))
        for m, (link, origin) in enumerate(origins):
            assert np.abs(urdf.get_transform(link, "world") @ origin - ours[t, m]).max() < 1e-9
        assert np.abs(urdf.get_transform("tcp", "world") - fk_tcp(unit, q[t])).max() < 1e-9


def test_fk_shapes_and_single_q(cell_model):
    """(T, 7) gives (T, L, 4, 4); (7,) gives (L, 4, 4) equal to the batched row."""
    unit = cell_model.units[0]
    q = _random_q(unit, np.random.default_rng(1), 5)
    T = fk_links(unit, q)
    assert T.shape == (5, len(unit.collision_links), 4, 4)
    assert np.array_equal(fk_links(unit, q[2]), T[2])
    assert fk_tcp(unit, q).shape == (5, 4, 4)
    assert np.allclose(T[:, :, 3], [0, 0, 0, 1])


def test_compiled_fk_matches_numpy_reference(cell_model):
    """The numba FK loop and the vectorised numpy FK agree to rounding."""
    unit = cell_model.units[2]
    q = _random_q(unit, np.random.default_rng(4), 200)
    assert np.abs(fk_links(unit, q) - fk_links_numpy(unit, q)).max() < 1e-12


@given(d=st.floats(-2.0, 2.0), seed=st.integers(0, 2**16))
def test_rail_shift_translates_everything(cell_model, d, seed):
    """Moving the rail by d translates every mesh and the TCP by d along world x, nothing else."""
    unit = cell_model.units[0]
    q = _random_q(unit, np.random.default_rng(seed), 1)[0]
    q[0] = np.clip(q[0], -2.4, 2.4)
    shifted = q.copy()
    shifted[0] += d
    a, b = fk_links(unit, q), fk_links(unit, shifted)
    assert np.allclose(b[:, :3, :3], a[:, :3, :3], atol=1e-12)
    assert np.allclose(b[:, :3, 3] - a[:, :3, 3], [d, 0.0, 0.0], atol=1e-12)


def test_rail_moves_carriage_along_world_x(cell_model):
    """q[0] is the world x of the carriage centre; the other joints do not move it."""
    unit = cell_model.units[0]
    q = np.tile(unit.home_q, (3, 1))
    q[:, 0] = [-3.0, 0.0, 2.5]
    q[1, 1:] += 0.7
    carriage = fk_links(unit, q)[:, 0]
    assert np.allclose(carriage[:, 0, 3], q[:, 0])
    assert np.allclose(carriage[:, 1, 3], cell_model.config.rail("rail_0").y_m)


def test_jacobian_matches_finite_differences(cell_model):
    """The geometric Jacobian's linear rows match central differences of fk_tcp."""
    unit = cell_model.units[2]
    rng = np.random.default_rng(3)
    for q in _random_q(unit, rng, 5):
        J = jacobian_tcp(unit, q)
        h = 1e-6
        for k in range(unit.dof):
            dq = np.zeros(unit.dof)
            dq[k] = h
            d = (fk_tcp(unit, q + dq)[:3, 3] - fk_tcp(unit, q - dq)[:3, 3]) / (2 * h)
            assert np.allclose(J[:3, k], d, atol=1e-6)
            R_plus, R_minus = fk_tcp(unit, q + dq)[:3, :3], fk_tcp(unit, q - dq)[:3, :3]
            W = (R_plus - R_minus) / (2 * h) @ fk_tcp(unit, q)[:3, :3].T
            assert np.allclose(J[3:, k], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-6)
