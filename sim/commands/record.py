"""`sim record`: write a Rerun recording (.rrd) of a run's coordinated motion, off-screen."""

from __future__ import annotations

import argparse

HELP = "record a run's coordinated motion to a Rerun .rrd file (headless, no viewer)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `sim record` (argparse only)."""
    parser.add_argument("run_dir", metavar="RUN_DIR", help="run directory of `sim generate`")
    parser.add_argument("--out", default=None, metavar="FILE.rrd",
                        help="output file (default RUN_DIR/recordings/scheduled.rrd, or "
                        "unscheduled.rrd with --unscheduled)")
    parser.add_argument("--unscheduled", action="store_true",
                        help="record all robots running at once (shows the collisions the "
                        "schedule avoids) instead of the schedule")


def run(args: argparse.Namespace) -> int:
    """Record and print where the file went, its size and how long it took."""
    import time

    from sim.recording import record_run

    mode = "unscheduled" if args.unscheduled else "scheduled"
    started = time.perf_counter()
    path = record_run(args.run_dir, args.out, mode=mode)
    seconds = time.perf_counter() - started
    size_mb = path.stat().st_size / 1e6
    print(f"{mode} recording written to {path} ({size_mb:.1f} MB in {seconds:.1f} s); "
          f"check it with `sim review {path}`, view it with `rerun {path}`")
    return 0
