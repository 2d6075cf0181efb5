"""Collision matrix throughput: FCL brute force vs the fast exact method.

Two UR10s (real collision meshes) facing each other 0.9 m (``--distance``) apart on
smooth random joint paths of N steps (default 2500 x 2500, 10 mm clearance). Brute force is
timed on a random sample of cells (it would take hours on the whole matrix) and extrapolated;
the fast method is run on the whole matrix, on one core and on the local process pool, and
checked against brute force on the sampled cells. Then the 15000 x 15000 case is projected
(or run with ``--run-15000``).

    nice -n 10 python benchmarks/bench_collision.py [--n 2500] [--brute-samples 400]
    nice -n 10 python benchmarks/bench_collision.py --real   # the `sim generate` default cell
    nice -n 10 python benchmarks/bench_collision.py --setup 40000   # worker set-up rows
    nice -n 10 python benchmarks/bench_collision.py --stage RUN_DIR [--rows R]  # stage rows

``--real`` times the project's default scenario instead (``robots.preset_cell(2)``, the
``wingcover`` part, ``jobs.plan_programs`` with seed 0: about 3277 x 3067 steps of two
carriage + UR10 + AFP-head units on one rail, 10 mm clearance): the whole matrix by the fast
method (one core, then the local pool) against brute force on sampled cells (half of them on
HIT/FREE boundaries, where the fast method works hardest), with the load average.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def real_scenario(samples: int, clearance: float) -> None:
    """The default `sim generate --robots 2 --part wingcover` pair (see the module docstring)."""
    import os
    import tempfile

    import jobs
    import robots
    from robots import fk_links
    from sim.collision import collision_matrix, prepare_links
    from sim.collision.brute import FclRobot, brute_cells

    cell = robots.preset_cell(2)
    cm = robots.build_cell(cell, tempfile.mkdtemp(prefix="bench_cell_"))
    progs = jobs.plan_programs(cm, jobs.make_part("wingcover"), jobs.default_plybook(),
                               jobs.JobConfig(), seed=0)
    P = [fk_links(u, p.q) for u, p in zip(cm.units, progs, strict=True)]
    A, B = (prepare_links(u.collision_links, u.name) for u in cm.units)
    collision_matrix(A, P[0][:64], B, P[1][:64], clearance, executor="serial", progress=False)
    rows = []
    for ex in ("serial", "local"):
        t0 = time.perf_counter()
        m = collision_matrix(A, P[0], B, P[1], clearance, executor=ex, progress=False)
        rows.append((ex, time.perf_counter() - t0))
    rng = np.random.default_rng(0)
    edge = np.argwhere(m[1:] != m[:-1])
    edge = edge[rng.choice(len(edge), min(samples // 2, len(edge)), replace=False)]
    rand = np.stack([rng.integers(0, m.shape[0], samples - len(edge)),
                     rng.integers(0, m.shape[1], samples - len(edge))], 1)
    cells = np.concatenate([edge, rand])
    t0 = time.perf_counter()
    brute = brute_cells(FclRobot(A), P[0], FclRobot(B), P[1], cells, clearance)
    brute_rate = len(cells) / (time.perf_counter() - t0)
    agree = bool(np.array_equal(m[cells[:, 0], cells[:, 1]], brute))
    n = m.size
    print(f"\nreal default scenario: {m.shape[0]} x {m.shape[1]} steps, clearance "
          f"{clearance * 1e3:g} mm, collision fraction {m.mean():.2%}, load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(f"{'method':<28}{'cells/s':>14}{'seconds':>10}{'vs brute':>12}")
    print(f"{'brute (1 core, sampled)':<28}{brute_rate:>14,.0f}{n / brute_rate:>10.0f}"
          f"{1.0:>12.1f}")
    for ex, s in rows:
        print(f"{'fast (' + ex + ')':<28}{n / s:>14,.0f}{s:>10.1f}{n / s / brute_rate:>12.1f}")
    print(f"fast == brute on the {len(cells)} sampled cells ({len(edge)} on boundaries): "
          f"{agree}")


def setup_rows(steps: int) -> None:
    """Per-worker set-up on whole-ply-sized poses (the default programs repeated to
    ``steps`` steps per robot), in one process: the block deviations as of main 7377edb
    (posed corner copies, numpy norms) against one numba pass over the poses, and the
    poses handed to a spawned worker pickled (7377edb) against written as ``.npy``."""
    import pickle
    import tempfile

    import jobs
    import robots
    from robots import fk_links
    from sim.collision import fast, prepare_links
    from sim.collision.geometry import obb_corners, world_capsules, world_obb_corners
    from sim.collision.tiles import PairProblem

    cm = robots.build_cell(robots.preset_cell(2), tempfile.mkdtemp(prefix="bench_cell_"))
    progs = jobs.plan_programs(cm, jobs.make_part("wingcover"), jobs.default_plybook(),
                               jobs.JobConfig(), seed=0)
    T = [np.ascontiguousarray(np.resize(fk_links(u, p.q), (steps, *fk_links(u, p.q).shape[1:])))
         for u, p in zip(cm.units, progs, strict=True)]
    links = [prepare_links(u.collision_links, u.name) for u in cm.units]

    def old() -> None:
        for L, P in zip(links, T, strict=True):
            P0, P1 = world_capsules(L, P)
            refs = [fast.block_deviation(P0, P1, b)[0] for b in (fast.BLOCK_COARSE,
                                                                fast.BLOCK_FINE)]
            C = world_obb_corners(L, P)
            for ref, b in zip(refs, (fast.BLOCK_COARSE, fast.BLOCK_FINE), strict=True):
                fast.corner_deviation(C, ref, b)

    def new() -> None:
        for L, P in zip(links, T, strict=True):
            ends = np.stack([L.cap_p0, L.cap_p1], axis=1)
            for b in (fast.BLOCK_COARSE, fast.BLOCK_FINE):
                ref = fast.block_refs(len(P), b)
                fast.pose_deviation(P, ends, ref, b)
                fast.pose_deviation(P, obb_corners(L), ref, b)

    new()  # compile / load the kernel
    rows = []
    for name, fn in (("block deviations, 7377edb (numpy)", old),
                     ("block deviations, now (numba pass)", new)):
        t0 = time.process_time()
        fn()
        rows.append((name, time.process_time() - t0))
    problem = PairProblem(links[0], T[0], links[1], T[1], 0.01, "fast")
    t0 = time.process_time()
    size = len(pickle.dumps(problem))
    rows.append((f"poses pickled per worker ({size / 2**20:.0f} MB), 7377edb",
                 time.process_time() - t0))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.process_time()
        np.save(Path(tmp) / "a.npy", T[0])
        np.save(Path(tmp) / "b.npy", T[1])
        rows.append(("poses written once as .npy, now", time.process_time() - t0))
    print(f"\n== worker set-up, {steps} x {steps} steps (CPU s, one process)")
    for k, (name, sec) in enumerate(rows):
        base = rows[k - k % 2][1]
        print(f"{name:<48} {sec:7.2f} s  {base / sec:6.1f}x")


def stage_rows(run: Path, rows: int | None, workers: int) -> None:
    """The collision stage of a run directory's pair 0-1 (its programs, cell and ply
    barriers; ``rows``: only the first ``rows`` tile rows of robot 0), on the local pool,
    checkpointed, in one process: as of main fca8a2d (one task per tile in grid order, one
    checkpoint file per tile), then now (shuffled guided chunks, batched checkpoints). Wall,
    CPU of this process and of the workers, and whether the bits agree."""
    import json
    import os
    import resource
    import shutil
    import tempfile
    from unittest import mock

    import jobs
    import robots
    from robots import fk_links
    from sim import rundir
    from sim.collision import checkpoint, collision_matrix, executors, prepare_links
    from sim.pipeline import skipped_tiles

    cm = robots.build_cell(robots.load_cell_toml(run / "cell.toml"),
                           tempfile.mkdtemp(prefix="bench_cell_"))
    progs = [rundir.load_run_program(run, k) for k in (0, 1)]
    plies = json.loads((run / "manifest.json").read_text())["job_config"].get("plies")
    poses = [np.ascontiguousarray(fk_links(u, p.q)) for u, p in zip(cm.units, progs,
                                                                     strict=True)]
    links = [prepare_links(u.collision_links, u.name) for u in cm.units]
    steps = [len(p.t) for p in progs]
    skip = skipped_tiles(steps, jobs.ply_barriers(progs, plies), 0, 1)
    if rows:
        steps[0] = min(steps[0], rows * 512)
        poses[0] = np.ascontiguousarray(poses[0][:steps[0]])
        skip = None if skip is None else np.ascontiguousarray(skip[:rows])
    before = (mock.patch.object(executors, "MAX_CHUNK_TILES", 1),
              mock.patch.object(executors, "dispatch_order", list),
              mock.patch.object(checkpoint, "FLUSH_TILES", 1))
    results = []
    for name, patches in (("one task + one file per tile (fca8a2d)", before), ("now", ())):
        ckpt = Path(tempfile.mkdtemp(prefix="bench_ckpt_"))
        for patch in patches:
            patch.start()
        try:
            r0, c0 = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                       resource.RUSAGE_CHILDREN))
            load0, t0 = os.getloadavg()[0], time.perf_counter()
            m = collision_matrix(links[0], poses[0], links[1], poses[1], 0.01,
                                 executor="local", workers=workers, checkpoint_dir=ckpt,
                                 progress=False, skip_tiles=skip)
            wall = time.perf_counter() - t0
            r1, c1 = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                       resource.RUSAGE_CHILDREN))
        finally:
            for patch in patches:
                patch.stop()
            shutil.rmtree(ckpt)
        bits = m.bits if hasattr(m, "bits") else np.packbits(m, axis=1)
        results.append((name, wall, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime,
                        c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime,
                        (load0 + os.getloadavg()[0]) / 2, bits))
    n_tiles = int((~skip).sum()) if skip is not None else -(-steps[0] // 512) * -(-steps[1] // 512)
    print(f"\n== collision stage of {run} pair 0-1: {steps[0]} x {steps[1]} steps, {n_tiles} "
          f"tiles, {workers} workers (s; CPU = user + sys)")
    print(f"{'':<40}{'wall':>8}{'parent CPU':>12}{'worker CPU':>12}{'load':>7}")
    for name, wall, parent, child, load, _ in results:
        print(f"{name:<40}{wall:>8.1f}{parent:>12.1f}{child:>12.1f}{load:>7.1f}")
    same = np.array_equal(results[0][5], results[1][5])
    if not rows:  # and the bits of the run directory's own matrix file
        ref = rundir.load_pair_matrix(run, 0, 1, tuple(steps))
        ref_bits = ref.bits if hasattr(ref, "bits") else np.packbits(ref, axis=1)
        same = same and np.array_equal(results[1][5], ref_bits)
    print(f"parent CPU ratio {results[0][2] / results[1][2]:.2f}x, same bits"
          f"{'' if rows else ' (both runs and the run directory)'}: {same}")


def main() -> None:
    from sim.collision import BetweenStepsWarning, collision_matrix, prepare_links
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from scenes import demo_pair  # the tests' bare-arm scene

    from sim.collision.brute import FclRobot, brute_cells
    from sim.collision.executors import default_workers
    from sim.collision.motion_bound import between_steps

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=2500)
    parser.add_argument("--brute-samples", type=int, default=400)
    parser.add_argument("--clearance", type=float, default=0.01)
    parser.add_argument("--distance", type=float, default=0.9,
                        help="base distance, m (0.5 gives about 30 %% collision cells)")
    parser.add_argument("--run-15000", action="store_true")
    parser.add_argument("--real", action="store_true",
                        help="time the project's default 2-robot wingcover scenario instead")
    parser.add_argument("--setup", type=int, default=0, metavar="STEPS",
                        help="only the per-worker set-up rows at STEPS steps per robot "
                             "(40000: a whole ply)")
    parser.add_argument("--stage", type=Path, metavar="RUN_DIR",
                        help="only the collision-stage rows on a run directory's pair 0-1")
    parser.add_argument("--rows", type=int, default=None,
                        help="with --stage: only the first ROWS tile rows of robot 0")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    warnings.simplefilter("ignore", BetweenStepsWarning)
    if args.stage:
        stage_rows(args.stage, args.rows, args.workers)
        return
    if args.setup:
        setup_rows(args.setup)
        return
    if args.real:
        real_scenario(args.brute_samples, args.clearance)
        return
    n, c = args.n, args.clearance
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(n, n, distance_m=args.distance, seed=3,
                                           n_knots=max(4, n // 200))
    A, B = prepare_links(arm_a.collision_links), prepare_links(arm_b.collision_links)
    motion = between_steps(A, T_a, B, T_b, c)
    cores = default_workers()

    rng = np.random.default_rng(0)
    cells = np.stack([rng.integers(0, n, args.brute_samples),
                      rng.integers(0, n, args.brute_samples)], 1)
    ra, rb = FclRobot(A), FclRobot(B)
    t0 = time.perf_counter()
    brute = brute_cells(ra, T_a, rb, T_b, cells, c)
    brute_s = time.perf_counter() - t0
    brute_rate = len(cells) / brute_s

    collision_matrix(A, T_a[:64], B, T_b[:64], c, executor="serial", progress=False)  # JIT
    t0 = time.perf_counter()
    serial_n = min(n, 1000)
    collision_matrix(A, T_a[:serial_n], B, T_b[:serial_n], c, executor="serial",
                     progress=False)
    fast1_rate = serial_n * serial_n / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    fast = collision_matrix(A, T_a, B, T_b, c, executor="local", progress=True)
    fast_s = time.perf_counter() - t0
    fast_rate = n * n / fast_s
    agree = bool(np.array_equal(fast[cells[:, 0], cells[:, 1]], brute))

    print(f"\nscene: 2 x UR10 (7 meshes, {len(A.faces)} triangles each) {args.distance} m "
          f"apart, {n} x {n} steps, "
          f"clearance {c * 1e3:g} mm, collision fraction {fast.mean():.1%}")
    print(f"max per-step motion: a {motion.motion_a_m * 1e3:.1f} mm, b "
          f"{motion.motion_b_m * 1e3:.1f} mm")
    print(f"{'method':<28}{'cells/s':>14}{'vs brute (1 core)':>20}")
    print(f"{'brute (1 core, sampled)':<28}{brute_rate:>14,.0f}{1.0:>20.1f}")
    print(f"{'fast (1 core)':<28}{fast1_rate:>14,.0f}{fast1_rate / brute_rate:>20.1f}")
    print(f"{f'fast (pool, {cores} cores)':<28}{fast_rate:>14,.0f}{fast_rate / brute_rate:>20.1f}")
    print(f"fast == brute on the {len(cells)} sampled cells: {agree}")
    print(f"brute on the whole {n} x {n}: ~{n * n / brute_rate / 3600:.1f} h on 1 core "
          f"(~{n * n / brute_rate / cores / 3600:.1f} h on {cores}); fast: {fast_s:.1f} s")
    big = 15000 * 15000
    print(f"15000 x 15000 projected at this rate: {big / fast_rate / 60:.1f} min, output "
          f"{big / 8 / 2**20:.0f} MiB bit-packed")
    if args.run_15000:
        arm_a, _, T_a, arm_b, _, T_b = demo_pair(15000, 15000, distance_m=args.distance, seed=3,
                                                 n_knots=75)
        t0 = time.perf_counter()
        packed = collision_matrix(A, T_a, B, T_b, c, executor="local", packed=True)
        s = time.perf_counter() - t0
        print(f"15000 x 15000 run: {s / 60:.1f} min ({big / s:,.0f} cells/s), collision "
              f"fraction {packed.unpack().mean():.1%}")


if __name__ == "__main__":
    main()
