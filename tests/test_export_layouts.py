"""`sim export --clearances-per-layout K`: programs planned once per layout, the same bits."""

from __future__ import annotations

import dataclasses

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
