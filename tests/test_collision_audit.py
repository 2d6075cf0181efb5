"""PyBullet audit: agrees with our matrices, catches a wrong matrix, and `sim audit` reads a
run directory (text and JSON) with clear errors on bad input."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from scenes import demo_pair, write_placed_urdf

from jobs import Program
from robots.files import atomic_save_npy, atomic_write_json
from sim.cli import main
from sim.collision import BetweenStepsWarning, audit_pair, collision_matrix
from sim.rundir import write_program


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A minimal run directory of two UR10s (layout of ARCHITECTURE.md)."""
    root = tmp_path_factory.mktemp("run")
    arm_a, q_a, T_a, arm_b, q_b, T_b = demo_pair(60, 60, distance_m=0.9, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BetweenStepsWarning)
        matrix = collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b, 0.01,
                                  executor="serial", progress=False)
    for k, (arm, q) in enumerate(((arm_a, q_a), (arm_b, q_b))):
        write_placed_urdf(arm, root / "robots" / f"robot{k}.urdf")
        n = len(q)
        write_program(root, k, Program(f"robot{k}", np.arange(n) * 0.004, q,
                                       np.tile(np.eye(4), (n, 1, 1)), np.zeros(n, np.int32),
                                       np.zeros(n, np.int8), np.ones(n, bool),
                                       tuple(arm.joint_names), np.zeros((0, 3), np.int32)))
    atomic_save_npy(root / "collision" / "pair_0_1.npy", matrix)
    atomic_write_json(root / "manifest.json", {"clearance_m": 0.01})
    return root, matrix, (arm_a, q_a, arm_b, q_b)


def test_audit_agrees(run_dir):
    """PyBullet (own kinematics and distances) agrees on sampled cells of every kind."""
    root, matrix, (arm_a, q_a, arm_b, q_b) = run_dir
    assert matrix.any() and not matrix.all()
    report = audit_pair(root / "robots/robot0.urdf", q_a, arm_a.joint_names,
                        root / "robots/robot1.urdf", q_b, arm_b.joint_names, matrix, 0.01,
                        samples=45, seed=1)
    assert report.n_checked == 45
    assert report.ok, report.as_dict()["disagreements"]
    assert sum(c[3] for c in report.cells) >= 10  # PyBullet saw real collisions too


def test_audit_catches_a_wrong_matrix(run_dir):
    """Flipping the matrix makes the audit fail."""
    root, matrix, (arm_a, q_a, arm_b, q_b) = run_dir
    report = audit_pair(root / "robots/robot0.urdf", q_a, arm_a.joint_names,
                        root / "robots/robot1.urdf", q_b, arm_b.joint_names, ~matrix, 0.01,
                        samples=12, seed=2)
    assert not report.ok and report.n_beyond_tolerance >= 10


def test_sim_audit_cli(run_dir, capsys):
    """`sim audit RUN_DIR --json` passes on a good run and names a missing program file."""
    root, _, _ = run_dir
    assert main(["audit", str(root), "--samples", "9", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["pairs"][0]["checked"] == 9
    assert main(["audit", str(root), "--samples", "6"]) == 0
    assert "audit passed" in capsys.readouterr().out
    program = root / "programs" / "robot1.npz"
    saved = program.read_bytes()
    program.unlink()
    try:
        assert main(["audit", str(root), "--samples", "3"]) == 2
        assert "robot1.npz: file not found" in capsys.readouterr().err
    finally:
        program.write_bytes(saved)


def test_audit_refuses_mismatched_joint_count(run_dir):
    """A program whose q does not match its joint names is refused by robot."""
    from sim.collision import CollisionInputError

    root, matrix, (arm_a, q_a, arm_b, q_b) = run_dir
    with pytest.raises(CollisionInputError, match="robot 1"):
        audit_pair(root / "robots/robot0.urdf", q_a, arm_a.joint_names,
                   root / "robots/robot1.urdf", q_b[:, :5], arm_b.joint_names, matrix, 0.01)


def test_audit_samples_a_tiled_pair_tile_by_tile(run_dir, tmp_path, monkeypatch, capsys):
    """A pair kept as tiles (too large to read dense) is sampled from its stored tiles only,
    without a dense read: PyBullet agrees, flipped tiles fail, and `sim audit` passes."""
    import shutil

    from scheduler import TiledMatrix
    from sim import rundir
    from sim.collision.audit import sample_tiled_cells

    root, matrix, (arm_a, q_a, arm_b, q_b) = run_dir
    stored = np.ones((4, 4), bool)
    stored[0, 3] = stored[3, 0] = False  # tiles left to a ply barrier's rule (read True)
    tiled = TiledMatrix.from_dense(matrix, 16, stored)
    cells = sample_tiled_cells(tiled, 40, seed=3, max_tiles=6)
    assert len(cells) == 40 and len({tuple(c) for c in cells}) == 40
    assert stored[cells[:, 0] // 16, cells[:, 1] // 16].all()
    values = matrix[cells[:, 0], cells[:, 1]]
    assert values.any() and not values.all()
    monkeypatch.setattr(TiledMatrix, "__array__", None)  # any dense read would now fail
    report = audit_pair(root / "robots/robot0.urdf", q_a, arm_a.joint_names,
                        root / "robots/robot1.urdf", q_b, arm_b.joint_names, tiled, 0.01,
                        samples=30, seed=4)
    assert report.n_checked == 30 and report.ok, report.as_dict()["disagreements"]
    flipped = TiledMatrix.from_dense(~matrix, 16, stored)
    report = audit_pair(root / "robots/robot0.urdf", q_a, arm_a.joint_names,
                        root / "robots/robot1.urdf", q_b, arm_b.joint_names, flipped, 0.01,
                        samples=12, seed=5)
    assert not report.ok and report.n_beyond_tolerance >= 10
    copy = tmp_path / "run"
    shutil.copytree(root, copy)
    rundir.write_pair_matrix(copy, 0, 1, tiled)
    monkeypatch.setattr(rundir, "DENSE_READ_CELLS", 0)  # the pair must be read as tiles
    assert main(["audit", str(copy), "--samples", "9", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["ok"] and out["pairs"][0]["checked"] == 9
