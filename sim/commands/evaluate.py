"""`sim evaluate`: score a trained policy against the exact dp optimum on held-out matrices."""

from __future__ import annotations

import argparse

HELP = "Score a trained policy against the exact optimum (success, step gap, time, Table 5.1)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("policy", metavar="POLICY",
                        help="policy file, training run directory, or 'dqn' / 'dqn-local' / "
                        "'dqn-scan' / 'dqn-window' / 'dqn-local-marks' for the shipped "
                        "policies (dqn-local = dqn-window: the scan network read on a "
                        "receding 2048-cell window with two coarse levels, never the whole "
                        "matrix; dqn-scan: the same network read on the whole matrix; "
                        "dqn-local-marks: the egocentric CNN whose view holds exact reach "
                        "marks, i.e. solver information)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="held-out matrices (default 1000 for dqn, 30 for dqn-local)")
    parser.add_argument("--seed", type=int, default=12345, help="held-out seed (default 12345)")
    parser.add_argument("--shield", action="store_true",
                        help="mask actions into collisions or dead ends; count interventions")
    parser.add_argument("--sizes", type=int, nargs=2, default=(1000, 3000), metavar=("MIN", "MAX"),
                        help="steps per axis of the real-like matrices for dqn-local "
                        "(default 1000 3000)")
    parser.add_argument("--latency-episodes", type=int, default=50,
                        help="episodes timed one by one for the inference time (default 50)")
    parser.add_argument("--no-table", action="store_true", help="skip the Table 5.1 row")
    parser.add_argument("--any-size", action="store_true",
                        help="read a scan policy file on whole matrices of any size (as "
                        "dqn-local does) instead of the padded 40 x 40 task")
    parser.add_argument("--geometry", action="store_true",
                        help="any-size policies: score on the held-out true geometry matrices "
                        "of 1000-5000 steps (scheduler.rl.families.geometry_large_matrices; "
                        "--episodes of them, default 40)")
    parser.add_argument("--windows", default=None, metavar="RUN",
                        help="any-size policies: score on --episodes (default 40) held-out "
                        "windows of 1000-5000 steps cut from a production run directory's "
                        "pair matrix (a whole ply's dense matrix: families.matrix_windows; a "
                        "multi-ply part's tiled matrix: families.production_windows beyond "
                        "its first ply)")
    parser.add_argument("--families", action="store_true",
                        help="40 x 40 policies: score on every held-out family instead "
                        "(scheduler.rl.families, fixed seeds; --episodes per family, default 200)")
    parser.add_argument("--threads", type=int, default=1,
                        help="torch CPU threads (default 1: fastest for these networks)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from scheduler.rl.errors import RLConfigError
    from scheduler.rl.evaluation import evaluate_policy, format_report
    from scheduler.rl.policy import (
        ANY_SIZE_ALGOS,
        DEFAULT_POLICIES,
        default_policy_path,
        load_policy,
        shipped_window,
    )

    shipped = args.policy in DEFAULT_POLICIES
    path = default_policy_path(args.policy) if shipped else Path(args.policy)
    import torch

    torch.set_num_threads(max(1, args.threads))
    policy = load_policy(path, any_size=args.any_size or (shipped and
                                                          args.policy in ANY_SIZE_ALGOS),
                         window=shipped_window(args.policy) if shipped else None)
    if args.geometry or args.windows:
        from scheduler.rl.evaluation import format_family_report, score_matrices
        from scheduler.rl.families import geometry_large_matrices

        if not policy.is_local:
            raise RLConfigError("--geometry / --windows score policies that read any size "
                                "(dqn-local, dqn-local-marks, or a scan policy with --any-size)")
        episodes = args.episodes or 40
        if episodes < 1:
            raise RLConfigError(f"--episodes must be >= 1, got {episodes}")
        mats = run_windows(args.windows, episodes) if args.windows else \
            geometry_large_matrices(episodes)
        row = score_matrices(policy, mats, shield=args.shield,
                             latency_episodes=min(args.latency_episodes, 5))
        from scheduler.rl.evaluation import LOCAL_FLOORS, dp_seconds

        row["dp_ms"] = 1e3 * dp_seconds(mats[:5])
        row["meets_floors"] = bool(row["success_rate"] >= LOCAL_FLOORS["success_rate"] and
                                   row["mean_gap"] <= LOCAL_FLOORS["mean_gap"])
        result = {("windows-1000-5000" if args.windows else "geometry-1000-5000"): row}
        if args.json:
            print(json.dumps(result, indent=2, sort_keys=True, default=float))
        else:
            print(format_family_report(result, f"{path} (shield {'on' if args.shield else 'off'}"
                                       f", floors 95 % / 5 %)\n"))
        return 0
    if args.families:
        from scheduler.rl.evaluation import evaluate_families, format_family_report

        if policy.is_local and not policy.any_size:
            raise RLConfigError("--families scores policies that read 30-40 matrices (dqn, "
                                "dqn-local); dqn-local-marks reads large matrices")
        episodes = args.episodes or 200
        if episodes < 1:
            raise RLConfigError(f"--episodes must be >= 1, got {episodes}")
        fams = evaluate_families(policy, episodes=episodes, shield=args.shield,
                                 latency_episodes=min(args.latency_episodes, episodes))
        if args.json:
            print(json.dumps(fams, indent=2, sort_keys=True, default=float))
        else:
            print(format_family_report(fams, f"{path} (shield {'on' if args.shield else 'off'})\n"))
        return 0
    episodes = args.episodes or (30 if policy.is_local else 1000)
    if episodes < 1:
        raise RLConfigError(f"--episodes must be >= 1, got {episodes}")
    result = evaluate_policy(policy, episodes=episodes, seed=args.seed, shield=args.shield,
                             latency_episodes=args.latency_episodes,
                             table_5_1=not args.no_table, sizes=tuple(args.sizes))
    if args.json:
        print(json.dumps(result, indent=2, sort_keys=True, default=float))
    else:
        print(format_report(result))
    return 0


def run_windows(run_dir, count: int, seed: int | None = None) -> list:
    """Held-out windows of 1000-5000 steps of a production run's pair (0, 1) matrix.

    A run whose pair is stored dense (e.g. a whole ply, ``/work/runs/fp_now``):
    :func:`scheduler.rl.families.matrix_windows` over its collision zone. A multi-ply run
    whose pair is stored as tiles (a whole part): :func:`scheduler.rl.families.
    production_windows` beyond the first step of each unit's second ply (from the manifest's
    ply barriers), inside computed tiles only: geometry a first-ply set never showed.
    """
    from robots.errors import InputFileError
    from scheduler.rl.families import HELDOUT_SEED, matrix_windows, production_windows
    from sim.rundir import (
        load_pair_matrix,
        load_pair_tiles,
        pair_file,
        read_json,
        stored_pair_file,
    )

    seed = HELDOUT_SEED if seed is None else seed
    if stored_pair_file(run_dir, 0, 1) == pair_file(0, 1):
        return matrix_windows(load_pair_matrix(run_dir, 0, 1), count, seed)
    barriers = read_json(run_dir, "manifest.json").get("layup", {}).get("barriers") or []
    starts = [min((int(b[1]) for b in barriers if int(b[0]) == unit), default=None)
              for unit in (0, 1)]
    if None in starts:
        raise InputFileError(f"{run_dir}/manifest.json: no ply barrier of both units (layup."
                             "barriers): held-out windows beyond the first ply need a "
                             "multi-ply run (`sim generate --full-ply --plies all`)")
    return production_windows(load_pair_tiles(run_dir, 0, 1), count, tuple(starts), seed)
