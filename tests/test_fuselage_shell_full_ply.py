"""The fuselage half-shell's whole ply with 4 units as one schedule (issue 11 item 5): the
swept-box certificate that leaves out the pairs that never meet, the n-unit pairs kept as
bit-packed tiles, and the linked 4-unit chain solved end to end at small scale."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

import robots
from jobs import JobConfig, default_plybook, make_part, plan_programs
from robots import fk_links
from scheduler import check_path
from sim import pipeline
from sim.cli import main
from sim.collision import collision_matrix, prepare_links
from sim.rundir import load_run_space


@pytest.fixture(scope="module")
def shell_programs(tmp_path_factory):
    """The half-shell cell's default job (one course per unit, brisk): links and poses."""
    cell = robots.build_cell(robots.preset_cell(4, "fuselage"),
                             tmp_path_factory.mktemp("shell-fp") / "cell")
    cfg = JobConfig(courses_per_unit=1, speed_mps=1.5, approach_speed_mps=1.0, accel_mps2=3.0,
                    approach_accel_mps2=3.0, approach_height_m=0.01)
    programs = plan_programs(cell, make_part("fuselage_half"), default_plybook(), cfg)
    links = [prepare_links(u.collision_links, u.name) for u in cell.units]
    poses = [fk_links(u, p.q) for u, p in zip(cell.units, programs)]
    return links, poses


def test_swept_boxes_contain_every_vertex(shell_programs):
    """Every vertex of every link at every 7th step (and the last) lies in its swept box."""
    links, poses = shell_programs
    for ls, T in zip(links, poses):
        box = pipeline.swept_boxes(ls, T)
        assert box.shape == (ls.n_links, 2, 3) and (box[:, 0] <= box[:, 1]).all()
        steps = np.r_[0:len(T):7, len(T) - 1]
        for link in range(ls.n_links):
            v, _ = ls.link_mesh(link)
            world = T[steps, link, :3, :3] @ v.T + T[steps, link, :3, 3:]  # (S, 3, V)
            assert (world.min(axis=(0, 2)) >= box[link, 0] - 1e-12).all()
            assert (world.max(axis=(0, 2)) <= box[link, 1] + 1e-12).all()


def test_swept_apart_pairs_are_free_and_meeting_pairs_are_not_certified(shell_programs):
    """A pair the swept boxes certify apart has an all-False computed matrix; the pairs
    whose units meet (each side band with its crown band: 10-13 % collision cells in the
    default job) are not certified; a clearance wider than the cell certifies nothing."""
    links, poses = shell_programs
    boxes = [pipeline.swept_boxes(ls, T) for ls, T in zip(links, poses)]
    apart = {(a, b) for a, b in itertools.combinations(range(4), 2)
             if pipeline.swept_apart(boxes[a], boxes[b], 0.01)}
    assert (0, 3) in apart and (0, 1) not in apart and (2, 3) not in apart
    for a, b in apart:
        m = collision_matrix(links[a], poses[a], links[b], poses[b], clearance_m=0.01,
                             executor="serial", progress=False)
        assert not m.any(), (a, b)
    assert not any(pipeline.swept_apart(boxes[a], boxes[b], 50.0)
                   for a, b in itertools.combinations(range(4), 2))


BRISK = ["--quiet", "--executor", "serial",
         "--job", "speed_mps=1.5", "--job", "approach_speed_mps=1.0",
         "--job", "accel_mps2=3.0", "--job", "approach_accel_mps2=3.0",
         "--job", "approach_height_m=0.01"]


def test_half_shell_linked_chain_end_to_end(tmp_path, monkeypatch):
    """The whole-ply path at small scale: every unit lays two neighbouring hoop courses of
    its band at the barrel's middle (``--courses 2 --job course_stride=1 --job
    boundary_margin_m=0.8``: 0.8 m from the home positions at x = -+0.81 m, where the
    whole ply's units meet), so the four bands chain (0,1), (1,2), (2,3) into one linked
    group of 4 as in the whole ply; every pair stored as tiles (the whole ply's storage,
    the threshold lowered), the far pairs certified apart; the schedule is feasible and
    checked against every pair matrix, no pair all True, start and goal free; the manifest
    reports the ply's coverage."""
    monkeypatch.setattr(pipeline, "N_UNIT_TILED_CELLS", 1 << 16)
    out = tmp_path / "shell-chain"
    assert main(["generate", "--robots", "4", "--part", "fuselage_half", "--courses", "2",
                 "--job", "course_stride=1", "--job", "boundary_margin_m=0.8", "--no-record",
                 "--out", str(out), *BRISK]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["feasible"] and sched["groups"] == [[0, 1, 2, 3]]
    pairs = manifest["pairs"]
    assert all(p["storage"] == "tiles" and p["skipped_cells"] == 0 for p in pairs.values())
    assert {k for k, p in pairs.items() if p.get("swept_apart")} >= {"pair_0_3"}
    for k in ("pair_0_1", "pair_1_2", "pair_2_3"):
        assert 0 < pairs[k]["collision_fraction"] < 1 and not pairs[k].get("swept_apart")
    space = load_run_space(out)
    path = np.asarray(sched["path"], dtype=np.int64)
    assert path.shape == (sched["makespan_steps"] + 1, 4)
    check_path(space, path)
    for (a, b), m in space.pair_matrices.items():
        dense = np.asarray(m, dtype=bool)
        assert not dense.all(), (a, b)
        assert not dense[np.arange(min(dense.shape)), np.arange(min(dense.shape))].all()
    assert not space.collides(space.origin) and not space.collides(space.goal)
    assert sched["makespan_steps"] < sched["sequential_steps"]
    if sched.get("optimal") is False:
        assert sched["lower_bound_steps"] <= sched["makespan_steps"]
    (ply,) = manifest["layup"]["plies"]
    assert ply["courses_laid"] >= 2 and manifest["layup"]["unreachable_courses"] == []
    assert 0 < ply["area_covered_m2"] < ply["ply_area_m2"]
