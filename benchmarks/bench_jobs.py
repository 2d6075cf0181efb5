"""Benchmark jobs/: course planning, program planning per 1000 steps, IK and checks per step.

Run: ``python benchmarks/bench_jobs.py [--full]``. Prints tables; ratios are against
baselines measured in the same process: PyBullet's own IK per step (``robots.ik.pybullet_ik``,
unrefined) for the seeded trajectory IK, and ``robots.unit_collision_mask`` (per-step FCL
with per-step boxes) for the program's batched collision screening. ``--full`` also plans a
full ply (tens of thousands of steps per robot).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

import robots
from jobs import JobConfig, default_plybook, make_part, plan_courses, plan_programs
from jobs.collide import first_collision
from jobs.motion import ruckig_transit
from jobs.obstacles import collision_bodies
from jobs.phases import TRANSIT
from jobs.unit_plan import job_poses


def _best(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def bench_courses() -> None:
    print("\n== courses (all 4 plies of the default ply book, 5 mm samples)")
    print(f"{'part':<10} {'courses':>8} {'length m':>9} {'time s':>8} {'ms/course':>10}")
    for name in ("coupon", "wingcover", "fuselage"):
        part = make_part(name)
        t, per_ply = _best(lambda part=part: plan_courses(part, default_plybook()), repeat=2)
        n = sum(len(c) for c in per_ply)
        length = sum(c.length_m for cs in per_ply for c in cs)
        print(f"{name:<10} {n:>8} {length:>9.1f} {t:>8.3f} {1e3 * t / n:>10.2f}")


def bench_programs(cell, full: bool) -> None:
    print("\n== plan_programs, 2-unit preset cell, wing cover (validation included)")
    print(f"{'config':<22} {'steps/robot':>16} {'plan s':>8} {'s/1000 steps':>13}")
    wing = make_part("wingcover")
    configs = [("default", JobConfig()),
               ("default, no checks", JobConfig(validate=False, check_collisions=False)),
               ("3 courses/unit", JobConfig(courses_per_unit=3, course_stride=3))]
    if full:
        configs.append(("full ply", JobConfig(full_ply=True)))
    for label, cfg in configs:
        t, progs = _best(lambda cfg=cfg: plan_programs(cell, wing, default_plybook(), cfg),
                         repeat=1 if "full" in label else 2)
        steps = [p.n_steps for p in progs]
        per = t / (sum(steps) / 1000)
        print(f"{label:<22} {str(steps):>16} {t:>8.2f} {per:>13.3f}")


def bench_ik(cell) -> None:
    from robots.ik import pybullet_ik

    print("\n== IK per step along one wing-cover course (approach + layup + retract)")
    unit = cell.units[0]
    wing = make_part("wingcover")
    course = plan_courses(wing, default_plybook())[0][24]
    poses, _ = job_poses(course, JobConfig())
    t_ours, q = _best(lambda: robots.solve_ik(unit, poses, unit.home_q))
    sub = poses[::25]
    q_seed = q[::25]

    def pyb():
        return [pybullet_ik(unit, T, qs, rail_m=qs[0]) for T, qs in zip(sub, q_seed,
                                                                       strict=True)]

    t_pb, _ = _best(pyb, repeat=1)
    per_ours, per_pb = t_ours / len(poses), t_pb / len(sub)
    print(f"{'solver':<34} {'steps':>6} {'us/step':>9} {'ratio':>7}")
    print(f"{'PyBullet IK (baseline, unrefined)':<34} {len(sub):>6} {1e6 * per_pb:>9.1f} "
          f"{1.0:>7.2f}")
    print(f"{'robots.solve_ik seeded trajectory':<34} {len(poses):>6} {1e6 * per_ours:>9.1f} "
          f"{per_pb / per_ours:>7.1f}x faster")


def _first_collision_7377edb(unit, q, bodies, *, steps, contact, contact_links=frozenset(),
                             contact_bodies=frozenset(), clearance_m=0.0):
    """jobs.collide.first_collision as of main 7377edb (the in-process baseline): world
    boxes from the 8 mapped corners (numpy), no oriented-box cull, a new FCL object per
    mesh and query (its constructor walks every vertex)."""
    import fcl

    from robots.collision import allowed_self_pairs, box_gaps, fcl_geometry, local_corners

    def placed(body, T):
        return fcl.CollisionObject(fcl_geometry(body), fcl.Transform(T[:3, :3], T[:3, 3]))

    def closer(a, Ta, b, Tb, c):
        oa, ob = placed(a, Ta), placed(b, Tb)
        if c <= 0.0:
            return bool(fcl.collide(oa, ob, fcl.CollisionRequest(), fcl.CollisionResult()))
        return fcl.distance(oa, ob, fcl.DistanceRequest(), fcl.DistanceResult()) < c

    links = unit.collision_links
    T_links = robots.fk_links(unit, q[steps])
    corners = np.stack([local_corners(b) for b in links])
    world = np.einsum("slij,lkj->slki", T_links[:, :, :3, :3], corners)
    world += T_links[:, :, None, :3, 3]
    boxes = np.stack([world.min(axis=2), world.max(axis=2)], axis=2)
    cands = []
    sb = np.stack([np.stack([b.vertices.min(axis=0), b.vertices.max(axis=0)]) for b in bodies])
    near = box_gaps(boxes[:, :, None], sb[None, None]) <= clearance_m
    for bi, body in enumerate(bodies):
        for li, link in enumerate(links):
            if body.name == unit.rail_name and unit.chain.mesh_frame[li] == 0:
                near[:, li, bi] = False
            elif link.name in contact_links and body.name in contact_bodies:
                near[:, li, bi] &= ~contact[steps]
    cands += [(int(s), 0, int(li), int(bi)) for s, li, bi in zip(*np.nonzero(near))]
    allowed = allowed_self_pairs(unit)
    pairs = [(i, j) for i in range(len(links)) for j in range(i + 1, len(links))
             if (i, j) not in allowed]
    ii, jj = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    overl = box_gaps(boxes[:, ii], boxes[:, jj]) <= 0.0
    cands += [(int(s), 1, int(ii[p]), int(jj[p])) for s, p in zip(*np.nonzero(overl))]
    eye = np.eye(4)
    for s, kind, i, j in sorted(cands):
        if kind == 0 and closer(links[i], T_links[s, i], bodies[j], eye, clearance_m):
            return s
        if kind == 1 and closer(links[i], T_links[s, i], links[j], T_links[s, j], 0.0):
            return s
    return None


def bench_checks(cell) -> None:
    from robots import unit_collision_mask

    print("\n== collision screening of one default program (self + static cell + part)")
    wing = make_part("wingcover")
    prog = plan_programs(cell, wing, default_plybook(), JobConfig())[0]
    unit = cell.units[0]
    bodies = collision_bodies(cell, wing)
    steps = np.arange(0, prog.n_steps, 5)
    contact = prog.phase != TRANSIT
    t_ours, _ = _best(lambda: first_collision(
        unit, prog.q, bodies, steps=steps, contact=contact,
        contact_links=frozenset({"afp_roller"}),
        contact_bodies=frozenset({"mould", "part:wingcover"})))
    kw = dict(steps=steps, contact=contact, contact_links=frozenset({"afp_roller"}),
              contact_bodies=frozenset(b.name for b in bodies if b.name.startswith("part:")
                                       or b.name == "mould"))
    t_new, hit_new = _best(lambda: first_collision(unit, prog.q, bodies, **kw))
    t_old, hit_old = _best(lambda: _first_collision_7377edb(unit, prog.q, bodies, **kw))
    assert (hit_new is None) == (hit_old is None)
    transit_steps = np.flatnonzero(~contact)[::5][:100]
    static = tuple(cell.static_bodies)
    t_base, _ = _best(lambda: unit_collision_mask(unit, prog.q[transit_steps], static),
                      repeat=1)
    per_ours, per_base = t_ours / len(steps), t_base / len(transit_steps)
    print(f"{'checker':<40} {'steps':>6} {'us/step':>9} {'ratio':>7}")
    print(f"{'robots.unit_collision_mask (baseline)':<40} {len(transit_steps):>6} "
          f"{1e6 * per_base:>9.1f} {1.0:>7.2f}")
    print(f"{'jobs.collide.first_collision (batched)':<40} {len(steps):>6} "
          f"{1e6 * per_ours:>9.1f} {per_base / per_ours:>7.1f}x faster")
    print(f"{'  the same, part tiles too: 7377edb':<40} {len(steps):>6} "
          f"{1e6 * t_old / len(steps):>9.1f} {1.0:>7.2f}")
    print(f"{'  the same, part tiles too: now':<40} {len(steps):>6} "
          f"{1e6 * t_new / len(steps):>9.1f} {t_old / t_new:>7.1f}x faster")

    q0, q1 = prog.q[0], prog.q[-1]
    t_r, path = _best(lambda: ruckig_transit(unit, q0, q1, JobConfig()))
    print(f"\nRuckig transit {len(path)} steps: {1e3 * t_r:.2f} ms "
          f"({1e6 * t_r / len(path):.2f} us/step)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--full", action="store_true", help="also plan a full ply")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cell = robots.build_cell(robots.preset_cell(2), tmp)
        robots.solve_ik(cell.units[0], robots.fk_tcp(cell.units[0], cell.units[0].home_q))
        bench_courses()
        bench_programs(cell, args.full)
        bench_ik(cell)
        bench_checks(cell)


if __name__ == "__main__":
    main()
