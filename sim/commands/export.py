"""`sim export`: many geometry-generated scenarios as an RL dataset (Parquet/HDF5 + Minari)."""

from __future__ import annotations

import argparse

HELP = "export many generated scenarios as a training dataset (Parquet/HDF5, Minari)"


def _csv(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _range(text: str) -> tuple[float, float]:
    try:
        values = [float(s) for s in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LOW,HIGH numbers") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LOW,HIGH")
    return values[0], values[1]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of `sim export` (argparse only)."""
    parser.add_argument("--count", type=int, help="number of distinct scenarios to export")
    parser.add_argument("--robots", type=int, default=None, help="units per cell (2-4, default 2)")
    parser.add_argument("--parts", type=_csv, default=None,
                        help="parts to draw from, comma-separated (default "
                        "wingcover,fuselage,coupon)")
    parser.add_argument("--arms", type=_csv, default=None,
                        help="arm models to draw from (default ur10,ur5)")
    parser.add_argument("--clearances-per-layout", type=int, default=None, metavar="K",
                        help="K scenarios per cell layout: each draw's cell and job serve K "
                        "consecutive scenarios with their own clearance, planned once "
                        "(default 1: every field drawn per scenario)")
    parser.add_argument("--clearance", type=_range, default=None, metavar="LOW,HIGH",
                        help="clearance range [m] (default 0.005,0.03)")
    parser.add_argument("--speed", type=_range, default=None, metavar="LOW,HIGH",
                        help="layup speed range [m/s] (default 0.1,0.3)")
    parser.add_argument("--rail-inset", type=_range, default=None, metavar="LOW,HIGH",
                        help="units moved along the rail towards the part [m]")
    parser.add_argument("--starts", type=_csv, default=None,
                        help="where programs start: first_course,home (default both)")
    parser.add_argument("--ends", type=_csv, default=None,
                        help="where programs end: park (default), home, stay")
    parser.add_argument("--courses-per-robot", type=int, default=None,
                        help="courses each robot lays (default 2; 0 = whole plies)")
    parser.add_argument("--step-stride", type=int, default=None, metavar="K",
                        help="keep every K-th 4 ms step (coarse, small matrices; default 1)")
    parser.add_argument("--distribution", default=None, metavar="FILE.toml",
                        help="scenario distribution (keys of ScenarioDistribution); the "
                        "options above override it")
    parser.add_argument("--seed", type=int, default=0, help="seed of the distribution")
    parser.add_argument("--out", default=None, help="export folder (default datasets/export)")
    parser.add_argument("--executor", choices=("local", "ray", "serial"), default="local",
                        help="local process pool (default), Ray, or one process")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes / Ray CPUs (default: all cores, at most 8)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (default: a private local instance)")
    parser.add_argument("--format", choices=("parquet", "hdf5", "both"), default="parquet",
                        help="shard format (default parquet)")
    parser.add_argument("--shard-size", type=int, default=100, help="scenarios per shard")
    parser.add_argument("--minari", type=_csv, default=("source40", "egocentric"),
                        help="Minari datasets to write: source40,egocentric (default) or none")
    parser.add_argument("--method", choices=("fast", "brute"), default="fast",
                        help="collision checking method (same matrices, default fast)")
    parser.add_argument("--verify", default=None, metavar="DIR",
                        help="only check an existing export's shards against its manifest")


def run(args: argparse.Namespace) -> int:
    """Run the export (or the verification) and print the dataset statistics."""
    from pathlib import Path

    from sim.export import (
        ExportConfig,
        ScenarioDistribution,
        export_dataset,
        format_stats,
        load_distribution,
        verify_dataset,
    )
    from sim.export.errors import ExportConfigError

    if args.verify:
        manifest = verify_dataset(args.verify)
        print(f"{args.verify}: {manifest['counts']['scenarios']} scenarios in "
              f"{len(manifest['shards'])} shard(s), all checksums match")
        return 0
    if args.count is None:
        raise ExportConfigError("--count N is required (or --verify DIR)")
    given = {
        "robots": args.robots,
        "parts": args.parts,
        "arm_models": args.arms,
        "clearance_m": args.clearance,
        "layup_speed_m_s": args.speed,
        "rail_inset_m": args.rail_inset,
        "starts": args.starts,
        "ends": args.ends,
        "step_stride": args.step_stride,
        "clearances_per_layout": args.clearances_per_layout,
    }
    overrides = {k: v for k, v in given.items() if v is not None}
    if args.courses_per_robot is not None:
        overrides["courses_per_robot"] = args.courses_per_robot or None
    if args.distribution:
        distribution = load_distribution(args.distribution, overrides)
    else:
        distribution = ScenarioDistribution(**overrides)
    fmts = ("parquet", "hdf5") if args.format == "both" else (args.format,)
    minari = () if args.minari in ((), ("none",)) else args.minari
    config = ExportConfig(count=args.count, seed=args.seed, distribution=distribution,
                          formats=fmts, shard_size=args.shard_size, minari=minari,
                          method=args.method, executor=args.executor, workers=args.workers,
                          address=args.address)
    out = Path(args.out) if args.out else Path("datasets") / "export"
    result = export_dataset(config, out, progress=not args.quiet)
    print(format_stats(result.stats))
    rate = (f", {60 * result.computed / result.seconds:.1f} scenarios/min"
            if result.computed else "")
    print(f"{out}: {result.manifest['counts']['scenarios']} scenarios "
          f"({result.computed} computed, {result.reused} reused, {result.duplicates} duplicate "
          f"draws skipped, {result.rejected} rejected) in {result.seconds:.1f} s{rate}")
    for dataset_id, info in result.manifest["minari"]["datasets"].items():
        print(f"  minari {dataset_id}: {info['episodes']} episodes, {info['steps']} steps "
              f"(MINARI_DATASETS_PATH={out / 'minari'})")
    return 0
