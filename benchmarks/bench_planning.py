"""Job-level planning on ply 0 of the wing cover with 2 units: optimised vs default plan.

    python benchmarks/bench_planning.py [--run-dir DIR] [--courses N] [--course-length M]
                                        [--budget-s S] [--method auto|exact|anneal]
                                        [--whole-ply-culling]

Prints: the default (zones, outside-in) plan's exact makespan, the optimised plan's, the
sequential makespan, the lower bound, the time to the best plan, the job-pair block figures
(pairs, pairs free by their swept boxes, cells checked against the single-program matrix,
time) and the time of one exact evaluation (compose + dp) of the optimised plan. The run
directory (default /tmp/fibresim-plan-bench) keeps the pieces and blocks: a second run with
the same inputs reuses them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    import jobs
    import robots
    from sim.planning.evaluate import Plan, compose, evaluate
    from sim.planning.run import PlanConfig, open_store, plan_run

    ap = argparse.ArgumentParser()
    ap.add_argument("--run-dir", default="/tmp/fibresim-plan-bench")
    ap.add_argument("--courses", type=int, default=None)
    ap.add_argument("--course-length", type=float, default=None)
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--method", default="auto", choices=["auto", "exact", "anneal"])
    ap.add_argument("--whole-ply-culling", action="store_true",
                    help="also plan every job piece of the whole ply and count the job pairs "
                    "their swept boxes prove free (no block is computed)")
    args = ap.parse_args()
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    if not (run / "manifest.json").exists():
        robots.save_cell_toml(robots.preset_cell(2), run / "cell.toml")
        (run / "manifest.json").write_text(json.dumps({
            "config": {"part": "wingcover"}, "job_config": jobs.JobConfig().to_dict(),
            "clearance_m": 0.01}))
    if args.whole_ply_culling:
        whole_ply_culling(run, args.workers)
    config = PlanConfig(budget_s=args.budget_s, courses=args.courses, method=args.method,
                        course_length_m=args.course_length, workers=args.workers)
    t0 = time.perf_counter()
    r = plan_run(run, config)
    wall = time.perf_counter() - t0
    store, tmp = open_store(run, config, progress=False)
    try:
        plan = Plan(tuple(tuple(o) for o in r["optimised"]["orders"]))
        evaluate(store, plan)
        times = []
        for _ in range(3):
            t = time.perf_counter()
            evaluate(store, plan)
            times.append(time.perf_counter() - t)
        t = time.perf_counter()
        compose(store, plan)
        compose_s = time.perf_counter() - t
    finally:
        tmp.cleanup()
    o, d, b, blk = r["optimised"], r["default"], r["lower_bound"], r["blocks"]
    mk, dk, lb = o["makespan_steps"], d["makespan_steps"], b["steps"]
    print(f"\njob-level planning, wing cover ply 0, {r['jobs']} courses "
          f"(courses={args.courses}, course_length_m={args.course_length}), method "
          f"{r['method']}, budget {args.budget_s:.0f} s, wall {wall:.0f} s")
    print("| plan | makespan [steps] | [s] | vs optimised |")
    print("| --- | --- | --- | --- |")
    for name, v in (("optimised", mk), ("default zones / outside-in", dk),
                    ("sequential (optimised programs)", o["sequential_steps"]),
                    ("lower bound (relaxation)", lb)):
        print(f"| {name} | {v} | {v * 0.004:.2f} | {v / mk:.3f} |")
    print(f"default above bound: {100 * (dk / lb - 1):.1f} %; optimised above bound: "
          f"{100 * (mk / lb - 1):.1f} %; optimised shorter than default: "
          f"{100 * (1 - mk / dk):.1f} %")
    print(f"time to best plan: {r['timings']['seconds_to_best']:.1f} s of "
          f"{r['timings']['search_s']:.1f} s search; {r['search']['evaluations']} surrogate, "
          f"{r['search']['exact_evaluations']} exact evaluations")
    print(f"job-pair blocks: {blk['pairs_checked']} pairs ({blk['pairs_free_aabb']} free by "
          f"swept boxes, {blk['pairs_same_course']} same course), {blk['cells_checked']:,} "
          f"cells checked ({blk['cells_free_aabb']:,} skipped) in {blk['seconds']:.1f} s; "
          f"the optimised plan's single-program matrix: {blk['single_program_cells']:,} cells "
          f"(ratio checked / single {blk['cells_checked'] / blk['single_program_cells']:.2f})")
    print(f"one exact evaluation (compose + dp) of the optimised plan "
          f"{o['step_counts'][0]} x {o['step_counts'][1]}: median "
          f"{sorted(times)[1] * 1e3:.0f} ms (compose alone {compose_s * 1e3:.0f} ms)")


def whole_ply_culling(run: Path, workers: int) -> None:
    """Job pieces of the whole ply and the job pairs their swept boxes prove free."""
    from sim.planning.evaluate import work_steps
    from sim.planning.optimise import default_plan
    from sim.planning.run import PlanConfig, open_store

    t0 = time.perf_counter()
    store, tmp = open_store(run, PlanConfig(workers=workers), progress=False)
    try:
        jobs_ = sorted(store.courses)
        reach = [[j for j in jobs_ if store.reachable(k, j)] for k in range(2)]
        t_pieces = time.perf_counter() - t0
        t0 = time.perf_counter()
        pairs = [(a, b) for a in reach[0] for b in reach[1] if a != b]
        cells = [store.piece(0, f"j{a}").n_steps * store.piece(1, f"j{b}").n_steps
                 for a, b in pairs]
        free = [store.swept_free(f"j{a}", f"j{b}") for a, b in pairs]
        t_cull = time.perf_counter() - t0
        plan = default_plan(store)
        n = [w + 1 for w in work_steps(store, plan)]
    finally:
        tmp.cleanup()
    kept = sum(c for c, f in zip(cells, free, strict=True) if not f)
    print(f"whole ply 0: {len(jobs_)} courses, unit reach {len(reach[0])} / {len(reach[1])} "
          f"courses, job pieces planned in {t_pieces:.0f} s")
    print(f"job pairs: {len(pairs)}, free by swept boxes: {sum(free)} "
          f"({100 * sum(free) / len(pairs):.1f} %, {t_cull:.2f} s); cells left to check "
          f"{kept:,} of {sum(cells):,}; the default plan's single-program matrix "
          f"{n[0]} x {n[1]} = {n[0] * n[1]:,} cells (ratio {kept / (n[0] * n[1]):.3f})")


if __name__ == "__main__":
    main()
