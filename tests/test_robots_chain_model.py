"""robots.read_chain_model, the one URDF tree model: its FK (robots.fk_chain_links /
fk_chain_tcp) against yourdfpy at the vertices, the motion bound over it, safe parsing."""

from __future__ import annotations

import numpy as np
import pytest

from robots import fk_chain_links, fk_chain_tcp, program_columns, read_chain_model
from robots.errors import RobotModelError
from sim.recording.clearance import body_radii, motion_bound
from sim.recording.demo import JOINT_NAMES, rail_ur10_urdf


@pytest.fixture(scope="module")
def urdf_path(tmp_path_factory):
    """A UR10 on a rail (a URDF not composed by build_cell), placed off the origin and turned."""
    path = tmp_path_factory.mktemp("urdf") / "robot.urdf"
    path.write_text(rail_ur10_urdf((1.5, -0.3, 0.2), 2.0))
    return path


def test_vertices_and_tool_match_yourdfpy(urdf_path):
    """Every collision vertex and the tool frame land where yourdfpy puts them."""
    import yourdfpy

    model = read_chain_model(urdf_path, tcp_link="tool0")
    assert model.joint_names == JOINT_NAMES
    reference = yourdfpy.URDF.load(str(urdf_path), load_meshes=False,
                                   build_collision_scene_graph=False,
                                   load_collision_meshes=False)
    q = np.random.default_rng(3).uniform(-1.0, 1.0, size=(5, 7))
    poses, tool = fk_chain_links(model.chain, q), fk_chain_tcp(model.chain, q)
    for t in range(q.shape[0]):
        reference.update_cfg(dict(zip(JOINT_NAMES, q[t], strict=True)))
        np.testing.assert_allclose(tool[t], reference.get_transform("tool0", "world"),
                                   atol=1e-10)
        seen: dict[str, int] = {}
        for m, body in enumerate(model.collision_links):
            k = seen[body.link] = seen.get(body.link, -1) + 1
            origin = reference.link_map[body.link].collisions[k].origin
            T_ref = reference.get_transform(body.link, "world") @ (
                np.eye(4) if origin is None else origin)
            ours = body.vertices @ poses[t, m, :3, :3].T + poses[t, m, :3, 3]
            theirs = body.vertices @ T_ref[:3, :3].T + T_ref[:3, 3]
            np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_motion_bound_covers_every_vertex(urdf_path):
    """No mesh vertex moves farther between frames than the motion bound says."""
    model = read_chain_model(urdf_path, tcp_link=None)
    q = np.cumsum(np.random.default_rng(5).normal(0, 0.05, size=(30, 7)), axis=0)
    poses = fk_chain_links(model.chain, q)
    bound = motion_bound(poses, body_radii(model.collision_links))
    worst = np.zeros(29)
    for s, body in enumerate(model.collision_links):
        v = np.c_[body.vertices, np.ones(len(body.vertices))]
        world = np.einsum("fij,vj->fvi", poses[:, s], v)[..., :3]
        worst = np.maximum(worst, np.linalg.norm(np.diff(world, axis=0), axis=-1).max(axis=1))
    assert np.all(worst <= bound + 1e-12)
    assert np.all(worst > 0.2 * bound)  # and the bound is not absurdly loose


def test_program_columns_reorder_and_name_missing_joints():
    """A program's columns are mapped by name; a joint it does not drive is named."""
    assert program_columns(("a", "b", "c"), ("c", "a", "b")).tolist() == [1, 2, 0]
    with pytest.raises(RobotModelError, match=r"\['c'\]"):
        program_columns(("a", "b", "c"), ("a", "b"), "robot1.urdf")


def test_unsafe_or_unusable_urdfs_are_refused(tmp_path):
    """Entities are not expanded; a missing file, broken XML or a non-chain is named."""
    evil = tmp_path / "evil.urdf"
    evil.write_text('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                    '<robot name="&x;"><link name="a"/></robot>')
    with pytest.raises(RobotModelError, match="evil.urdf"):  # refused, never resolved
        read_chain_model(evil)
    with pytest.raises(RobotModelError, match="not found"):
        read_chain_model(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot><link name=")
    with pytest.raises(RobotModelError, match="broken.urdf"):
        read_chain_model(broken)
    short = tmp_path / "short.urdf"
    short.write_text('<robot name="r"><link name="a"/><link name="b"/><joint name="j" '
                     'type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
                     '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    with pytest.raises(RobotModelError, match="7 actuated joints"):
        read_chain_model(short, tcp_link=None)
