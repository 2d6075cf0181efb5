"""End to end through `sim`'s CLI what test_pipeline does not cover: 3 and 4 robots, `--cell`,
`--executor ray`, the job options order / assignment / end, `sim schedule` on a run directory
and `--algo dqn`, `sim record` and `sim review` through the CLI. The 3- and 4-unit runs are
also the production checks of 3 and 4 units on two rails (every pair matrix, the sufficient
condition, PyBullet's audit): one pipeline run each serves both."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robots import preset_cell, save_cell_toml
from sim.cli import main

# One brisk course per unit (as in test_pipeline): ~750 steps per robot.
BRISK = ["--quiet", "--job", "courses_per_unit=1", "--job", "speed_mps=1.5",
         "--job", "approach_speed_mps=1.0", "--job", "accel_mps2=3.0",
         "--job", "approach_accel_mps2=3.0", "--job", "approach_height_m=0.01",
         "--job", "boundary_margin_m=0.3"]


def _check_run(out, n_robots: int) -> dict:
    """The run directory has every program and pair, and its schedule is a valid path."""
    import scheduler
    from sim.rundir import load_run_space

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["robots"] == n_robots
    pairs = sorted(p.stem for p in (out / "collision").glob("pair_*_*.npy"))
    assert pairs == [f"pair_{a}_{b}" for a in range(n_robots) for b in range(a + 1, n_robots)]
    schedule = json.loads((out / "schedule.json").read_text())
    assert schedule["feasible"]
    space = load_run_space(out)
    scheduler.check_path(space, np.array(schedule["path"]))
    assert schedule["makespan_steps"] < schedule["sequential_steps"]
    return manifest


@pytest.fixture(scope="module")
def four_robot_run(tmp_path_factory):
    """`sim generate --cell FILE` of the 4-robot preset, order/assignment/end set."""
    root = tmp_path_factory.mktemp("e2e4")
    cell = root / "four.toml"
    save_cell_toml(preset_cell(4), cell)
    out = root / "run4"
    status = main(["generate", "--robots", "4", "--cell", str(cell), "--out", str(out),
                   "--no-record", "--executor", "serial", *BRISK, "--job", "order=inside_out",
                   "--job", "assignment=balanced", "--job", "end=park"])
    assert status == 0
    return out


def test_four_robots_from_a_cell_file_with_job_options(four_robot_run, capsys):
    """4 units (two rails) from a TOML cell: 6 pair matrices, a valid schedule, groups solved
    and merged, the options recorded; sampled cells agree with PyBullet."""
    from test_pipeline_production import _check_run as check_production_run

    manifest = _check_run(four_robot_run, 4)
    check_production_run(four_robot_run, 4)
    assert main(["audit", str(four_robot_run), "--samples", "20"]) == 0
    capsys.readouterr()
    job = manifest["job_config"]
    assert (job["order"], job["assignment"], job["end"]) == ("inside_out", "balanced", "park")
    assert manifest["config"]["cell_toml"].endswith("four.toml")


def test_schedule_the_run_through_the_cli(four_robot_run, capsys):
    """`sim schedule RUN --json` reads the run directory and finds the stored makespan."""
    stored = json.loads((four_robot_run / "schedule.json").read_text())
    assert main(["schedule", str(four_robot_run), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["makespan_steps"] == stored["makespan_steps"]
    assert result["step_counts"] == json.loads(
        (four_robot_run / "manifest.json").read_text())["step_counts"]


def test_record_and_review_through_the_cli(tmp_path, capsys):
    """`sim record RUN --out F.rrd` then `sim review F.rrd --json`: the scheduled motion shows
    waits and no clearance violation; `--unscheduled` shows the collision it avoids."""
    from sim.recording.demo import write_demo_run

    run = write_demo_run(tmp_path / "demo", n_steps=(30, 26))
    rrd = tmp_path / "scheduled.rrd"
    assert main(["record", str(run), "--out", str(rrd), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["review", str(rrd), "--json"]) == 0
    review = json.loads(capsys.readouterr().out)
    assert review["violations"] == [] and sum(review["waits_steps"].values()) > 0
    raw = tmp_path / "unscheduled.rrd"
    assert main(["record", str(run), "--out", str(raw), "--unscheduled", "--quiet"]) == 0
    capsys.readouterr()
    assert main(["review", str(raw), "--json"]) == 4  # a clearance violation: status 4
    assert json.loads(capsys.readouterr().out)["violations"]


def test_three_robots_on_ray(tmp_path):
    """`--robots 3 --executor ray` (a private local Ray instance), two rails: 3 pairs, a valid
    schedule, groups solved and merged; sampled cells agree with PyBullet. (That Ray gives
    the serial executor's bits is tests/test_collision_tiles.py's.) The zones meet without a
    margin, so pair (0, 1) interacts and its tiles are computed on Ray (with BRISK's margin
    every pair is swept apart and no task would reach Ray)."""
    from test_pipeline_production import _check_run as check_production_run

    out = tmp_path / "run3"
    assert main(["generate", "--robots", "3", "--out", str(out), "--no-record",
                 "--executor", "ray", "--workers", "2", *BRISK,
                 "--job", "boundary_margin_m=0.0"]) == 0
    pairs = _check_run(out, 3)["pairs"]
    assert not pairs["pair_0_1"].get("swept_apart") and pairs["pair_0_1"]["collision_fraction"] > 0
    check_production_run(out, 3)
    assert main(["audit", str(out), "--samples", "20"]) == 0


def test_schedule_algo_dqn_through_the_cli(tmp_path, capsys):
    """`sim schedule M.npy --algo dqn` with the packaged policy: a valid schedule no shorter
    than the exact dp's."""
    import scheduler
    from robots.files import atomic_save_npy

    matrix = scheduler.reallike_matrix(np.random.default_rng(4), 40, 40)
    atomic_save_npy(tmp_path / "m.npy", matrix)
    assert main(["schedule", str(tmp_path / "m.npy"), "--json"]) == 0
    exact = json.loads(capsys.readouterr().out)
    status = main(["schedule", str(tmp_path / "m.npy"), "--algo", "dqn", "--json"])
    learned = json.loads(capsys.readouterr().out)
    if status == 3:  # the learned policy may get stuck: then it says so, it never cheats
        assert not learned["feasible"]
        return
    assert status == 0 and learned["algo"] == "dqn"
    scheduler.check_path(scheduler.CoordinationSpace.from_matrix(matrix),
                         np.array(learned["path"]))
    assert learned["makespan_steps"] >= exact["makespan_steps"]
