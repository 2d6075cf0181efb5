"""`sim generate`: the whole pipeline (cell, programs, collision matrices, schedule, recording)."""

from __future__ import annotations

import argparse

HELP = "build the cell, plan the programs, compute the collision matrices, schedule and record"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of `sim generate` (mirrors `sim.pipeline.GenerateConfig`)."""
    parser.add_argument("--robots", type=int, default=2, help="number of layup units (2-4)")
    parser.add_argument("--layout", default=None,
                        choices=["upright", "one_rail", "fuselage"],
                        help="preset cell: upright (the upright mould, 3-4 units on two rails; "
                        "the default), one_rail (all units on one rail, e.g. 3 in a row) or "
                        "fuselage (4 units around a fuselage half-shell on a mandrel: two "
                        "floor rails, two overhead gantry rails; the default for --part "
                        "fuselage_half)")
    parser.add_argument("--part", default="wingcover",
                        help="wingcover | fuselage | fuselage_half | coupon | path to a mesh "
                        "file (STL/OBJ/PLY)")
    parser.add_argument("--out", default=None, help="run directory (default runs/<part>-<N>r)")
    parser.add_argument("--seed", type=int, default=0,
                        help="the run's one seed: same seed and config, same bytes (default 0)")
    parser.add_argument("--clearance", type=float, default=0.01, dest="clearance_m",
                        help="clearance in metres below which two units count as colliding")
    parser.add_argument("--method", default="fast", choices=["fast", "brute"],
                        help="collision engine: fast (numba tiles, default) or brute (FCL at "
                        "every cell); both give the same matrices")
    parser.add_argument("--executor", default="local", choices=["local", "ray", "serial"],
                        help="where collision tiles run: local process pool (default), Ray, "
                        "or one process")
    parser.add_argument("--address", default=None, help="Ray cluster address (with --executor ray)")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: all cores)")
    parser.add_argument("--cell", default=None, help="TOML cell description instead of the preset")
    parser.add_argument("--full-ply", action="store_true", default=None,
                        help="lay every course of the selected plies: the default with 2 "
                        "units (not with --courses, nor on the fuselage parts and the one_rail "
                        "/ fuselage layouts); 3-4 units default to 2 courses per unit")
    parser.add_argument("--plies", default=None, metavar="all|I,J,...",
                        help="plies of the ply book to lay, in order: 'all' (the whole part) "
                        "or indices such as 0,1 (default 0)")
    parser.add_argument("--courses", type=int, default=None, metavar="N",
                        help="quick demo: N courses per unit instead of the whole ply "
                        "(e.g. --courses 2: about 4000 steps per unit, seconds to plan)")
    parser.add_argument("--dense", action="store_true",
                        help="also write the dense n-D collision tensor (refused when too large)")
    parser.add_argument("--no-record", action="store_true", help="skip the Rerun recording")
    parser.add_argument("--job", action="append", default=[], metavar="FIELD=VALUE",
                        help="override a jobs.JobConfig field, e.g. --job speed_mps=0.5 "
                        "(repeatable; values are JSON literals or plain strings)")
    parser.add_argument("--force", action="store_true",
                        help="start even when the work estimate is above the limit (1 h)")


def parse_job_options(items: list[str]) -> tuple[tuple[str, object], ...]:
    """``["speed_mps=0.5", "order=shuffle"]`` -> ``(("speed_mps", 0.5), ("order", "shuffle"))``."""
    import json

    from robots.errors import ConfigError

    out = []
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--job {item!r}: expected FIELD=VALUE, e.g. --job speed_mps=0.5")
        try:
            value = json.loads(raw)
        except ValueError:
            value = raw
        if isinstance(value, list):
            value = tuple(value)
        out.append((key.strip(), value))
    return tuple(out)


def parse_plies(text: str) -> tuple[int, ...]:
    """``"all"`` -> every ply of the default ply book; ``"0,2"`` -> ``(0, 2)``."""
    from jobs import default_plybook
    from robots.errors import ConfigError

    if text.strip().lower() == "all":
        return tuple(range(len(default_plybook())))
    try:
        plies = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise ConfigError(f"--plies {text!r}: expected 'all' or indices such as 0,1") from None
    if not plies:
        raise ConfigError(f"--plies {text!r}: expected 'all' or indices such as 0,1")
    return plies


def run(args: argparse.Namespace) -> int:
    """Run the pipeline and print a short summary."""
    from robots.errors import ConfigError
    from sim.pipeline import GenerateConfig, generate_run, summary_lines

    options = parse_job_options(args.job)
    if args.courses is not None and args.full_ply:
        raise ConfigError(f"--courses {args.courses} and --full-ply: choose one (the whole "
                          "ply is the default; --courses N lays N courses per unit)")
    if args.plies is not None:
        options += (("plies", parse_plies(args.plies)),)
    if args.courses is not None:
        options += (("courses_per_unit", args.courses),)
    config = GenerateConfig(
        robots=args.robots, part=args.part, seed=args.seed,
        layout=args.layout or ("fuselage" if args.part == "fuselage_half" else "upright"),
        clearance_m=args.clearance_m,
        method=args.method, executor=args.executor, address=args.address, workers=args.workers,
        cell_toml=args.cell, full_ply=args.full_ply, dense=args.dense,
        record=not args.no_record, job_options=options, force=args.force,
    )
    result = generate_run(config, out_dir=args.out, progress=not args.quiet)
    for line in summary_lines(result):
        print(line)
    return 0
