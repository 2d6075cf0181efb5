"""Write a Rerun recording (``.rrd``) of a run's coordinated motion, off-screen.

No viewer, no network: the stream goes straight to a file (``RecordingStream.save``), written
to a temporary sibling and renamed, so a recording appears complete or not at all.

Timelines: ``frame`` (one per executed state, see :mod:`sim.recording.timewarp`) and
``time`` (``frame * dt_s`` seconds). Bulk data go through ``send_columns`` (one call per
entity for the whole run); meshes are logged once, statically.

Entity layout (what :mod:`sim.recording.review` reads back is marked *):

- ``/meta/run`` * static JSON (TextDocument): format, mode, robots, joint names, ``dt_s``,
  ``clearance_m``, step counts, frames, makespan, sequential, waits per robot, pairs.
- ``/meta/readme``: static markdown for people.
- ``/world/static/{name}``: rails, mould, part (Mesh3D); ``/world/courses``: ply courses.
- ``/robot{k}/...``: the URDF (``rr.urdf.UrdfTree``, entity prefix ``robot{k}``, frame
  prefix ``robot{k}/``, static transforms in ``/robot{k}/tf_static``, its root frame hung on
  the scene root by ``/robot{k}/tf_root``); ``/robot{k}/joints/{joint}``: its joint
  transforms per frame; ``/robot{k}/tcp``: the head, coloured by status;
  ``/world/fibre/robot{k}/course_{c}``: the fibre laid so far.
- ``/joints/robot{k}/{joint}`` * Scalars: the joint value per frame [rad | m].
- ``/progress/robot{k}`` Scalars: program step per frame; ``/progress/makespan``: fraction.
- ``/status/robot{k}`` TextLog: phase (idle, approach, layup, retract, transit), waiting,
  finished, logged where it changes.
- ``/clearance/pair_{a}_{b}`` * Scalars: FCL minimum distance [m] at the queried frames
  (:mod:`sim.recording.clearance`); ``/clearance/limit``: the run's clearance.
- ``/collision/pair_{a}_{b}/in_collision`` * Scalars 0/1 per frame: the collision matrix read
  along the executed states; ``.../matrix`` SegmentationImage (block-OR downsampled to at most
  1024 px a side), ``.../optimal``, ``.../sequential``, ``.../executed`` paths (LineStrips2D)
  and ``.../cursor`` (Points2D per frame).

Recording ids are derived from the run's seed and mode (not random); rerun's row ids still
embed the wall clock, so two recordings of the same run have the same content (see
``review_recording(...)["content_sha256"]``) but not the same bytes.
"""

from __future__ import annotations

import json
import os
import uuid
from pathlib import Path

import numpy as np

from jobs import PHASES
from robots.errors import ConfigError, InputFileError
from sim.rundir import RunInputs, load_run_inputs

from .timewarp import sequential_states, unscheduled_states, wait_mask, waits_per_robot

FORMAT = "fibresim-recording/1"
MODES = ("scheduled", "unscheduled")
MAX_IMAGE_PX = 1024
_MAX_FIBRE_POINTS = 64
FIBRE_FRAME_STRIDE = 25  # the fibre laid so far is logged every 25 frames (0.1 s at 4 ms)
# status codes beyond the phases
WAITING, FINISHED = len(PHASES), len(PHASES) + 1
STATUS_NAMES = (*PHASES, "waiting", "finished")
STATUS_COLORS = np.array([
    [150, 150, 150], [120, 180, 255], [40, 200, 80], [255, 170, 40], [60, 110, 230],
    [230, 40, 40], [90, 90, 90]], dtype=np.uint8)


def recording_id(seed: int, mode: str, name: str) -> str:
    """A fixed UUID for a run's recording (same run, same mode -> same id)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"fibresim:{name}:{seed}:{mode}"))


def executed_states(run: RunInputs, mode: str) -> np.ndarray:
    """``int64 (F, k)``: each robot's program step at every frame of the recording."""
    if mode == "scheduled":
        from sim.execution.run import load_executed_steps

        executed = load_executed_steps(run.run_dir, run.step_counts)
        if executed is not None:  # the timed, interlocked execution (sim.execution)
            return executed
        if run.schedule_path is None:
            raise InputFileError(f"{run.run_dir}: schedule.json is missing; record with "
                                 "--unscheduled or run `sim generate` again")
        return run.schedule_path
    if mode == "unscheduled":
        return unscheduled_states(run.step_counts)
    raise ConfigError(f"recording mode {mode!r} is not one of {MODES}")


def robot_status(run: RunInputs, states: np.ndarray) -> np.ndarray:
    """``int8 (F, k)``: status code per frame (phase code, WAITING or FINISHED)."""
    counts = np.asarray(run.step_counts)
    status = np.stack([p.phase[states[:, k]] for k, p in enumerate(run.programs)], axis=1)
    status = status.astype(np.int8)
    status[wait_mask(states, run.step_counts)] = WAITING
    done = states == counts[None, :] - 1
    if states.shape[0] > 1:  # finished = arrived at the last step in an earlier frame
        finished = np.zeros_like(done)
        finished[1:] = done[1:] & done[:-1]
        status[finished] = FINISHED
    return status


def _downsample_any(matrix: np.ndarray, max_px: int) -> tuple[np.ndarray, tuple[int, int]]:
    """Block-OR ``matrix`` so that no side exceeds ``max_px``; returns (image, factors)."""
    fa = max(1, -(-matrix.shape[0] // max_px))
    fb = max(1, -(-matrix.shape[1] // max_px))
    if fa == 1 and fb == 1:
        return matrix, (1, 1)
    # OR over row blocks, then over column blocks (a last block is the rest of the rows or
    # columns, as zero padding would give): one pass over the matrix, no padded copy
    rows = np.logical_or.reduceat(np.asarray(matrix, dtype=bool),
                                  np.arange(0, matrix.shape[0], fa), axis=0)
    return np.logical_or.reduceat(rows, np.arange(0, matrix.shape[1], fb), axis=1), (fa, fb)


def _layup_runs(phase: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous program-step ranges ``[start, stop)`` in the layup phase."""
    layup = np.concatenate([[False], phase == PHASES.index("layup"), [False]])
    edges = np.flatnonzero(np.diff(layup.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _log_static_scene(rec, rr, run: RunInputs) -> None:
    import trimesh

    colors = {"mould": [170, 170, 180], "part": [220, 190, 120]}
    for name, path in run.static_meshes:
        try:
            mesh = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many kinds on bad files
            raise InputFileError(f"{path}: cannot read static mesh ({exc})") from None
        color = next((c for key, c in colors.items() if key in name), [110, 110, 120])
        rec.log(f"world/static/{name}", rr.Mesh3D(
            vertex_positions=np.asarray(mesh.vertices, dtype=np.float32),
            triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
            vertex_normals=np.asarray(mesh.vertex_normals, dtype=np.float32),
            albedo_factor=color), static=True)
    if run.courses:
        rec.log("world/courses", rr.LineStrips3D(
            [c.astype(np.float32) for c in run.courses], radii=0.001,
            colors=[200, 200, 200]), static=True)


def _log_robots(rec, rr, run: RunInputs, states: np.ndarray, status: np.ndarray,
                indexes: list) -> None:
    n_frames = states.shape[0]
    frames = np.arange(n_frames)
    for k, (urdf_path, program) in enumerate(zip(run.urdf_paths, run.programs, strict=True)):
        tree = rr.urdf.UrdfTree.from_file_path(
            urdf_path, entity_path_prefix=f"robot{k}", frame_prefix=f"robot{k}/",
            static_transform_entity_path=f"robot{k}/tf_static")
        tree.log_urdf_to_recording(rec)
        root = tree.root_link().name
        # The URDF is placed in the world: hang its root frame on the scene's root.
        rec.log(f"robot{k}/tf_root", rr.Transform3D(
            parent_frame="tf#/", child_frame=f"robot{k}/{root}"), static=True)
        q = program.q[states[:, k]]  # (F, J), the time-warped program
        for j, joint_name in enumerate(program.joint_names):
            joint = tree.get_joint_by_name(joint_name)
            if joint is None:
                raise InputFileError(
                    f"{urdf_path}: has no joint {joint_name!r} named by "
                    f"programs/robot{k}.npz (its joints: {[jt.name for jt in tree.joints()]})")
            rec.send_columns(f"robot{k}/joints/{joint_name}", indexes=indexes,
                             columns=joint.compute_transform_columns(q[:, j], clamp=False))
            rec.send_columns(f"joints/robot{k}/{joint_name}", indexes=indexes,
                             columns=rr.Scalars.columns(scalars=q[:, j]))
        tcp = program.T_world_tcp[states[:, k], :3, 3].astype(np.float32)
        rec.send_columns(f"robot{k}/tcp", indexes=indexes, columns=rr.Points3D.columns(
            positions=tcp, colors=STATUS_COLORS[status[:, k]], radii=np.full(n_frames, 0.02)))
        rec.send_columns(f"progress/robot{k}", indexes=indexes,
                         columns=rr.Scalars.columns(scalars=states[:, k].astype(np.float64)))
        # Status text where it changes.
        change = np.flatnonzero(np.concatenate([[True], status[1:, k] != status[:-1, k]]))
        texts = [f"robot{k}: {STATUS_NAMES[status[f, k]]} (step {states[f, k]})"
                 for f in change]
        levels = ["WARN" if status[f, k] == WAITING else "INFO" for f in change]
        rec.send_columns(f"status/robot{k}", indexes=_index_columns(rr, frames[change], run),
                         columns=rr.TextLog.columns(text=texts, level=levels))
        _log_fibre(rec, rr, run, k, states[:, k])


def _log_fibre(rec, rr, run: RunInputs, k: int, steps: np.ndarray) -> None:
    """The fibre laid so far: per course, a strip that grows with each layup step."""
    tcp = run.programs[k].T_world_tcp[:, :3, 3].astype(np.float32)
    for c, (start, stop) in enumerate(_layup_runs(run.programs[k].phase)):
        # frames at which the robot first stands on each step of this course (after start)
        in_course = (steps > start) & (steps < stop)
        first = np.concatenate([[True], steps[1:] != steps[:-1]])
        frames = np.flatnonzero(in_course & first)
        if frames.size == 0:
            continue
        # one update every FIBRE_FRAME_STRIDE of them and the last (the whole course): the
        # viewer shows the same growing fibre, a 40 000-step run logs 25x fewer strips
        frames = np.unique(np.append(frames[::FIBRE_FRAME_STRIDE], frames[-1]))
        stride = max(1, -(-(stop - start) // _MAX_FIBRE_POINTS))
        strips = []
        for f in frames:
            idx = np.arange(start, steps[f] + 1, stride)
            if idx[-1] != steps[f]:
                idx = np.append(idx, steps[f])
            strips.append(tcp[idx])
        rec.send_columns(
            f"world/fibre/robot{k}/course_{c}", indexes=_index_columns(rr, frames, run),
            columns=rr.LineStrips3D.columns(strips=strips, radii=np.full(len(strips), 0.004),
                                            colors=np.tile(STATUS_COLORS[2], (len(strips), 1)))
            .partition(np.ones(len(strips), dtype=np.int64)))


def _index_columns(rr, frames: np.ndarray, run: RunInputs) -> list:
    frames = np.asarray(frames, dtype=np.int64)
    return [rr.TimeColumn("frame", sequence=frames),
            rr.TimeColumn("time", duration=frames * run.dt_s)]


def _log_collision(rec, rr, run: RunInputs, states: np.ndarray, mode: str,
                   indexes: list) -> dict[str, int]:
    """Matrices, paths and cursors; returns frames in collision per pair (matrix verdict)."""
    rec.log("collision", rr.AnnotationContext([
        rr.AnnotationInfo(id=0, label="free", color=(25, 25, 30)),
        rr.AnnotationInfo(id=1, label="collision", color=(200, 60, 60))]), static=True)
    sequential = sequential_states(run.step_counts)
    in_collision = {}
    for (a, b), matrix in run.pair_matrices.items():
        base = f"collision/pair_{a}_{b}"
        image, (fa, fb) = _downsample_any(matrix, MAX_IMAGE_PX)
        rec.log(f"{base}/matrix", rr.SegmentationImage(image.astype(np.uint8)), static=True)

        def pixels(s, fa=fa, fb=fb, a=a, b=b):
            return np.stack([(s[:, b] + 0.5) / fb, (s[:, a] + 0.5) / fa], axis=1)\
                .astype(np.float32)

        paths = {"sequential": (sequential, (120, 120, 255))}
        if run.schedule_path is not None:
            paths["optimal"] = (run.schedule_path, (60, 230, 90))
        if mode == "unscheduled":
            paths["executed"] = (states, (255, 200, 40))
        for label, (s, color) in paths.items():
            rec.log(f"{base}/{label}", rr.LineStrips2D([pixels(s)], colors=[color],
                                                       labels=[label]), static=True)
        rec.send_columns(f"{base}/cursor", indexes=indexes, columns=rr.Points2D.columns(
            positions=pixels(states), radii=np.full(states.shape[0], -6.0),
            colors=np.tile(np.array([255, 255, 255], dtype=np.uint8), (states.shape[0], 1))))
        hits = matrix[states[:, a], states[:, b]]
        in_collision[f"{a}_{b}"] = int(hits.sum())
        rec.send_columns(f"{base}/in_collision", indexes=indexes,
                         columns=rr.Scalars.columns(scalars=hits.astype(np.float64)))
    return in_collision


def _log_clearance(rec, rr, run: RunInputs, states: np.ndarray) -> dict[str, dict]:
    from robots import fk_chain_links, program_columns, read_chain_model

    from .clearance import pair_clearance

    models = [read_chain_model(p, tcp_link=None) for p in run.urdf_paths]
    poses = [fk_chain_links(m.chain, p.q[states[:, k]][:, program_columns(
                 m.joint_names, p.joint_names, str(m.urdf_path))])
             for k, (m, p) in enumerate(zip(models, run.programs, strict=True))]
    results = {}
    for a, b in run.pair_matrices:
        result = pair_clearance(models[a].collision_links, poses[a], models[b].collision_links,
                                poses[b], run.clearance_m)
        rec.send_columns(f"clearance/pair_{a}_{b}", indexes=_index_columns(rr, result.frames,
                                                                              run),
                         columns=rr.Scalars.columns(scalars=result.distance_m))
        results[f"{a}_{b}"] = {"min_distance_m": result.min_distance_m,
                               "min_frame": result.min_frame,
                               "queried_frames": int(result.frames.size)}
    ends = np.array([0, states.shape[0] - 1])
    rec.send_columns("clearance/limit", indexes=_index_columns(rr, ends, run),
                     columns=rr.Scalars.columns(scalars=np.full(2, run.clearance_m)))
    return results


def _blueprint(rrb, run: RunInputs):
    pair_views = [rrb.Spatial2DView(origin=f"/collision/pair_{a}_{b}",
                                    name=f"pair {a}-{b} (rows robot{a}, columns robot{b})")
                  for a, b in run.pair_matrices]
    return rrb.Blueprint(rrb.Horizontal(
        rrb.Spatial3DView(origin="/", name="cell", contents=[
            "/world/**", *(f"/robot{k}/**" for k in range(len(run.programs)))]),
        rrb.Vertical(
            rrb.Tabs(*pair_views, name="collision matrices"),
            rrb.TimeSeriesView(origin="/clearance", name="minimum distance [m]"),
            rrb.TextLogView(origin="/status", name="status"),
        ), column_shares=[3, 2]))


def record_run(run_dir: str | Path, out_path: str | Path | None = None,
               mode: str = "scheduled") -> Path:
    """Record a run directory's motion to ``out_path`` (default
    ``RUN_DIR/recordings/{mode}.rrd``); returns the path written.

    ``mode="scheduled"``: robots follow the schedule (``schedule.json``); one frame per state,
    ``makespan_steps + 1`` frames. ``mode="unscheduled"``: all robots start together and never
    wait (``max(n_k)`` frames), showing the collisions the schedule avoids.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    if mode not in MODES:
        raise ConfigError(f"recording mode {mode!r} is not one of {MODES}")
    run = load_run_inputs(run_dir, need_schedule=(mode == "scheduled"))
    states = executed_states(run, mode)
    out = Path(out_path) if out_path is not None else \
        Path(run_dir) / "recordings" / f"{mode}.rrd"
    if out.suffix != ".rrd":
        raise ConfigError(f"{out}: a recording file must end in .rrd")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp")

    status = robot_status(run, states)
    frames = np.arange(states.shape[0])
    indexes = _index_columns(rr, frames, run)
    rec = rr.RecordingStream("fibresim", recording_id=recording_id(run.seed, mode, run.name),
                             send_properties=False, batcher_config=rr.ChunkBatcherConfig.NEVER())
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    try:
        rec.save(tmp, default_blueprint=_blueprint(rrb, run))
        rec.send_recording_name(f"{run.name} ({mode})")
        _log_static_scene(rec, rr, run)
        _log_robots(rec, rr, run, states, status, indexes)
        in_collision = _log_collision(rec, rr, run, states, mode, indexes)
        clearance = _log_clearance(rec, rr, run, states)
        makespan = states.shape[0] - 1
        rec.send_columns("progress/makespan", indexes=indexes, columns=rr.Scalars.columns(
            scalars=frames / max(makespan, 1)))
        meta = {
            "format": FORMAT, "mode": mode, "run": run.name, "seed": run.seed,
            "robots": [f"robot{k}" for k in range(len(run.programs))],
            "joint_names": [list(p.joint_names) for p in run.programs],
            "dt_s": run.dt_s, "clearance_m": run.clearance_m,
            "step_counts": list(run.step_counts), "frames": int(states.shape[0]),
            "executed_steps": makespan,
            "makespan_steps": run.makespan_steps, "sequential_steps": run.sequential_steps,
            "waits_steps": waits_per_robot(states, run.step_counts).tolist(),
            "pairs": [f"{a}_{b}" for a, b in run.pair_matrices],
            "frames_in_collision": in_collision, "clearance": clearance,
        }
        from sim.execution.run import executable_meta

        meta.update(executable_meta(run.run_dir))
        rec.log("meta/run", rr.TextDocument(json.dumps(meta, sort_keys=True)), static=True)
        rec.log("meta/readme", rr.TextDocument(_readme(meta), media_type="text/markdown"),
                static=True)
        rec.flush()
        rec.disconnect()
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, out)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return out


def _readme(meta: dict) -> str:
    lines = [f"# {meta['run']}: {meta['mode']} motion", "",
             f"{len(meta['robots'])} robots, {meta['frames']} frames of {meta['dt_s'] * 1e3:g} "
             f"ms, clearance {meta['clearance_m'] * 1e3:g} mm.", ""]
    if meta["makespan_steps"] is not None:
        lines.append(f"Makespan {meta['makespan_steps']} steps vs sequential "
                     f"{meta['sequential_steps']} steps.")
    for pair, c in meta["clearance"].items():
        lines.append(f"- pair {pair}: minimum distance {c['min_distance_m'] * 1e3:.1f} mm at "
                     f"frame {c['min_frame']}")
    return "\n".join(lines) + "\n"
