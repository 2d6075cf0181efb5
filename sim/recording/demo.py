"""A small, real run directory for the recording's tests and benchmark.

Two (or three) UR10 arms of example-robot-data, each on its own linear rail (prismatic joint
``rail`` + the six arm joints, the contract's 7-joint layout), facing each other across a
shared workspace. Their programs reach into the middle (approach, layup, retract, transit), so the
unscheduled motion collides. The collision matrix is computed by ``sim.collision.collision_matrix``
at the URDF's real collision meshes (posed by ``robots.fk_chain_links``), and the schedule
with the scheduler's exact dp (``scheduler.solve``).

This is what `sim generate` produces in miniature, with the same file layout; it exists so
that recording can be tested before (and independently of) the full pipeline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jobs import PHASES
from robots.files import atomic_save_npy, atomic_save_npz, atomic_write_json, atomic_write_text

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")
JOINT_NAMES = ("rail", *ARM_JOINTS)


def rail_ur10_urdf(xyz: tuple[float, float, float], yaw: float) -> str:
    """A UR10 on a linear rail placed at ``xyz`` with heading ``yaw`` [rad], absolute meshes."""
    from robots.sources import example_robot_data_dir

    robots = example_robot_data_dir()
    text = (robots / "ur_description/urdf/ur10_robot.urdf").read_text(encoding="utf-8")
    text = text.replace("package://example-robot-data/robots/", f"{robots}/")
    rail = f"""  <link name="world"/>
  <joint name="rail" type="prismatic">
    <parent link="world"/>
    <child link="carriage"/>
    <origin xyz="{xyz[0]} {xyz[1]} {xyz[2]}" rpy="0 0 {yaw}"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.0" upper="1.0" effort="1000" velocity="1.0"/>
  </joint>
  <link name="carriage">
    <visual><origin xyz="0 0 -0.05"/><geometry><box size="0.4 0.4 0.1"/></geometry></visual>
    <collision><origin xyz="0 0 -0.05"/><geometry><box size="0.4 0.4 0.1"/></geometry>
    </collision>
  </link>
  <joint name="world_joint" type="fixed">
    <parent link="carriage"/>
    <child link="base_link"/>
    <origin rpy="0 0 0" xyz="0 0 0"/>
  </joint>
</robot>"""
    head, _, _ = text.rpartition('  <link name="world"/>')
    return head + rail + "\n"


def _smooth(s: np.ndarray) -> np.ndarray:
    """0 -> 1 with zero velocity at both ends (cosine ramp)."""
    return 0.5 - 0.5 * np.cos(np.pi * np.clip(s, 0.0, 1.0))


def demo_program(n_steps: int, reach: float, rail_m: float, seed: int) -> dict[str, np.ndarray]:
    """Joint program of one robot: approach, layup (rail sweep), retract, transit."""
    rng = np.random.default_rng(seed)
    home = np.array([0.0, 0.0, -1.9, 1.9, -1.57, -1.57, 0.0])
    out = np.array([0.0, 0.0, -0.5 - 0.3 * reach, 0.9 - 0.4 * reach, -1.9, -1.57, 0.0])
    out[1] += rng.uniform(-0.1, 0.1)
    bounds = np.round(np.array([0.0, 0.25, 0.6, 0.8, 1.0]) * (n_steps - 1)).astype(int)
    phase = np.zeros(n_steps, dtype=np.int8)
    q = np.zeros((n_steps, 7))
    steps = np.arange(n_steps)
    for p, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        s = _smooth((steps[a:b + 1] - a) / max(b - a, 1))[:, None]
        if p == 0:
            q[a:b + 1] = home + (out - home) * s
            phase[a:b + 1] = PHASES.index("approach")
        elif p == 1:
            q[a:b + 1] = out
            q[a:b + 1, 0] = rail_m * s[:, 0]
            phase[a:b + 1] = PHASES.index("layup")
        elif p == 2:
            end = out.copy()
            end[0] = rail_m
            back = home.copy()
            back[0] = rail_m
            q[a:b + 1] = end + (back - end) * s
            phase[a + 1:b + 1] = PHASES.index("retract")
        else:
            start = home.copy()
            start[0] = rail_m
            q[a:b + 1] = start + (home - start) * s
            phase[a + 1:b + 1] = PHASES.index("transit")
    return {"q": q, "phase": phase, "can_wait": phase != PHASES.index("layup")}


PLACEMENTS = (((0.0, 0.0, 0.0), 0.0), ((1.0, 0.0, 0.0), np.pi), ((0.5, 1.8, 0.0), -np.pi / 2))


def write_demo_run(run_dir: str | Path, n_steps: tuple[int, ...] = (40, 36),
                   dt_s: float = 0.004, clearance_m: float = 0.05, seed: int = 0,
                   gap_m: float = 2.0) -> Path:
    """Write a run directory of 2 or 3 robots (manifest, URDFs, programs, pairwise matrices,
    schedule, static geometry, courses) and return its path. Robot 1 faces robot 0 across
    ``gap_m``; a third robot faces the middle from the side. The matrices come from
    :func:`sim.collision.collision_matrix` (the one matrix algorithm) on the URDFs' collision
    meshes, posed by :func:`robots.fk_chain_links`."""
    import warnings

    import trimesh

    from robots import fk_chain_links, fk_chain_tcp, read_chain_model
    from scheduler import CoordinationSpace, solve
    from sim.collision import BetweenStepsWarning, collision_matrix

    if not 2 <= len(n_steps) <= len(PLACEMENTS):
        raise ValueError(f"the demo has 2 or 3 robots, got {len(n_steps)} step counts")
    run_dir = Path(run_dir)
    models, programs = [], []
    for k, n in enumerate(n_steps):
        (x, y, z), yaw = PLACEMENTS[k]
        path = run_dir / "robots" / f"robot{k}.urdf"
        atomic_write_text(path, rail_ur10_urdf((x * gap_m, y, z), yaw))
        model = read_chain_model(path, tcp_link="tool0")
        assert model.joint_names == JOINT_NAMES, model.joint_names
        program = demo_program(n, reach=1.0, rail_m=(0.4, -0.4, 0.3)[k], seed=seed + k)
        program["T_world_tcp"] = fk_chain_tcp(model.chain, program["q"])
        program["t"] = np.arange(n) * dt_s
        program["job_id"] = np.zeros(n, dtype=np.int32)
        program["joint_names"] = np.array(JOINT_NAMES)
        atomic_save_npz(run_dir / "programs" / f"robot{k}.npz", program)
        models.append(model)
        programs.append(program)

    pairs = {}
    for a in range(len(n_steps)):
        for b in range(a + 1, len(n_steps)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", BetweenStepsWarning)
                pairs[(a, b)] = collision_matrix(
                    models[a].collision_links, fk_chain_links(models[a].chain, programs[a]["q"]),
                    models[b].collision_links, fk_chain_links(models[b].chain, programs[b]["q"]),
                    clearance_m, executor="serial", progress=False)
            atomic_save_npy(run_dir / "collision" / f"pair_{a}_{b}.npy", pairs[(a, b)])
    space = CoordinationSpace(tuple(n_steps), pairs,
                              tuple(p["can_wait"] for p in programs))
    schedule = solve(space, "dp").to_json()
    schedule["solve_seconds"] = 0.0  # wall time would make the file differ run to run
    atomic_write_json(run_dir / "schedule.json", schedule)
    atomic_write_json(run_dir / "manifest.json", {
        "name": run_dir.name, "seed": seed, "dt_s": dt_s, "clearance_m": clearance_m,
        "n_robots": len(n_steps), "step_counts": list(n_steps)})
    # static geometry: a mould table between the robots, and the courses on it
    mould = trimesh.creation.box(extents=(0.8, 1.6, 0.05))
    mould.apply_translation((gap_m / 2, 0.0, -0.35))
    (run_dir / "static").mkdir(parents=True, exist_ok=True)
    mould.export(run_dir / "static" / "mould.stl")
    courses = {f"course_{i}": np.stack([np.full(20, gap_m / 2 - 0.3 + 0.3 * i),
                                        np.linspace(-0.7, 0.7, 20), np.full(20, -0.32)],
                                       axis=1) for i in range(3)}
    atomic_save_npz(run_dir / "courses.npz", courses)
    atomic_write_text(run_dir / "cell.toml", "# demo cell: two UR10 on rails, facing\n"
                      f"n_robots = 2\ngap_m = {gap_m}\n")
    return run_dir
