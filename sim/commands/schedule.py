"""`sim schedule`: the fastest collision-free schedule of a matrix, a space or a run directory."""

from __future__ import annotations

import argparse

HELP = "shortest collision-free schedule of a .npy matrix, a .npz space or a run directory"

ALGO_CHOICES = ["dp", "astar", "dijkstra", "bidijkstra", "biastar", "dijkstra-matrix", "dqn",
                "dqn-local"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `sim schedule` (they map one to one onto `scheduler.solve`)."""
    parser.add_argument("path", metavar="PATH",
                        help="a .npy collision matrix, a .npz coordination space or a run dir")
    parser.add_argument("--algo", default="dp", choices=ALGO_CHOICES,
                        help="solver (default dp; dqn/dqn-local are the learned, inexact ones)")
    parser.add_argument("--band", type=int, default=None, metavar="C",
                        help="restrict 2-D graph solvers to the band |j - i| <= |n2 - n1| + C")
    parser.add_argument("--drop-collision-vertices", action="store_true",
                        help="2-D graph solvers: build the graph without collision vertices")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object (algo, makespan_steps, path, ...)")
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="also write the JSON result to FILE (atomically)")
    parser.add_argument("--shield", action="store_true",
                        help="dqn: mask actions that lead into collision or dead ends")
    parser.add_argument("--executable", action="store_true",
                        help="RUN_DIR only: re-solve with the tie-break (waits at standstill) "
                        "and write the timed trajectories (executed/), interlocks.json, "
                        "controller/ CSVs and the executable figures into schedule.json")
    parser.add_argument("--policy", default=None, metavar="PATH",
                        help="dqn: policy checkpoint (default: the packaged one)")


def run(args: argparse.Namespace) -> int:
    """Solve and print a summary (or JSON); exit status 3 when no schedule exists."""
    import json
    import sys
    from pathlib import Path

    from scheduler import NoScheduleError, solve
    from scheduler.io import load_space
    from sim.rundir import load_run_space

    if args.executable:
        return _run_executable(args)
    space = load_run_space(args.path) if Path(args.path).is_dir() else load_space(args.path)
    try:
        schedule = solve(space, args.algo, band=args.band,
                         drop_collision_vertices=args.drop_collision_vertices,
                         shield=args.shield, policy_path=args.policy)
    except NoScheduleError as exc:
        if not (args.json or args.out):
            raise
        result = {
            "algo": args.algo, "feasible": False, "makespan_steps": -1, "weighted_cost": -1,
            "path": [], "visited": 0, "solve_seconds": None,
            "sequential_steps": int(sum(n - 1 for n in space.step_counts)),
            "farthest_state": None if exc.farthest_state is None else list(exc.farthest_state),
            "step_counts": list(space.step_counts), "error": str(exc),
        }
        _emit(result, args)
        print(f"sim schedule: error: {exc}", file=sys.stderr)
        return exc.exit_code
    result = schedule.to_json()
    result["step_counts"] = list(space.step_counts)
    if args.json or args.out:
        _emit(result, args)
    if not args.json:
        counts = " x ".join(map(str, space.step_counts))
        rep = f" on the {schedule.representation} graph" if schedule.representation else ""
        print(f"{args.path}: {counts} steps, {space.n_robots} robots")
        print(f"  {schedule.algo}{rep}: makespan {schedule.makespan_steps} steps "
              f"({schedule.seconds:.3f} s), weighted cost {schedule.weighted_cost}, "
              f"{schedule.visited} visited, solved in {schedule.solve_seconds * 1e3:.2f} ms")
        if not schedule.optimal:
            print(f"  not proven optimal (the exact search ran out of its budget): lower "
                  f"bound {schedule.lower_bound_steps} steps, gap <= {100 * schedule.gap:.2f} %")
        seq = "free" if schedule.sequential_free else "in collision"
        diag = "free" if schedule.diagonal_free else "in collision"
        print(f"  baselines: sequential {schedule.sequential_steps} steps ({seq}); "
              f"all robots without waiting: {diag}")
    del json
    return 0


def _emit(result: dict, args: argparse.Namespace) -> None:
    import json

    if args.out:
        from robots.files import atomic_write_json

        atomic_write_json(args.out, result)
    if args.json:
        print(json.dumps(result))


def _run_executable(args: argparse.Namespace) -> int:
    """``--executable``: the executable coordination of an existing run directory."""
    import json
    from pathlib import Path

    from robots.errors import ConfigError
    from sim.execution.run import run_executable

    if not Path(args.path).is_dir():
        raise ConfigError(f"{args.path}: --executable needs a run directory written by "
                          "`sim generate`")
    if args.algo not in ("dp", "astar"):
        raise ConfigError(f"--executable uses the tie-break of dp or astar, not {args.algo}")
    result = run_executable(args.path, algo=args.algo)
    if not result["feasible"]:
        print(f"{args.path}: no collision-free schedule; nothing to execute")
        return 3
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "path"}))
    else:
        lim = result["limit_fractions"]
        print(f"{args.path}: executable makespan {result['executable_makespan_s']:.3f} s "
              f"({result['executable_makespan_steps']} ticks; grid optimum "
              f"{result['makespan_steps']}, {100 * result['executable_over_grid']:+.2f} %), "
              f"{result['interlocks']} interlocks, limit fractions vel {lim['vel']:.3f} "
              f"acc {lim['acc']:.3f} jerk {lim['jerk']:.3f}, "
              f"{result['executed_collisions']} collisions at 1 ms")
        for v in result["limit_violations"]:
            src = "inherited from the program" if v["inherited"] else "added by the timing"
            print(f"  robot {v['robot']} {v['kind']} {v['fraction']:.3f} x limit at joint "
                  f"{v['joint']}, tick {v['tick']} ({src})")
    return 0
