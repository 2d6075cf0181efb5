"""Executable coordination benchmark: tie-break, timing, interlocks, disturbances.

    python benchmarks/bench_execution.py --run runs/wingcover-2r      # a `sim generate` run
    python benchmarks/bench_execution.py --run DIR --disturbed 1000   # the issue's 1000 runs

For one run directory (same process, same machine): the plain optimum vs the tie-broken one
(waits in motion, switches, solve time), the interlocks each needs, the executable makespan
beside the grid optimum and sequential execution, the largest limit fractions of the executed
motion (finite differences at 4 ms) beside the programs' own, the time the timing takes, and
N disturbed interlocked executions (slowdowns 0-30 % per 1 s segment, start delays 0-2 s,
pauses at standstill) checked for collisions at 1 ms.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default="runs/wingcover-2r", help="run directory (sim generate)")
    p.add_argument("--disturbed", type=int, default=1000, help="disturbed executions")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import jobs
    import robots
    import scheduler
    from scheduler.interlocks import compile_interlocks
    from scheduler.tiebreak import path_cost
    from sim import rundir
    from sim.execution.run import limits_of, make_executable, moving_masks, summary
    from sim.execution.timing import check_collisions, simulate

    run_dir = Path(args.run)
    if not rundir.is_run_dir(run_dir):
        raise SystemExit(f"{run_dir}: not a run directory; make one with `sim generate "
                         "--robots 2 --part wingcover --no-record`")
    arrays = rundir.load_run_arrays(run_dir)
    programs = [rundir.load_run_program(run_dir, k) for k in rundir.robot_indices(run_dir)]
    manifest = rundir.read_json(run_dir, rundir.MANIFEST)
    jerk = float((manifest.get("job_config") or {}).get("jerk_per_acc",
                                                         jobs.JobConfig().jerk_per_acc))
    cell = robots.load_cell_toml(rundir.run_file(run_dir, rundir.CELL_TOML))
    with tempfile.TemporaryDirectory() as tmp:
        units = robots.build_cell(cell, Path(tmp)).units
    limits = limits_of(units, jerk)
    space = scheduler.CoordinationSpace(arrays.step_counts, arrays.pair_matrices,
                                        arrays.can_wait)
    algo = "dp" if space.n_robots == 2 else "astar"
    masks = moving_masks(programs, limits)
    scheduler.solve(space, algo)
    scheduler.solve(space, algo, moving=masks)  # compile / load the kernels
    t = time.perf_counter()
    plain = scheduler.solve(space, algo)
    t_plain = time.perf_counter() - t
    t = time.perf_counter()
    tie = scheduler.solve(space, algo, moving=masks)
    t_tie = time.perf_counter() - t
    print(f"run {run_dir}: {' x '.join(map(str, space.step_counts))} steps")
    print(f"\n{'schedule':<12}{'makespan':>10}{'waits in motion':>17}{'switches':>10}"
          f"{'interlocks':>12}{'solve':>10}")
    still = [~m for m in masks]
    for name, s, ts in (("plain", plain, t_plain), ("tie-broken", tie, t_tie)):
        T, W, S = path_cost(s.path, space.step_counts, masks)
        n_il = len(compile_interlocks(s.path, space.pair_matrices, still))
        print(f"{name:<12}{T:>10}{W:>17}{S:>10}{n_il:>12}{ts * 1e3:>8.1f}ms")

    res = make_executable(programs, limits, space.pair_matrices, tie.path)  # warm
    t = time.perf_counter()
    res = make_executable(programs, limits, space.pair_matrices, tie.path)
    t_exec = time.perf_counter() - t
    fig = summary(res, tie.makespan_steps)
    seq = tie.sequential_steps
    print(f"\nexecutable makespan {fig['executable_makespan_s']:.3f} s "
          f"({fig['executable_makespan_steps']} ticks) vs grid optimum "
          f"{tie.makespan_steps * 0.004:.3f} s ({100 * fig['executable_over_grid']:+.2f} %, "
          f"floor +2 %) vs sequential {seq * 0.004:.3f} s; {fig['interlocks']} interlocks; "
          f"{fig['executed_collisions']} collisions at 1 ms; timing took {t_exec:.2f} s "
          "(floor 5 s)")
    print(f"\n{'robot':<8}{'vel':>8}{'acc':>8}{'jerk':>8}   program's own: vel / acc / jerk")
    for r, (fe, fp) in enumerate(zip(fig["limit_fractions_per_robot"],
                                     fig["program_limit_fractions_per_robot"], strict=True)):
        print(f"robot{r:<3}{fe['vel']:>8.3f}{fe['acc']:>8.3f}{fe['jerk']:>8.3f}   "
              f"{fp['vel']:.3f} / {fp['acc']:.3f} / {fp['jerk']:.3f}")
    for v in fig["limit_violations"]:
        src = "inherited from the program" if v["inherited"] else "ADDED by the timing"
        print(f"  over the limit: robot {v['robot']} {v['kind']} {v['fraction']:.3f} "
              f"(joint {v['joint']}, tick {v['tick']}): {src}")

    rng = np.random.default_rng(args.seed)
    plans = res.plans  # the executed plans; where a robot must wait in motion, it brakes
    k = space.n_robots
    hits = held = 0
    longest = 0
    t = time.perf_counter()
    for i in range(args.disturbed):
        sig, h = simulate(plans,
                          res.interlocks, start_delay_ticks=rng.integers(0, 501, k),
                          slowdowns=rng.uniform(0.0, 0.3, (k, 64)), slow_len=250,
                          pause_prob=0.01, pause_ticks=250, seed=args.seed * 100003 + i,
                          brakes=res.variants)
        hits += bool(check_collisions(sig, space.pair_matrices))
        held += h
        longest = max(longest, len(sig) - 1)
    t_dist = time.perf_counter() - t
    print(f"\n{args.disturbed} disturbed executions: {hits} with a collision (1 ms check), "
          f"{held / max(args.disturbed, 1):.0f} ticks per run held at a step in motion "
          f"(stops in one tick: where no brake variant applies), {len(res.variants)} brake "
          f"variants, longest {longest * 0.004:.1f} s; "
          f"{t_dist:.1f} s")


if __name__ == "__main__":
    main()
