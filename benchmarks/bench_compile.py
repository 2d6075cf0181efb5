"""The programs stage with an empty vs a warm numba cache: CPU and wall time, each in a fresh
process, with the kernels compiled up front (`jobs.compile_kernels`, used) or lazily, where
each planning process compiles them on first use (the baseline, run in the same session).

Usage: python benchmarks/bench_compile.py [--full-ply | --courses N]

One case = a fresh Python process that builds the 2-unit wing-cover cell, runs
``jobs.plan_programs`` and ``jobs.clearance_conflicts`` (the pipeline's programs stage) and
reports its CPU time (its own and its forked children's: the child that plans robot 1, the
compile helper) and wall time; ``NUMBA_CACHE_DIR`` is a new empty folder for the fresh rows
and that same folder, now filled, for the warm ones. The load average is printed before and
after each case (the machine is shared: compare CPU times, and ratios within one session).
Issue 11: numba compilation should not dominate a fresh run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import json, resource, sys, tempfile, time
from pathlib import Path
t0 = time.perf_counter()
import jobs, robots
if sys.argv[1] == "lazy":
    import jobs.kernels
    jobs.kernels._COMPILED.add("done")  # no up-front compile: each process compiles lazily
cfg = json.loads(sys.argv[2])
with tempfile.TemporaryDirectory() as tmp:
    cell = robots.build_cell(robots.preset_cell(2), Path(tmp) / "robots")
    programs = jobs.plan_programs(cell, jobs.make_part("wingcover"), jobs.default_plybook(),
                                  jobs.JobConfig.from_dict(cfg), seed=0, unreachable=[])
    jobs.clearance_conflicts(cell, programs, clearance_m=0.02)
me = resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"wall_s": time.perf_counter() - t0,
                  "cpu_s": me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime,
                  "steps": [len(p.t) for p in programs]}))
"""


def run_case(mode: str, cfg: dict, cache_dir: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir, "NUMBA_NUM_THREADS": "1",
           "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    before = os.getloadavg()[0]
    proc = subprocess.run([sys.executable, "-c", _CHILD, mode, json.dumps(cfg)], env=env,
                          capture_output=True, text=True, check=True)
    row = json.loads(proc.stdout.strip().splitlines()[-1])
    row["load"] = (before, os.getloadavg()[0])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full-ply", action="store_true", help="the whole ply 0 (about 1 min "
                        "of CPU per case) instead of --courses")
    parser.add_argument("--courses", type=int, default=1, help="courses per unit (default 1)")
    args = parser.parse_args()
    cfg = {"full_ply": True} if args.full_ply else {"courses_per_unit": args.courses}
    rows = []
    for mode in ("lazy", "up-front"):
        with tempfile.TemporaryDirectory(prefix="numba-") as cache:
            fresh = run_case("lazy" if mode == "lazy" else "upfront", cfg, cache)
            warm = run_case("lazy" if mode == "lazy" else "upfront", cfg, cache)
        rows.append((mode, fresh, warm))
    base = rows[0][1]["cpu_s"]
    print(f"programs stage, 2 units, {cfg}; steps {rows[0][1]['steps']}")
    print(f"{'kernels':<10}{'cache':<7}{'CPU s':>8}{'wall s':>8}{'CPU / lazy fresh':>18}"
          f"{'load':>12}")
    for mode, fresh, warm in rows:
        for label, row in (("fresh", fresh), ("warm", warm)):
            print(f"{mode:<10}{label:<7}{row['cpu_s']:>8.1f}{row['wall_s']:>8.1f}"
                  f"{row['cpu_s'] / base:>18.2f}{row['load'][0]:>6.1f}-{row['load'][1]:.1f}")


if __name__ == "__main__":
    main()
