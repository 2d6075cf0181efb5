"""The URDF reader behind the recording's clearance: FK against yourdfpy, safe parsing."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import RobotModelError
from sim.recording.clearance import motion_bound
from sim.recording.demo import JOINT_NAMES, rail_ur10_urdf
from sim.recording.urdf_model import load_urdf_model


@pytest.fixture(scope="module")
def urdf_path(tmp_path_factory):
    """A UR10 on a rail, placed off the origin and turned."""
    path = tmp_path_factory.mktemp("urdf") / "robot.urdf"
    path.write_text(rail_ur10_urdf((1.5, -0.3, 0.2), 2.0))
    return path


def test_link_poses_match_yourdfpy(urdf_path):
    """Vectorised FK equals yourdfpy's per-configuration FK at random joint values."""
    import yourdfpy

    model = load_urdf_model(urdf_path)
    assert model.joint_names == JOINT_NAMES
    reference = yourdfpy.URDF.load(str(urdf_path), load_meshes=False,
                                   build_collision_scene_graph=False,
                                   load_collision_meshes=False)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.0, 1.0, size=(5, 7))
    poses = model.link_poses(q, JOINT_NAMES)
    for t in range(q.shape[0]):
        reference.update_cfg(dict(zip(JOINT_NAMES, q[t], strict=True)))
        for link in ("carriage", "upper_arm_link", "wrist_3_link", "tool0"):
            np.testing.assert_allclose(poses[link][t], reference.get_transform(link, "world"),
                                       atol=1e-10)


def test_motion_bound_covers_every_vertex(urdf_path):
    """No mesh vertex moves farther between frames than the motion bound says."""
    model = load_urdf_model(urdf_path)
    rng = np.random.default_rng(5)
    q = np.cumsum(rng.normal(0, 0.05, size=(30, 7)), axis=0)
    poses = model.shape_poses(q, JOINT_NAMES)
    bound = motion_bound(poses, np.array([s.radius_m for s in model.shapes]))
    worst = np.zeros(29)
    for s, shape in enumerate(model.shapes):
        if shape.kind != "mesh":
            continue
        v = np.c_[shape.vertices, np.ones(len(shape.vertices))]
        world = np.einsum("fij,vj->fvi", poses[:, s], v)[..., :3]
        worst = np.maximum(worst, np.linalg.norm(np.diff(world, axis=0), axis=-1).max(axis=1))
    assert np.all(worst <= bound + 1e-12)
    assert np.all(worst > 0.2 * bound)  # and the bound is not absurdly loose


def test_unsafe_or_unusable_urdfs_are_refused(tmp_path):
    """Entities are not expanded; package:// meshes and missing files are named."""
    evil = tmp_path / "evil.urdf"
    evil.write_text('<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                    '<robot name="&x;"><link name="a"/></robot>')
    with pytest.raises(RobotModelError, match="entity"):  # refused, never resolved
        load_urdf_model(evil)
    package = tmp_path / "package.urdf"
    package.write_text('<robot name="r"><link name="a"/><joint name="j" type="revolute">'
                       '<parent link="a"/><child link="b"/></joint><link name="b"><collision>'
                       '<geometry><mesh filename="package://x/y.stl"/></geometry></collision>'
                       '</link></robot>')
    with pytest.raises(RobotModelError, match="package://"):
        load_urdf_model(package)
    with pytest.raises(RobotModelError, match="not found"):
        load_urdf_model(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot><link name=")
    with pytest.raises(RobotModelError, match="broken.urdf"):
        load_urdf_model(broken)


def test_same_geometry_as_the_cell_model(tmp_path):
    """On a composed unit URDF of robots.build_cell, every collision shape lands where
    robots.fk_links puts the unit's collision mesh (same order, same world vertices)."""
    from robots import build_cell, fk_links, preset_cell

    unit = build_cell(preset_cell(2), tmp_path).units[1]
    model = load_urdf_model(unit.urdf_path)
    assert model.joint_names == tuple(unit.joint_names)
    q = unit.home_q + np.random.default_rng(0).normal(0, 0.2, (4, 7))
    ours, theirs = model.shape_poses(q, unit.joint_names), fk_links(unit, q)
    assert len(model.shapes) == len(unit.collision_links)
    for s, (shape, body) in enumerate(zip(model.shapes, unit.collision_links, strict=True)):
        if shape.kind == "mesh":
            local = shape.vertices
        else:
            assert shape.kind == "box"
            h = shape.size_m / 2
            local = np.array([[x, y, z] for x in (-h[0], h[0]) for y in (-h[1], h[1])
                              for z in (-h[2], h[2])])
        for t in range(q.shape[0]):
            a = local @ ours[t, s, :3, :3].T + ours[t, s, :3, 3]
            b = body.vertices @ theirs[t, s, :3, :3].T + theirs[t, s, :3, 3]
            np.testing.assert_allclose(a.min(axis=0), b.min(axis=0), atol=1e-9)
            np.testing.assert_allclose(a.max(axis=0), b.max(axis=0), atol=1e-9)
