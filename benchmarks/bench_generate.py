"""`sim generate --robots 2 --part wingcover` end to end: stage times, and the collision
stage against brute-force FCL on a sample of the same matrix's cells (same process).

Usage: python benchmarks/bench_generate.py [--robots 2] [--part wingcover] [--samples 300]
The floor (issue 5) is under 60 s end to end for the 2-robot wingcover default.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=2)
    parser.add_argument("--part", default="wingcover")
    parser.add_argument("--samples", type=int, default=300, help="brute-force cells sampled")
    parser.add_argument("--record", action="store_true", help="include the recording stage")
    args = parser.parse_args()

    from sim.pipeline import GenerateConfig, generate_run

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        result = generate_run(GenerateConfig(robots=args.robots, part=args.part,
                                             record=args.record), Path(tmp) / "run",
                              progress=False)
        total = time.perf_counter() - t0
        m = result.manifest
        cells = sum(int(np.prod(p["shape"])) for p in m["pairs"].values())
        print(f"\n## sim generate --robots {args.robots} --part {args.part}\n")
        print("| stage | seconds |\n| --- | --- |")
        for k, v in result.timings_s.items():
            print(f"| {k} | {v:.2f} |")
        print(f"| **total** | **{total:.2f}** (floor 60 s: {'met' if total < 60 else 'MISSED'}) |")
        print(f"\nsteps {m['step_counts']}, {cells:,} cells, collision fractions "
              f"{[round(p['collision_fraction'], 3) for p in m['pairs'].values()]}, optimal "
              f"{m['makespans']['optimal_steps']} vs sequential "
              f"{m['makespans']['sequential_steps']} steps, pure parallel free: "
              f"{m['makespans']['pure_parallel_free']}")
        fast_rate = cells / result.timings_s["collision_s"]

        # Brute force on random cells of pair (0, 1), in this process, for the ratio.
        import robots
        from jobs import load_program
        from sim.collision import prepare_links
        from sim.collision.brute import FclRobot, brute_cells

        run = result.run_dir
        cell = robots.load_cell_toml(run / "cell.toml")
        model = robots.build_cell(cell, Path(tmp) / "cell")
        progs = [load_program(run / f"programs/robot{k}.npz") for k in range(2)]
        poses = [robots.fk_links(u, p.q) for u, p in zip(model.units, progs)]
        links = [prepare_links(u.collision_links, u.name) for u in model.units[:2]]
        rng = np.random.default_rng(0)
        i = rng.integers(0, len(progs[0].t), args.samples)
        j = rng.integers(0, len(progs[1].t), args.samples)
        fcl_a, fcl_b = FclRobot(links[0]), FclRobot(links[1])
        t0 = time.perf_counter()
        got = brute_cells(fcl_a, poses[0], fcl_b, poses[1], np.c_[i, j], m["clearance_m"])
        brute_rate = args.samples / (time.perf_counter() - t0)
        matrix = np.load(run / "collision/pair_0_1.npy")
        agree = float((got == matrix[i, j]).mean())
        print("\n| collision stage | cells/s | ratio |\n| --- | --- | --- |")
        print(f"| brute FCL, 1 process, {args.samples} sampled cells | {brute_rate:,.0f} | 1.0 |")
        print(f"| fast, local pool (whole matrices) | {fast_rate:,.0f} | "
              f"{fast_rate / brute_rate:.1f} |")
        print(f"\nbrute agrees with the fast matrix on {100 * agree:.1f} % of sampled cells")


if __name__ == "__main__":
    main()
