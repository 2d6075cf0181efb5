"""Multi-ply jobs end to end at small scale: the collision stage skips the tiles wholly inside
the ply barriers, stores the pair tiled, and the result equals the dense computation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import scheduler
from jobs import broken_barriers, ply_barriers
from scheduler import TiledMatrix, barrier_tiles, check_path, with_barriers
from scheduler.tiled import dp_tiled
from sim import rundir
from sim.cli import main
from sim.rundir import load_run_space

# 3 courses per unit over plies 0 and 2 of the wing cover: robot1 lays ply 2 only and waits
# at its start until robot0 has laid ply 0 (54 % of the cells are inside that barrier)
PLIES = ["--robots", "2", "--part", "wingcover", "--plies", "0,2", "--courses", "3",
         "--quiet", "--executor", "serial", "--no-record",
         "--job", "speed_mps=1.5", "--job", "approach_speed_mps=1.0",
         "--job", "accel_mps2=3.0", "--job", "approach_accel_mps2=3.0",
         "--job", "approach_height_m=0.01"]


@pytest.fixture(scope="module")
def plies_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plies") / "wing-plies"
    assert main(["generate", *PLIES, "--out", str(out)]) == 0
    return out


def _programs(run: Path):
    return [rundir.load_run_program(run, k) for k in rundir.robot_indices(run)]


def test_multi_ply_run_is_tiled_feasible_and_checked(plies_run, capsys):
    """The pair is stored as tiles without the barrier-only tiles; the schedule is feasible,
    respects the barriers and passes the path checker against every pair matrix; the
    manifest reports both plies; sampled computed cells agree with PyBullet."""
    assert (plies_run / rundir.pair_tiles_file(0, 1)).is_file()
    assert not (plies_run / rundir.pair_file(0, 1)).exists()
    manifest = json.loads((plies_run / "manifest.json").read_text())
    sched = json.loads((plies_run / "schedule.json").read_text())
    assert sched["feasible"]
    programs = _programs(plies_run)
    steps = tuple(p.n_steps for p in programs)
    bars = ply_barriers(programs, (0, 2))
    assert bars and [list(b) for b in bars] == manifest["layup"]["barriers"]
    path = np.asarray(sched["path"], dtype=np.int64)
    space = load_run_space(plies_run)
    check_path(space, path)
    assert not broken_barriers(path, bars)
    assert not space.collides(space.origin) and not space.collides(space.goal)
    # the skipped tiles are exactly those every cell of which the barriers block
    tiled = rundir.load_pair_tiles(plies_run, 0, 1)
    skip = barrier_tiles(steps, bars, 0, 1, tiled.tile)
    assert skip.any() and np.array_equal(~tiled.stored, skip)
    blocked = with_barriers(steps, {(0, 1): np.zeros(steps, bool)}, bars)[(0, 1)]
    t = tiled.tile
    for r in range(skip.shape[0]):
        for c in range(skip.shape[1]):
            assert skip[r, c] == blocked[r * t:(r + 1) * t, c * t:(c + 1) * t].all()
    pair = manifest["pairs"]["pair_0_1"]
    assert pair["storage"] == "tiles" and pair["computed_cells"] == tiled.stored_cells()
    assert pair["computed_cells"] + pair["skipped_cells"] == steps[0] * steps[1]
    plies = {p["ply"]: p for p in manifest["layup"]["plies"]}
    assert set(plies) == {0, 2} and all(p["courses_laid"] >= 1 for p in plies.values())
    assert manifest["layup"]["total"]["courses_laid"] == sum(
        p["courses_laid"] for p in plies.values())
    assert main(["audit", str(plies_run), "--samples", "12"]) == 0
    capsys.readouterr()


def test_multi_ply_matrix_equals_the_dense_computation(plies_run):
    """Every computed tile is bit-identical to the dense matrix of the same programs; the
    tiled dp and the dense dp (barriers ORed in) give the run's makespan."""
    import robots
    from robots import fk_links
    from sim.collision import collision_matrix, prepare_links

    programs = _programs(plies_run)
    steps = tuple(p.n_steps for p in programs)
    cell = robots.build_cell(robots.load_cell_toml(plies_run / "cell.toml"),
                             plies_run / "robots")
    links = [prepare_links(u.collision_links, u.name) for u in cell.units]
    poses = [fk_links(u, p.q) for u, p in zip(cell.units, programs, strict=True)]
    clearance = rundir.read_clearance_m(plies_run)
    dense = collision_matrix(links[0], poses[0], links[1], poses[1], clearance_m=clearance,
                             executor="serial", progress=False)
    tiled = rundir.load_pair_tiles(plies_run, 0, 1)
    computed = tiled.computed_mask()
    assert np.array_equal(tiled.dense()[computed], dense[computed])
    assert tiled.true_stored_cells() == int(dense[computed].sum())
    bars = ply_barriers(programs, (0, 2))
    waits = [p.can_wait for p in programs]
    want = scheduler.solve(scheduler.CoordinationSpace(
        steps, with_barriers(steps, {(0, 1): dense}, bars), waits))
    barred = with_barriers(steps, {(0, 1): tiled}, bars)[(0, 1)]
    assert isinstance(barred, TiledMatrix)
    path, makespan, _ = dp_tiled(barred, *scheduler.CoordinationSpace(
        steps, {(0, 1): barred}, waits).can_wait)
    sched = json.loads((plies_run / "schedule.json").read_text())
    assert makespan == want.makespan_steps == sched["makespan_steps"]
    assert np.array_equal(path, want.path)


def test_tiles_file_round_trip_and_checksum(tmp_path):
    """A tiled pair reads back bit for bit (dense when small, tiled above the limit); a file
    whose bits fail their checksum is refused by name."""
    from robots.errors import InputFileError
    from robots.files import atomic_save_npz, load_npz

    rng = np.random.default_rng(1)
    m = rng.random((70, 50)) < 0.2
    stored = rng.random((9, 7)) < 0.6
    tiled = TiledMatrix.from_dense(m, 8, stored)
    rundir.write_pair_matrix(tmp_path, 0, 1, tiled)
    assert rundir.stored_pair_file(tmp_path, 0, 1) == rundir.pair_tiles_file(0, 1)
    assert rundir.pair_indices(tmp_path) == [(0, 1)]
    back = rundir.load_pair_tiles(tmp_path, 0, 1)
    assert np.array_equal(back.bits, tiled.bits) and np.array_equal(back.offsets, tiled.offsets)
    assert np.array_equal(rundir.load_pair_matrix(tmp_path, 0, 1, (70, 50)), tiled.dense())
    assert isinstance(rundir.load_pair_matrix(tmp_path, 0, 1, dense_max_cells=100), TiledMatrix)
    assert np.array_equal(rundir.load_pair_computed(tmp_path, 0, 1), tiled.computed_mask())
    path = tmp_path / rundir.pair_tiles_file(0, 1)
    arrays = load_npz(path)
    arrays["bits"] = arrays["bits"].copy()
    arrays["bits"][0] ^= 1
    atomic_save_npz(path, arrays)
    with pytest.raises(InputFileError, match="checksum"):
        rundir.load_pair_tiles(tmp_path, 0, 1)
    # a dense matrix written for the pair replaces the tiled file
    rundir.write_pair_matrix(tmp_path, 0, 1, m)
    assert not path.exists() and rundir.load_pair_computed(tmp_path, 0, 1) is None


def test_executable_stage_runs_on_a_tiled_pair(plies_run, tmp_path, monkeypatch):
    """`sim schedule --executable` with the pair read tiled (as a whole part's is) writes
    the executable files from the tie-broken schedule (the tiled tie-break: the dense one's
    path); its interlocks and executed steps equal those computed on the dense matrix, and
    the execution is collision-free."""
    import shutil

    from sim.execution.run import limits_of, make_executable

    run = tmp_path / "run"
    shutil.copytree(plies_run, run)
    monkeypatch.setattr(rundir, "DENSE_READ_CELLS", 0)  # every tiled pair stays tiled
    arrays = rundir.load_run_arrays(run)
    assert isinstance(arrays.pair_matrices[(0, 1)], TiledMatrix)
    assert main(["schedule", str(run), "--executable"]) == 0
    sched = json.loads((run / "schedule.json").read_text())
    assert sched["feasible"] and sched["tiled_pairs"] == ["pair_0_1"]
    assert "tie_break_skipped" not in sched and sched["executed_collisions"] == 0
    interlocks = json.loads((run / "interlocks.json").read_text())["interlocks"]
    assert interlocks and (run / "executed" / "robot1.npz").is_file()
    # the same executable from the dense matrix (barriers ORed in) and the same path
    import robots

    programs = _programs(run)
    cell = robots.build_cell(robots.load_cell_toml(run / "cell.toml"), tmp_path / "robots")
    limits = limits_of(cell.units, json.loads((run / "manifest.json").read_text())
                       ["job_config"]["jerk_per_acc"])
    dense = {(0, 1): arrays.pair_matrices[(0, 1)].dense()}
    path = np.asarray(sched["path"], dtype=np.int64)
    from sim.execution.run import moving_masks

    tie = scheduler.solve(scheduler.CoordinationSpace(arrays.step_counts, dense,
                                                      arrays.can_wait),
                          moving=moving_masks(programs, limits))
    assert np.array_equal(tie.path, path) and tie.waits_in_motion == sched["waits_in_motion"]
    want = make_executable(programs, limits, dense, path)
    got = make_executable(programs, limits, arrays.pair_matrices, path)
    assert [il.to_json() for il in want.interlocks] == interlocks
    assert got.interlocks == want.interlocks and np.array_equal(got.sigma, want.sigma)
    assert not got.collisions
