"""The fuselage half-shell's whole ply with 4 units as one schedule (issue 11 item 5): the
swept-box certificate that leaves out the pairs that never meet, the n-unit pairs kept as
bit-packed tiles, and the linked 4-unit chain solved end to end at small scale."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import robots
from jobs import JobConfig, default_plybook, make_part, plan_programs
from robots import fk_links
from sim import pipeline
from sim.collision import collision_matrix, prepare_links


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
    whose units meet (each side band with its crown band) are not certified; a clearance
    wider than the cell certifies nothing."""
    links, poses = shell_programs
    boxes = [pipeline.swept_boxes(ls, T) for ls, T in zip(links, poses)]
    apart = {(a, b) for a, b in itertools.combinations(range(4), 2)
             if pipeline.swept_apart(boxes[a], boxes[b], 0.01)}
    assert (0, 3) in apart and (0, 1) not in apart and (2, 3) not in apart
    for a, b in apart:
        m = collision_matrix(links[a], poses[a], links[b], poses[b], clearance_m=0.01,
                             executor="serial", progress=False)
        assert not m.any(), (a, b)
    m01 = collision_matrix(links[0], poses[0], links[1], poses[1], clearance_m=0.01,
                           executor="serial", progress=False)
    assert m01.any()
    assert not any(pipeline.swept_apart(boxes[a], boxes[b], 50.0)
                   for a, b in itertools.combinations(range(4), 2))
