"""Production layups end to end (`sim generate ... --no-record`), each in a fresh process:
wall time, stage times, peak memory, collision fraction, makespan against sequential.

Usage: python benchmarks/bench_production.py [--only NAME ...] [--fresh-numba]
       [--job FIELD=VALUE ...] [--keep DIR]

Cases: ``ply0-2r`` (whole ply 0 of the wing cover, 2 units), ``part-2r`` (all 4 plies),
``wing-4r`` and ``fuselage-4r`` (the default jobs on 4 units), ``shell-4r`` (the
fuselage half-shell's default job, 4 units) and ``shell-ply0-4r`` (its whole ply 0: 116
band pieces, six pairs of ~1.8 G cells, three of them certified apart by their swept
boxes, i.e. not computed), ``demo-2r`` (the quick demo,
2 courses per unit: the baseline every row is compared with, run in the same session).
``--fresh-numba`` also runs the demo with an empty numba cache (NUMBA_CACHE_DIR in a new
temporary folder), i.e. compiling every kernel, against the warm cache. ``--job`` is passed
to every case (e.g. ``--job validate=false`` to time a run whose validation refuses it).
Every stage (cell, programs, collision, schedule) is printed with its ratio to the demo's,
the CPU time (user + sys of the run and its workers, which the load changes less than the
wall time), and the load average (``os.getloadavg``) before and after each case.
Floors (issue 11): ply0-2r <= 60 s warm (120 s fresh), part-2r <= 6 min and 6 GB,
4 units <= 3 min each. ``cells computed / all``: a multi-ply job's pairs skip the tiles
wholly inside the ply barriers (stored tiled, ``pair_{a}_{b}.tiles.npz``).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CASES = {
    "demo-2r": ["--robots", "2", "--part", "wingcover", "--courses", "2"],
    "ply0-2r": ["--robots", "2", "--part", "wingcover", "--full-ply"],
    "part-2r": ["--robots", "2", "--part", "wingcover", "--full-ply", "--plies", "all"],
    "wing-4r": ["--robots", "4", "--part", "wingcover", "--courses", "2"],
    "fuselage-4r": ["--robots", "4", "--part", "fuselage", "--courses", "2"],
    "shell-4r": ["--robots", "4", "--part", "fuselage_half", "--courses", "2"],
    "shell-ply0-4r": ["--robots", "4", "--part", "fuselage_half", "--full-ply"],
}

# run the CLI in a child and report its peak RSS and its workers' (ru_maxrss, KiB on Linux)
_CHILD = ("import resource, sys; from sim.cli import main; code = main(sys.argv[1:]); "
          "print('MAXRSS', max(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, "
          "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)); sys.exit(code)")


def run_case(name: str, args: list[str], env: dict | None = None,
             keep: str | None = None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(keep or tmp) / name
        load = os.getloadavg()[0]
        used = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", _CHILD, "generate", *args, "--no-record",
                               "--quiet", "--out", str(out)], capture_output=True, text=True,
                              env=env, check=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the child and its workers
        cpu = (after.ru_utime - used.ru_utime) + (after.ru_stime - used.ru_stime)
        row = {"case": name, "exit": proc.returncode, "wall_s": wall, "cpu_s": cpu,
               "load": (round(load, 1), round(os.getloadavg()[0], 1))}
        for line in proc.stdout.splitlines():
            if line.startswith("MAXRSS"):
                row["peak_gb"] = int(line.split()[1]) / 2**20
        if (out / "manifest.json").is_file():
            m = json.loads((out / "manifest.json").read_text())
            t = json.loads((out / "timings.json").read_text())
            row.update(steps=m["step_counts"], timings=t,
                       fractions=[round(p["collision_fraction"], 3) for p in m["pairs"].values()],
                       makespan=m["makespans"]["optimal_steps"],
                       sequential=m["makespans"]["sequential_steps"],
                       saving=m["makespans"]["saving_vs_sequential"],
                       cells=sum(p["shape"][0] * p["shape"][1] for p in m["pairs"].values()),
                       computed=sum(0 if p.get("swept_apart") else
                                    p.get("computed_cells", p["shape"][0] * p["shape"][1])
                                    for p in m["pairs"].values()),
                       groups=json.loads((out / "schedule.json").read_text()).get("groups"),
                       gap=json.loads((out / "schedule.json").read_text()).get("gap"),
                       laid=m["layup"]["total"]["courses_laid"],
                       planned=m["layup"]["total"]["courses_planned"])
        if proc.returncode:
            row["error"] = proc.stderr.strip().splitlines()[-1:] if proc.stderr else []
        return row


def _giga(cells) -> str:
    return "-" if cells is None else f"{cells / 1e9:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, choices=sorted(CASES))
    parser.add_argument("--fresh-numba", action="store_true")
    parser.add_argument("--job", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--keep", default=None, metavar="DIR",
                        help="write each case's run directory under DIR (kept, e.g. to "
                             "compare its files_sha256 with another run's)")
    args = parser.parse_args()
    extra = [x for j in args.job for x in ("--job", j)]
    names = args.only or list(CASES)
    rows = []
    if "demo-2r" not in names:
        names = ["demo-2r", *names]
    if args.fresh_numba:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            row = run_case("demo-2r", CASES["demo-2r"] + extra, env)
            row["case"] = "demo-2r (empty numba cache)"
            rows.append(row)
    for name in names:
        rows.append(run_case(name, CASES[name] + extra, keep=args.keep))
        print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    base = next(r for r in rows if r["case"] == "demo-2r")
    stages = ("cell_s", "programs_s", "collision_s", "schedule_s")

    def ratio(r: dict, key: str) -> str:
        if key == "wall_s":
            a, b = r.get("wall_s"), base.get("wall_s")
        else:
            a, b = r.get("timings", {}).get(key), base.get("timings", {}).get(key)
        return "-" if a is None or not b else f"{a:.1f} ({a / b:.1f}x)"

    print("\n| case | exit | load before/after | wall s (x demo) | CPU s | cell | programs | "
          "collision | "
          "schedule (solve) | peak GB | steps | cells computed / all (G) | collision fraction "
          "| makespan / sequential (cut) | courses laid / planned |")
    print("| --- " * 15 + "|")
    for r in rows:
        t = r.get("timings", {})
        cut = "-" if r.get("saving") is None else f"{100 * r['saving']:.1f} %"
        if r.get("gap") is not None:  # the n-unit A* ran out of its budget
            cut += f", gap <= {100 * r['gap']:.1f} %"
        cols = [ratio(r, k) for k in ("wall_s", *stages)]
        cols[-1] += f" ({t.get('solve_s', 0):.1f})" if t else ""
        print(f"| {r['case']} | {r['exit']} | {r['load'][0]} / {r['load'][1]} | "
              + " | ".join(cols[:1] + [f"{r['cpu_s']:.0f}"] + cols[1:])
              + f" | {r.get('peak_gb', float('nan')):.2f} | {r.get('steps', '-')} | "
              f"{_giga(r.get('computed'))} / {_giga(r.get('cells'))} | "
              f"{r.get('fractions', '-')} | {r.get('makespan', '-')} / "
              f"{r.get('sequential', '-')} ({cut}) | {r.get('laid', '-')} / "
              f"{r.get('planned', '-')} |")
        if r.get("error"):
            print(f"|  | error: {r['error']} |")


if __name__ == "__main__":
    main()
