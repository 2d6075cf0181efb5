"""`sim export --clearances-per-layout K`: a layout planned once, scenario tasks, the same bits."""

from __future__ import annotations

import dataclasses
import json
import shutil
import warnings

import pytest

from sim.export import ExportConfig, ScenarioDistribution, export_dataset
from sim.export.runner import SCENARIO_DIR, compute_task
from sim.export.scenarios import draw_scenario, iter_distinct, layout_id

# the coupon, one course per robot from and back to home, every 8th step (about 200 x 200);
# UR10 arms only (the UR5's short reach makes the planner search, up to ten times longer;
# what these tests prove does not depend on the arm model)
SMALL = ScenarioDistribution(parts=("coupon",), robots=2, courses_per_robot=1,
                             arm_models=("ur10",),
                             starts=("home",), ends=("home",), rail_inset_m=(0.9, 1.3),
                             step_stride=8)


def test_layout_draws_share_everything_but_the_clearance():
    """With K = 3, draws 3L..3L+2 are draw L's layout with their own clearances; K = 1 draws
    (and the manifest's distribution) are unchanged."""
    grouped = dataclasses.replace(SMALL, clearances_per_layout=3)
    for layout in range(4):
        base = draw_scenario(SMALL, 5, layout)
        draws = [draw_scenario(grouped, 5, 3 * layout + r) for r in range(3)]
        assert {layout_id(d) for d in draws} == {layout_id(base)}
        for d in draws:
            assert dataclasses.replace(d, clearance_m=base.clearance_m) == base
            assert SMALL.clearance_m[0] <= d.clearance_m <= SMALL.clearance_m[1]
    assert layout_id(draw_scenario(grouped, 5, 2)) != layout_id(draw_scenario(grouped, 5, 3))
    assert "clearances_per_layout" not in SMALL.to_json()
    assert grouped.to_json()["clearances_per_layout"] == 3


# clearances up to 0.3 m so that some draws have no schedule: with seed 1 one draw is rejected
# (no collision-free schedule) before the export's two scenarios
GROUPED = dataclasses.replace(SMALL, clearances_per_layout=2, clearance_m=(0.005, 0.3))
SEED = 1


def _export(out, executor: str = "serial", workers: int = 1):
    config = ExportConfig(count=2, seed=SEED, distribution=GROUPED, minari=("source40",),
                          executor=executor, workers=workers, shard_size=2)
    return export_dataset(config, out, progress=False)


@pytest.fixture(scope="module")
def grouped(tmp_path_factory):
    """One grouped export (2 scenarios per layout) in this process, shared by the tests."""
    return _export(tmp_path_factory.mktemp("grouped") / "serial")


def test_grouped_export_equals_planning_every_scenario(grouped, tmp_path):
    """Every draw up to the last exported one has the same outcome, and every exported
    scenario the same file, as planning each draw on its own (K = 1's path)."""
    ids = grouped.manifest["scenario_ids"]
    assert grouped.computed == 2 and len(ids) == 2 and grouped.rejected >= 1
    alone = tmp_path / "alone"
    (alone / SCENARIO_DIR).mkdir(parents=True)
    done = 0
    for index, scenario in iter_distinct(GROUPED, SEED, 200):  # repeats are skipped, as exported
        sid = scenario.scenario_id
        status = compute_task({"index": index, "scenario": scenario.to_json(),
                               "method": "fast", "out": str(alone)})
        exported = grouped.out_dir / SCENARIO_DIR
        assert (status[1] == "ok") == (sid in ids)
        assert (status[1] == "ok") == (exported / f"{sid}.npz").is_file()
        assert (status[1] == "rejected") == (exported / f"{sid}.rejected.json").is_file()
        if sid in ids:
            assert (alone / SCENARIO_DIR / f"{sid}.npz").read_bytes() == \
                (exported / f"{sid}.npz").read_bytes()
            done += 1
            if done == 2:
                break
    assert done == 2


def test_a_larger_clearance_only_adds_collisions(grouped):
    """The rule that lets a layout's later draws be rejected unseen: on the layout's real
    geometry, the matrix at a larger clearance holds every collision of a smaller one."""
    from sim.collision import collision_matrix
    from sim.export.runner import layout_geometry_of

    scenario = next(s for _, s in iter_distinct(GROUPED, SEED, 50)
                    if s.scenario_id == grouped.manifest["scenario_ids"][0])
    g = layout_geometry_of(grouped.out_dir, layout_id(scenario), scenario)
    with warnings.catch_warnings():  # stride 8: the between-step bound is not the point here
        warnings.simplefilter("ignore")
        mats = [collision_matrix(g.links[0], g.poses[0], g.links[1], g.poses[1],
                                 clearance_m=c, executor="serial", progress=False)
                for c in (0.005, 0.02, 0.08)]
    assert mats[0].any() and not mats[2].all()
    for small, large in zip(mats, mats[1:]):
        assert not (small & ~large).any() and (large & ~small).any()


def test_layout_is_planned_once_and_resumes_after_an_interruption(grouped, tmp_path):
    """A grouped export writes its layout's geometry, link trees and marker once; after an
    interruption (a scenario file lost, the layout file damaged, no shards yet) the local pool
    reuses the finished scenario, plans the layout again and writes byte-identical files."""
    from sim.export.runner import LAYOUT_DIR, layout_state

    out = tmp_path / "copy"
    shutil.copytree(grouped.out_dir, out)
    ids = grouped.manifest["scenario_ids"]
    by_id = {s.scenario_id: s for _, s in iter_distinct(GROUPED, SEED, 50)}
    lid = layout_id(by_id[ids[1]])
    assert layout_state(out, lid) == ("ok", "")
    assert (out / LAYOUT_DIR / f"{lid}.npz").is_file()
    marker = json.loads((out / LAYOUT_DIR / f"{lid}.json").read_text())
    assert all((out / LAYOUT_DIR / "links" / f"{sha}.npz").is_file()
               for sha in marker["links_sha256"])
    manifest = (out / "manifest.json").read_bytes()
    shard = out / grouped.manifest["shards"][0]["path"]
    shard_bytes = shard.read_bytes()
    # the interruption: the second scenario and every dataset file gone, the layout damaged
    (out / SCENARIO_DIR / f"{ids[1]}.npz").unlink()
    (out / "manifest.json").unlink()
    shard.unlink()
    damaged = out / LAYOUT_DIR / f"{lid}.npz"
    damaged.write_bytes(damaged.read_bytes()[:100])
    again = _export(out, executor="local", workers=2)
    assert (again.computed, again.reused) == (1, 1)
    assert (out / "manifest.json").read_bytes() == manifest
    assert shard.read_bytes() == shard_bytes


def test_layout_tasks_on_ray_give_the_same_dataset(grouped, tmp_path):
    """On a real local Ray instance (2 workers) a layout task plans the layout again and a
    scenario task computes the missing scenario: manifest and shards are byte-identical."""
    from sim.export.runner import LAYOUT_DIR

    out = tmp_path / "ray"
    shutil.copytree(grouped.out_dir, out)
    shutil.rmtree(out / LAYOUT_DIR)
    (out / SCENARIO_DIR / f"{grouped.manifest['scenario_ids'][1]}.npz").unlink()
    ray = _export(out, executor="ray", workers=2)
    assert (ray.computed, ray.reused) == (1, 1)
    assert (out / LAYOUT_DIR).is_dir()
    assert (out / "manifest.json").read_bytes() == \
        (grouped.out_dir / "manifest.json").read_bytes()
    for entry in grouped.manifest["shards"]:
        assert (out / entry["path"]).read_bytes() == \
            (grouped.out_dir / entry["path"]).read_bytes()
