"""`sim audit RUN_DIR`: re-check sampled collision-matrix cells with PyBullet's own engine."""

from __future__ import annotations

import argparse
import json

HELP = "re-check random collision-matrix cells of a run with PyBullet (getClosestPoints)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory of `sim generate`")
    parser.add_argument("--samples", type=int, default=100,
                        help="cells to re-check per robot pair (default 100)")
    parser.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    parser.add_argument("--clearance", type=float, default=None, metavar="M",
                        help="clearance in m (default: the run's manifest.json)")
    parser.add_argument("--tolerance", type=float, default=1e-3, metavar="M",
                        help="disagreements allowed within this distance of the clearance, m "
                             "(default 0.001)")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")


def run(args: argparse.Namespace) -> int:
    from robots.errors import ConfigError
    from sim.collision.audit import audit_run

    if args.samples < 1:
        raise ConfigError(f"--samples must be at least 1, got {args.samples}")
    if args.tolerance < 0:
        raise ConfigError(f"--tolerance must be >= 0, got {args.tolerance}")
    reports = audit_run(args.run_dir, samples=args.samples, seed=args.seed,
                        clearance_m=args.clearance, tolerance_m=args.tolerance)
    ok = all(r.ok for r in reports)
    if args.json:
        print(json.dumps({"run_dir": str(args.run_dir), "ok": ok,
                          "pairs": [r.as_dict() for r in reports]}, indent=2, sort_keys=True))
    else:
        print(f"{'pair':>6} {'checked':>8} {'agree':>6} {'within tol':>10} {'beyond tol':>10}")
        for r in reports:
            print(f"{r.pair[0]}-{r.pair[1]:<4} {r.n_checked:>8} {r.n_agree:>6} "
                  f"{r.n_within_tolerance:>10} {r.n_beyond_tolerance:>10}")
            for i, j, ours, pb, d in r.cells:
                if ours != pb and abs(d - r.clearance_m) > r.tolerance_m:
                    print(f"  cell ({i}, {j}): matrix {ours}, PyBullet {pb} at "
                          f"{d * 1e3:.2f} mm")
        print("audit " + ("passed" if ok else "FAILED") +
              f" (clearance {reports[0].clearance_m * 1e3:.3g} mm, tolerance "
              f"{args.tolerance * 1e3:.3g} mm)")
    return 0 if ok else 1
