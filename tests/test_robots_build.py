"""Composed unit URDFs: every engine loads the same file; broken inputs give clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from robots import RobotModelError, build_cell, preset_cell
from robots.build import read_unit_model
from robots.config import with_units
from robots.engines import load_pybullet, load_rerun_tree, load_yourdfpy
from robots.sources import example_robot_data_dir
from robots.urdf_io import read_urdf_robot


@pytest.fixture(scope="module")
def cell_model(tmp_path_factory):
    return build_cell(preset_cell(3), tmp_path_factory.mktemp("cell3"))


def test_units_and_static_bodies(cell_model):
    """Units have the contract's joints, limits and meshes; static bodies are rails + mould."""
    for unit in cell_model.units:
        assert unit.joint_names[0] == "rail" and len(unit.joint_names) == 7
        for arr in (unit.lower, unit.upper, unit.vel_limit, unit.acc_limit, unit.home_q):
            assert arr.shape == (7,)
        assert np.all(unit.lower < unit.upper) and np.all(unit.vel_limit > 0)
        assert np.all((unit.lower <= unit.home_q) & (unit.home_q <= unit.upper))
        names = [m.name for m in unit.collision_links]
        assert names[:2] == ["carriage", "riser"]
        assert names[-3:] == ["afp_head", "afp_creel", "afp_roller"]
        assert len(names) == 12 and len(set(names)) == 12
        for mesh in unit.collision_links:
            assert mesh.vertices.shape[1] == 3 and len(mesh.faces) >= 12
    assert [b.name for b in cell_model.static_bodies] == ["rail_0", "rail_1", "mould",
                                                          "mould_stand"]


def test_urdf_is_self_contained(cell_model):
    """Every mesh path is relative and inside the workdir; arm collision meshes are byte
    copies, its COLLADA visuals clean STL conversions with the same vertices."""
    import trimesh

    data_dir = example_robot_data_dir()
    converted = 0
    for k, unit in enumerate(cell_model.units):
        assert unit.urdf_path.name == f"robot{k}.urdf"
        assert ".dae" not in unit.urdf_path.read_text()
        robot = read_urdf_robot(unit.urdf_path)
        for link in robot.links:
            for elem in (*link.visuals, *link.collisions):
                if elem.geometry.mesh is not None:
                    rel = Path(elem.geometry.mesh.filename)
                    assert not rel.is_absolute()
                    path = (unit.urdf_path.parent / rel).resolve()
                    assert path.is_file() and cell_model.workdir in path.parents
                    if "example-robot-data" not in rel.parts:
                        continue
                    source = data_dir / Path(*rel.parts[2:])
                    if source.is_file():
                        assert source.read_bytes() == path.read_bytes()
                        continue
                    dae = source.with_suffix(".dae")
                    ours = trimesh.load(path, force="mesh", process=False)
                    theirs = trimesh.load(dae, force="mesh", process=False)
                    np.testing.assert_allclose(ours.vertices[ours.faces],
                                               theirs.vertices[theirs.faces], atol=1e-6)
                    converted += 1
    assert converted == 7 * len(cell_model.units)


def test_loads_in_pybullet(cell_model):
    """PyBullet (DIRECT, visual shapes ignored) loads the URDF with all 7 joints."""
    import pybullet as pb

    unit = cell_model.units[0]
    pbu = load_pybullet(unit)
    try:
        for j, name in zip(pbu.joint_index, unit.joint_names):
            info = pb.getJointInfo(pbu.body, j, physicsClientId=pbu.client)
            assert info[1].decode() == name
            assert np.isclose(info[8], unit.lower[unit.joint_names.index(name)])
        assert pb.getJointInfo(pbu.body, pbu.joint_index[0],
                               physicsClientId=pbu.client)[2] == pb.JOINT_PRISMATIC
    finally:
        pb.disconnect(pbu.client)


def test_loads_in_yourdfpy(cell_model):
    """yourdfpy reads the same joints in the same order."""
    unit = cell_model.units[1]
    urdf = load_yourdfpy(unit)
    assert tuple(urdf.actuated_joint_names) == unit.joint_names


def test_loads_in_rerun(cell_model):
    """Rerun's URDF importer reads the file and finds the head's collision mesh."""
    unit = cell_model.units[2]
    tree = load_rerun_tree(unit)
    assert tree.root_link().name == "world"
    assert tree.get_joint_by_name("rail") is not None
    assert tree.get_collision_geometry_paths("afp_roller")


def test_rerun_logs_the_meshes(cell_model):
    """Rerun logs the whole model (STL head parts, UR meshes) and reads the rail limits."""
    import rerun as rr

    unit = cell_model.units[0]
    tree = load_rerun_tree(unit)
    rail = tree.get_joint_by_name("rail")
    assert (rail.limit_lower, rail.limit_upper) == pytest.approx(tuple(unit.config.rail_travel_m))
    rec = rr.RecordingStream("robots_test")
    memory = rec.memory_recording()
    tree.log_urdf_to_recording(rec)
    rec.flush()
    assert len(memory.drain_as_bytes()) > 1_000_000  # the UR10 and head meshes, not just frames


def test_other_arm_from_example_robot_data(tmp_path):
    """The arm is a parameter: a UR5 unit builds from the same package."""
    cell = with_units(preset_cell(2), arm_urdf="ur_description/urdf/ur5_robot.urdf")
    model = build_cell(cell, tmp_path)
    upper = [m for m in model.units[0].collision_links if m.name == "upper_arm_link"][0]
    ur10 = build_cell(preset_cell(2), tmp_path / "ur10").units[0]
    upper10 = [m for m in ur10.collision_links if m.name == "upper_arm_link"][0]
    assert np.ptp(upper.vertices[:, 2]) < np.ptp(upper10.vertices[:, 2])


def test_missing_arm_urdf(tmp_path):
    """A wrong arm path names the path and where it looked."""
    cell = with_units(preset_cell(2), arm_urdf="ur_description/urdf/ur99.urdf")
    with pytest.raises(RobotModelError, match="ur99.urdf.*not found"):
        build_cell(cell, tmp_path)


def test_broken_urdf_xml(tmp_path):
    """Malformed XML and entity tricks are refused with the file named."""
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(RobotModelError, match="bad.urdf.*not well-formed"):
        read_urdf_robot(bad)
    bad.write_text("<?xml version='1.0'?><!DOCTYPE r [<!ENTITY e SYSTEM 'file:///etc/passwd'>]>"
                   "<robot name='&e;'><link name='a'/></robot>")
    with pytest.raises(RobotModelError, match="bad.urdf.*entity"):
        read_urdf_robot(bad)


def test_missing_mesh(tmp_path, cell_model):
    """A URDF whose mesh file is gone fails with the mesh and the link named."""
    unit = cell_model.units[0]
    text = unit.urdf_path.read_text()
    broken = unit.urdf_path.parent / "broken_missing.urdf"  # beside it: relative mesh paths
    broken.write_text(text.replace("afp_roller.stl", "afp_roller_missing.stl"))
    with pytest.raises(RobotModelError, match="afp_roller_missing.stl.*not found"):
        read_unit_model(broken, unit.config, unit.rail_name)


def test_corrupt_mesh(tmp_path, cell_model):
    """A mesh file that is not a mesh fails with the file named."""
    unit = cell_model.units[0]
    bad_stl = tmp_path / "garbage.stl"
    bad_stl.write_bytes(b"\x00not an stl at all")
    broken = unit.urdf_path.parent / "broken_corrupt.urdf"  # beside it: relative mesh paths
    roller = next(m for m in unit.urdf_path.read_text().split('"') if m.endswith("afp_roller.stl"))
    broken.write_text(unit.urdf_path.read_text().replace(roller, str(bad_stl)))
    with pytest.raises(RobotModelError, match="garbage.stl"):
        read_unit_model(broken, unit.config, unit.rail_name)


def test_arm_with_wrong_joint_count(tmp_path):
    """An arm chain that is not 6 joints is refused with the count."""
    cell = preset_cell(2)
    cell = with_units(cell, arm_flange_link="wrist_2_link")
    with pytest.raises(RobotModelError, match="expected 6 actuated joints.*found 5"):
        build_cell(cell, tmp_path)


def test_build_is_deterministic(tmp_path):
    """Building the same cell twice, anywhere, writes identical URDFs and meshes."""
    a = build_cell(preset_cell(2), tmp_path / "a")
    b = build_cell(preset_cell(2), tmp_path / "b")
    for ua, ub in zip(a.units, b.units):
        assert ua.urdf_path.read_bytes() == ub.urdf_path.read_bytes()
    files = sorted(f for f in (tmp_path / "a" / "meshes").rglob("*") if f.is_file())
    assert files
    for f in files:
        rel = f.relative_to(tmp_path / "a")
        assert f.read_bytes() == (tmp_path / "b" / rel).read_bytes()
