"""Job-level planning on ply 0 of the wing cover with 2 units: optimised vs default plan.

    python benchmarks/bench_planning.py [--run-dir DIR] [--courses N] [--course-length M]
                                        [--budget-s S] [--method auto|exact|anneal]
                                        [--all-job-pairs] [--dense-compare]
                                        [--work-model-s S] [--global-bound-s S]

Prints: the default (zones, outside-in) plan's exact makespan, the optimised plan's, the
sequential makespan, the lower bound, the time to the best plan, the job-pair block figures
(pairs, pairs free by their swept boxes, computed, not computed, cells against the
single-program matrix, time) and the time of one exact evaluation of the optimised plan by
the block-wise dp, against composing its matrix and solving it with dense ``dp`` in the same
process (``--dense-compare``; a whole ply's matrix is about 2 GB); with ``--work-model-s``
also the CP-SAT work model's bound over the planned pieces (``sim.planning.costs``), the
optimised plan's unit work and the best balance of its total; with
``--global-bound-s`` the work model's bound with every arc valued (any jump). The run directory
(default /tmp/fibresim-plan-bench) keeps the pieces and blocks: a second run with the same
inputs reuses them.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path


def main() -> None:
    import jobs
    import robots
    from sim.planning.blockwise import BlockwiseEvaluator
    from sim.planning.evaluate import Plan, compose, evaluate
    from sim.planning.run import PlanConfig, open_store, plan_run

    ap = argparse.ArgumentParser()
    ap.add_argument("--run-dir", default="/tmp/fibresim-plan-bench")
    ap.add_argument("--courses", type=int, default=None)
    ap.add_argument("--course-length", type=float, default=None)
    ap.add_argument("--budget-s", type=float, default=300.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--method", default="auto", choices=["auto", "exact", "anneal"])
    ap.add_argument("--all-job-pairs", action="store_true",
                    help="compute every job-pair block first (else only those reached)")
    ap.add_argument("--solve-after", action="store_true",
                    help="search on the known blocks' upper bounds, solve the best plan "
                    "exactly after the budget (whole plies: new blocks take minutes)")
    ap.add_argument("--work-model-s", type=float, default=0.0,
                    help="seconds per round of the CP-SAT work model over the planned "
                    "pieces (its bound and its plan; 0: not run)")
    ap.add_argument("--global-bound-s", type=float, default=0.0,
                    help="seconds per solve of the work model with every arc valued, any "
                    "jump (sim.planning.costs.global_bound; 0: not run)")
    ap.add_argument("--dense-compare", action="store_true",
                    help="also compose the optimised plan's matrix and solve it with dp")
    args = ap.parse_args()
    run = Path(args.run_dir)
    run.mkdir(parents=True, exist_ok=True)
    if not (run / "manifest.json").exists():
        robots.save_cell_toml(robots.preset_cell(2), run / "cell.toml")
        (run / "manifest.json").write_text(json.dumps({
            "config": {"part": "wingcover"}, "job_config": jobs.JobConfig().to_dict(),
            "clearance_m": 0.01}))
    config = PlanConfig(budget_s=args.budget_s, courses=args.courses, method=args.method,
                        course_length_m=args.course_length, workers=args.workers,
                        seed=args.seed, all_job_pairs=args.all_job_pairs,
                        solve_during_search=not args.solve_after,
                        work_model_s=args.work_model_s)
    t0 = time.perf_counter()
    r = plan_run(run, config)
    wall = time.perf_counter() - t0
    load = os.getloadavg()[0]
    store, tmp = open_store(run, config, progress=False)
    try:
        census = store.job_pair_census()
        plan = Plan.from_json(r["optimised"])
        evaluator = BlockwiseEvaluator(store)
        mk = evaluator.makespan(plan)  # every block it needs is stored: no geometry
        times = []
        for _ in range(5):
            t = time.perf_counter()
            again = evaluator.makespan(plan)
            times.append(time.perf_counter() - t)
            assert again == mk
        fresh_times = []
        for _ in range(3):
            t = time.perf_counter()
            BlockwiseEvaluator(store).makespan(plan)
            fresh_times.append(time.perf_counter() - t)
        gb = None
        if args.global_bound_s > 0:
            from sim.planning.costs import global_bound

            gb = global_bound(store, near=config.max_jump, time_limit_s=args.global_bound_s,
                              hint=plan, progress=True)
            store.save(run / "planning")  # the valued arcs, for the next run
        dense_s = compose_s = None
        if args.dense_compare:
            t = time.perf_counter()
            compose(store, plan)
            compose_s = time.perf_counter() - t
            t = time.perf_counter()
            dense = evaluate(store, plan)
            dense_s = time.perf_counter() - t
            assert dense.makespan_steps == mk, (dense.makespan_steps, mk)
    finally:
        tmp.cleanup()
    o, d, b, blk = r["optimised"], r["default"], r["lower_bound"], r["blocks"]
    dk, lb = d["makespan_steps"], b["steps"]
    print(f"\njob-level planning, wing cover ply 0, {r['jobs']} courses "
          f"(courses={args.courses}, course_length_m={args.course_length}), method "
          f"{r['method']}, budget {args.budget_s:.0f} s, wall {wall:.0f} s, load {load:.1f}")
    print("| plan | makespan [steps] | [s] | vs optimised |")
    print("| --- | --- | --- | --- |")
    for name, v in (("optimised", mk), ("default zones / outside-in", dk),
                    ("sequential (optimised programs)", o["sequential_steps"]),
                    ("sequential (default programs)", d["sequential_steps"]),
                    ("lower bound (relaxation)", lb)):
        print(f"| {name} | {v} | {v * 0.004:.2f} | {v / mk:.3f} |")
    pb = r.get("piece_bound")
    if pb is not None:
        lb = max(lb, pb["steps"])
        print(f"| lower bound (work model over the planned pieces) | {pb['steps']} | "
              f"{pb['steps'] * 0.004:.2f} | {pb['steps'] / mk:.3f} |")
    if gb is not None:
        lb = max(lb, gb.steps)
        print(f"| lower bound (work model, every arc valued, any jump) | {gb.steps} | "
              f"{gb.steps * 0.004:.2f} | {gb.steps / mk:.3f} |")
    n0, n1 = o["step_counts"]
    print(f"optimised plan: unit work {n0 - 1} / {n1 - 1} steps, total {n0 + n1 - 2}, best "
          f"balance of that total {(n0 + n1 - 1) // 2}; the 10 % floor: <= "
          f"{int(0.9 * dk)} steps; stages (exact makespans) {r.get('stages')}")
    if gb is not None:
        print(f"global work model: {gb.status}, {gb.transits} arcs valued, "
              f"{gb.model_steps} at their jerk-limited bound, {gb.seconds:.1f} s")
    if pb is not None:
        print(f"work model: {pb['status']}, {pb['rounds']} rounds, model plan work "
              f"{pb['model_steps']}, {pb['transits_tabulated']} transits tabulated, "
              f"{pb['seconds']:.1f} s")
    print(f"default above bound: {100 * (dk / lb - 1):.1f} %; optimised above bound: "
          f"{100 * (mk / lb - 1):.1f} %; optimised shorter than default: "
          f"{100 * (1 - mk / dk):.1f} %")
    tm = r["timings"]
    print(f"time to best plan: {tm['seconds_to_best']:.1f} s of {tm['search_s']:.1f} s search "
          f"({r['search']['evaluations']} candidates, {r['search']['exact_evaluations']} "
          f"solved exactly); default plan solved exactly (with its blocks) in "
          f"{tm['default_plan_s']:.1f} s")
    print(f"job pairs: {census['pairs']}, free by swept boxes {census['free_by_boxes']}, "
          f"computed {census['computed']} ({census['computed_colliding']} with a colliding "
          f"cell), not computed {census['not_computed']}; cells: {census['cells']:,} in all, "
          f"{census['cells_free_by_boxes']:,} free by boxes, {census['cells_computed']:,} "
          f"computed, {census['cells_not_computed']:,} not needed by any evaluated plan")
    print(f"all piece pairs: {blk['pairs_checked']} classified, {blk['pairs_free_aabb']} free "
          f"by boxes, {blk['cells_checked']:,} cells computed in {blk['seconds']:.1f} s; the "
          f"optimised plan's single-program matrix {o['step_counts'][0]} x "
          f"{o['step_counts'][1]} = {blk['single_program_cells']:,} cells (computed / single "
          f"{blk['cells_checked'] / blk['single_program_cells']:.3f})")
    med = sorted(times)[len(times) // 2]
    print(f"one exact evaluation of the optimised plan by the block-wise dp: median "
          f"{med * 1e3:.1f} ms (a fresh evaluator, copying its blocks: "
          f"{sorted(fresh_times)[1] * 1e3:.1f} ms)")
    if dense_s is not None:
        print(f"compose its matrix + dense dp: {dense_s * 1e3:.0f} ms (compose alone "
              f"{compose_s * 1e3:.0f} ms); ratio block-wise / dense {med / dense_s:.4f}")


if __name__ == "__main__":
    main()
