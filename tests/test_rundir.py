"""sim.rundir, the one reader and writer of the run-directory layout: round trips, the space it
hands the scheduler, and refusals of escaping, mismatched or missing files."""

from __future__ import annotations

import numpy as np
import pytest

from jobs import Program
from robots.errors import InputFileError
from robots.files import atomic_save_npz, atomic_write_json, sha256_file
from scheduler import solve
from sim import rundir


def _program(n: int, can_wait: np.ndarray | None = None) -> Program:
    """A synthetic 7-joint program of ``n`` steps."""
    q = np.linspace(0.0, 1.0, n)[:, None] * np.arange(1, 8)
    return Program("unit", np.arange(n) * 0.004, q, np.tile(np.eye(4), (n, 1, 1)),
                   np.zeros(n, np.int32), np.zeros(n, np.int8),
                   np.ones(n, bool) if can_wait is None else can_wait,
                   tuple(f"j{i}" for i in range(7)), np.zeros((0, 3), np.int32))


def _write_run(root, counts=(5, 6)):
    for k, n in enumerate(counts):
        wait = np.ones(n, bool)
        if k == 1:
            wait[2:4] = False
        rundir.write_program(root, k, _program(n, wait))
    m = np.zeros(counts[:2], dtype=bool)
    m[2, 2] = True
    rundir.write_pair_matrix(root, 0, 1, m)
    rundir.write_json(root, rundir.MANIFEST, {"clearance_m": 0.01, "seed": 3})
    return m


def test_space_of_a_run_directory(tmp_path, monkeypatch):
    """Step counts and wait masks come from the programs, matrices from collision/."""
    m = _write_run(tmp_path / "run")
    space = rundir.load_run_space(tmp_path / "run")
    assert space.step_counts == (5, 6)
    assert not space.can_wait[1][2] and space.can_wait[1][1]
    assert np.array_equal(space.pair_matrices[(0, 1)], m)
    assert solve(space, "astar").feasible
    monkeypatch.chdir(tmp_path)
    assert rundir.load_run_space("run").step_counts == (5, 6)  # a relative run directory
    assert rundir.read_clearance_m("run") == 0.01
    assert rundir.pair_indices("run") == [(0, 1)]


def test_program_round_trip_is_bit_identical(tmp_path):
    """A program written twice gives the same bytes and reads back equal."""
    p = _program(9)
    a = rundir.write_program(tmp_path / "a", 0, p)
    b = rundir.write_program(tmp_path / "b", 0, p)
    assert sha256_file(a) == sha256_file(b)
    back = rundir.load_run_program(tmp_path / "a", 0)
    assert np.array_equal(back.q, p.q) and back.joint_names == p.joint_names


def test_refuses_escaping_and_mismatched_files(tmp_path):
    """A symlink out of the run, a matrix of the wrong shape and a gap in the programs are
    refused, each naming the file."""
    run = tmp_path / "run"
    _write_run(run)
    atomic_save_npz(tmp_path / "outside.npz", {"q": np.zeros((5, 7))})
    (run / "programs" / "robot0.npz").rename(run / "robot0.bak")
    (run / "programs" / "robot0.npz").symlink_to(tmp_path / "outside.npz")
    with pytest.raises(InputFileError, match="escapes"):
        rundir.load_run_space(run)
    (run / "programs" / "robot0.npz").unlink()
    (run / "robot0.bak").rename(run / "programs" / "robot0.npz")
    rundir.write_pair_matrix(run, 0, 1, np.zeros((5, 7), bool))
    with pytest.raises(InputFileError, match="pair_0_1.npy: shape"):
        rundir.load_run_space(run)
    rundir.write_pair_matrix(run, 0, 1, np.zeros((5, 6), np.uint8))
    with pytest.raises(InputFileError, match="bool"):
        rundir.load_run_space(run)
    (run / "programs" / "robot1.npz").rename(run / "programs" / "robot2.npz")
    with pytest.raises(InputFileError, match="robot0.npz .. robot"):
        rundir.load_run_space(run)


def test_missing_parts_name_the_file(tmp_path):
    """No collision folder, no manifest clearance, a non-object JSON: clear errors."""
    with pytest.raises(InputFileError, match="no collision/ folder"):
        rundir.load_run_space(tmp_path)
    run = tmp_path / "run"
    _write_run(run)
    atomic_write_json(run / "manifest.json", {"seed": 1})
    with pytest.raises(InputFileError, match="missing 'clearance_m'"):
        rundir.read_clearance_m(run)
    atomic_write_json(run / "manifest.json", [1, 2])
    with pytest.raises(InputFileError, match="expected a JSON object"):
        rundir.read_clearance_m(run)
    with pytest.raises(ValueError, match="not a JSON file"):
        rundir.write_json(run, "other.json", {})
    assert rundir.reusable_pair_matrix(run, 0, 1, "k", (5, 6)) is None  # no resume record
    rundir.write_resume_record(run, 0, 1, "k", sha256_file(run / rundir.pair_file(0, 1)))
    assert rundir.reusable_pair_matrix(run, 0, 1, "k", (5, 6)) is not None
    assert rundir.reusable_pair_matrix(run, 0, 1, "other", (5, 6)) is None
    assert rundir.reusable_pair_matrix(run, 0, 1, "k", (5, 7)) is None


def test_output_files_leave_out_manifest_timings_and_checkpoints(tmp_path):
    """The manifest's digests cover results only."""
    _write_run(tmp_path)
    rundir.write_json(tmp_path, rundir.TIMINGS, {"cell_s": 1.0})
    atomic_save_npz(rundir.checkpoint_dir(tmp_path, 0, 1) / "tile_000000.npz",
                    {"x": np.zeros(1)})
    names = [rel for rel, _ in rundir.output_files(tmp_path)]
    assert names == ["collision/pair_0_1.npy", "programs/robot0.npz", "programs/robot1.npz"]
