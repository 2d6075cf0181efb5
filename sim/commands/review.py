"""`sim review`: read a recording back headless and summarise it (exit 4 on a violation)."""

from __future__ import annotations

import argparse

HELP = "summarise a recording headless: clearance per pair, waits, makespan (exit 4 on violation)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `sim review` (argparse only)."""
    parser.add_argument("file", metavar="FILE.rrd", help="a recording written by `sim record`")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON "
                        "object")
    parser.add_argument("--screenshot", default=None, metavar="OUT.png",
                        help="also render a frame to PNG with rerun's headless viewer (needs a "
                        "Vulkan driver, e.g. Mesa's lavapipe)")
    parser.add_argument("--frame", type=int, default=0, help="frame for --screenshot "
                        "(default 0)")


def run(args: argparse.Namespace) -> int:
    """Print the summary; 4 when the recording shows a clearance violation."""
    import json

    from sim.recording import format_review, render_screenshot, review_recording
    from sim.recording.review import VIOLATION_EXIT_CODE

    summary = review_recording(args.file)
    if args.screenshot:
        summary["screenshot"] = str(render_screenshot(args.file, args.screenshot, args.frame))
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
    else:
        print(format_review(summary))
        if args.screenshot:
            print(f"  screenshot of frame {args.frame}: {summary['screenshot']}")
    return VIOLATION_EXIT_CODE if summary["violations"] else 0
