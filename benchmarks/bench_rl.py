"""RL timings: inference per episode and Double DQN train step, source network vs ours.

Run: ``python benchmarks/bench_rl.py [--threads 1] [--repeats 20]``. Every figure is measured in
this process; ratios are against the source's CNN (SPEC.md: ~100 ms per train step, ~1.2 ms per
action on this machine). Weights are random (timing does not depend on them) unless the shipped
policies exist, which are timed as well.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from scheduler import reallike_matrix, source_random_matrix
from scheduler.rl.config import DDQNConfig
from scheduler.rl.ddqn import DoubleDQN
from scheduler.rl.env import CollisionControlEnv
from scheduler.rl.families import TrainingFamilies
from scheduler.rl.networks import build_network, count_parameters
from scheduler.rl.policy import Policy, default_policy_path, load_policy
from scheduler.rl.replay import ReplayBuffer
from scheduler.rl.rollout import run_grid_episodes, run_local_episodes


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def train_step_times(repeats: int) -> list[tuple[str, int, float]]:
    """Median seconds of one Double DQN update at batch 128 from a filled replay."""
    rows = []
    env = CollisionControlEnv()
    obs, _ = env.reset(seed=0)
    for network in ("source", "lean", "qmap"):
        cfg = DDQNConfig(network=network)
        torch.manual_seed(0)
        agent = DoubleDQN(cfg, build_network(cfg))
        buf = ReplayBuffer(2000, obs, packed=True)
        rng = np.random.default_rng(0)
        o = obs
        for _ in range(1000):
            o2, r, term, trunc, _ = env.step(int(rng.integers(3)))
            buf.add(o, 0, r, o2, term)
            o = env.reset()[0] if term or trunc else o2
        agent.update(buf.sample(rng, 128))  # warm-up
        t = _median_time(lambda a=agent, b=buf, g=rng: a.update(b.sample(g, 128)),
                         max(3, repeats // (4 if network != "lean" else 1)))
        rows.append((network, count_parameters(agent.online), t))
    return rows


def qmap_iteration_split(iterations: int, per_grid: int, network: str = "qmap",
                         manual_backward: bool = True) -> dict[str, float]:
    """Seconds per part of one Q-map Double DQN iteration at batch 128 (the training loop's
    own calls): epsilon-greedy action, environment step + replay add, replay sampling, loss
    forward, backward, optimiser step. ``per_grid = 0`` is the per-transition baseline (the
    observation replay and three full-grid passes per transition, as before the fix).
    ``network``: ``qmap`` or ``scan`` (both give a whole Q-map per pass); for ``scan``,
    ``manual_backward=False`` takes autograd through the scan instead of its hand-written
    backward (the baseline)."""
    from scheduler.rl.replay import GridReplay

    cfg = DDQNConfig(network=network, margin_weight=1.0, matrix_family="families",
                     transitions_per_grid=max(per_grid, 1))
    env = CollisionControlEnv(matrices=TrainingFamilies(), expert_labels=True)
    obs, info = env.reset(seed=0)
    torch.manual_seed(0)
    net = build_network(cfg)
    if network == "scan":
        net.manual_backward = manual_backward
    agent = DoubleDQN(cfg, net)
    grid = per_grid > 0
    buf = GridReplay(5000, 40) if grid else ReplayBuffer(5000, obs, packed=True)
    rng = np.random.default_rng(0)
    parts = dict.fromkeys(("act", "env step + replay add", "replay sample", "loss forward",
                           "backward", "optimiser"), 0.0)
    cpu = 0.0  # this process's CPU seconds per iteration: the wall time of an idle core

    def step(action: int) -> None:
        nonlocal obs, info
        pos = env._pos[0].copy()
        o2, r, term, trunc, i2 = env.step(action)
        if grid:
            buf.add(env._grid[0], pos, action, r, env._pos[0], term, info["optimal_actions"])
        else:
            buf.add(obs, action, r, o2, term, info["optimal_actions"])
        obs, info = env.reset() if term or trunc else (o2, i2)

    for _ in range(1000):
        step(int(rng.integers(3)))
    for it in range(iterations + 1):
        c0 = time.process_time()
        t = [time.perf_counter()]
        a = int(agent.act(obs[None], 0.1, rng)[0])
        t.append(time.perf_counter())
        step(a)
        t.append(time.perf_counter())
        batch = buf.sample_grouped(rng, 128, per_grid) if grid else buf.sample(rng, 128)
        t.append(time.perf_counter())
        loss, _ = agent.loss_grouped(batch) if grid else agent.loss(batch)
        t.append(time.perf_counter())
        agent.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        t.append(time.perf_counter())
        agent.optimizer.step()
        t.append(time.perf_counter())
        if it:  # the first iteration warms up
            for k, name in enumerate(parts):
                parts[name] += (t[k + 1] - t[k]) / iterations
            cpu += (time.process_time() - c0) / iterations
    return {**parts, "cpu": cpu}


def inference_times(repeats: int) -> list[tuple[str, float, int]]:
    """Median seconds of one greedy 40 x 40 episode played alone (n1 = 37, n2 = 40)."""
    mats = [source_random_matrix(np.random.default_rng(s), 37, 40) for s in range(repeats)]
    rows = []
    for network in ("source", "lean", "qmap", "scan"):
        torch.manual_seed(0)
        cfg = DDQNConfig(network=network)
        policy = Policy(cfg, build_network(cfg))
        rows.append((f"{network} (random weights)", _episode_time(policy, mats), 40))
    path = default_policy_path("dqn")
    if path.exists():
        rows.append((f"shipped {path.name}", _episode_time(load_policy(path), mats), 40))
    return rows


def dqn_inference(episodes: int, rounds: int = 2) -> list[tuple[str, str, float, float]]:
    """CPU and wall ms per greedy episode of the shipped ``dqn`` played alone, on 40 x 40
    episodes (``episodes`` Table 5.1 matrices 37 x 40 and the first ``episodes`` of
    random-walk-7): the TorchScript scan (before) and the compiled loop
    (:mod:`scheduler.rl.scan_fast`), alternating ``rounds`` times in this process."""
    from scheduler.rl.families import heldout_family

    sets = {"37 x 40 (Table 5.1)": [source_random_matrix(np.random.default_rng(s), 37, 40)
                                    for s in range(episodes)],
            "random-walk-7": heldout_family("random-walk-7").matrices(episodes)}
    policy = load_policy(default_policy_path("dqn"))
    rows = []
    for r in range(rounds):
        for fast in (False, True):
            policy.fast_scan = fast
            for name, mats in sets.items():
                run_grid_episodes(policy, mats[:2])  # compile / warm up
                c0, t0 = time.process_time(), time.perf_counter()
                for m in mats:
                    run_grid_episodes(policy, [m])
                cpu = (time.process_time() - c0) / len(mats)
                wall = (time.perf_counter() - t0) / len(mats)
                label = ("compiled loop" if fast else "TorchScript scan") + (
                    " (again)" if r else "")
                rows.append((label, name, cpu, wall))
    return rows


def _episode_time(policy: Policy, mats: list[np.ndarray]) -> float:
    run_grid_episodes(policy, mats[:1])
    return float(np.median([_timed(lambda m=m: run_grid_episodes(policy, [m])) for m in mats]))


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def local_times(repeats: int) -> list[tuple[str, float, int]]:
    """Seconds per episode of the egocentric agent on large real-like matrices."""
    rows = []
    path = default_policy_path("dqn-local-marks")
    if path.exists():
        policy = load_policy(path)
    else:
        cfg = DDQNConfig(env="local", network="local")
        policy = Policy(cfg, build_network(cfg))
    for n in (1000, 2000):
        m = reallike_matrix(np.random.default_rng(n), n, int(0.94 * n))
        t = _timed(lambda m=m: run_local_episodes(policy, [m], shield=True))
        rows.append((f"{path.name if path.exists() else 'local (random)'} {m.shape}", t, n))
    return rows


def local_geometry(episodes: int, matrix: str | None, only: str | None = None,
                   runs: tuple[str, ...] = (), shipped: bool = True) -> None:
    """``dqn-local`` on held-out true geometry matrices of 1000-5000 steps: the scan network
    read on a receding window (``dqn-local`` = ``dqn-window``) and on the whole matrix
    (``dqn-scan``, no solver information either) beside the egocentric CNN's two views
    (window-only reach marks; whole-matrix exact reach marks = solver information).
    ``only``: comma-separated variant names to run (``window``, ``scan``, ``marks-window``,
    ``marks``); ``runs``: run directories whose held-out windows are scored too
    (``sim.commands.evaluate.run_windows``: a whole ply's dense pair, or a whole part's
    tiled pair beyond its first ply); ``shipped``: score the shipped geometry set."""
    import dataclasses

    from scheduler import cost_to_go_2d
    from scheduler.rl.evaluation import dp_seconds
    from scheduler.rl.families import geometry_large_matrices, matrix_windows
    from scheduler.rl.policy import load_shipped_policy
    from scheduler.rl.training import episode_metrics, play
    from sim.commands.evaluate import run_windows

    sets = [("shipped geometry (families.geometry_large_matrices)",
             geometry_large_matrices(episodes))] if shipped else []
    for run in runs:
        sets.append((f"windows of the run {run}", run_windows(run, episodes)))
    if matrix:
        source = np.load(matrix, mmap_mode="r")
        sets.append((f"windows of {matrix} {source.shape}",
                     matrix_windows(source, episodes)))
    scan = load_shipped_policy("dqn-scan")
    window = load_shipped_policy("dqn-window")
    marks = load_shipped_policy("dqn-local-marks")
    window_only = Policy(dataclasses.replace(marks.config, exact_reach=0.0), marks.net)
    variants = [("window", f"dqn-local (dqn-window): {window.window.window} window", "no",
                 window),
                ("scan", "dqn-scan: whole matrix", "no", scan),
                ("marks-window", "dqn-local-marks, window-only marks", "no", window_only),
                ("marks", "dqn-local-marks, whole-matrix marks", "YES", marks)]
    if only:
        keep = set(only.split(","))
        variants = [v for v in variants if v[0] in keep]
    print(f"machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; "
          "unshielded; floors 95 % success, 5 % mean gap")
    for name, mats in sets:
        opt = np.array([cost_to_go_2d(m)[0, 0] for m in mats], dtype=np.float64)
        sides = [s for m in mats for s in m.shape]
        fr = [m.mean() for m in mats]
        print(f"\n{name}: {len(mats)} matrices, sides {min(sides)}-{max(sides)}, collision "
              f"cells {100 * min(fr):.1f}-{100 * max(fr):.1f} %, dp "
              f"{1e3 * dp_seconds(mats[:5]):.1f} ms per matrix")
        print(f"  {'variant':40s} solver info  success   mean gap   max gap   CPU s/episode")
        for _, label, info, policy in variants:
            t0 = time.process_time()
            eps = play(policy, mats)
            cpu = (time.process_time() - t0) / len(mats)
            r = episode_metrics(eps, opt)
            print(f"  {label:40s} {info:>11s}  {100 * r['accuracy']:6.1f} %  "
                  f"{100 * r['mean_gap']:7.3f} %  {100 * r['max_gap']:6.2f} %  {cpu:9.2f}",
                  flush=True)


def view_times(repeats: int) -> list[tuple[str, float, float]]:
    """Egocentric view of one state on a 2000 x 1880 matrix: exact reach region 1/4 of the side
    (marks recomputed per state) vs the whole matrix (one backward pass per matrix)."""
    from scheduler.rl.local_view import MatrixView, ViewSpec

    m = reallike_matrix(np.random.default_rng(2000), 2000, 1880)
    rng = np.random.default_rng(0)
    pos = np.stack([rng.integers(0, 1500, 64), rng.integers(0, 1400, 64)], axis=1)
    rows = []
    for reach in (0.25, 1.0):
        spec = ViewSpec(exact_reach=reach)
        MatrixView(m, spec).observe(pos[:1])  # compile
        build = _median_time(lambda spec=spec: MatrixView(m, spec), max(3, repeats // 5))
        view = MatrixView(m, spec)
        per = float(np.median([_timed(lambda p=p, v=view: v.observe(p[None])) for p in pos]))
        rows.append((f"exact_reach {reach:g}", build, per))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--split-only", action="store_true",
                    help="only the Q-map iteration split (baseline vs grouped)")
    ap.add_argument("--local-geometry", type=int, default=0, metavar="N",
                    help="only dqn-local's variants on N held-out true geometry matrices "
                    "of 1000-5000 steps")
    ap.add_argument("--matrix", default=None, metavar="PATH.npy",
                    help="with --local-geometry: also N windows of this large collision "
                    "matrix (e.g. a whole ply run's collision/pair_0_1.npy)")
    ap.add_argument("--run", action="append", default=[], metavar="RUN",
                    help="with --local-geometry: also N held-out windows of this run "
                    "directory (repeatable; a whole ply or a whole part)")
    ap.add_argument("--no-shipped", action="store_true",
                    help="with --local-geometry: skip the shipped geometry set")
    ap.add_argument("--variants", default=None, metavar="A,B",
                    help="with --local-geometry: only these of window, scan, marks-window, "
                    "marks (default all)")
    ap.add_argument("--scan-split-only", action="store_true",
                    help="only the scan network's iteration split (autograd vs hand-written "
                    "backward)")
    ap.add_argument("--dqn-inference", type=int, default=0, metavar="N",
                    help="only the shipped dqn's CPU per episode on N matrices of each 40 x 40 "
                    "set: TorchScript scan vs the compiled loop")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} thread(s)\n")
    if args.dqn_inference:
        rows = dqn_inference(args.dqn_inference)
        print(f"machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        print("shipped dqn, one episode alone           matrices              CPU ms   wall ms"
              "   CPU vs TorchScript")
        base = {name: cpu for label, name, cpu, _ in rows if label == "TorchScript scan"}
        for label, name, cpu, wall in rows:
            print(f"  {label:38s} {name:20s} {1e3 * cpu:7.2f}  {1e3 * wall:8.2f}   "
                  f"{cpu / base[name]:6.3f}x")
        return
    if args.local_geometry:
        local_geometry(args.local_geometry, args.matrix, args.variants, tuple(args.run),
                       not args.no_shipped)
        return
    scan = [("scan, 32 per grid, autograd backward", qmap_iteration_split(10, 32, "scan", False)),
            ("scan, 32 per grid, hand-written backward", qmap_iteration_split(10, 32, "scan"))]
    if args.scan_split_only:  # the baseline row first: the ratios are against it
        splits = scan + [(label + " (again)", qmap_iteration_split(10, 32, "scan", manual))
                         for (label, _), manual in zip(scan, (False, True), strict=True)]
    else:
        splits = [("per transition (before)", qmap_iteration_split(3, 0)),
                  ("grouped, 1 per grid (uniform)", qmap_iteration_split(3, 1)),
                  ("grouped, 32 per grid (default)", qmap_iteration_split(20, 32)), *scan]
    names = [n for n in splits[0][1] if n != "cpu"]
    print(f"machine load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("Q-map Double DQN iteration, batch 128, ms   " + "  ".join(f"{n[:9]:>9s}" for n in names)
          + "      total   vs before   CPU ms")
    base = sum(splits[0][1][n] for n in names)
    for label, parts in splits:
        total = sum(parts[n] for n in names)
        print(f"  {label:40s} " + "  ".join(f"{1e3 * parts[n]:9.1f}" for n in names)
              + f"  {1e3 * total:9.1f}   {total / base:7.3f}x  {1e3 * parts['cpu']:7.1f}")
    print("  (CPU ms: this process's CPU time per iteration, one thread: what an idle core "
          "would take; the wall columns include the waits of a shared machine)")
    print()
    if args.split_only or args.scan_split_only:
        return
    rows = train_step_times(args.repeats)
    base = rows[0][2]
    print("Double DQN train step, batch 128         params     ms/step   vs source")
    for name, params, t in rows:
        print(f"  {name:36s} {params:>9,d}  {1e3 * t:9.1f}   {t / base:6.2f}x")
    print("  (source's 1 000 000 iterations at this rate: "
          f"{base * 1e6 / 3600:.1f} h source net, {rows[1][2] * 1e6 / 3600:.1f} h lean)\n")
    inf = inference_times(args.repeats)
    base = inf[0][1]
    print("Greedy episode alone, 37 x 40             ms/episode   vs source   source thesis")
    for name, t, _ in inf:
        print(f"  {name:38s} {1e3 * t:9.2f}   {t / base:8.3f}x   198.4 ms")
    print()
    vt = view_times(args.repeats)
    print("Egocentric view, 2000 x 1880          build ms   ms/state   vs 1/4 region")
    for name, build, per in vt:
        print(f"  {name:34s} {1e3 * build:8.1f}  {1e3 * per:9.3f}   {per / vt[0][2]:8.3f}x")
    print()
    print("Egocentric agent with shield, one episode        s/episode")
    for name, t, _ in local_times(args.repeats):
        print(f"  {name:46s} {t:8.2f}")


if __name__ == "__main__":
    main()
