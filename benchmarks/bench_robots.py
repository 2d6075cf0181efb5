"""Benchmark robots/: batched FK against PyBullet and yourdfpy loops; IK per step.

Run: ``python benchmarks/bench_robots.py [--steps 100000]``. Prints tables with ratios to a
baseline measured in the same process (PyBullet per-step loop for FK, PyBullet's IK for IK).
Engines that loop per step in Python are timed on a subset and scaled to the full count.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import numpy as np

from robots import build_cell, fk_links, fk_tcp, preset_cell, solve_ik, solve_ik_trajectory
from robots.engines import load_pybullet, load_yourdfpy
from robots.ik import pybullet_ik
from robots.kinematics import fk_links_numpy


def _timed(fn, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _face_pose(x, z, y=-0.145):
    T = np.eye(4)
    T[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    T[:3, 3] = [x, y, z]
    return T


def bench_fk(unit, n_steps: int) -> None:
    import pybullet as pb

    rng = np.random.default_rng(0)
    q = rng.uniform(unit.lower, unit.upper, size=(n_steps, unit.dof))
    n_links = len(unit.collision_links)
    t_links = _timed(lambda: fk_links(unit, q))
    t_tcp = _timed(lambda: fk_tcp(unit, q))
    t_numpy = _timed(lambda: fk_links_numpy(unit, q))

    pbu = load_pybullet(unit)
    index = pbu.link_indices()
    link_ids = sorted({index[m.link] for m in unit.collision_links if m.link in index})
    n_pb = min(n_steps, 5000)

    def pybullet_loop():
        for t in range(n_pb):
            for j, v in zip(pbu.joint_index, q[t]):
                pb.resetJointState(pbu.body, j, float(v), physicsClientId=pbu.client)
            pb.getLinkStates(pbu.body, link_ids, computeForwardKinematics=True,
                             physicsClientId=pbu.client)

    t_pb = _timed(pybullet_loop, repeat=1) * n_steps / n_pb
    pb.disconnect(pbu.client)

    urdf = load_yourdfpy(unit)
    links = [m.link for m in unit.collision_links]
    n_yd = min(n_steps, 300)

    def yourdfpy_loop():
        for t in range(n_yd):
            urdf.update_cfg(dict(zip(unit.joint_names, q[t])))
            for link in links:
                urdf.get_transform(link, "world")

    t_yd = _timed(yourdfpy_loop, repeat=1) * n_steps / n_yd
    print(f"\nFK, {n_steps} steps x {n_links} collision meshes (UR10 unit)")
    print(f"{'method':44s} {'total s':>10s} {'us/step':>10s} {'vs PyBullet':>12s}")
    rows = [("PyBullet loop (reset 7 joints + getLinkStates)", t_pb),
            ("yourdfpy loop (update_cfg + get_transform)", t_yd),
            ("robots.fk_links_numpy (vectorised numpy)", t_numpy),
            ("robots.fk_links (numba, all meshes)", t_links),
            ("robots.fk_tcp (numba, TCP only)", t_tcp)]
    for name, t in rows:
        print(f"{name:44s} {t:10.3f} {t / n_steps * 1e6:10.2f} {t_pb / t:11.1f}x")


def bench_ik(unit) -> None:
    # A 4 ms layup course: 0.5 m/s along the span with a gentle wave in height.
    xs = np.arange(-3.0, 0.0, 0.5 * 0.004)
    targets = np.stack([_face_pose(x, 1.2 + 0.3 * math.sin(x)) for x in xs])
    q0 = solve_ik(unit, targets[0], unit.home_q)
    solve_ik(unit, targets[:10], q0)  # compile / load the numba cache outside the timing
    t_traj = _timed(lambda: solve_ik(unit, targets, q0))
    result = solve_ik_trajectory(unit, targets, q0)

    rng = np.random.default_rng(1)
    poses = []
    for _ in range(100):
        q = unit.home_q + rng.normal(0.0, 0.3, unit.dof)
        q[0] = unit.home_q[0]
        poses.append(fk_tcp(unit, np.clip(q, unit.lower, unit.upper)))
    t0 = time.perf_counter()
    for T in poses:
        solve_ik(unit, T, unit.home_q)
    t_cold = (time.perf_counter() - t0) / len(poses)
    pb_err = []
    t0 = time.perf_counter()
    for T in poses:
        pb_err.append(np.linalg.norm(fk_tcp(unit, pybullet_ik(unit, T, unit.home_q,
                                                              iterations=20))[:3, 3] - T[:3, 3]))
    t_pb = (time.perf_counter() - t0) / len(poses)
    print("\nIK per step (UR10 unit, rail follows the TCP)")
    print(f"{'method':52s} {'us/step':>10s} {'vs PyBullet':>12s} {'pos err':>14s}")
    print(f"{'PyBullet calculateInverseKinematics (20 it.)':52s} {t_pb * 1e6:10.1f} "
          f"{1.0:11.1f}x {np.median(pb_err) * 1e3:9.2f} mm med")
    print(f"{'solve_ik, one pose from home (cold start)':52s} {t_cold * 1e6:10.1f} "
          f"{t_pb / t_cold:11.1f}x {'<= 0.5 mm':>14s}")
    per_step = t_traj / len(xs)
    print(f"{f'solve_ik, trajectory of {len(xs)} steps (seeded)':52s} {per_step * 1e6:10.1f} "
          f"{t_pb / per_step:11.1f}x {result.pos_err_m.max() * 1e3:9.5f} mm max")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=100_000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        unit = build_cell(preset_cell(2), tmp).units[0]
        bench_fk(unit, args.steps)
        bench_ik(unit)


if __name__ == "__main__":
    main()
