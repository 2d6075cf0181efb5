"""Recording a 3000-step two-robot run: time, file size, and the two choices that make it fast.

    python benchmarks/bench_recording.py [--steps 3000] [--out /tmp/bench_recording]

Builds a demo run (two UR10 on rails, programs of ``--steps`` steps at 4 ms, a conservative
tiled FCL collision matrix, dp schedule), records it in both modes, reviews it, and compares
in the same process:

- joints through ``send_columns`` (one call per joint) vs ``rec.log`` per frame and joint;
- the clearance series by motion-bound branch and bound vs an FCL query at every frame
  (measured on a sample of frames and scaled).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def _time(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()

    import rerun as rr

    from robots import fk_chain_links, read_chain_model
    from robots.collision import PosedBodies
    from sim.recording import record_run, review_recording
    from sim.recording.clearance import pair_clearance
    from sim.recording.demo import JOINT_NAMES, write_demo_run
    from sim.recording.record import executed_states
    from sim.rundir import load_run_inputs

    root = Path(args.out or tempfile.mkdtemp(prefix="bench_recording_"))
    n = (args.steps, int(args.steps * 0.93))
    run_dir, t_build = _time(lambda: write_demo_run(root / "run", n_steps=n))
    rows = []
    for mode in ("scheduled", "unscheduled"):
        path, t_rec = _time(lambda mode=mode: record_run(run_dir, mode=mode))
        summary, t_rev = _time(lambda path=path: review_recording(path))
        rows.append((mode, summary["frames"], t_rec, t_rev, path.stat().st_size / 1e6,
                     summary["min_clearance_m"]["0_1"]["distance_m"],
                     len(summary["violations"])))
    print(f"demo run {n[0]} x {n[1]} steps built in {t_build:.1f} s ({run_dir})")
    print(f"{'mode':<12}{'frames':>8}{'record s':>10}{'review s':>10}{'MB':>8}"
          f"{'min dist mm':>13}{'violations':>12}")
    for mode, frames, t_rec, t_rev, mb, dmin, viol in rows:
        print(f"{mode:<12}{frames:>8}{t_rec:>10.2f}{t_rev:>10.2f}{mb:>8.1f}{dmin * 1e3:>13.1f}"
              f"{viol:>12}")

    # send_columns vs per-frame logging of the joints of both robots.
    run = load_run_inputs(run_dir)
    states = executed_states(run, "scheduled")
    frames = np.arange(states.shape[0])
    trees = [rr.urdf.UrdfTree.from_file_path(p, frame_prefix=f"robot{k}/")
             for k, p in enumerate(run.urdf_paths)]

    def columns():
        rec = rr.RecordingStream("bench", recording_id="columns")
        rec.save(root / "columns.rrd")
        for k, tree in enumerate(trees):
            q = run.programs[k].q[states[:, k]]
            for j, name in enumerate(JOINT_NAMES):
                rec.send_columns(f"robot{k}/joints/{name}",
                                 indexes=[rr.TimeColumn("frame", sequence=frames)],
                                 columns=tree.get_joint_by_name(name)
                                 .compute_transform_columns(q[:, j], clamp=False))
        rec.flush()
        rec.disconnect()

    def per_frame(limit):
        rec = rr.RecordingStream("bench", recording_id="rows")
        rec.save(root / "rows.rrd")
        joints = [[tree.get_joint_by_name(name) for name in JOINT_NAMES] for tree in trees]
        for f in frames[:limit]:
            rec.set_time("frame", sequence=int(f))
            for k in range(len(trees)):
                for j, joint in enumerate(joints[k]):
                    rec.log(f"robot{k}/joints/{JOINT_NAMES[j]}",
                            joint.compute_transform(run.programs[k].q[states[f, k], j],
                                                    clamp=False))
        rec.flush()
        rec.disconnect()

    _, t_columns = _time(columns)
    sample = min(300, frames.size)
    _, t_rows = _time(lambda: per_frame(sample))
    t_rows *= frames.size / sample
    print(f"\njoints of {frames.size} frames x 2 robots x 7 joints")
    print(f"{'method':<34}{'s':>8}{'ratio':>8}")
    print(f"{'send_columns (used)':<34}{t_columns:>8.3f}{1.0:>8.2f}")
    print(f"{'rec.log per frame (scaled from %d)' % sample:<34}{t_rows:>8.3f}"
          f"{t_rows / t_columns:>8.1f}")

    # Clearance: branch and bound vs FCL at every frame.
    models = [read_chain_model(p, tcp_link=None) for p in run.urdf_paths]
    poses = [fk_chain_links(m.chain, run.programs[k].q[states[:, k]])
             for k, m in enumerate(models)]
    result, t_bb = _time(lambda: pair_clearance(models[0].collision_links, poses[0],
                                                models[1].collision_links, poses[1],
                                                run.clearance_m))
    bodies = [PosedBodies(m.collision_links) for m in models]
    probe = np.linspace(0, frames.size - 1, min(200, frames.size)).astype(int)

    def brute_min():
        out = []
        for f in probe:
            bodies[0].place(poses[0][f])
            bodies[1].place(poses[1][f])
            out.append(bodies[0].min_distance(bodies[1]))
        return min(out)

    probe_min, t_probe = _time(brute_min)
    t_all = t_probe * frames.size / probe.size
    print(f"\nclearance of pair 0-1 over {frames.size} frames")
    print(f"{'method':<34}{'s':>8}{'ratio':>8}{'FCL queries':>13}")
    print(f"{'branch and bound (used)':<34}{t_bb:>8.3f}{1.0:>8.2f}{result.frames.size:>13}")
    print(f"{'every frame (scaled from %d)' % probe.size:<34}{t_all:>8.3f}"
          f"{t_all / t_bb:>8.1f}{frames.size:>13}")
    print(f"minimum: branch and bound {result.min_distance_m * 1e3:.1f} mm at frame "
          f"{result.min_frame}; sampled frames never lower: {probe_min >= result.min_distance_m}")


if __name__ == "__main__":
    main()
