"""Coordination-space validation and loading: .npy and .npz files, untrusted input."""

from __future__ import annotations

import numpy as np
import pytest

from robots.errors import InputFileError
from robots.files import atomic_save_npy, atomic_save_npz
from scheduler import CoordinationSpace, ScheduleInputError, solve
from scheduler.io import load_space, save_space


def test_space_validation_errors():
    """Pair keys, shapes and masks are checked at the boundary with clear messages."""
    with pytest.raises(ScheduleInputError, match=">= 2 robots"):
        CoordinationSpace((5,), {})
    with pytest.raises(ScheduleInputError, match="does not match"):
        CoordinationSpace((3, 4), {(0, 1): np.zeros((4, 3), bool)})
    with pytest.raises(ScheduleInputError, match="must differ"):
        CoordinationSpace((3, 4), {(1, 1): np.zeros((4, 4), bool)})
    with pytest.raises(ScheduleInputError, match="robot 1"):
        CoordinationSpace((3, 4), {}, can_wait=[None, np.ones(3, bool)])
    with pytest.raises(ScheduleInputError, match="0 and 1"):
        CoordinationSpace.from_matrix(np.full((3, 3), 2))
    space = CoordinationSpace((3, 4), {(1, 0): np.eye(4, 3, dtype=bool)})
    assert list(space.pair_matrices) == [(0, 1)]
    assert np.array_equal(space.matrix, np.eye(3, 4, dtype=bool))


def test_npy_and_npz_round_trip(tmp_path):
    """A saved space loads back identical (bit-reproducible bytes) and solves the same."""
    rng = np.random.default_rng(0)
    pairs = {(0, 1): rng.random((6, 5)) < 0.2, (1, 2): rng.random((5, 4)) < 0.2}
    masks = [rng.random(6) < 0.8, None, rng.random(4) < 0.8]
    space = CoordinationSpace((6, 5, 4), pairs, masks)
    p1, p2 = save_space(space, tmp_path / "a.npz"), save_space(space, tmp_path / "b.npz")
    assert p1.read_bytes() == p2.read_bytes()
    back = load_space(p1)
    assert back.step_counts == space.step_counts
    for key in pairs:
        assert np.array_equal(back.pair_matrices[key], space.pair_matrices[key])
    for a, b in zip(back.can_wait, space.can_wait, strict=True):
        assert np.array_equal(a, b)
    assert solve(back, allow_infeasible=True).makespan_steps == solve(
        space, allow_infeasible=True).makespan_steps
    m = rng.random((7, 8)) < 0.2
    m[0, 0] = m[-1, -1] = False
    atomic_save_npy(tmp_path / "m.npy", m)
    assert np.array_equal(load_space(tmp_path / "m.npy").matrix, m)
    atomic_save_npz(tmp_path / "one.npz", {"collision": m})
    assert np.array_equal(load_space(tmp_path / "one.npz").matrix, m)


def test_untrusted_and_missing_files(tmp_path):
    """Pickled, corrupt, missing and wrong-kind files give InputFileError, never a traceback."""
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(InputFileError):
        load_space(tmp_path / "obj.npy")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFileError):
        load_space(tmp_path / "junk.npz")
    with pytest.raises(InputFileError, match="no such file"):
        load_space(tmp_path / "missing.npy")
    (tmp_path / "x.txt").write_text("1 0\n0 1\n")
    with pytest.raises(InputFileError, match="expected"):
        load_space(tmp_path / "x.txt")
    with pytest.raises(InputFileError, match="a directory.*sim schedule"):
        load_space(tmp_path)  # run directories are sim's: sim.rundir.load_run_space
    atomic_save_npz(tmp_path / "bad.npz", {"step_counts": np.array([3.0, 4.0])})
    with pytest.raises(ScheduleInputError, match="step_counts"):
        load_space(tmp_path / "bad.npz")
