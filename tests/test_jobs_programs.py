"""Robot programs on the real two-UR10 cell: limits, FK, speed, surface, determinism, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh

import robots
from jobs import (
    PHASES,
    JobConfig,
    JointAccelerationError,
    JointJerkError,
    JointJumpError,
    JointLimitError,
    JointVelocityError,
    Ply,
    PlyBook,
    StaticCollisionError,
    UnreachableCourseError,
    default_plybook,
    load_program,
    make_part,
    plan_programs,
    save_program,
    validate_program,
)
from robots.errors import ConfigError, InputFileError
from robots.files import sha256_file

LAYUP = PHASES.index("layup")


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    return robots.build_cell(robots.preset_cell(2), tmp_path_factory.mktemp("cell"))


@pytest.fixture(scope="module")
def wing():
    return make_part("wingcover")


@pytest.fixture(scope="module")
def programs(cell, wing):
    return plan_programs(cell, wing, default_plybook(), JobConfig(), seed=0)


def test_default_programs_size_and_labels(programs):
    """Default wing cover: 2 courses per robot, ~18 s at 4 ms (with the park run to the
    rail's end), every phase labelled."""
    assert len(programs) == 2
    for p in programs:
        assert 1500 <= p.n_steps <= 5500
        np.testing.assert_array_equal(p.t, np.arange(p.n_steps) * 0.004)
        assert len(p.jobs) == 2
        assert set(np.unique(p.phase)) == {1, 2, 3, 4}  # approach, layup, retract, transit
        np.testing.assert_array_equal(p.can_wait, p.phase != LAYUP)
        assert set(np.unique(p.job_id[p.phase != 4])) == set(p.jobs[:, 0])
        assert p.joint_names[0] == "rail" and len(p.joint_names) == 7


def test_programs_respect_joint_limits(cell, programs):
    """Positions, velocities and accelerations between steps stay within each unit's limits."""
    for unit, p in zip(cell.units, programs, strict=True):
        assert np.all(p.q >= unit.lower - 1e-9) and np.all(p.q <= unit.upper + 1e-9)
        v = np.abs(np.diff(p.q, axis=0)) / 0.004
        assert np.all(v <= unit.vel_limit * (1 + 1e-6))
        a = np.abs(np.diff(p.q, 2, axis=0)) / 0.004**2
        assert np.all(a <= unit.acc_limit * (1 + 1e-3))


def test_fk_reproduces_planned_tcp(cell, programs):
    """FK of q gives the planned TCP pose within the IK tolerance (0.5 mm, 0.5 deg)."""
    for unit, p in zip(cell.units, programs, strict=True):
        T = robots.fk_tcp(unit, p.q)
        assert np.linalg.norm(T[:, :3, 3] - p.T_world_tcp[:, :3, 3], axis=1).max() < 0.5e-3
        c = (np.einsum("nij,nij->n", T[:, :3, :3], p.T_world_tcp[:, :3, :3]) - 1) / 2
        assert np.degrees(np.arccos(np.clip(c, -1, 1))).max() < 0.5


def test_layup_speed_and_surface_contact(programs, wing):
    """During layup the TCP cruises at 0.3 m/s (1 %) on the part surface, pressing along -n."""
    mesh = wing.mesh_world()
    for p in programs:
        lay = np.flatnonzero(p.phase == LAYUP)
        runs = np.split(lay, np.flatnonzero(np.diff(lay) > 1) + 1)
        for run in runs:
            pos = p.T_world_tcp[run, :3, 3]
            speed = np.linalg.norm(np.diff(pos, axis=0), axis=1) / 0.004
            ramp = int(np.ceil(np.pi * 0.3 / (2.0 * JobConfig().accel_mps2) / 0.004)) + 2
            cruise = speed[ramp:-ramp]
            assert np.abs(cruise / 0.3 - 1).max() < 0.01
            assert speed.max() <= 0.3 * 1.001
            _, dist, tri = trimesh.proximity.closest_point(mesh, pos[::20])
            assert dist.max() < 1e-4
            # compaction axis (TCP z) against the surface normal (layup side)
            z = p.T_world_tcp[run[::20], :3, 2]
            assert np.einsum("ij,ij->i", z, mesh.face_normals[tri]).max() < -0.99


def test_units_meet_in_the_middle(programs):
    """Zones meet mid-span: run side by side, the heads come within a few centimetres (a real
    scheduling problem), while the carriages never touch and both ends are apart."""
    a, b = programs
    n = min(a.n_steps, b.n_steps)
    head_gap = np.linalg.norm(a.T_world_tcp[:n, :3, 3] - b.T_world_tcp[:n, :3, 3], axis=1)
    assert head_gap.min() < 0.15
    carriage_gap = b.q[:, 0].min() - a.q[:, 0].max() - 0.9  # carriage length 0.9 m
    assert carriage_gap >= 0.1 - 1e-9
    for i, j in ((0, 0), (-1, -1)):
        assert np.linalg.norm(a.T_world_tcp[i, :3, 3] - b.T_world_tcp[j, :3, 3]) > 0.4


def test_same_seed_bit_identical_and_roundtrip(cell, wing, programs, tmp_path):
    """Planning twice with one seed gives byte-identical files; load returns the arrays."""
    again = plan_programs(cell, wing, default_plybook(), JobConfig(), seed=0)
    for k, (p, q) in enumerate(zip(programs, again, strict=True)):
        save_program(p, tmp_path / f"a{k}.npz")
        save_program(q, tmp_path / f"b{k}.npz")
        assert sha256_file(tmp_path / f"a{k}.npz") == sha256_file(tmp_path / f"b{k}.npz")
        back = load_program(tmp_path / f"a{k}.npz")
        for key in ("t", "q", "T_world_tcp", "job_id", "phase", "can_wait", "jobs"):
            np.testing.assert_array_equal(getattr(back, key), getattr(p, key))
        assert back.joint_names == p.joint_names and back.robot == p.robot


def test_validation_names_robot_job_and_step(cell, programs):
    """Broken programs raise the specific error with robot, job and step in the message."""
    unit, p = cell.units[0], programs[0]
    lay = int(np.flatnonzero(p.phase == LAYUP)[100])
    job = int(p.job_id[lay])

    q = p.q.copy()
    q[lay, 3] += 0.5  # a one-step branch flip in the elbow
    with pytest.raises(JointJumpError, match=rf"robot 'robot0', job {job}, step {lay}"):
        validate_program(unit, dataclasses.replace(p, q=q))
    q = p.q.copy()
    q[lay:, 0] += 0.005  # 1.25 m/s of rail for one step: too fast, but no jump
    with pytest.raises(JointVelocityError, match=rf"step {lay}: joint rail velocity"):
        validate_program(unit, dataclasses.replace(p, q=q))
    q = p.q.copy()
    q[lay:, 0] += 0.002  # 0.5 m/s in one step: within the velocity limit, not the acceleration
    with pytest.raises(JointAccelerationError, match=rf"step {lay}: joint rail acceleration"):
        validate_program(unit, dataclasses.replace(p, q=q))
    q = p.q.copy()
    # a rail acceleration bump of +-0.5 m/s^2 (half the limit) that starts in one step:
    # within the acceleration limit, not the jerk limit (10 m/s^3)
    acc = np.zeros(len(q))
    acc[lay:lay + 50], acc[lay + 50:lay + 100] = 0.5, -0.5
    q[:, 0] += np.cumsum(np.cumsum(acc) * 0.004) * 0.004
    with pytest.raises(JointJerkError, match=rf"step {lay}: joint rail jerk"):
        validate_program(unit, dataclasses.replace(p, q=q))
    q = p.q.copy()
    q[:, 0] = np.linspace(0, 1, len(q)) * 0 + unit.upper[0] + 0.01
    with pytest.raises(JointLimitError, match="rail"):
        validate_program(unit, dataclasses.replace(p, q=q))


def test_static_collision_is_found(cell, programs):
    """A move that pushes the head into the mould is a StaticCollisionError at that step."""
    from robots.ik import solve_ik

    unit, p = cell.units[0], programs[0]
    T_in = robots.fk_tcp(unit, unit.home_q)
    T_in[1, 3] = -0.05  # 75 mm inside the mould's -y face
    q_in = solve_ik(unit, T_in, unit.home_q)
    n = 400
    path = np.linspace(unit.home_q, q_in, n)
    prog = dataclasses.replace(
        p, t=np.arange(n) * 0.004, q=path, T_world_tcp=robots.fk_tcp(unit, path),
        job_id=np.full(n, -1, np.int32), phase=np.full(n, 4, np.int8),
        can_wait=np.ones(n, bool), jobs=np.zeros((0, 3), np.int32))
    with pytest.raises(StaticCollisionError, match=r"robot 'robot0', job -1, step \d+: afp"):
        validate_program(unit, prog, cell, None)
    validate_program(unit, dataclasses.replace(prog, q=path[:10], t=prog.t[:10],
                                               T_world_tcp=prog.T_world_tcp[:10],
                                               job_id=prog.job_id[:10], phase=prog.phase[:10],
                                               can_wait=prog.can_wait[:10]), cell, None)


def test_unreachable_part_is_a_clear_error(cell):
    """A coupon placed 3 m behind the mould is out of reach: the error names robot and job."""
    far = np.eye(4)
    far[:3, 3] = (0.0, 3.0, 1.5)
    far[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]  # layup side towards -y
    part = make_part("coupon", T_world_part=far)
    with pytest.raises(UnreachableCourseError, match=r"robot 'robot\d', job \d+, step \d+"):
        plan_programs(cell, part, PlyBook((Ply(90.0),)), JobConfig(check_collisions=False))


def test_balanced_assignment_and_config_errors(cell, wing):
    """Balanced mode splits a full ply into two near-equal course lengths; bad configs fail."""
    from jobs.assignment import split_zones

    x = np.linspace(-2.0, 2.0, 41)
    lengths = np.where(x < 0, 2.0, 1.0)
    zone, bounds = split_zones(x, lengths, 2, "balanced", -2.3, 2.3)
    share = [lengths[zone == k].sum() for k in (0, 1)]
    assert abs(share[0] - share[1]) <= 2.0 and bounds[1] < 0
    zone, bounds = split_zones(x, lengths, 2, "zones", -2.3, 2.3)
    assert bounds[1] == 0.0 and np.all(x[zone == 0] < 0)
    with pytest.raises(ConfigError, match="assignment"):
        JobConfig(assignment="random")
    with pytest.raises(ConfigError, match="speed_mps"):
        JobConfig(speed_mps=-0.3)
    with pytest.raises(ConfigError, match="ply index 7"):
        plan_programs(cell, wing, default_plybook(), JobConfig(plies=(7,)))


def test_load_program_rejects_bad_files(tmp_path):
    """Corrupt or incomplete program files raise InputFileError."""
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputFileError):
        load_program(bad)
    from robots.files import atomic_save_npz

    atomic_save_npz(tmp_path / "part.npz", {"t": np.zeros(3)})
    with pytest.raises(InputFileError, match="missing"):
        load_program(tmp_path / "part.npz")


def test_user_mesh_part_programs(cell, tmp_path):
    """A faceted STL panel (mm) gets valid programs that stay within 0.2 mm of its mesh."""
    u, v = np.meshgrid(np.linspace(-400, 400, 41), np.linspace(-250, 250, 26), indexing="ij")
    top = np.c_[u.ravel(), v.ravel(), (20.0 * (1 - (v / 250.0) ** 2)).ravel()]
    idx = np.arange(41 * 26).reshape(41, 26)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), \
        idx[:-1, 1:].ravel()
    path = tmp_path / "panel.stl"
    trimesh.Trimesh(top, np.r_[np.c_[a, b, c], np.c_[a, c, d]]).export(path)
    from jobs import load_part_mesh

    part = load_part_mesh(path, scale=0.001)
    programs = plan_programs(cell, part, PlyBook((Ply(90.0),)), JobConfig())
    mesh = part.mesh_world()
    for p in programs:
        assert len(p.jobs) >= 1
        lay = p.T_world_tcp[p.phase == LAYUP][::10, :3, 3]
        assert trimesh.proximity.closest_point(mesh, lay)[1].max() < 2e-4


def test_fuselage_programs_and_config_roundtrip(cell):
    """The fuselage shell gets valid hoop-ply programs; JobConfig survives its dict form."""
    cfg = JobConfig(plies=(0,), courses_per_unit=1)
    programs = plan_programs(cell, make_part("fuselage"), default_plybook(), cfg)
    assert all(len(p.jobs) == 1 and p.n_steps > 500 for p in programs)
    assert JobConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ConfigError, match="unknown field"):
        JobConfig.from_dict({"speed": 0.3})


def test_cell_parts_mirror_on_the_double_sided_mould(cell, wing, tmp_path):
    """Two units on one rail lay the part itself; with a second rail, also its mirror."""
    from jobs import cell_parts

    assert cell_parts(cell, wing) == (wing,)
    cell4 = robots.build_cell(robots.preset_cell(4), tmp_path / "cell4")
    parts = cell_parts(cell4, wing)
    assert [p.mould_side for p in parts] == [-1, 1]
    np.testing.assert_allclose(parts[1].vertices_world[:, 1], -wing.vertices_world[:, 1],
                               atol=1e-12)


def test_neighbours_first_poses_apart_with_one_course_each(cell, wing):
    """With one course per unit both heads would start above the courses next to their
    shared zone boundary, forearms touching (a start state that collides: no schedule); the
    planner starts the later unit from home instead, so the first poses stay apart."""
    from jobs import JobConfig as Config
    from jobs.clearance import first_poses_touch

    progs = plan_programs(cell, wing, default_plybook(),
                          Config(courses_per_unit=1, speed_mps=1.5), seed=0)
    a, b = cell.units
    assert not first_poses_touch(a, progs[0].q[0], b, progs[1].q[0], 0.02)
    np.testing.assert_allclose(progs[1].q[0, 1:], b.home_q[1:])


def test_units_planned_in_a_forked_child_equal_serial_planning(cell, wing, monkeypatch):
    """plan_units' forked child gives every unit's program and missed list bit-exactly."""
    import multiprocessing

    config = JobConfig(courses_per_unit=3)
    forked = plan_programs(cell, wing, default_plybook(), config)
    monkeypatch.setattr(multiprocessing, "get_all_start_methods", lambda: ["spawn"])
    serial = plan_programs(cell, wing, default_plybook(), config)
    for a, b in zip(forked, serial, strict=True):
        for field in dataclasses.fields(a):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(x, np.ndarray):
                assert x.dtype == y.dtype and np.array_equal(x, y), field.name
            else:
                assert x == y, field.name
