"""Dataset export throughput: scenarios per minute, and the projected time for 10 000 scenarios.

Measures, in one process on this machine:

1. the per-scenario cost in a single process, split into geometry (cell, programs, collision
   matrices) and the exact solve + record, over ``--count`` scenarios;
2. the whole `sim export` on the local process pool with ``--workers`` workers (fresh folder),
   i.e. the throughput including process start-up, shards, Minari and manifest;
3. the driver-side cost of writing the dataset (shards + Minari + manifest) per scenario.

From these it projects the wall time of 10 000 scenarios on k workers: per-scenario compute /
(k x the parallel efficiency measured in step 2) plus the serial driver-side writing.

    python benchmarks/bench_export.py --count 8 --parts wingcover,coupon --workers 2
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--parts", default="wingcover,coupon")
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--courses-per-robot", type=int, default=2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--starts", default="home")
    parser.add_argument("--ends", default="home")
    parser.add_argument("--rail-inset", default="0.9,1.3")
    parser.add_argument("--step-stride", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target", type=int, default=10_000)
    parser.add_argument("--runs", default="local:1,local:2,ray:1,ray:2",
                        help="whole exports to time, EXECUTOR:WORKERS (default local:1,local:2,"
                        "ray:1,ray:2; this 2-core machine runs at most 2 workers)")
    args = parser.parse_args()

    from robots.errors import FibreSimError
    from sim.export import ExportConfig, ScenarioDistribution, export_dataset
    from sim.export.geometry import scenario_arrays
    from sim.export.runner import write_dataset
    from sim.export.scenario_record import make_scenario_record
    from sim.export.scenarios import unique_scenarios

    lo, hi = (float(x) for x in args.rail_inset.split(","))
    distribution = ScenarioDistribution(robots=args.robots,
                                        parts=tuple(args.parts.split(",")),
                                        courses_per_robot=args.courses_per_robot or None,
                                        starts=tuple(args.starts.split(",")),
                                        ends=tuple(args.ends.split(",")),
                                        rail_inset_m=(lo, hi), step_stride=args.step_stride)
    scenarios = unique_scenarios(distribution, args.seed, args.count)

    # 1. per-scenario cost in one process
    geometry_s, solve_s, records, cells = [], [], [], []
    for index, scenario in scenarios:
        t0 = time.perf_counter()
        t1 = t0
        try:
            counts, pairs, waits, safe = scenario_arrays(scenario)
            t1 = time.perf_counter()
            record = make_scenario_record(scenario.scenario_id, index, scenario.to_json(), counts,
                                 pairs, waits, safe)
        except FibreSimError as exc:  # a rejected draw still costs its time; report, go on
            print(f"  scenario {index}: rejected ({type(exc).__name__}: {str(exc)[:100]})")
            geometry_s.append(time.perf_counter() - t0)
            continue
        t2 = time.perf_counter()
        geometry_s.append(t1 - t0)
        solve_s.append(t2 - t1)
        records.append(record)
        cells.append(sum(m.size for m in record.matrices))
    # rejected draws cost time too: charge it to the accepted ones
    per_scenario = (sum(geometry_s) + sum(solve_s)) / max(len(records), 1)

    tmp = Path(tempfile.mkdtemp(prefix="bench_export_"))
    try:
        # 3. driver-side writing (shards in both formats + Minari + manifest)
        config = ExportConfig(count=max(len(records), 1), seed=args.seed,
                              distribution=distribution, formats=("parquet", "hdf5"))
        t0 = time.perf_counter()
        write_dataset(tmp / "write", records, config, 0, 0)
        write_s = (time.perf_counter() - t0) / max(len(records), 1)

        # 2. whole exports (fresh folders): per-worker scenarios and shards, merged manifest
        runs = []
        for item in args.runs.split(","):
            kind, workers = item.split(":")
            run_config = ExportConfig(count=args.count, seed=args.seed,
                                      distribution=distribution, formats=("parquet",),
                                      executor=kind, workers=int(workers))
            r = export_dataset(run_config, tmp / item.replace(":", "-"), progress=False)
            runs.append((kind, int(workers), r, r.manifest["shards"][0]["sha256"]))
            if kind == "local" and int(workers) == args.workers:
                result = r
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    print(f"\nwhole export of {args.count} scenarios (parquet + Minari), fresh folder")
    print(f"{'executor':<10}{'workers':>8}{'s':>10}{'per min':>10}{'vs 1 worker':>13}"
          f"{'vs 7.2/min':>12}  first shard sha256")
    one = {}
    for kind, workers, r, sha in runs:
        rate = 60.0 * r.computed / r.seconds
        one.setdefault(kind, rate if workers == 1 else None)
        base1 = one.get(kind)
        print(f"{kind:<10}{workers:>8}{r.seconds:>10.1f}{rate:>10.2f}"
              f"{(rate / base1 if base1 else float('nan')):>13.2f}{rate / 7.2:>12.2f}  {sha[:12]}")
    print("  geometry per draw, in draw order (the first builds the link trees): "
          + ", ".join(f"{g:.1f}" for g in geometry_s) + " s")
    hours = args.target * per_scenario / 64 / 3600
    print(f"  projected {args.target} scenarios on a 64-core Ray cluster at the measured "
          f"per-scenario cost ({per_scenario:.1f} s, one core each): {hours:.2f} h (ideal)")

    serial_rate = 60.0 / (per_scenario + write_s)
    pool_rate = 60.0 * result.computed / result.seconds
    efficiency = pool_rate / (serial_rate * args.workers)
    n_draws = len(geometry_s)
    print(f"\nsim export benchmark: {len(records)} of {n_draws} draws accepted, parts "
          f"{args.parts}, {args.robots} robots, {args.courses_per_robot} course(s) per robot, "
          f"start {args.starts}, end {args.ends}, step stride {args.step_stride}")
    if cells:
        print(f"  matrix cells per scenario: median {statistics.median(cells):.0f}, "
              f"max {max(cells)}")
    print(f"{'stage':<48}{'s':>10}{'per min':>10}{'ratio':>8}")
    base = per_scenario + write_s
    rows = [
        ("per draw: cell + programs + matrices", statistics.mean(geometry_s)),
        ("per accepted: exact solve + record", statistics.mean(solve_s) if solve_s else 0.0),
        ("per accepted: writing (2 formats, Minari)", write_s),
        ("per accepted, one process (rejects charged)", base),
        (f"per accepted, local pool of {args.workers} (whole export)", 60.0 / pool_rate),
    ]
    for name, sec in rows:
        rate = 60.0 / sec if sec > 0 else float("inf")
        print(f"{name:<48}{sec:>10.3f}{rate:>10.1f}{sec / base:>8.2f}")
    print(f"  local pool speed-up {efficiency * args.workers:.2f} on {args.workers} workers "
          f"(efficiency {efficiency:.2f}; machine load average {os.getloadavg()[0]:.1f})")
    print(f"\nprojected wall time for {args.target} scenarios on k independent workers: "
          "compute / k (ideal; scenarios share nothing) and / (k x the measured efficiency),"
          " plus the driver's serial writing:")
    print(f"{'workers k':>10}{'ideal h':>10}{'measured h':>12}")
    for k in (1, 2, 8, 32, 128, 512):
        eff = 1.0 if k == 1 else min(efficiency, 1.0)
        ideal = args.target * (per_scenario / k + write_s)
        measured = args.target * (per_scenario / (k * eff) + write_s)
        print(f"{k:>10}{ideal / 3600:>10.2f}{measured / 3600:>12.2f}")


if __name__ == "__main__":
    main()
