"""`sim export --clearances-per-layout K`: programs planned once per layout, the same bits."""

from __future__ import annotations

import dataclasses
import json

from sim.export import ExportConfig, ScenarioDistribution, export_dataset
from sim.export.runner import SCENARIO_DIR, compute_task
from sim.export.scenarios import draw_scenario, iter_distinct, layout_id

# the coupon, one course per robot from and back to home, every 8th step (about 200 x 200)
SMALL = ScenarioDistribution(parts=("coupon",), robots=2, courses_per_robot=1,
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


def test_grouped_export_equals_planning_every_scenario(tmp_path):
    """An export whose two scenarios share one planned layout writes the same scenario files
    as planning each scenario on its own."""
    grouped = dataclasses.replace(SMALL, clearances_per_layout=2)
    config = ExportConfig(count=2, seed=5, distribution=grouped, minari=(),
                          executor="serial", shard_size=2)
    result = export_dataset(config, tmp_path / "grouped", progress=False)
    ids = result.manifest["scenario_ids"]
    assert result.computed == 2 and len(ids) == 2
    alone = tmp_path / "alone"
    (alone / SCENARIO_DIR).mkdir(parents=True)
    done = 0
    for index, scenario in iter_distinct(grouped, 5, 200):  # repeats are skipped, as exported
        if scenario.scenario_id not in ids:
            continue
        status = compute_task({"index": index, "scenario": scenario.to_json(),
                               "method": "fast", "out": str(alone)})
        assert status[1] == "ok"
        name = f"{scenario.scenario_id}.npz"
        assert (alone / SCENARIO_DIR / name).read_bytes() == \
            (tmp_path / "grouped" / SCENARIO_DIR / name).read_bytes()
        done += 1
    assert done == 2


def _grouped_export(tmp_path, name: str, executor: str = "serial", workers: int = 1):
    grouped = dataclasses.replace(SMALL, clearances_per_layout=2)
    config = ExportConfig(count=2, seed=5, distribution=grouped, minari=("source40",),
                          executor=executor, workers=workers, shard_size=2)
    return export_dataset(config, tmp_path / name, progress=False)


def test_layout_is_planned_once_and_resumes_after_an_interruption(tmp_path):
    """A grouped export writes its layout's geometry, link trees and marker once; after an
    interruption (a scenario file lost, the layout file damaged, no shards yet) the local pool
    reuses the finished scenario, plans the layout again and writes byte-identical files."""
    from sim.export.runner import LAYOUT_DIR, layout_state

    first = _grouped_export(tmp_path, "a")
    out = first.out_dir
    ids = first.manifest["scenario_ids"]
    grouped = dataclasses.replace(SMALL, clearances_per_layout=2)
    by_id = {s.scenario_id: s for _, s in iter_distinct(grouped, 5, 50)}
    lid = layout_id(by_id[ids[1]])
    assert layout_state(out, lid) == ("ok", "")
    assert (out / LAYOUT_DIR / f"{lid}.npz").is_file()
    marker = json.loads((out / LAYOUT_DIR / f"{lid}.json").read_text())
    assert all((out / LAYOUT_DIR / "links" / f"{sha}.npz").is_file()
               for sha in marker["links_sha256"])
    manifest = (out / "manifest.json").read_bytes()
    shard = out / first.manifest["shards"][0]["path"]
    shard_bytes = shard.read_bytes()
    # the interruption: the second scenario and every dataset file gone, a program damaged
    (out / SCENARIO_DIR / f"{ids[1]}.npz").unlink()
    (out / "manifest.json").unlink()
    shard.unlink()
    damaged = out / LAYOUT_DIR / f"{lid}.npz"
    damaged.write_bytes(damaged.read_bytes()[:100])
    again = _grouped_export(tmp_path, "a", executor="local", workers=2)
    assert (again.computed, again.reused) == (1, 1)
    assert (out / "manifest.json").read_bytes() == manifest
    assert shard.read_bytes() == shard_bytes


def test_layout_tasks_on_ray_give_the_same_dataset(tmp_path):
    """Layout and scenario tasks on a real local Ray instance (2 workers) write the serial
    export's manifest and shards byte for byte."""
    serial = _grouped_export(tmp_path, "serial")
    ray = _grouped_export(tmp_path, "ray", executor="ray", workers=2)
    assert ray.computed == 2
    assert (ray.out_dir / "manifest.json").read_bytes() == \
        (serial.out_dir / "manifest.json").read_bytes()
    for entry in serial.manifest["shards"]:
        assert (ray.out_dir / entry["path"]).read_bytes() == \
            (serial.out_dir / entry["path"]).read_bytes()
