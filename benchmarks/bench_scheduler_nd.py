"""The n-robot solve (budgeted A* + prioritized planning) on linked 4-unit groups of ~40 000
steps per unit (#11: no product of step counts may limit what runs; a proven gap).

    python benchmarks/bench_scheduler_nd.py                 # 4 x 10 000 and 4 x 40 000
    python benchmarks/bench_scheduler_nd.py --n 40000 --kinds scattered --seeds 0 1
    python benchmarks/bench_scheduler_nd.py --case scattered 40000 0   # one case, JSON

Synthetic linked chain: pairs (0,1), (1,2), (2,3) hold ~0.3 % collision cells (rectangles of
20-120 steps, like the whole-ply pairs), the other pairs none, so the group of 4 cannot be
split. Step counts n, n - n/40, n + n/80, n - n/20. Kinds: ``scattered`` (rectangles spread
along the pair's diagonal, +-5 %) and ``episodes`` (rectangles clustered in encounters of
+-300 steps: the units meet now and then). The pairs are built as bit-packed
``scheduler.TiledMatrix`` (a dense 40 000 x 40 000 pair is 1.6 GB; bit-packed 200 MB).

Each case runs in a fresh child process (its peak RSS is the solver's with its inputs), with
a wall-clock limit. Rows: prioritized planning alone (``scheduler.prioritized``: every order,
both traces) and the production path ``scheduler.solve(space, "astar")`` with its default
budget (exact A* for 4 M expansions; then prioritized planning as the first incumbent, which
ends the search where it meets the exact search's lower bound, else weighted A* seeking a
shorter path): makespan, the proven lower bound, the gap and which method found it. Before
(main fca8a2d): the exact A* did not finish a 4 x 40 000 chain in 800 s; with the budget it
ended at the one-after-the-other schedule (the "sequential" column).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np

OLD_KEY_LIMIT = 1 << 42


def sparse_pair(rng, n1: int, n2: int, kind: str, fraction: float = 0.003,
                size=(20, 120), tile: int = 512):
    """A bit-packed ``n1 x n2`` pair with ~``fraction`` collision cells in rectangles; the
    first and last 2 % of steps of both robots are free (start and goal free)."""
    from scheduler import TiledMatrix

    mean = ((size[0] + size[1]) / 2) ** 2
    nb = max(1, int(fraction * n1 * n2 / mean))
    h = rng.integers(size[0], size[1], nb)
    w = rng.integers(size[0], size[1], nb)
    lo, hi = n1 // 50 + 400, n1 - n1 // 50 - 400
    if kind == "scattered":
        ci = rng.integers(lo, hi, nb)
        cj = (ci * (n2 / n1) + rng.normal(0, 0.05 * n2, nb)).astype(np.int64)
    elif kind == "episodes":
        ne = max(1, nb // 25)
        ei = rng.integers(lo, hi, ne)
        ej = (ei * (n2 / n1) + rng.normal(0, 0.05 * n2, ne)).astype(np.int64)
        pick = rng.integers(0, ne, nb)
        ci = ei[pick] + rng.integers(-300, 300, nb)
        cj = ej[pick] + rng.integers(-300, 300, nb)
    else:
        raise SystemExit(f"kind {kind!r}: scattered or episodes")
    i0, i1 = np.clip(ci - h // 2, 0, n1), np.clip(ci + h // 2, 0, n1)
    j0 = np.clip(cj - w // 2, n2 // 50, n2 - n2 // 50)
    j1 = np.clip(cj + w // 2, n2 // 50, n2 - n2 // 50)
    R, C = -(-n1 // tile), -(-n2 // tile)
    sizes = np.array([[(min(tile, n1 - r * tile) * min(tile, n2 - c * tile) + 7) // 8
                       for c in range(C)] for r in range(R)], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).reshape(R, C)
    bits = np.zeros(int(sizes.sum()), dtype=np.uint8)
    for r in range(R):
        a, b = r * tile, min(n1, (r + 1) * tile)
        strip = np.zeros((b - a, n2), dtype=bool)
        for k in np.flatnonzero((i0 < b) & (i1 > a)):
            strip[max(i0[k], a) - a:min(i1[k], b) - a, j0[k]:j1[k]] = True
        for c in range(C):
            t = np.packbits(strip[:, c * tile:(c + 1) * tile].ravel())
            bits[offsets[r, c]:offsets[r, c] + t.size] = t
    return TiledMatrix((n1, n2), tile, offsets, bits)


def linked_space(kind: str, n: int, seed: int):
    from scheduler import CoordinationSpace

    counts = (n, n - n // 40, n + n // 80, n - n // 20)
    rng = np.random.default_rng(seed)
    pairs = {(r, r + 1): sparse_pair(rng, counts[r], counts[r + 1], kind) for r in range(3)}
    return CoordinationSpace(counts, pairs)


def run_case(kind: str, n: int, seed: int, max_gb: float, max_expansions: int) -> dict:
    """One case in this process: the budgeted solve's and prioritized planning's figures."""
    import scheduler
    from scheduler import check_path
    from scheduler.astar_nd import useful_waits
    from scheduler.ctg import PairTables
    from scheduler.prioritized import prioritized

    t0 = time.perf_counter()
    space = linked_space(kind, n, seed)
    t_gen = time.perf_counter() - t0
    counts = space.step_counts
    old_refused = float(np.prod(np.array(counts, dtype=np.float64))) >= OLD_KEY_LIMIT or \
        sum(counts) >= 1 << 20
    t0 = time.perf_counter()
    tables = PairTables(counts, space.pair_matrices, space.can_wait, cost_to_go=False)
    tables.compute_cost_to_go(useful_waits(space.can_wait, tables.busy_steps()))
    pair_bound = max(tables.value(p, 0, 0) for p in range(tables.n_pairs))
    t_bound = time.perf_counter() - t0
    del tables
    out = {"kind": kind, "n": n, "seed": seed, "steps": list(counts),
           "collision_fraction": [round(m.true_stored_cells() / m.stored_cells(), 5)
                                  for m in space.pair_matrices.values()],
           "old_astar": "refused (state keys)" if old_refused else "ran",
           "generate_s": round(t_gen, 1), "pair_bound_s": round(t_bound, 1),
           "lower_bound": max(counts) - 1, "pair_bound": int(pair_bound),
           "sequential": int(sum(counts) - len(counts))}
    # prioritized planning alone (every order, both traces), then the production solve:
    # exact A* within its budget, prioritized planning, weighted A* below its makespan
    t0, c0 = time.perf_counter(), time.process_time()
    pr = prioritized(counts, space.pair_matrices, space.can_wait)
    out.update(prio_s=round(time.perf_counter() - t0, 1),
               prio_cpu_s=round(time.process_time() - c0, 1), prio_makespan=pr.makespan,
               prio_order=list(pr.order), prio_trace=pr.trace, prio_plans=pr.plans)
    if pr.path is not None:
        check_path(space, pr.path)
    t0, c0 = time.perf_counter(), time.process_time()
    sched = scheduler.solve(space, "astar", max_bytes=int(max_gb * 2**30), time_budget_s=None,
                            max_expansions=max_expansions)
    check_path(space, sched.path)
    out.update(solve_s=round(time.perf_counter() - t0, 1),
               solve_cpu_s=round(time.process_time() - c0, 1), expanded=int(sched.visited),
               makespan=sched.makespan_steps, optimal=sched.optimal,
               proven_bound=(sched.makespan_steps if sched.optimal
                             else sched.lower_bound_steps),
               gap=0.0 if sched.optimal else round(sched.gap, 5), fallback=sched.fallback)
    out["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20, 2)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, nargs="+", default=[10_000, 40_000])
    p.add_argument("--kinds", nargs="+", default=["scattered", "episodes"])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--max-gb", type=float, default=3.0, help="the A*'s memory budget")
    p.add_argument("--max-expansions", type=int, default=4_000_000,
                   help="the exact A*'s budget (scheduler.solve's default)")
    p.add_argument("--timeout", type=float, default=900.0, help="wall-clock limit per case")
    p.add_argument("--case", nargs=3, metavar=("KIND", "N", "SEED"), default=None)
    a = p.parse_args(argv)
    if a.case:
        print(json.dumps(run_case(a.case[0], int(a.case[1]), int(a.case[2]), a.max_gb,
                                  a.max_expansions)))
        return 0
    import os

    print(f"load average: {os.getloadavg()}")
    print("| kind | steps | collisions | sequential | max(n)-1 | pairwise bound | prioritized "
          "(CPU s) | solve: makespan | proven bound | gap | found by | solve CPU s / wall s "
          "| peak RSS GB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in a.n:
        for kind in a.kinds:
            for seed in a.seeds:
                cmd = [sys.executable, __file__, "--case", kind, str(n), str(seed),
                       "--max-gb", str(a.max_gb), "--max-expansions", str(a.max_expansions)]
                try:
                    res = subprocess.run(cmd, capture_output=True, text=True,
                                         timeout=a.timeout, check=True)
                    r = json.loads(res.stdout.strip().splitlines()[-1])
                except subprocess.TimeoutExpired:
                    print(f"| {kind} (seed {seed}) | 4 x {n} | timed out after "
                          f"{a.timeout:.0f} s |", flush=True)
                    continue
                print(f"| {kind} (seed {seed}) | {'x'.join(map(str, r['steps']))} | "
                      f"{max(r['collision_fraction']) * 100:.2f} % | {r['sequential']} | "
                      f"{r['lower_bound']} | {r['pair_bound']} | {r['prio_makespan']} "
                      f"({r['prio_cpu_s']}) | {r['makespan']} | {r['proven_bound']} | "
                      f"{100 * r['gap']:.2f} % | {r['fallback'] or 'exact A*'} | "
                      f"{r['solve_cpu_s']} / {r['solve_s']} | {r['peak_rss_gb']} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
