"""Dataset export throughput: scenarios per minute, and the projected time for 10 000 scenarios.

Measures, in one process on this machine:

1. the per-draw cost in a single process, split into the cell + programs, the collision
   matrices, and the exact solve + record, over ``--count`` scenarios (rejected draws are
   charged to the accepted ones);
2. what a worker spends per scenario writing its shard (Parquet, HDF5, the Minari expert
   episodes) and what the driver spends per scenario (appending a shard's episodes to the
   Minari datasets, stats and manifest): the driver's part runs while the workers compute;
3. whole `sim export` runs (fresh folders) on the executors and worker counts of ``--runs``,
   with the first shard's sha256 (equal in every run: same seed, same bytes).

From these it projects the wall time of 10 000 scenarios on k workers: each scenario costs a
worker its compute + shard writing, the driver's per-scenario part overlaps the workers', so
the rate is bounded by k / (compute + writing) and by 1 / (driver part).

    python benchmarks/bench_export.py --count 4 --runs local:1,local:2,ray:1,ray:2
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path


def cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its finished (waited) children."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def own_cpu_seconds() -> float:
    """User + system CPU seconds of this process alone (the export's driver)."""
    import resource

    own = resource.getrusage(resource.RUSAGE_SELF)
    return own.ru_utime + own.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=8)
    parser.add_argument("--parts", default="wingcover,coupon")
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--courses-per-robot", type=int, default=2)
    parser.add_argument("--starts", default="home")
    parser.add_argument("--ends", default="home")
    parser.add_argument("--rail-inset", default="0.9,1.15",
                        help="units moved towards the coupon [m]; above about 1.2 m a unit's "
                        "home blocks the other's courses (no schedule), see docs/DATASETS.md")
    parser.add_argument("--no-split", action="store_true",
                        help="skip the one-process per-draw split and shard-writing parts")
    parser.add_argument("--step-stride", type=int, default=1)
    parser.add_argument("--clearances-per-layout", type=int, default=1,
                        help="K scenarios per planned cell layout (sim export "
                        "--clearances-per-layout); the per-draw split then plans each layout "
                        "once, as the export's workers do")
    parser.add_argument("--baseline", action="store_true",
                        help="also time the same draws with every scenario planned on its own "
                        "(the K = 1 cost of the same scenarios, in this process)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--target", type=int, default=10_000)
    parser.add_argument("--cluster", type=int, default=64, help="cores of the projected cluster")
    parser.add_argument("--runs", default="local:1,local:2,ray:1,ray:2",
                        help="whole exports to time, EXECUTOR:WORKERS (default local:1,local:2,"
                        "ray:1,ray:2; this 2-core machine runs at most 2 workers)")
    args = parser.parse_args()

    from robots.errors import FibreSimError
    from sim.export import ExportConfig, ScenarioDistribution, export_dataset
    from sim.export.geometry import scenario_arrays, scenario_programs
    from sim.export.scenario_record import make_scenario_record
    from sim.export.scenarios import default_max_draws, iter_distinct, layout_id

    lo, hi = (float(x) for x in args.rail_inset.split(","))
    distribution = ScenarioDistribution(robots=args.robots,
                                        parts=tuple(args.parts.split(",")),
                                        courses_per_robot=args.courses_per_robot or None,
                                        starts=tuple(args.starts.split(",")),
                                        ends=tuple(args.ends.split(",")),
                                        rail_inset_m=(lo, hi), step_stride=args.step_stride,
                                        clearances_per_layout=args.clearances_per_layout)
    # 1. per-draw cost in one process: the distinct draws in order until --count are accepted
    stages = {"layout planning": [], "cell + programs": [], "matrices": [],
              "solve + record": []}
    draws_s, draws_cpu, records, cells = [], [], [], []
    layouts: dict = {}  # layout id -> (cell_model, programs), as a group task reuses them
    baseline_s = []
    for index, scenario in iter_distinct(distribution, args.seed,
                                         default_max_draws(args.count)):
        if len(records) == args.count or args.no_split:
            break
        if args.baseline:  # the same draw planned on its own (what K = 1 costs)
            t0 = time.perf_counter()
            try:
                scenario_arrays(scenario)
            except FibreSimError:
                pass
            baseline_s.append(time.perf_counter() - t0)
        t0, c0 = time.perf_counter(), cpu_seconds()
        timings: dict = {}
        try:
            planned = None
            if args.clearances_per_layout > 1:
                lid = layout_id(scenario)
                if lid not in layouts:
                    with tempfile.TemporaryDirectory(prefix="bench_export_") as work:
                        layouts[lid] = scenario_programs(scenario, work)
                    timings["layout planning"] = time.perf_counter() - t0
                planned = layouts[lid]
            counts, pairs, waits, safe = scenario_arrays(scenario, timings=timings,
                                                         planned=planned)
            t1 = time.perf_counter()
            record = make_scenario_record(scenario.scenario_id, index, scenario.to_json(),
                                          counts, pairs, waits, safe)
            timings["solve + record"] = time.perf_counter() - t1
        except FibreSimError as exc:  # a rejected draw still costs its time; report, go on
            print(f"  scenario {index}: rejected ({type(exc).__name__}: {str(exc)[:100]})")
        else:
            records.append(record)
            cells.append(sum(m.size for m in record.matrices))
        draws_s.append(time.perf_counter() - t0)
        draws_cpu.append(cpu_seconds() - c0)
        for k, values in stages.items():
            values.append(timings.get(k, 0.0))
    n_ok = max(len(records), 1)
    compute = sum(draws_s) / n_ok  # rejected draws charged to the accepted ones
    compute_cpu = sum(draws_cpu) / n_ok  # with the planner's forked child
    if baseline_s:
        print(f"  same {len(draws_s)} draws, each planned on its own: "
              f"{sum(baseline_s) / n_ok:.2f} s per accepted scenario vs {compute:.2f} s "
              f"with {args.clearances_per_layout} per layout "
              f"({sum(baseline_s) / max(sum(draws_s), 1e-9):.2f}x)")

    tmp = Path(tempfile.mkdtemp(prefix="bench_export_"))
    writing = dict.fromkeys(("parquet", "hdf5", "source40", "egocentric"), 0.0)
    driver_s = 0.0
    try:
        if records:
            driver_s = shard_writing(records, distribution, args.seed, tmp / "write", writing)
        # 3. whole exports (fresh folders); CPU seconds of this process and its workers (the
        # local pool's workers are waited for when it closes; Ray's are not our children)
        runs = []
        for item in args.runs.split(","):
            kind, workers = item.split(":")
            run_config = ExportConfig(count=args.count, seed=args.seed,
                                      distribution=distribution, formats=("parquet",),
                                      executor=kind, workers=int(workers))
            c0, own0 = cpu_seconds(), own_cpu_seconds()
            r = export_dataset(run_config, tmp / item.replace(":", "-"), progress=False)
            cpu = cpu_seconds() - c0  # the driver (and, on the local pool, its workers)
            timing = json.loads((r.out_dir / "timing.json").read_text())
            if kind == "ray":  # Ray's workers are not our children: their CPU inside tasks
                cpu += timing["worker_cpu_s"]
            runs.append((kind, int(workers), r, r.manifest["shards"][0]["sha256"], cpu,
                         own_cpu_seconds() - own0, timing["worker_busy_share"]))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    load = os.getloadavg()[0]
    print(f"\nsim export benchmark: parts {args.parts}, {args.robots} robots, "
          f"{args.courses_per_robot} course(s) per robot, start {args.starts}, end {args.ends}, "
          f"rail inset {args.rail_inset} m, step stride {args.step_stride}, "
          f"{args.clearances_per_layout} clearance(s) per layout; machine load average "
          f"{load:.1f} on {os.cpu_count()} cores")
    worker_s = compute + sum(writing.values())
    if records:
        print(f"  one process: {len(records)} of {len(draws_s)} draws accepted; matrix cells "
              f"per scenario: median {statistics.median(cells):.0f}, max {max(cells)}")
        print("  draws in order, s: " + ", ".join(f"{g:.1f}" for g in draws_s)
              + " (the first of a process also builds the link trees)")
        print(f"\n{'per accepted scenario, one process':<52}{'s':>9}{'share':>8}")
        per_stage = {k: sum(v) / n_ok for k, v in stages.items()}
        rows = [*per_stage.items(),
                *((f"worker writes its shard: {k}", v) for k, v in writing.items())]
        for name, sec in rows:
            print(f"  {name:<50}{sec:>9.3f}{sec / worker_s:>8.1%}")
        print(f"  {'= a worker per scenario (wall)':<50}{worker_s:>9.3f}")
        print(f"  {'  compute CPU s (with the planner child)':<50}{compute_cpu:>9.3f}")
        print(f"  {'driver per scenario (Minari append, manifest)':<50}{driver_s:>9.3f}"
              "   (overlaps the workers)")

    print(f"\nwhole export of {args.count} scenarios (parquet + Minari), fresh folder")
    print(f"{'executor':<10}{'workers':>8}{'s':>9}{'per min':>9}{'vs 1 worker':>12}"
          f"{'per worker':>11}{'busy':>6}{'vs 7.2/min':>11}{'CPU s/scen':>11}{'driver':>8}"
          f"{'rejected':>9}  first shard sha256")
    one: dict = {}
    cpu_rates, ray_rates, driver_rates = [], [], []
    for kind, workers, r, sha, cpu, own, busy in runs:
        rate = 60.0 * r.computed / r.seconds
        if workers == 1:
            one[kind] = rate
        base1 = one.get(kind)
        per = cpu / max(r.computed, 1)
        (cpu_rates if kind != "ray" else ray_rates).append(per)
        eff = rate / (workers * base1) if base1 else float("nan")
        driver_rates.append(own / max(r.computed, 1))
        print(f"{kind:<10}{workers:>8}{r.seconds:>9.1f}{rate:>9.2f}"
              f"{(rate / base1 if base1 else float('nan')):>12.2f}{eff:>11.2f}{busy:>6.0%}"
              f"{rate / 7.2:>11.2f}{per:>11.2f}{driver_rates[-1]:>8.3f}{r.rejected:>9}"
              f"  {sha[:12]}")
    print(f"  same first shard in every run: {len({run[3] for run in runs}) == 1}")
    print("  CPU s/scen: driver + workers (+ the planner's forked children) per scenario (Ray:"
          " the workers' CPU inside tasks, without their start-up, raylet or GCS); driver: the "
          "driver process alone; busy: the workers' share of workers x wall time inside tasks")
    if not driver_s and driver_rates:
        driver_s = statistics.median(driver_rates)  # the runs' driver CPU per scenario (median)

    # projection: a core per worker; the measured CPU seconds per scenario of the local runs
    # (everything: planning, its child, matrices, solve, shards, Minari, the driver), else the
    # one-process split
    source = "local runs" if cpu_rates else "Ray runs" if ray_rates else "one-process split"
    per_scenario = statistics.median(cpu_rates or ray_rates) if cpu_rates or ray_rates \
        else worker_s
    print(f"\nprojected wall time for {args.target} scenarios on k cores: "
          f"{per_scenario:.2f} CPU s per scenario ({source}), the driver "
          f"{driver_s:.2f} s per scenario alongside")
    print(f"{'cores k':>10}{'scen/min':>10}{'hours':>8}  bound")
    for k in sorted({1, 2, 8, 32, args.cluster, 128}):
        workers_rate = k / per_scenario
        rate = min(workers_rate, 1.0 / driver_s) if driver_s else workers_rate
        bound = "workers" if rate == workers_rate else "driver"
        print(f"{k:>10}{60 * rate:>10.1f}{args.target / rate / 3600:>8.2f}  {bound}")


def shard_writing(records, distribution, seed: int, out: Path, writing: dict) -> float:
    """A worker's shard writing per scenario (by format and Minari kind, into ``writing``)
    and the driver's part per scenario (Minari gathering, stats, manifest), in seconds."""
    from sim.export import ExportConfig
    from sim.export.minari_export import MinariGatherer
    from sim.export.runner import MINARI_EPISODES, SCENARIO_DIR, merge_shards, shard_task
    from sim.export.scenario_record import save_scenario_record

    n_ok = len(records)
    (out / SCENARIO_DIR).mkdir(parents=True)
    for r in records:
        save_scenario_record(r, out / SCENARIO_DIR / f"{r.scenario_id}.npz")
    ids = [r.scenario_id for r in records]
    config = ExportConfig(count=n_ok, seed=seed, distribution=distribution,
                          formats=("parquet", "hdf5"), shard_size=2)
    results = []
    for s, start in enumerate(range(0, len(ids), 2)):
        chunk = ids[start:start + 2]
        for part in writing:
            fmts = [part] if part in ("parquet", "hdf5") else []
            minari = [] if fmts else [part]
            t0 = time.perf_counter()
            shard_task({"out": str(out), "shard": s, "scenario_ids": chunk,
                        "formats": fmts, "minari": minari, "seed": seed})
            writing[part] += (time.perf_counter() - t0) / n_ok
        results.append(shard_task({"out": str(out), "shard": s, "scenario_ids": chunk,
                                   "formats": ["parquet", "hdf5"],
                                   "minari": ["source40", "egocentric"], "seed": seed}))
    t0 = time.perf_counter()
    gatherer = MinariGatherer(out / "minari", out / MINARI_EPISODES, config.minari)
    for s in range(len(results)):
        gatherer.append(s)
    merge_shards(out, results, ids, config, 0, 0, gatherer.finish())
    return (time.perf_counter() - t0) / n_ok


if __name__ == "__main__":
    main()
