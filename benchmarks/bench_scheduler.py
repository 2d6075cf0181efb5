"""Scheduling benchmark: the source's three comparisons, an external peer, n robots, floors.

    python benchmarks/bench_scheduler.py            # full run (about 3-5 minutes on 2 cores)
    python benchmarks/bench_scheduler.py --quick    # 10 matrices per table, no networkx
    python benchmarks/bench_scheduler.py --detours-only       # dp before/after, long detours
    python benchmarks/bench_scheduler.py --whole-ply [RUN_DIR]  # whole-ply solve stage (6)
    python benchmarks/bench_scheduler.py --tiled [RUN_DIR]      # whole-part tiled solve (7)

(1) 100 source matrices 37 x 40: Dijkstra on an adjacency matrix vs adjacency lists vs dp
    (source Table 5.1); (2) 100 source matrices 500 x 480: four algorithms x four graph
    representations, c = 10 (Table 5.2); (3) one real-like 1761 x 1649 matrix with ~50 %
    collisions, c = 100, plus dp and networkx's A* as the external peer (Table 5.3);
    (4) n robots: implicit A* on 3 x 1000 and 4 x 300; (5) floors: dp <= 2 ms on 1761 x 1649
    (#11: long detours too), 15 000 x 15 000 under 2 s and 1.5 GB peak RSS (measured in a
    fresh child process); (6) the whole-ply solve stage; (7) the whole part's solve stage on
    a tiled pair with ply barriers (a run directory's, or a synthetic 4-ply one).
Times include building the graph, as in the source. The source's figures come from its
Python implementation on its own machine; ratios are printed as source / ours.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time

import numpy as np

import scheduler
from scheduler import (
    CoordinationSpace,
    reallike_matrix,
    reallike_pairs,
    solve,
    source_random_matrix,
)

ALGOS = ("dijkstra", "astar", "bidijkstra", "biastar")
REPS = (("full", None, False), ("free", None, True), ("band", "c", False),
        ("band-free", "c", True))

SOURCE_T51 = {"rl": (0.98, 0.1984, 41.15, 48.45), "dijkstra-matrix": (1.0, 1.5423, 39.44, 43.32),
              "dijkstra": (1.0, 0.01652, 39.44, 43.32)}
SOURCE_T52 = {  # (time s, vertices) per representation and algorithm
    "full": ((3.1386, 239938), (1.1856, 1762), (2.6395, 68615), (2.1213, 3359)),
    "free": ((3.1096, 238666), (1.1770, 1743), (2.5885, 68145), (2.1075, 3321)),
    "band": ((0.3661, 28315), (0.1968, 1762), (0.3657, 26996), (0.3228, 3359)),
    "band-free": None,
}
SOURCE_T53 = {
    "full": ((23.5191, 1056917), (13.1491, 10891), (27.1244, 288855), (24.2478, 11269)),
    "free": ((17.0112, 1039276), (7.2813, 10049), (15.3152, 278114), (12.0255, 9645)),
    "band": ((5.4040, 244744), (3.6583, 10891), (7.1745, 148329), (6.2175, 11269)),
    "band-free": ((4.1924, 239186), (2.5746, 10049), (4.5573, 141556), (3.7477, 9645)),
}


def timed(fn, repeat=1):
    best = math.inf
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


def warm_up():
    c = source_random_matrix(0, 30, 31)
    for algo in (*ALGOS, "dp", "dijkstra-matrix"):
        solve(c, algo)
        solve(c, algo, band=2, drop_collision_vertices=True) if algo != "dp" else None
    sp = CoordinationSpace((5, 6, 4), {(0, 1): np.zeros((5, 6), bool)})
    solve(sp, "astar")
    solve(sp, "dp")


def table_5_1(n_matrices, rng):
    rows = {"dijkstra-matrix": [], "dijkstra": [], "dp": []}
    for _ in range(n_matrices):
        c = source_random_matrix(rng, 37, 40)
        ref = solve(c, "dp")
        for algo, vals in rows.items():
            s, t = timed(lambda a=algo: solve(c, a))
            vals.append((s.makespan_steps == ref.makespan_steps, t, s.makespan_steps,
                               s.weighted_cost))
    print(f"\n(1) {n_matrices} source matrices 37 x 40 (source Table 5.1)")
    print(f"{'method':<28}{'accuracy':>9}{'avg time':>12}{'steps':>8}{'weight':>8}"
          f"{'source time':>13}{'src/ours':>10}{'src steps':>10}{'src weight':>11}")
    names = {"dijkstra-matrix": "Dijkstra, adjacency matrix",
             "dijkstra": "Dijkstra, adjacency list", "dp": "dp (ours)"}
    for algo, vals in rows.items():
        arr = np.array(vals, dtype=float)
        acc, t, steps, weight = arr[:, 0].mean(), arr[:, 1].mean(), arr[:, 2].mean(), \
            arr[:, 3].mean()
        src = SOURCE_T51.get(algo)
        src_cols = (f"{src[1]:>12.4f}s{src[1] / t:>10.0f}{src[2]:>10.2f}{src[3]:>11.2f}"
                    if src else f"{'-':>13}{'-':>10}{'-':>10}{'-':>11}")
        print(f"{names[algo]:<28}{acc:>9.0%}{t * 1e3:>10.3f}ms{steps:>8.2f}{weight:>8.2f}"
              + src_cols)
    r = SOURCE_T51["rl"]
    print(f"{'source DDQN (for reference)':<28}{r[0]:>9.0%}{r[1] * 1e3:>10.1f}ms{r[2]:>8.2f}"
          f"{r[3]:>8.2f}   (see the RL benchmark for ours)")
    return rows


def grid_table(title, mats, c, source, extra_dp=True, repeat=1):
    print(f"\n{title}")
    print(f"{'graph':<12}{'algorithm':<12}{'time':>11}{'visited':>11}"
          f"{'% of grid':>10}{'source time':>13}{'src/ours':>10}{'src visited':>13}")
    results = {}
    n_cells = mats[0].size
    ref = [solve(m, "dp").makespan_steps for m in mats]
    for rep, band, drop in REPS:
        for a, algo in enumerate(ALGOS):
            ts, vs = [], []
            for m, r in zip(mats, ref, strict=True):
                s, t = timed(lambda m=m, algo=algo, band=band, drop=drop: solve(
                    m, algo, band=c if band else None, drop_collision_vertices=drop),
                    repeat=repeat)
                assert s.makespan_steps == r, (rep, algo)
                ts.append(t)
                vs.append(s.visited)
            t, v = float(np.mean(ts)), float(np.mean(vs))
            results[(rep, algo)] = (t, v)
            src = source[rep][a] if source.get(rep) else None
            src_cols = (f"{src[0]:>12.4f}s{src[0] / t:>10.0f}{src[1]:>13}" if src
                        else f"{'-':>13}{'-':>10}{'-':>13}")
            print(f"{rep:<12}{algo:<12}{t * 1e3:>9.2f}ms{v:>11.0f}{v / n_cells:>10.2%}"
                  + src_cols)
    if extra_dp:
        ts = [timed(lambda m=m: solve(m, "dp"), repeat=max(repeat, 5))[1] for m in mats]
        t = float(np.mean(ts))
        results[("matrix", "dp")] = (t, n_cells)
        print(f"{'matrix':<12}{'dp':<12}{t * 1e3:>9.2f}ms{n_cells:>11}{1:>10.0%}"
              f"{'-':>13}{'-':>10}{'-':>13}")
    return results


def networkx_peer(m, ours_astar_s, ours_dp_s):
    import networkx as nx

    n1, n2 = m.shape

    def build():
        g = nx.DiGraph()
        free = ~m
        for di, dj, w in ((1, 0, 2), (0, 1, 2), (1, 1, 1)):
            src = free[: n1 - di, : n2 - dj] & free[di:, dj:]
            ii, jj = np.nonzero(src)
            g.add_weighted_edges_from(
                zip(zip(ii.tolist(), jj.tolist()),
                    zip((ii + di).tolist(), (jj + dj).tolist()), [w] * len(ii)))
        return g

    g, t_build = timed(build)
    n_nodes, n_edges = g.number_of_nodes(), g.number_of_edges()

    def h(u, v):
        a, b = v[0] - u[0], v[1] - u[1]
        return 2 * max(a, b) - min(a, b)

    path, t_search = timed(lambda g=g: nx.astar_path(g, (0, 0), (n1 - 1, n2 - 1), heuristic=h,
                                                 weight="weight"))
    del g
    print(f"\nexternal peer: networkx {nx.__version__} A* on the graph without collision "
          f"vertices ({n_nodes} vertices, {n_edges} edges)")
    print(f"  build {t_build:.2f} s + search {t_search:.3f} s = {t_build + t_search:.2f} s; "
          f"makespan {len(path) - 1}")
    print(f"  ours (free graph, build + A*): {ours_astar_s * 1e3:.2f} ms -> networkx / ours = "
          f"{(t_build + t_search) / ours_astar_s:.0f}x; networkx search alone / ours = "
          f"{t_search / ours_astar_s:.0f}x; networkx / dp = "
          f"{(t_build + t_search) / ours_dp_s:.0f}x")
    return len(path) - 1


def n_robot_rows():
    from scheduler.dp import dp_nd_table_bytes

    print("\n(4) n robots: implicit A* with the pairwise-dp heuristic (tensor never built) vs the "
          "dense n-D dp (k bits per cell)")
    print(f"{'space':<10}{'pairs (collision %)':<22}{'A* time':>9}{'expanded':>10}{'of space':>9}"
          f"{'makespan':>9}{'h(start)':>9}{'sequential':>11}{'dense dp':>10}{'dp/A*':>7}")
    cases = [
        ("3 x 1000", 3, 1000, {(0, 1): 0.35, (1, 2): 0.3, (0, 2): 0.15}, 11),
        ("3 x 1000", 3, 1000, {(0, 1): 0.35, (1, 2): 0.35, (0, 2): 0.35}, 12),
        ("4 x 300", 4, 300, {(0, 1): 0.3, (1, 2): 0.3, (2, 3): 0.3, (0, 2): 0.1,
                             (1, 3): 0.1}, 13),
    ]
    out = []
    for name, k, n, fractions, seed in cases:
        pairs = reallike_pairs(seed, (n,) * k, fractions)
        sp = CoordinationSpace((n,) * k, pairs)
        h0 = max(int(scheduler.cost_to_go_2d(m)[0, 0]) for m in pairs.values())
        s, t = timed(lambda sp=sp: solve(sp, "astar"))
        need = dp_nd_table_bytes(sp.step_counts)
        if need <= 1 << 30:
            d, t_dp = timed(lambda sp=sp: solve(sp, "dp"))
            assert d.makespan_steps == s.makespan_steps
            dp_cols = f"{t_dp:>9.1f}s{t_dp / t:>6.0f}x"
        else:
            dp_cols = f"{need / 2**30:>7.1f}GiB{'-':>7}"
        desc = ",".join(f"{int(f * 100)}" for f in fractions.values())
        print(f"{name:<10}{desc:<22}{t:>8.2f}s{s.visited:>10}{s.visited / sp.n_cells:>9.3%}"
              f"{s.makespan_steps:>9}{h0:>9}{s.sequential_steps:>11}" + dp_cols)
        out.append((name, desc, t, s.visited, s.makespan_steps))
    print("  (dense dp refused above 1 GiB of tables; the 4 x 300 space has 8.1e9 cells)")
    return out


CHILD = r"""
import json, sys, time
import numpy as np
from scheduler import reallike_matrix, solve


def status_mb(field):
    # VmHWM: this process's own peak RSS (ru_maxrss would include the forking parent's)
    for line in open("/proc/self/status"):
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peak_mb():
    return status_mb("VmHWM")


c = np.zeros((8, 8), bool); solve(c)  # load the compiled kernels
n = int(sys.argv[1])
t = time.perf_counter(); m = reallike_matrix(np.random.default_rng(2), n, n, 0.4)
t_gen = time.perf_counter() - t
rss_gen = peak_mb()
rss_before = status_mb("VmRSS")
t = time.perf_counter(); s = solve(m, "dp"); t_solve = time.perf_counter() - t
print(json.dumps({"n": n, "gen_s": t_gen, "solve_s": t_solve, "makespan": s.makespan_steps,
                  "peak_rss_mb": peak_mb(), "rss_after_gen_mb": rss_gen,
                  "rss_before_solve_mb": rss_before}))
"""


def _unbounded_dp(collision, w0, w1):
    """The single unbounded forward pass plus trace or farthest state (dp before the bound)."""
    from scheduler.dp import INF, dp_2d_kernel, farthest_2d, trace_2d

    n1, n2 = collision.shape
    back = np.zeros((n1, (n2 + 3) // 4), dtype=np.uint8)
    cost = int(dp_2d_kernel(collision, w0, w1, back, int(INF)))
    if cost < int(INF):
        return trace_2d(back, n1, n2, cost + 1)
    return farthest_2d(collision, back)


_COARSE = 4  # the previous dp's block side
_COARSE_FIRST_CELLS = 50_000_000


def _block_waits(wait0, wait1, f):
    """The wait masks of the previous dp's ``f x f`` block grid."""
    out = []
    for w in (wait0, wait1):
        m = -(-len(w) // f)
        padded = np.ones(m * f, dtype=np.bool_)
        padded[:len(w)] = w
        out.append(padded.reshape(m, f).all(axis=1))
    return out[0], out[1]


def _coarse_bound_before(collision, wait0, wait1):
    """The previous dp's bound from the conservative 4 x 4 block grid (or None)."""
    from scheduler.dp import INF, dp_2d_blocks_kernel

    f = _COARSE
    w0, w1 = _block_waits(wait0, wait1, f)
    m1, m2 = len(w0), len(w1)
    if collision[:f, :f].any() or collision[(m1 - 1) * f:, (m2 - 1) * f:].any():
        return None
    back = np.zeros((m1, (m2 + 3) // 4), dtype=np.uint8)
    cost = int(INF)
    slack = max(16, (m1 + m2) // 16)
    if slack < min(m1, m2) - 1:
        cost = int(dp_2d_blocks_kernel(collision, w0, w1, back, max(m1, m2) - 1 + slack, f))
    if cost >= int(INF):
        back[:] = 0
        cost = int(dp_2d_blocks_kernel(collision, w0, w1, back, int(INF), f))
    if cost >= int(INF):
        return None
    return _COARSE * cost + 2 * _COARSE


def dp_before(collision, wait0, wait1):
    """``dp_2d`` before this round (main 7377edb): back-pointer passes (2 bits per cell, one
    scalar cell at a time), bounded by the 4 x 4 block grid's makespan first up to 50 M
    cells, by a slack of (n1 + n2) / 16 first above; then unbounded. The reference of the
    before/after rows: same makespan and path as ``dp_2d`` now."""
    from scheduler.dp import INF, dp_2d_kernel, farthest_2d, trace_2d

    n1, n2 = collision.shape
    back = np.zeros((n1, (n2 + 3) // 4), dtype=np.uint8)
    cost = int(INF)
    slack = max(16, (n1 + n2) // 16)
    coarse_first = n1 * n2 <= _COARSE_FIRST_CELLS
    for kind in ("coarse", "narrow") if coarse_first else ("narrow", "coarse"):
        if kind == "coarse":
            guess = _coarse_bound_before(collision, wait0, wait1) if min(n1, n2) >= 256 \
                else None
            bound = -1 if guess is None else guess
        else:
            bound = max(n1, n2) - 1 + slack if slack < min(n1, n2) - 1 else -1
        if bound >= 0:
            cost = int(dp_2d_kernel(collision, wait0, wait1, back, bound))
            if cost < int(INF):
                break
            back[:] = 0
    if cost >= int(INF):
        cost = int(dp_2d_kernel(collision, wait0, wait1, back, int(INF)))
    if cost >= int(INF):
        fi, fj = farthest_2d(collision, back)
        return None, -1, None if fi < 0 else (int(fi), int(fj))
    return trace_2d(back, n1, n2, cost + 1), cost, (n1 - 1, n2 - 1)


def dp_detour_before_after(repeat=51):
    """dp_2d on 1761 x 1649, 50 % blobs, corridors of long detours (waypoints up to 4 %,
    15 % and 30 % of the side off the diagonal), same process, interleaved, medians and
    bests of ``repeat``: the back-pointer dp of main 7377edb (``dp_before``), the windowed dp
    of main ce615b4 (``benchmarks/dp_reference.py``, the start of this round), dp now, and one
    unbounded back-pointer pass. What is timed is ``dp_2d``: the optimal schedule (makespan
    and path, ties as the back-pointer pass breaks them), from the checked matrix and masks
    to the path; ``solve()`` adds its input checks and the schedule's baselines. The CPU-time
    medians (this thread's, so time the scheduler gave to other processes is left out) are
    the quiet-equivalent figures on a loaded machine."""
    import os

    from dp_reference import dp_2d_before as dp_ce615b4

    from scheduler._checks import wait_masks
    from scheduler.dp import dp_2d

    load = os.getloadavg()
    print(f"  dp_2d (makespan + path), medians of {repeat}, load {load[0]:.1f} {load[1]:.1f} "
          f"(1 / 5 min) at the start")
    print(f"  {'dp, 1761 x 1649, 50 %':<30}{'7377edb':>10}{'ce615b4':>10}{'now':>10}"
          f"{'ce615b4/now':>12}{'unbounded':>11}{'optimum':>9}{'diagonal':>9}")
    for detour in (0.04, 0.15, 0.3):
        m = reallike_matrix(np.random.default_rng(1761), 1761, 1649, 0.5, detour=detour)
        w = wait_masks(None, m.shape)
        after = dp_2d(m, *w)
        for ref in (dp_before(m, *w), dp_ce615b4(m, *w)):
            assert after[1] == ref[1] and np.array_equal(after[0], ref[0])  # unchanged
        runs = {"7377edb": lambda m=m, w=w: dp_before(m, *w),
                "ce615b4": lambda m=m, w=w: dp_ce615b4(m, *w),
                "now": lambda m=m, w=w: dp_2d(m, *w),
                "unbounded": lambda m=m, w=w: _unbounded_dp(m, *w)}
        ts = {k: [] for k in runs}
        cpu = {k: [] for k in runs}
        for _ in range(repeat):
            for k, fn in runs.items():
                c = time.thread_time()
                ts[k].append(timed(fn)[1])
                cpu[k].append(time.thread_time() - c)
        med = {k: float(np.median(v)) * 1e3 for k, v in ts.items()}
        best = {k: float(min(v)) * 1e3 for k, v in ts.items()}
        cpu_med = {k: float(np.median(v)) * 1e3 for k, v in cpu.items()}
        for label, d in ((f"detours up to {detour:.0%} of the side", med), ("  best", best),
                         ("  CPU-time median", cpu_med)):
            print(f"  {label:<30}{d['7377edb']:>8.2f}ms{d['ce615b4']:>8.2f}ms{d['now']:>8.2f}ms"
                  f"{d['ce615b4'] / d['now']:>12.2f}{d['unbounded']:>9.2f}ms"
                  f"{after[1] if d is med else '':>9}{max(m.shape) - 1 if d is med else '':>9}")
    load = os.getloadavg()
    print(f"  load {load[0]:.1f} {load[1]:.1f} at the end")


def dp_bounded_vs_unbounded(real_matrix):
    """dp_2d (a bounded pass, then unbounded) vs one unbounded pass, same process, medians."""
    from scheduler._checks import wait_masks
    from scheduler.dp import dp_2d

    detour = np.ones_like(real_matrix)
    detour[:, 0] = detour[-1, :] = False  # only the sequential schedule: the worst case
    wall = real_matrix.copy()
    wall[wall.shape[0] // 2, :] = True  # infeasible
    print(f"  {'1761 x 1649 matrix':<30}{'bounded':>10}{'unbounded':>11}{'ratio':>7}")
    for name, m in (("real-like, 50 %", real_matrix), ("sequential detour only", detour),
                    ("infeasible (a blocked row)", wall)):
        w = wait_masks(None, m.shape)
        tb, tu = [], []
        for _ in range(15):  # interleaved so that a busy neighbour hits both alike
            tb.append(timed(lambda m=m, w=w: dp_2d(m, *w))[1])
            tu.append(timed(lambda m=m, w=w: _unbounded_dp(m, *w))[1])
        b, u = float(np.median(tb)), float(np.median(tu))
        print(f"  {name:<30}{b * 1e3:>8.2f}ms{u * 1e3:>9.2f}ms{b / u:>7.2f}")


def tiebreak_rows(real_matrix):
    """The tie-break (waits at standstill, fewest switches) against the plain dp and A*,
    same process, medians of 7: cost of the second, lexicographic pass."""
    from scheduler.tiebreak import path_cost

    rng = np.random.default_rng(5)
    moving = tuple(rng.random(n) < 0.7 for n in real_matrix.shape)
    print(f"  {'tie-break, 1761 x 1649':<30}{'plain':>10}{'tie-break':>11}{'ratio':>7}"
          f"{'W plain -> tie':>18}{'S plain -> tie':>17}")
    for algo in ("dp", "astar"):
        solve(real_matrix, algo)
        solve(real_matrix, algo, moving=moving)
        tp, tt = [], []
        for _ in range(7):
            a, t1 = timed(lambda algo=algo: solve(real_matrix, algo))
            b, t2 = timed(lambda algo=algo: solve(real_matrix, algo, moving=moving))
            tp.append(t1)
            tt.append(t2)
        _, wa, sa = path_cost(a.path, real_matrix.shape, moving)
        p, t = float(np.median(tp)), float(np.median(tt))
        print(f"  {algo:<30}{p * 1e3:>8.2f}ms{t * 1e3:>9.2f}ms{t / p:>7.1f}"
              f"{f'{wa} -> {b.waits_in_motion}':>18}{f'{sa} -> {b.switches}':>17}")


def floors(real_matrix):
    print("\n(5) floors")
    ts = []
    for _ in range(30):
        _, t = timed(lambda: solve(real_matrix, "dp"))
        ts.append(t)
    med, best = float(np.median(ts)), float(min(ts))
    print(f"  dp on 1761 x 1649 (solve(), incl. checks and baselines): median "
          f"{med * 1e3:.2f} ms, best {best * 1e3:.2f} ms (floor 2 ms: "
          f"{'met' if med <= 0.002 else 'best met' if best <= 0.002 else 'MISSED'})")
    from scheduler._checks import wait_masks
    from scheduler.dp import dp_2d

    w = wait_masks(None, real_matrix.shape)
    ks = [timed(lambda: dp_2d(real_matrix, *w))[1] for _ in range(30)]
    print(f"  dp kernel alone: median {np.median(ks) * 1e3:.2f} ms, best {min(ks) * 1e3:.2f} ms")
    dp_bounded_vs_unbounded(real_matrix)
    dp_detour_before_after()
    tiebreak_rows(real_matrix)
    res = subprocess.run([sys.executable, "-c", CHILD, "15000"], capture_output=True, text=True,
                         check=True)
    r = json.loads(res.stdout.strip().splitlines()[-1])
    print(f"  15000 x 15000 (fresh process): dp {r['solve_s']:.2f} s (floor 2 s: "
          f"{'met' if r['solve_s'] < 2 else 'MISSED'}), process peak RSS {r['peak_rss_mb']:.0f} MB"
          f" (the generator's peak {r['rss_after_gen_mb']:.0f} MB; {r['rss_before_solve_mb']:.0f}"
          f" MB resident when the solve starts: Python, numba, the 225 MB matrix) (floor 1.5 GB: "
          f"{'met' if r['peak_rss_mb'] < 1536 else 'MISSED'}); generation {r['gen_s']:.1f} s, "
          f"makespan {r['makespan']}")
    return med, r


def _run_dir_problem(run_dir):
    """A run directory's 2-D problem through the one run-directory reader: ``(matrix, can_wait,
    moving)``, the moving masks as ``sim schedule --executable`` computes them."""
    import tempfile
    from pathlib import Path

    import jobs
    import robots
    from sim import rundir
    from sim.execution.run import limits_of, moving_masks

    arrays = rundir.load_run_arrays(run_dir)
    if len(arrays.step_counts) != 2:
        raise SystemExit(f"{run_dir}: {len(arrays.step_counts)} robots; the row needs 2")
    programs = [rundir.load_run_program(run_dir, k) for k in rundir.robot_indices(run_dir)]
    job = rundir.read_json(run_dir, rundir.MANIFEST).get("job_config") or {}
    jerk = float(job.get("jerk_per_acc", jobs.JobConfig().jerk_per_acc))
    cell = robots.load_cell_toml(rundir.run_file(run_dir, rundir.CELL_TOML))
    with tempfile.TemporaryDirectory(prefix="bench-scheduler-") as tmp:
        limits = limits_of(robots.build_cell(cell, Path(tmp)).units, jerk)
    return arrays.pair_matrices[(0, 1)], arrays.can_wait, moving_masks(programs, limits)


def whole_ply_rows(run_dir=None, repeat=3):
    """The whole-ply solve stage before (main 7377edb: ``dp_before``, then the tie-break pass
    over the band bounded by its optimum) vs now (``solve(..., moving=...)``: ``dp_2d``, or
    no search when the pure-parallel schedule is free), same process, medians of ``repeat``
    (one run of each before-row: they take tens of seconds). ``run_dir``: a whole-ply run
    (e.g. ply 0, wing cover, 2 units); None: a synthetic 40348 x 34985 matrix with 0.3 %
    collisions whose pure-parallel schedule is blocked (the general case)."""
    import resource

    from scheduler.dp import dp_2d
    from scheduler.tiebreak import dp_2d_tie

    if run_dir is not None:
        m, can_wait, moving = _run_dir_problem(run_dir)
        name = f"{run_dir}"
    else:
        rng = np.random.default_rng(40348)
        m = reallike_matrix(rng, 40348, 34985, 0.003, detour=0.01)
        k = np.arange(20000, 20040)
        m[k, k] = True  # a conflict on the diagonal: robot 0 or 1 must yield once
        can_wait = (rng.random(40348) < 0.4, rng.random(34985) < 0.45)
        moving = (rng.random(40348) < 0.997, rng.random(34985) < 0.997)
        name = "synthetic, diagonal blocked"
    space = CoordinationSpace(m.shape, {(0, 1): m}, can_wait)
    w0, w1 = space.can_wait
    solve(np.zeros((4, 4), bool), moving=(np.ones(4, bool), np.ones(4, bool)))
    print(f"\n(6) whole-ply solve stage: {name}, {m.shape[0]} x {m.shape[1]} "
          f"({m.size / 1e9:.2f} G cells, {m.mean():.2%} collisions), medians of {repeat}")
    before_plain, t_bp = timed(lambda: dp_before(m, w0, w1))
    t_now = [timed(lambda: dp_2d(m, w0, w1))[1] for _ in range(repeat)]
    now_plain = dp_2d(m, w0, w1)
    assert now_plain[1] == before_plain[1] and np.array_equal(now_plain[0], before_plain[0])
    print(f"  {'plain dp (makespan, path)':<36}{'before':>9}{'now':>9}{'before/now':>11}"
          f"{'makespan':>10}{'lower bound':>12}")
    print(f"  {'':<36}{t_bp:>8.2f}s{np.median(t_now):>8.2f}s{t_bp / np.median(t_now):>11.1f}"
          f"{now_plain[1]:>10}{max(m.shape) - 1:>12}")
    (tie_path, tie_cost), t_bt = timed(lambda: dp_2d_tie(space.matrix, w0, w1, *moving,
                                                         before_plain[1]))
    t_bt += t_bp  # the tie-break pass came after the plain pass
    runs = [timed(lambda: solve(space, "dp", moving=moving)) for _ in range(repeat)]
    now = runs[-1][0]
    assert (now.makespan_steps, now.waits_in_motion, now.switches) == tie_cost
    assert np.array_equal(now.path, tie_path)
    t_tn = float(np.median([t for _, t in runs]))
    print(f"  {'tie-break solve (T, W, S)':<36}{t_bt:>8.2f}s{t_tn:>8.2f}s{t_bt / t_tn:>11.1f}"
          f"{f'{tie_cost}':>22}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak RSS of this process {peak_mb:.0f} MB (the matrix, the before-rows' tables)")


def _synthetic_plies(seed=7):
    """A 4-ply tiled pair: each ply a real-like block (25 % collisions, its own schedule)
    along the staircase of the ply barriers, tile 512 as the collision stage stores it;
    ``(tiled matrix with the barriers, can_wait, barriers)``."""
    from scheduler import TiledMatrix, barrier_tiles, with_barriers

    rng = np.random.default_rng(seed)
    plies0, plies1 = (6000, 5000, 6500, 6000), (5000, 5600, 5600, 5100)
    a, b = np.cumsum((0, *plies0)), np.cumsum((0, *plies1))
    m = np.zeros((int(a[-1]), int(b[-1])), bool)
    for k in range(4):
        m[a[k]:a[k + 1], b[k]:b[k + 1]] = reallike_matrix(rng, plies0[k], plies1[k], 0.25,
                                                          detour=0.02)
    bars = []
    for k in range(1, 4):
        bars += [(0, int(a[k]) - 1, 1, int(b[k]) - 1), (1, int(b[k]) - 1, 0, int(a[k]) - 1)]
    skip = barrier_tiles(m.shape, bars, 0, 1, 512)
    tiled = with_barriers(m.shape, {(0, 1): TiledMatrix.from_dense(m, 512, ~skip)}, bars)
    can_wait = (rng.random(m.shape[0]) < 0.95, rng.random(m.shape[1]) < 0.95)
    for w in can_wait:
        w[-1] = True
    return tiled[(0, 1)], can_wait, bars


def _cpu_timed(fn):
    """``(result, wall s, CPU s of this process)``."""
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def tiled_rows(run_dir=None):
    """The whole part's solve stage on a tiled pair (ply barriers): before (main fca8a2d:
    one unbounded back-pointer pass over every stored cell, ``dp_tiled(..., bounds=[])``)
    vs now (``dp_tiled``: windowed passes bounded by the stored tiles' lower bound plus
    64, 256, ... until one reaches the goal), one run each in this process, wall and CPU
    (the machine is shared: CPU is the steadier figure), the same makespan and path
    asserted; then each bounded pass alone. ``run_dir``: a whole-part run directory (e.g.
    ``--full-ply --plies all``, wing cover, 2 units); None: :func:`_synthetic_plies`."""
    import os
    import resource

    from scheduler.tiled import dp_tiled, tiled_lower_bound

    if run_dir is not None:
        from sim import rundir

        arrays = rundir.load_run_arrays(run_dir)
        m, can_wait = arrays.pair_matrices[(0, 1)], arrays.can_wait
        if not isinstance(m, scheduler.TiledMatrix):
            raise SystemExit(f"{run_dir}: pair_0_1 is not tiled (a multi-ply run's is)")
        name = str(run_dir)
    else:
        m, can_wait, _ = _synthetic_plies()
        name = "synthetic, 4 plies"
    w0, w1 = (np.ascontiguousarray(w, dtype=bool) for w in can_wait)
    small = scheduler.TiledMatrix.from_dense(np.zeros((40, 30), bool), 8)
    dp_tiled(small, np.ones(40, bool), np.ones(30, bool))  # compile outside the timings
    dp_tiled(small, np.ones(40, bool), np.ones(30, bool), bounds=[])
    n1, n2 = m.shape
    low = tiled_lower_bound(m)
    print(f"\n(7) whole-part solve stage, tiled: {name}, {n1} x {n2} "
          f"({n1 * n2 / 1e9:.2f} G cells, {m.stored_cells() / 1e9:.2f} G stored), load "
          f"{os.getloadavg()[0]:.1f}")
    before, wb, cb = _cpu_timed(lambda: dp_tiled(m, w0, w1, bounds=[]))
    passes = []
    now, wn, cn = _cpu_timed(lambda: dp_tiled(m, w0, w1, passes=passes))
    assert now[1] == before[1] and np.array_equal(now[0], before[0]), "not the same path"
    print(f"  {'':<34}{'wall':>9}{'CPU':>9}{'makespan':>10}")
    print(f"  {'before: one unbounded pass':<34}{wb:>8.2f}s{cb:>8.2f}s{before[1]:>10}")
    print(f"  {'now: bounded passes':<34}{wn:>8.2f}s{cn:>8.2f}s{now[1]:>10}"
          f"   before/now {wb / wn:.1f}x wall, {cb / cn:.1f}x CPU; same path")
    print(f"  lower bound {low} (max(n1, n2) - 1 = {max(n1, n2) - 1}), optimum {now[1]}; "
          f"the passes:")
    for bound, cells, cost, rows in passes:
        print(f"    bound {bound:>7} (+{bound - low:>5}): {cells / 1e9:6.3f} G window cells, "
              f"{'goal ' + str(cost) if cost >= 0 else f'stops at row {rows}'}")
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"  peak RSS of this process {peak_mb:.0f} MB (the before-pass's 2 bits per stored "
          f"cell), load {os.getloadavg()[0]:.1f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="10 matrices per table, no networkx")
    p.add_argument("--matrices", type=int, default=None, help="matrices per table (default 100)")
    p.add_argument("--no-networkx", action="store_true")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--detours-only", action="store_true",
                   help="only the dp before/after rows on the long-detour matrices")
    p.add_argument("--whole-ply", nargs="?", const="synthetic", default=None, metavar="RUN_DIR",
                   help="only the whole-ply solve-stage rows: a run directory's matrix, or a "
                        "synthetic one of that size")
    p.add_argument("--tiled", nargs="?", const="synthetic", default=None, metavar="RUN_DIR",
                   help="only the whole-part tiled solve-stage rows: a multi-ply run "
                        "directory's tiled pair, or a synthetic 4-ply one")
    args = p.parse_args(argv)
    if args.tiled:
        tiled_rows(None if args.tiled == "synthetic" else args.tiled)
        return
    if args.detours_only or args.whole_ply:
        warm_up()
        if args.detours_only:
            dp_detour_before_after()
        if args.whole_ply:
            whole_ply_rows(None if args.whole_ply == "synthetic" else args.whole_ply)
        return
    n_mats = args.matrices or (10 if args.quick else 100)
    t_all = time.perf_counter()
    warm_up()
    rng = np.random.default_rng(args.seed)
    table_5_1(n_mats, rng)
    mats = [source_random_matrix(rng, 500, 480, n_max=500) for _ in range(n_mats)]
    grid_table(f"(2) {n_mats} source matrices 500 x 480, band c = 10 (source Table 5.2)",
               mats, 10, SOURCE_T52)
    real = reallike_matrix(np.random.default_rng(1761), 1761, 1649, 0.5)
    print(f"\nreal-like matrix 1761 x 1649: {real.mean():.1%} collision cells, optimum "
          f"{solve(real).makespan_steps} steps (diagonal {max(real.shape) - 1})")
    res = grid_table("(3) real-like 1761 x 1649, band c = 100 (source Table 5.3), best of 3",
                     [real], 100, SOURCE_T53, repeat=3)
    if not (args.quick or args.no_networkx):
        networkx_peer(real, res[("free", "astar")][0], res[("matrix", "dp")][0])
    n_robot_rows()
    floors(real)
    print(f"\nbenchmark wall time {time.perf_counter() - t_all:.0f} s")


if __name__ == "__main__":
    main()
