"""Production layups end to end at small scale: a whole ply, 3 and 4 units, parks out of the
way; every schedule checked against every pair matrix, matrices audited with PyBullet."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_SCALE

from scheduler import check_path
from sim.cli import main
from sim.rundir import load_run_space as load_space

# brisk motions keep the programs short; the coupon's ply 0 has 5 courses
BRISK = ["--quiet", "--executor", "serial",
         "--job", "speed_mps=1.5", "--job", "approach_speed_mps=1.0",
         "--job", "accel_mps2=3.0", "--job", "approach_accel_mps2=3.0",
         "--job", "approach_height_m=0.01"]


def _check_run(out: Path, n_robots: int, clear_sequence: bool = True) -> dict:
    """Feasible schedule, path valid for every pair matrix, no pair all True, start and
    goal free (and, with ``clear_sequence``, FCL's sufficient condition of
    ``jobs.clearance_conflicts`` holds too); returns the manifest."""
    manifest = json.loads((out / "manifest.json").read_text())
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["feasible"]
    space = load_space(out)
    assert space.n_robots == n_robots
    path = np.asarray(sched["path"], dtype=np.int64)
    assert path.shape == (sched["makespan_steps"] + 1, n_robots)
    check_path(space, path)
    for (a, b), m in space.pair_matrices.items():
        assert not m.all(), (a, b)
        assert not m[np.arange(min(m.shape)), np.arange(min(m.shape))].all(), (a, b)
    assert not space.collides(space.origin) and not space.collides(space.goal)
    assert sorted(r for g in sched["groups"] for r in g) == list(range(n_robots))
    if clear_sequence:
        assert manifest["layup"]["clearance_conflicts"] == []
    return manifest


@pytest.fixture(scope="module")
def full_ply_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prod") / "coupon-full"
    assert main(["generate", "--robots", "2", "--part", "coupon", "--full-ply",
                 "--out", str(out), *BRISK]) == 0
    return out


@pytest.mark.slow
@pytest.mark.skipif(TEST_SCALE != "full", reason="minutes of collision checks; the small "
                    "form is test_whole_ply_programs_park_out_of_the_way")
def test_whole_ply_is_laid_scheduled_audited_and_recorded(full_ply_run, capsys):
    """Every course of the coupon's ply 0 is laid and scheduled; the manifest reports it
    per ply; sampled cells agree with PyBullet; the recording shows no violation."""
    manifest = _check_run(full_ply_run, 2)
    (ply,) = manifest["layup"]["plies"]
    assert ply["ply"] == 0 and ply["courses_laid"] == ply["courses_planned"] == 5
    assert 0.5 * ply["ply_area_m2"] < ply["area_covered_m2"] <= 1.2 * ply["ply_area_m2"]
    assert 0 < ply["layup_time_s"] and 0 < ply["makespan_s"] <= manifest["makespans"][
        "optimal_seconds"]
    assert manifest["layup"]["unreachable_courses"] == []
    assert main(["audit", str(full_ply_run), "--samples", "40"]) == 0
    capsys.readouterr()
    assert main(["review", str(full_ply_run / "recordings" / "scheduled.rrd"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert not summary["violations"]


def test_whole_ply_programs_park_out_of_the_way(tmp_path):
    """A whole ply of the coupon: every course laid, each unit parks at the outer end of
    its rail, and FCL finds no finished or waiting unit in another's way."""
    import robots
    from jobs import JobConfig, clearance_conflicts, default_plybook, make_part, plan_programs

    cell = robots.build_cell(robots.preset_cell(2), tmp_path / "cell")
    part = make_part("coupon")
    cfg = JobConfig(full_ply=True, speed_mps=1.5, approach_speed_mps=1.0, accel_mps2=3.0,
                    approach_accel_mps2=3.0, approach_height_m=0.01, keepout_fallback=False)
    unreachable: list = []
    programs = plan_programs(cell, part, default_plybook(), cfg, unreachable=unreachable)
    assert unreachable == []
    laid = sorted(int(c) for p in programs for c in p.jobs[:, 2])
    assert sorted(set(laid)) == list(range(5))
    assert programs[0].q[-1, 0] == pytest.approx(cell.units[0].lower[0])
    assert programs[1].q[-1, 0] == pytest.approx(cell.units[1].upper[0])
    assert clearance_conflicts(cell, programs) == ()


# 3 and 4 units on two rails on the wing cover (feasible, groups solved and merged, every
# pair checked, sampled cells agree with PyBullet): tests/test_cli_e2e.py's 3-unit (Ray) and
# 4-unit (`--cell`) runs, checked there with this file's _check_run and `sim audit`.


def test_three_units_on_one_rail(tmp_path):
    """3 units in a row on one rail (``--layout one_rail``): every unit's program laid,
    the middle one parks mid-zone; the n-robot schedule is feasible and valid for every
    pair; sampled cells agree with PyBullet."""
    out = tmp_path / "wingcover-3r-one_rail"
    assert main(["generate", "--robots", "3", "--layout", "one_rail", "--part", "wingcover",
                 "--courses", "1", "--job", "boundary_margin_m=0.3", "--no-record",
                 "--out", str(out), *BRISK]) == 0
    manifest = _check_run(out, 3)
    assert manifest["cell_preset"] == "one_rail_3"
    assert main(["audit", str(out), "--samples", "20"]) == 0


@pytest.mark.slow
@pytest.mark.skipif(TEST_SCALE != "full", reason="about 5 min of collision checks; the small "
                    "form is test_three_units_on_one_rail")
def test_three_units_on_one_rail_interact(tmp_path):
    """2 courses per unit on one rail: the middle unit works at both its boundaries, both
    neighbour pairs have collision cells, and the three are solved as one group."""
    out = tmp_path / "wingcover-3r-one_rail"
    assert main(["generate", "--robots", "3", "--layout", "one_rail", "--part", "wingcover",
                 "--courses", "2", "--no-record", "--out", str(out), *BRISK]) == 0
    manifest = _check_run(out, 3)
    pairs = manifest["pairs"]
    assert pairs["pair_0_1"]["collision_fraction"] > 0
    assert pairs["pair_1_2"]["collision_fraction"] > 0
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["groups"] == [[0, 1, 2]]


def test_fuselage_boundary_course_is_laid_in_zone(tmp_path):
    """The fuselage's middle hoop course sits on the zone boundary: out of reach from
    either keep-out zone, it is laid by its unit with its carriage let in for that job
    only (no carriages-follow-heads fallback, nothing left out)."""
    import robots
    from jobs import JobConfig, default_plybook, make_part, plan_programs
    from jobs.planner import BOUNDARY_REACH_M

    cell = robots.build_cell(robots.preset_cell(2), tmp_path / "cell")
    cfg = JobConfig(keepout_fallback=False, validate=False)
    unreachable: list = []
    programs = plan_programs(cell, make_part("fuselage"), default_plybook(), cfg,
                             unreachable=unreachable)
    assert unreachable == []
    laid = sorted(int(c) for p in programs for c in p.jobs[:, 2])
    assert 14 in laid and len(laid) == len(set(laid)) == 4
    keep = cell.units[0].config.carriage_size_m[0] / 2 + cfg.rail_keepout_m
    for k, prog in enumerate(programs):
        inward = -prog.q[:, 0] if k == 0 else prog.q[:, 0]  # distance past the boundary
        boundary = np.isin(prog.job_id, prog.jobs[prog.jobs[:, 2] == 14, 0])
        before = np.arange(len(boundary)) < (np.flatnonzero(boundary)[0] if boundary.any()
                                             else len(boundary))
        # only the boundary job (laid last, then the park) brings the carriage in
        assert inward[before].min() >= keep - 1e-9
        assert inward.min() >= keep - max(BOUNDARY_REACH_M) - 1e-9
    assert any(np.isin(p.job_id, p.jobs[p.jobs[:, 2] == 14, 0]).any() for p in programs)


def test_four_units_on_the_fuselage(tmp_path):
    """4 units (two per rail) on the fuselage shell: feasible, no pair matrix all True or
    colliding all along its diagonal (the carriages stay in their zones), start and goal
    free, every course of the selection laid. The boundary course's carriage incursion
    can break the one-after-the-other sufficient condition; the exact schedule exists."""
    out = tmp_path / "fuselage-4r"
    assert main(["generate", "--robots", "4", "--part", "fuselage", "--courses", "1",
                 "--no-record", "--out", str(out), *BRISK]) == 0
    manifest = _check_run(out, 4, clear_sequence=False)
    assert manifest["layup"]["unreachable_courses"] == []
    for pair in manifest["pairs"].values():
        assert pair["collision_fraction"] < 0.5


def test_four_units_on_one_rail_keep_their_carriages_apart(tmp_path):
    """4 units in a row on one rail (1.15 m zones): every unit lays its courses with its
    carriage inside its own zone (validated, no carriages-follow-heads fallback), so the
    carriages never meet and the first poses are apart."""
    import robots
    from jobs import JobConfig, default_plybook, make_part, plan_programs
    from jobs.clearance import first_poses_touch

    cell = robots.build_cell(robots.one_rail_cell(4), tmp_path / "cell")
    programs = plan_programs(cell, make_part("wingcover"), default_plybook(),
                             JobConfig(keepout_fallback=False))
    assert all(len(p.jobs) == 2 for p in programs)
    half = cell.units[0].config.carriage_size_m[0] / 2
    for a, b in zip(programs, programs[1:]):
        assert a.q[:, 0].max() + half < b.q[:, 0].min() - half  # carriages never meet
    for k in range(3):
        assert not first_poses_touch(cell.units[k], programs[k].q[0], cell.units[k + 1],
                                     programs[k + 1].q[0], 0.02)


def test_four_units_on_one_rail(tmp_path):
    """4 units in a row on one rail (``--layout one_rail``, 2 courses each, brisk): every
    neighbour pair has collision cells, the four are one linked group, and its schedule is
    feasible and valid for every pair, start and goal free."""
    out = tmp_path / "wingcover-4r-one_rail"
    assert main(["generate", "--robots", "4", "--layout", "one_rail", "--part", "wingcover",
                 "--courses", "2", "--no-record", "--out", str(out), *BRISK]) == 0
    manifest = _check_run(out, 4, clear_sequence=False)
    assert manifest["cell_preset"] == "one_rail_4"
    pairs = manifest["pairs"]
    assert all(pairs[f"pair_{k}_{k + 1}"]["collision_fraction"] > 0 for k in range(3))
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["groups"] == [[0, 1, 2, 3]]
    assert sched["makespan_steps"] < sched["sequential_steps"]
