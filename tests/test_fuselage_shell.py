"""The fuselage half-shell cell (``--layout fuselage``): the gantry mounting, the bands the
four rails share the half-shell in, every course laid, and the run end to end."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TEST_SCALE

import robots
from jobs import JobConfig, default_plybook, make_part, plan_ply_courses, plan_programs
from jobs.assignment import cut_courses, rail_axis, rail_groups
from sim.cli import main


@pytest.fixture(scope="module")
def shell_cell(tmp_path_factory):
    return robots.build_cell(robots.preset_cell(4, "fuselage"),
                             tmp_path_factory.mktemp("shell") / "cell")


def _base_pose(cell_model, k: int) -> np.ndarray:
    """World pose (4, 4) of unit ``k``'s arm base link at its home rail position."""
    unit = cell_model.units[k]
    rail = cell_model.config.rail(unit.config.rail)
    T = np.eye(4)
    T[:3, 3] = (unit.config.home_rail_m, rail.y_m, rail.height_m)
    return T @ unit.config.T_carriage_mount(rail)


def test_fuselage_cell_roundtrips_and_mounts(shell_cell, tmp_path):
    """The cell survives cell.toml; each gantry arm base is the other side's floor arm base
    turned 90 degrees about the barrel axis; only 4 units are accepted."""
    cell = shell_cell.config
    assert robots.load_cell_toml(robots.save_cell_toml(cell, tmp_path / "c.toml")) == cell
    assert [cell.rail(u.rail).overhead for u in cell.units] == [False, True, True, False]
    axis = np.array([0.0, 0.0, robots.config.FUSELAGE_RIM_Z_M])
    for gantry, floor, turn in ((1, 3, np.pi / 2), (2, 0, -np.pi / 2)):
        R = robots.config.rpy_matrix((turn, 0.0, 0.0))
        Tf, Tg = _base_pose(shell_cell, floor), _base_pose(shell_cell, gantry)
        np.testing.assert_allclose(Tg[:3, :3], R @ Tf[:3, :3], atol=1e-9)
        # across the rails (x is the home rail position)
        np.testing.assert_allclose(Tg[1:3, 3], (R @ (Tf[:3, 3] - axis) + axis)[1:], atol=1e-9)
        assert shell_cell.units[gantry].home_q[1:] == pytest.approx(
            shell_cell.units[floor].home_q[1:])
    with pytest.raises(robots.ConfigError, match="4 units"):
        robots.preset_cell(2, "fuselage")


def test_half_shell_bands_cover_every_course(shell_cell):
    """Every course of every ply of the half-shell is cut into pieces of the four rails'
    bands that add up to the whole course (nothing is dropped between two bands), and each
    rail's band is one connected quarter-ish of the hoop."""
    groups = rail_groups(shell_cell, make_part("fuselage_half"))
    assert len(groups) == 4 and all(g.part is groups[0].part for g in groups)
    cfg = JobConfig(course_step_m=0.02)
    origin, direction = rail_axis(shell_cell.units[0])
    for p, ply in enumerate(default_plybook()):
        courses = plan_ply_courses(groups[0].part, ply, ply_index=p, step_m=cfg.course_step_m)
        total = {c.index: 0.0 for c in courses}
        for g in groups:
            for piece in cut_courses(list(courses), g.part, cfg, origin, direction, [], g):
                total[piece.index] += piece.length_m
        for c in courses:
            # each cut loses at most one sample step
            assert total[c.index] == pytest.approx(c.length_m, abs=4 * cfg.course_step_m), (p,
                                                                                        c.index)
    # the bands in robot order around the hoop: -y side, -y crown, +y crown, +y side
    part = groups[0].part
    ang = np.linspace(-np.pi / 2, np.pi / 2, 181)
    pts = np.stack([np.zeros_like(ang), np.sin(ang), np.cos(ang)], 1)
    pts = pts @ part.T_world_part[:3, :3].T + part.T_world_part[:3, 3]
    from jobs.assignment import facing_group
    band = facing_group(pts, (pts - part.T_world_part[:3, 3]), groups[0].facing_bases_m,
                        direction)
    robot_of = np.array([groups[b].unit_indices[0] for b in band])
    assert (np.diff(robot_of) >= 0).all() and set(robot_of) == {0, 1, 2, 3}


def _lays_every_piece(cell_model, cfg: JobConfig) -> None:
    unreachable: list = []
    programs = plan_programs(cell_model, make_part("fuselage_half"), default_plybook(), cfg,
                             unreachable=unreachable)
    assert unreachable == []
    assert all(len(p.jobs) > 0 for p in programs)


def test_half_shell_programs_lay_their_courses(shell_cell):
    """2 courses per unit (one course in each band): every unit reaches its courses, no
    course is left out."""
    _lays_every_piece(shell_cell, JobConfig(validate=False, keepout_fallback=False))


@pytest.mark.slow
@pytest.mark.skipif(TEST_SCALE != "full", reason="minutes of IK; the small form is "
                    "test_half_shell_programs_lay_their_courses")
@pytest.mark.parametrize("ply", [0, 1, 2, 3])
def test_half_shell_whole_ply_is_reached(shell_cell, ply):
    """A whole ply of the half-shell: every piece of every course reached by its unit."""
    _lays_every_piece(shell_cell, JobConfig(full_ply=True, plies=(ply,), validate=False,
                                            course_step_m=0.02, keepout_fallback=False))


def test_four_units_lay_the_half_shell(tmp_path):
    """``--robots 4 --part fuselage_half --courses 1`` (the fuselage layout): feasible, no pair
    matrix all True or colliding all along its diagonal, start and goal free, nothing left
    out; sampled cells agree with PyBullet."""
    from test_pipeline_production import BRISK, _check_run

    out = tmp_path / "shell-4r"
    assert main(["generate", "--robots", "4", "--part", "fuselage_half", "--courses", "1",
                 "--no-record", "--out", str(out), *BRISK]) == 0
    manifest = _check_run(out, 4, clear_sequence=False)
    assert manifest["layup"]["unreachable_courses"] == []
    assert manifest["cell_preset"] == "fuselage_4"
    (ply,) = manifest["layup"]["plies"]
    assert ply["courses_laid"] >= 1
    assert main(["audit", str(out), "--samples", "20"]) == 0
