"""End-to-end `sim generate` on small real scenarios (one brisk course per unit)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from robots.files import sha256_file
from sim.cli import main

# One course per unit on the wing cover, at a brisk pace, 0.3 m from the shared zone
# boundary: ~750 steps per robot, a few seconds of collision checks.
BRISK = ["--quiet", "--executor", "serial", "--job", "courses_per_unit=1",
         "--job", "speed_mps=1.5", "--job", "approach_speed_mps=1.0",
         "--job", "accel_mps2=3.0", "--job", "approach_accel_mps2=3.0",
         "--job", "approach_height_m=0.01", "--job", "end=stay"]
SMALL = ["--part", "wingcover", "--job", "boundary_margin_m=0.3", *BRISK]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "coupon-2r"
    assert main(["generate", "--robots", "2", "--out", str(out), *SMALL]) == 0
    return out


def test_run_directory_layout_and_checksums(run_dir):
    """The run directory holds every promised file and the manifest's checksums match."""
    manifest = json.loads((run_dir / "manifest.json").read_text())
    for rel in ("robots/robot0.urdf", "robots/robot1.urdf", "programs/robot0.npz",
                "programs/robot1.npz", "collision/pair_0_1.npy", "schedule.json", "cell.toml",
                "courses.npz", "static/part.stl", "recordings/scheduled.rrd"):
        assert (run_dir / rel).is_file(), rel
        assert manifest["files_sha256"][rel] == sha256_file(run_dir / rel), rel
    assert manifest["dt_s"] == 0.004 and manifest["clearance_m"] == 0.01
    assert set(manifest["versions"]) >= {"numpy", "python-fcl", "pybullet", "rerun-sdk"}
    assert manifest["job_config"]["courses_per_unit"] == 1


def test_matrix_and_schedule_are_consistent(run_dir):
    """Matrix shape = step counts; the schedule is a valid collision-free path in it."""
    import scheduler
    from jobs import load_program
    from sim.rundir import load_run_space

    manifest = json.loads((run_dir / "manifest.json").read_text())
    programs = [load_program(run_dir / f"programs/robot{k}.npz") for k in range(2)]
    m = np.load(run_dir / "collision/pair_0_1.npy", allow_pickle=False)
    assert m.dtype == bool
    assert m.shape == tuple(manifest["step_counts"]) == tuple(p.n_steps for p in programs)
    sched = json.loads((run_dir / "schedule.json").read_text())
    space = load_run_space(run_dir)
    assert sched["feasible"]
    path = np.array(sched["path"])
    scheduler.check_path(space, path)
    assert sched["makespan_steps"] == len(path) - 1 == manifest["makespans"]["optimal_steps"]
    # dp is exact: nothing shorter exists.
    assert scheduler.solve(space, algo="astar").makespan_steps == sched["makespan_steps"]


def test_matrix_agrees_with_pybullet_and_the_recording_is_clear(run_dir):
    """An independent engine (PyBullet's own kinematics and distances) agrees with the real
    run's matrix on sampled cells, and the recording of the schedule shows no clearance
    violation. (This small scenario keeps the units 0.3 m from the zone boundary, so its
    cells are free; collision cells are audited in tests/test_collision_audit.py.)"""
    from sim.collision import audit_run
    from sim.recording import review_recording

    m = np.load(run_dir / "collision/pair_0_1.npy", allow_pickle=False)
    assert not m.all()
    (report,) = audit_run(run_dir, samples=16, seed=2)
    assert report.n_checked == 16 and report.ok, report.as_dict()["disagreements"]
    review = review_recording(run_dir / "recordings" / "scheduled.rrd")
    assert review["violations"] == []


def test_same_config_gives_identical_bits(run_dir, tmp_path):
    """A second run of the same config in a fresh directory writes the same bytes."""
    out = tmp_path / "again"
    assert main(["generate", "--robots", "2", "--out", str(out), "--no-record", *SMALL]) == 0
    for rel in ("programs/robot0.npz", "programs/robot1.npz", "collision/pair_0_1.npy",
                "schedule.json", "robots/robot0.urdf", "courses.npz", "cell.toml",
                "executed/robot0.npz", "interlocks.json", "controller/robot1.csv"):
        a, b = (run_dir / rel).read_bytes(), (out / rel).read_bytes()
        if rel.endswith(".urdf"):  # absolute mesh paths name the run directory
            a = a.replace(str(run_dir.resolve()).encode(), b"RUN")
            b = b.replace(str(out.resolve()).encode(), b"RUN")
        assert a == b, rel


def test_executed_motion_interlocks_and_controller_files(run_dir, tmp_path, capsys):
    """executed/, interlocks.json and controller/ agree with schedule.json's figures; the
    limit fractions re-measured by finite differences match; `sim schedule --executable`
    and `sim review` report the same."""
    import shutil

    from robots.files import load_npz
    from sim.execution.export import read_controller_csv

    sched = json.loads((run_dir / "schedule.json").read_text())
    interlocks = json.loads((run_dir / "interlocks.json").read_text())
    assert interlocks["count"] == sched["interlocks"] == len(interlocks["interlocks"])
    assert sched["executed_collisions"] == 0
    assert sched["waits_in_motion"] == 0
    assert sched["executable_makespan_steps"] <= 1.02 * sched["makespan_steps"]
    assert not [v for v in sched["limit_violations"] if not v["inherited"]]
    ticks = sched["executable_makespan_steps"] + 1
    import robots

    units = robots.build_cell(robots.load_cell_toml(run_dir / "cell.toml"), tmp_path / "c").units
    for k in range(2):
        ex = load_npz(run_dir / f"executed/robot{k}.npz",
                      required=("t", "q", "T_world_tcp", "phase", "step"))
        assert ex["q"].shape == (ticks, 7) and ex["T_world_tcp"].shape == (ticks, 4, 4)
        assert ex["t"][1] - ex["t"][0] == pytest.approx(0.004)
        assert np.all(np.diff(ex["step"]) >= 0)
        v = np.diff(ex["q"], axis=0) / 0.004  # finite differences at 4 ms
        a = np.diff(v, axis=0) / 0.004
        j = np.diff(a, axis=0) / 0.004
        lim = sched["limit_fractions_per_robot"][k]
        unit = units[k]
        jerk = unit.acc_limit * json.loads((run_dir / "manifest.json").read_text())[
            "job_config"]["jerk_per_acc"]
        for d, limit, kind in ((v, unit.vel_limit, "vel"), (a, unit.acc_limit, "acc"),
                               (j, jerk, "jerk")):
            assert (np.abs(d) / limit).max() == pytest.approx(lim[kind], abs=1e-5), kind
        csv = read_controller_csv(run_dir / f"controller/robot{k}.csv")
        assert np.array_equal(csv.q, ex["q"]) and np.array_equal(csv.step, ex["step"])
    copy = tmp_path / "again"
    shutil.copytree(run_dir, copy)
    assert main(["schedule", str(copy), "--executable", "--json"]) == 0
    again = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("executable_makespan_s", "interlocks", "limit_fractions", "makespan_steps"):
        assert again[key] == sched[key], key
    assert main(["review", str(run_dir / "recordings" / "scheduled.rrd"), "--json"]) == 0
    review = json.loads(capsys.readouterr().out)
    assert review["frames"] == ticks
    assert review["executable"]["interlocks"] == sched["interlocks"]


def test_executable_updates_the_manifest_digests(run_dir, tmp_path, capsys):
    """`sim schedule RUN_DIR --executable` (astar: other schedule.json bytes) records the new
    files' digests, so the run reads again untampered; a later edit is still caught."""
    import shutil

    from robots.files import TamperedFilesError
    from sim import rundir

    copy = tmp_path / "exec-again"
    shutil.copytree(run_dir, copy)
    before = (copy / "schedule.json").read_bytes()
    assert main(["schedule", str(copy), "--executable", "--algo", "astar", "--json"]) == 0
    assert (copy / "schedule.json").read_bytes() != before  # "algo", "visited" changed
    manifest = json.loads((copy / "manifest.json").read_text())
    for rel in ("schedule.json", "interlocks.json", "executed/robot0.npz",
                "controller/robot1.csv", "programs/robot0.npz"):
        assert manifest["files_sha256"][rel] == sha256_file(copy / rel), rel
    rundir.verify(copy)
    capsys.readouterr()
    assert main(["schedule", str(copy), "--json"]) == 0  # reads through the verifying reader
    assert json.loads(capsys.readouterr().out)["feasible"]
    with open(copy / "interlocks.json", "a", encoding="utf-8") as f:
        f.write(" ")
    with pytest.raises(TamperedFilesError, match="interlocks.json"):
        rundir.verify(copy)


def test_rerun_in_place_resumes_and_other_config_is_refused(run_dir, capsys):
    """Re-running reuses the finished matrices; a different config in the same dir is refused."""
    before = sha256_file(run_dir / "collision/pair_0_1.npy")
    assert main(["generate", "--robots", "2", "--out", str(run_dir), "--no-record",
                 *SMALL]) == 0
    assert sha256_file(run_dir / "collision/pair_0_1.npy") == before
    capsys.readouterr()
    assert main(["generate", "--robots", "2", "--out", str(run_dir), "--clearance", "0.02",
                 *SMALL]) == 2
    err = capsys.readouterr().err
    assert "different config" in err and "Traceback" not in err


def test_infeasible_run_keeps_its_work_and_exits_3(tmp_path, capsys):
    """Both units' only course at the shared boundary: no schedule, exit 3, files kept."""
    out = tmp_path / "blocked"
    code = main(["generate", "--robots", "2", "--out", str(out), "--part", "wingcover",
                 "--no-record", *BRISK])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "no collision-free schedule" in err and "Traceback" not in err
    # the blocking state names both units, their steps and the links in contact
    assert "in contact there: robot0 at its step" in err and "mm apart" in err
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["feasible"] is False
    assert ("start state" in err) == (sched["farthest_state"] is None)
    assert np.load(out / "collision/pair_0_1.npy").any()
    assert (out / "manifest.json").is_file()


def test_default_job_is_the_whole_ply_and_courses_keeps_the_demo(tmp_path, capsys):
    """`sim generate` lays every course of ply 0 by default with 2 units; a course count
    (--courses N or --job courses_per_unit=N) selects the quick demo; 3-4 units, the
    fuselage parts and the one-rail layout keep the demo by default; --courses with
    --full-ply is refused."""
    from sim.pipeline import GenerateConfig

    assert GenerateConfig().full_ply is True
    assert GenerateConfig(part="coupon").full_ply is True
    assert GenerateConfig(robots=4).full_ply is False
    assert GenerateConfig(robots=4, full_ply=True).full_ply is True
    assert GenerateConfig(job_options=(("courses_per_unit", 2),)).full_ply is False
    assert GenerateConfig(part="fuselage").full_ply is False
    assert GenerateConfig(robots=4, part="fuselage_half", layout="fuselage").full_ply is False
    assert GenerateConfig(robots=3, layout="one_rail").full_ply is False
    assert GenerateConfig(robots=3, layout="one_rail", full_ply=True).full_ply is True
    code = main(["generate", "--courses", "2", "--full-ply", "--out", str(tmp_path / "x"),
                 "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "choose one" in err and "Traceback" not in err, err
    assert not (tmp_path / "x").exists()


def test_bad_inputs_give_clear_errors(tmp_path, capsys):
    """Unknown parts, job fields and robot counts are reported by name, without a traceback."""
    cases = [(["--part", "no_such_part"], "no_such_part"),
             (["--job", "warp_speed=9"], "warp_speed"),
             (["--robots", "7"], "--robots 7")]
    for extra, needle in cases:
        code = main(["generate", "--out", str(tmp_path / "x"), "--quiet", *extra])
        err = capsys.readouterr().err
        assert code == 2, extra
        assert needle in err and "Traceback" not in err, err


def test_cli_help_imports_no_heavy_stack():
    """`sim --help` stays instant: building the parser imports no heavy engine."""
    code = ("import sys, sim.cli; sim.cli.build_parser(); "
            "heavy = [m for m in ('torch', 'pybullet', 'rerun', 'ray', 'fcl', 'trimesh', "
            "'numba', 'gymnasium') if m in sys.modules]; print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
