"""Executable coordination benchmark: tie-break, timing, interlocks, disturbances.

    python benchmarks/bench_execution.py --run runs/wingcover-2r      # a `sim generate` run
    python benchmarks/bench_execution.py --run DIR --disturbed 1000   # the issue's 1000 runs
    python benchmarks/bench_execution.py --run DIR --stage-only       # the stage's cost only
    python benchmarks/bench_execution.py --run A B C --disturbed 300  # one summary row per run

With several runs (e.g. 2, 3 units on one rail, 4 units on the wing cover, the fuselage and
the fuselage half) every run prints its tables and a last table has one row per run:
executable vs grid optimum vs sequential, interlocks, the largest limit fractions, the
nominal execution's stops in motion and deviation from the grid path, and the disturbed
executions' collisions and stops in one tick.

For one run directory (same process, same machine): the plain optimum vs the tie-broken one
(waits in motion, switches, solve time), the interlocks each needs, the executable makespan
beside the grid optimum and sequential execution, the largest limit fractions of the executed
motion (finite differences at 4 ms) beside the programs' own, the time the timing takes, and
N disturbed interlocked executions (slowdowns 0-30 % per 1 s segment, start delays 0-2 s,
pauses at standstill) checked for collisions at 1 ms.

The stage table (``--stage-only`` prints just it, without solving) splits the pipeline's
executable stage on the run's own schedule into its parts, before and after this round's
changes in one process: the interlock compiler's per-cell pass over every row (before) vs
the same pass over the rows holding a collision cell, found by numpy first (after); the
timing (interlocked execution, brakes, brake variants); the checks (limit fractions, 1 ms
collision re-check); the files: deflated ``executed/*.npz`` + ``csv.writer``
+ ``numpy.format_float_positional`` per URScript number (before) vs stored npz + one
``repr`` per number shared by the CSV and the URScript (after, the same bytes in the text
files).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _requirements_per_cell(collision, first_b, first_a):  # pragma: no cover - compiled
    """The interlock compiler's pass before this round: one branch per cell (baseline)."""
    n_a, n_b = collision.shape
    req_a = np.full(n_a, -1, dtype=np.int64)
    req_b = np.full(n_b, -1, dtype=np.int64)
    for i in range(n_a):
        fb = first_b[i]
        row = collision[i]
        for j in range(n_b):
            if row[j]:
                if j < fb:
                    req_a[i] = j
                if i < first_a[j]:
                    req_b[j] = i
    return req_a, req_b


def _files_before(out: Path, programs, units, res) -> None:
    """The files as written before this round (deflated npz, csv.writer, positional
    formatting per URScript number): the baseline of the files row."""
    import csv
    import io

    from robots import fk_tcp
    from robots.files import atomic_save_npz, atomic_write_text
    from sim.execution.urscript import format_number

    t = np.arange(len(res.sigma), dtype=np.float64) * 0.004
    for r, (prog, unit) in enumerate(zip(programs, units, strict=True)):
        step = res.sigma[:, r].astype(np.float64)
        q = res.q[r]
        atomic_save_npz(out / f"robot{r}.npz", {"t": t, "q": q, "T_world_tcp": fk_tcp(unit, q),
                                                "step": step})
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        for i in range(len(t)):
            w.writerow([repr(float(t[i])), repr(float(step[i])),
                        *(repr(float(x)) for x in q[i]), ""])
        atomic_write_text(out / f"robot{r}.csv", buf.getvalue())
        atomic_write_text(out / f"robot{r}.script", "\n".join(
            f"fs_tick([{', '.join(format_number(x) for x in row[1:])}], "
            f"{format_number(row[0])})" for row in q))


class _Clock:
    """Wall and CPU seconds of this process since it was made (CPU: the work itself, less
    dependent on the shared machine's load than wall time)."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def read(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def stage_table(programs, units, limits, pair_matrices, path, grid_steps: int) -> dict:
    """The executable stage in parts, before vs after (wall and CPU seconds, one process)."""
    from scheduler.interlocks import compile_interlocks, first_steps, interlock_requirements
    from sim.execution.limits import limit_fractions
    from sim.execution.run import make_executable, moving_masks, write_executable
    from sim.execution.timing import check_collisions

    res = make_executable(programs, limits, pair_matrices, path)  # warm every kernel
    rows = {}
    before = after = np.zeros(2)
    for (a, b), given in sorted(pair_matrices.items()):
        m = np.ascontiguousarray(given, dtype=bool)
        fb = first_steps(path, a, b, m.shape[0])
        fa = first_steps(path, b, a, m.shape[1])
        c = _Clock()
        r0 = _requirements_per_cell(m, fb, fa)
        before = before + c.read()
        c = _Clock()
        r1 = interlock_requirements(m, fb, fa)
        after = after + c.read()
        assert all(np.array_equal(x, y) for x, y in zip(r0, r1, strict=True))
    rows["interlock pass (all pairs)"] = (tuple(before), tuple(after))
    c = _Clock()
    still = [~mk for mk in moving_masks(programs, limits)]
    compile_interlocks(path, pair_matrices, still)
    rows["interlocks (whole compiler)"] = (None, c.read())
    c = _Clock()
    res = make_executable(programs, limits, pair_matrices, path)
    total = np.array(c.read())
    c = _Clock()
    for q, lim in zip(res.q, limits, strict=True):
        limit_fractions(q, lim)
    check_collisions(res.sigma, pair_matrices)
    checks = np.array(c.read())
    rows["timing (make_executable minus checks)"] = (None, tuple(total - checks))
    rows["checks (fractions, 1 ms re-check)"] = (None, tuple(checks))
    with tempfile.TemporaryDirectory() as tmp:
        c = _Clock()
        _files_before(Path(tmp), programs, units, res)
        f_before = c.read()
        c = _Clock()
        write_executable(tmp, programs, units, res, limits)
        f_after = c.read()
    rows["files (executed/, controller/)"] = (f_before, f_after)
    print(f"\n{'executable stage part':<40}{'before wall/CPU':>17}{'after wall/CPU':>17}"
          f"{'ratio (CPU)':>12}")
    for name, (b0, a0) in rows.items():
        b_txt = "" if b0 is None else f"{b0[0]:.2f}/{b0[1]:.2f}s"
        ratio = "" if b0 is None else f"{b0[1] / max(a0[1], 1e-9):.1f}x"
        print(f"{name:<40}{b_txt:>17}{a0[0]:>10.2f}/{a0[1]:.2f}s{ratio:>12}")
    stage = total + f_after
    print(f"{'whole stage (make_executable + files)':<40}{'':>17}{stage[0]:>10.2f}/"
          f"{stage[1]:.2f}s   (floor 5 s; excludes the solve)")
    del grid_steps
    if len(programs) > 2:
        _scaling_row(programs, units, limits, pair_matrices, path, stage)
    return dict(rows)


def _scaling_row(programs, units, limits, pair_matrices, path, stage_all) -> None:
    """With 3+ units: the same stage on the first interacting pair alone (its own columns
    of the schedule), so that two independent pairs can be compared with one."""
    from scheduler import CoordinationSpace
    from scheduler.groups import interaction_groups
    from sim.execution.run import make_executable, write_executable

    space = CoordinationSpace(tuple(len(p.q) for p in programs), pair_matrices)
    groups = [g for g in interaction_groups(space) if len(g) == 2]
    if not groups:
        return
    a, b = groups[0]
    sub = path[:, [a, b]]
    ends = np.flatnonzero((sub == sub[-1]).all(axis=1))
    sub = sub[:int(ends[0]) + 1]
    pm = {(0, 1): pair_matrices[(a, b)]}
    progs, lims, us = [programs[a], programs[b]], [limits[a], limits[b]], [units[a], units[b]]
    with tempfile.TemporaryDirectory() as tmp:
        c = _Clock()
        res = make_executable(progs, lims, pm, sub)
        write_executable(tmp, progs, us, res, lims)
        one = c.read()
    print(f"{'the pair (%d, %d) alone (same stage)' % (a, b):<40}{'':>17}{one[0]:>10.2f}/"
          f"{one[1]:.2f}s   all {len(programs)} units / this pair (CPU): "
          f"{stage_all[1] / max(one[1], 1e-9):.2f}x (groups {interaction_groups(space)})")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", nargs="+", default=["runs/wingcover-2r"],
                   help="run directories (sim generate); several: a summary row per run")
    p.add_argument("--disturbed", type=int, default=1000, help="disturbed executions")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--stage-only", action="store_true",
                   help="only the executable stage's parts (before/after) on the run's own "
                   "schedule.json path; no solve, no disturbed runs")
    args = p.parse_args(argv)
    rows = [bench_run(Path(run), args) for run in args.run]
    if len(rows) > 1 and not args.stage_only:
        summary_table(rows)


def summary_table(rows: list[dict]) -> None:
    """One row per run: the figures of #12 side by side."""
    head = (f"{'run':<22}{'units':>6}{'grid':>7}{'exec':>7}{'over':>7}{'seq':>7}{'il':>5}"
            f"{'vel':>7}{'acc':>7}{'jerk':>7}{'unacc':>6}{'held':>5}{'|dev|':>6}{'dist':>6}"
            f"{'coll':>5}"
            f"{'held/run':>9}")
    print(f"\n{head}\n{'-' * len(head)}")
    for r in rows:
        lf = r["limit_fractions"]
        print(f"{r['run'][-22:]:<22}{r['units']:>6}{r['grid']:>7}{r['exec']:>7}"
              f"{100 * r['over']:>6.2f}%{r['seq']:>7}{r['interlocks']:>5}{lf['vel']:>7.3f}"
              f"{lf['acc']:>7.3f}{lf['jerk']:>7.3f}{r['unaccompanied']:>6}{r['held']:>5}"
              f"{r['deviation']:>6.1f}"
              f"{r['disturbed']:>6}{r['collided']:>5}{r['held_per_run']:>9.1f}")
    print("grid/exec/seq: makespans [4 ms ticks]; il: interlocks; vel/acc/jerk: largest "
          "executed limit fraction (finite differences at 4 ms); unacc: restarts at standstill "
          "that no robot of the group accompanies (scheduler.interlocks."
          "unaccompanied_restarts, before align_restarts); held: nominal ticks held at a "
          "step in motion; |dev|: largest |executed step - grid step| (align_restarts may "
          "move a tick); dist: disturbed runs; "
          "coll: runs with a collision (1 ms); held/run: ticks per disturbed run stopped in "
          "one tick in motion")


def bench_run(run_dir: Path, args) -> dict:
    """The tables of one run directory; returns its summary row."""
    import jobs
    import robots
    import scheduler
    from scheduler.interlocks import compile_interlocks
    from scheduler.tiebreak import path_cost
    from sim import rundir
    from sim.execution.run import (
        limits_of,
        make_executable,
        moving_masks,
        solve_tie_broken,
        summary,
    )
    from sim.execution.timing import check_collisions, simulate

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
    if args.stage_only:
        sched = rundir.read_json(run_dir, rundir.SCHEDULE)
        print(f"run {run_dir}: {' x '.join(map(str, space.step_counts))} steps, "
              f"{len(space.pair_matrices)} pair matrices")
        stage_table(programs, units, limits, space.pair_matrices,
                    np.asarray(sched["path"], dtype=np.int64), int(sched["makespan_steps"]))
        return {}
    algo = "dp" if space.n_robots == 2 else "astar"
    masks = moving_masks(programs, limits)
    # the pipeline's tie-break: group by group for 3+ units (sim.execution.run)
    scheduler.solve(space, algo)
    solve_tie_broken(space, programs, limits, algo)  # compile / load the kernels
    t = time.perf_counter()
    plain = scheduler.solve(space, algo)
    t_plain = time.perf_counter() - t
    t = time.perf_counter()
    tie = solve_tie_broken(space, programs, limits, algo)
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
    from scheduler.interlocks import unaccompanied_restarts

    unacc = len(unaccompanied_restarts(tie.path, space.pair_matrices, still))
    grid = tie.path.astype(np.float64)
    n = min(len(grid), len(res.sigma))
    deviation = float(np.abs(res.sigma[:n] - grid[:n]).max()) if len(res.sigma) == len(
        grid) else float("inf")
    return {"run": str(run_dir), "units": k, "grid": int(tie.makespan_steps),
            "exec": int(fig["executable_makespan_steps"]),
            "over": float(fig["executable_over_grid"]), "seq": int(seq),
            "interlocks": int(fig["interlocks"]), "limit_fractions": fig["limit_fractions"],
            "held": int(fig["held_in_motion_ticks"]), "deviation": deviation,
            "unaccompanied": unacc,
            "disturbed": int(args.disturbed), "collided": int(hits),
            "held_per_run": held / max(args.disturbed, 1)}


if __name__ == "__main__":
    main()
