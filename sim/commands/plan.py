"""`sim plan RUN_DIR`: choose which unit lays which course, and in what order (job-level
planning); writes ``RUN_DIR/planning/``."""

from __future__ import annotations

import argparse

HELP = "job-level planning: optimised assignment and order of a run's courses (sim plan RUN_DIR)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `sim plan` (they map onto `sim.planning.run.PlanConfig`)."""
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory of `sim generate`")
    parser.add_argument("--budget-s", type=float, default=300.0, metavar="S",
                        help="time budget of the search in seconds (default 300)")
    parser.add_argument("--method", default="auto", choices=["auto", "exact", "anneal"],
                        help="exact branch and bound, simulated annealing, or auto (exact up "
                        "to 6 courses)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the annealing")
    parser.add_argument("--courses", type=int, default=None, metavar="N",
                        help="plan only the N courses nearest the shared zone boundary")
    parser.add_argument("--course-length", type=float, default=None, metavar="M",
                        help="cut every course to M metres (quick small instances)")
    parser.add_argument("--max-jump", type=int, default=4, metavar="K",
                        help="consecutive courses of a unit at most K courses apart")
    parser.add_argument("--max-evaluations", type=int, default=None, metavar="N",
                        help="stop the annealing after N candidate plans (the same seed then "
                        "gives the same plan)")
    parser.add_argument("--order-only", action="store_true",
                        help="keep the default zones; search the orders only")
    parser.add_argument("--solve-after", action="store_true",
                        help="search on the known blocks' upper bounds and solve the best "
                        "plan exactly after the budget (whole plies: new blocks take minutes)")
    parser.add_argument("--all-job-pairs", action="store_true",
                        help="compute every job-pair block first (else only those reached)")
    parser.add_argument("--work-model-s", type=float, default=0.0, metavar="S",
                        help="after the search, the CP-SAT work model over the planned pieces "
                        "(S seconds per round): a lower bound on every plan of these pieces, "
                        "and its plan solved exactly (0: not run)")
    parser.add_argument("--global-bound-s", type=float, default=0.0, metavar="S",
                        help="after the search, the lower bound over every plan of these "
                        "pieces with any jump between courses (every transit valued first, "
                        "then CP-SAT, S seconds per solve; minutes on a whole ply; 0: not run)")
    parser.add_argument("--rule-ways", action="store_true",
                        help="lay each course in the direction and roll of the pipeline's "
                        "rule (else the best plan's ways are chosen freely)")
    parser.add_argument("--workers", type=int, default=2, help="collision worker processes")
    parser.add_argument("--job", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a jobs.JobConfig field of the run")
    parser.add_argument("--json", action="store_true", help="print plan.json")


def run(args: argparse.Namespace) -> int:
    """Plan and print a summary (or the JSON report)."""
    import json

    from sim.commands.generate import parse_job_options
    from sim.planning.run import PlanConfig, plan_run

    config = PlanConfig(budget_s=args.budget_s, seed=args.seed, method=args.method,
                        courses=args.courses, course_length_m=args.course_length,
                        max_jump=args.max_jump, workers=args.workers,
                        max_evaluations=args.max_evaluations, reassign=not args.order_only,
                        solve_during_search=not args.solve_after,
                        all_job_pairs=args.all_job_pairs,
                        work_model_s=args.work_model_s,
                        global_bound_s=args.global_bound_s, free_ways=not args.rule_ways,
                        job_options=parse_job_options(args.job))
    report = plan_run(args.run_dir, config, progress=not args.quiet)
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    o, d, b = report["optimised"], report["default"], report["lower_bound"]
    blocks = report["blocks"]
    print(f"jobs: {report['jobs']}, method {report['method']}")
    print(f"optimised makespan: {o['makespan_steps']} steps; default (zones, outside-in): "
          f"{d['makespan_steps']} steps; sequential: {o['sequential_steps']} steps; "
          f"lower bound: {b['steps']} steps")
    if report.get("piece_bound"):
        print(f"lower bound over the planned pieces (work model): "
              f"{report['piece_bound']['steps']} steps")
    if report.get("global_bound"):
        g = report["global_bound"]
        print(f"lower bound over every plan of the pieces, any jump (global): {g['steps']} "
              f"steps ({g['status']}; the default is "
              f"{100 * (d['makespan_steps'] / g['steps'] - 1):.1f} % above it)")
    print(f"piece-pair blocks: {blocks['pairs_checked']} pairs classified, "
          f"{blocks['pairs_free_aabb']} free by their swept boxes, {blocks['cells_checked']} "
          f"cells computed in {blocks['seconds']:.1f} s; the optimised plan's single matrix "
          f"has {blocks['single_program_cells']} cells")
    print(f"time to best plan: {report['timings']['seconds_to_best']:.1f} s; written to "
          f"{args.run_dir}/planning/")
    return 0
