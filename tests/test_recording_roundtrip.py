"""Record a real two-robot run to .rrd, read it back headless, check what it shows."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from robots.errors import InputFileError
from sim.cli import main
from sim.recording import read_joint_values, record_run, review_recording
from sim.recording.demo import JOINT_NAMES, write_demo_run
from sim.recording.review import load_recording


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A small real run: two UR10 on rails, FCL collision matrix, dp schedule."""
    return write_demo_run(tmp_path_factory.mktemp("runs") / "demo", n_steps=(40, 36))


@pytest.fixture(scope="module")
def recordings(run_dir):
    """Both recordings of the run (scheduled, unscheduled)."""
    return {mode: record_run(run_dir, mode=mode) for mode in ("scheduled", "unscheduled")}


def _schedule(run_dir):
    return json.loads((run_dir / "schedule.json").read_text())


def test_frame_count_is_makespan_plus_one(run_dir, recordings):
    """One frame per executed state: makespan + 1 frames spanning makespan * dt_s seconds."""
    schedule = _schedule(run_dir)
    summary = review_recording(recordings["scheduled"])
    assert summary["frames"] == schedule["makespan_steps"] + 1 == len(schedule["path"])
    assert summary["duration_s"] == pytest.approx(schedule["makespan_steps"] * 0.004)
    assert summary["makespan_steps"] == schedule["makespan_steps"]
    assert summary["sequential_steps"] == schedule["sequential_steps"]
    unscheduled = review_recording(recordings["unscheduled"])
    assert unscheduled["frames"] == max(unscheduled["step_counts"]) == 40


def test_joint_values_equal_the_time_warped_program(run_dir, recordings):
    """Joint scalars and the URDF joint transforms read back equal q[path[f, k]]."""
    path = np.array(_schedule(run_dir)["path"])
    q_read = read_joint_values(recordings["scheduled"])
    for k in range(2):
        q = np.load(run_dir / "programs" / f"robot{k}.npz")["q"]
        np.testing.assert_array_equal(q_read[f"robot{k}"], q[path[:, k]])
    # The transform that drives robot 1's shoulder pan joint (about z) in the 3D view.
    from rerun.chunk import RrdReader

    store = RrdReader(recordings["scheduled"]).stream().collect()
    q1 = np.load(run_dir / "programs" / "robot1.npz")["q"][path[:, 1]]
    seen = 0
    for chunk in store.stream():
        if chunk.entity_path != "/robot1/joints/shoulder_pan_joint":
            continue
        batch = chunk.to_record_batch()
        frames = np.asarray(batch.column("frame").to_pylist())
        quats = np.array([row[0] for row in batch.column("Transform3D:quaternion").to_pylist()])
        for f in (0, 10, 20, len(path) - 1):
            if f in frames:
                x, y, z, w = quats[list(frames).index(f)]
                angle = 2 * np.arctan2(z, w)
                assert np.angle(np.exp(1j * (angle - q1[f, 1]))) == pytest.approx(0, abs=1e-5)
                assert abs(x) < 1e-6 and abs(y) < 1e-6
                seen += 1
    assert seen == 4


def test_scheduled_is_clear_and_unscheduled_violates(recordings):
    """The schedule keeps the clearance; running both robots at once breaks it (exit 4)."""
    scheduled = review_recording(recordings["scheduled"])
    unscheduled = review_recording(recordings["unscheduled"])
    assert scheduled["violations"] == []
    assert scheduled["min_clearance_m"]["0_1"]["distance_m"] >= scheduled["clearance_m"]
    assert unscheduled["violations"] and unscheduled["violations"][0]["frames_in_collision"] > 0
    assert unscheduled["min_clearance_m"]["0_1"]["distance_m"] < unscheduled["clearance_m"]
    assert main(["review", str(recordings["scheduled"])]) == 0
    assert main(["review", str(recordings["unscheduled"]), "--json"]) == 4
    assert sum(scheduled["waits_steps"].values()) > 0
    assert sum(unscheduled["waits_steps"].values()) == 0


def test_min_clearance_equals_fcl_at_every_frame(run_dir, recordings):
    """The recorded minimum distance equals brute-force FCL over every executed frame."""
    from robots import fk_chain_links, read_chain_model
    from robots.collision import PosedBodies

    path = np.array(_schedule(run_dir)["path"])
    bodies, poses = [], []
    for k in range(2):
        model = read_chain_model(run_dir / "robots" / f"robot{k}.urdf", tcp_link=None)
        assert model.joint_names == JOINT_NAMES
        q = np.load(run_dir / "programs" / f"robot{k}.npz")["q"][path[:, k]]
        bodies.append(PosedBodies(model.collision_links))
        poses.append(fk_chain_links(model.chain, q))
    brute = []
    for f in range(len(path)):
        bodies[0].place(poses[0][f])
        bodies[1].place(poses[1][f])
        brute.append(bodies[0].min_distance(bodies[1]))
    brute = np.array(brute)
    summary = review_recording(recordings["scheduled"])["min_clearance_m"]["0_1"]
    assert summary["distance_m"] == pytest.approx(brute.min(), abs=max(1e-3, 0.02 * brute.min()))
    assert brute[summary["frame"]] == pytest.approx(summary["distance_m"], abs=1e-9)
    # every value in the series is a real FCL distance at its frame
    frames, values = load_recording(recordings["scheduled"]).series["/clearance/pair_0_1"]
    np.testing.assert_allclose(values, brute[frames], atol=1e-9)


def test_clearance_bounds_are_certified_and_the_first_crossing_exact(run_dir):
    """pair_clearance against FCL at every frame: its box bound and per-frame lower bound
    never exceed the true distance, the minimum is exact to its tolerance, and with a
    clearance that the motion crosses the first frame below it is queried and every frame
    before it is certified above it."""
    from robots import fk_chain_links, read_chain_model
    from robots.collision import PosedBodies
    from sim.recording.clearance import box_bound, pair_clearance

    path = np.array(_schedule(run_dir)["path"])
    models = [read_chain_model(run_dir / "robots" / f"robot{k}.urdf", tcp_link=None)
              for k in range(2)]
    poses = [fk_chain_links(m.chain, np.load(run_dir / "programs" / f"robot{k}.npz")["q"]
                            [path[:, k]]) for k, m in enumerate(models)]
    bodies = [PosedBodies(m.collision_links) for m in models]
    brute = []
    for f in range(len(path)):
        bodies[0].place(poses[0][f])
        bodies[1].place(poses[1][f])
        brute.append(bodies[0].min_distance(bodies[1]))
    brute = np.array(brute)
    assert np.all(box_bound(bodies[0], poses[0], bodies[1], poses[1], chunk=7)
                  <= brute + 1e-9)
    clearance = float(np.median(brute))
    assert brute.min() < clearance < brute[0]
    result = pair_clearance(models[0].collision_links, poses[0], models[1].collision_links,
                            poses[1], clearance)
    assert np.all(result.lower_bound_m <= brute + 1e-9)
    assert result.min_distance_m == pytest.approx(brute.min(),
                                                  abs=max(1e-3, 0.02 * brute.min()))
    first = int(np.argmax(brute < clearance))
    assert first in set(result.frames.tolist())
    certified = (result.lower_bound_m[:first] >= clearance) | np.isin(np.arange(first),
                                                                      result.frames)
    assert certified.all()


def test_same_run_gives_the_same_content(run_dir, recordings, tmp_path):
    """Recording the same run twice gives the same content digest and recording id."""
    again = record_run(run_dir, tmp_path / "again.rrd")
    from rerun.chunk import RrdReader

    assert review_recording(again)["content_sha256"] == \
        review_recording(recordings["scheduled"])["content_sha256"]
    assert RrdReader(again).recordings()[0].recording_id == \
        RrdReader(recordings["scheduled"]).recordings()[0].recording_id


def test_truncated_or_foreign_file_is_a_clear_error(run_dir, recordings, tmp_path, capsys):
    """Truncated, empty, text and .npz files give an InputFileError naming the file (exit 2)."""
    data = recordings["scheduled"].read_bytes()
    cases = {
        "truncated.rrd": data[: len(data) // 2],
        "header_only.rrd": data[:100],
        "empty.rrd": b"",
        "text.rrd": b"hello, not a recording\n",
        "program.rrd": (run_dir / "programs" / "robot0.npz").read_bytes(),
    }
    for name, content in cases.items():
        bad = tmp_path / name
        bad.write_bytes(content)
        with pytest.raises(InputFileError, match=name):
            review_recording(bad)
        assert main(["review", str(bad)]) == 2
        assert name in capsys.readouterr().err
    with pytest.raises(InputFileError, match="not found"):
        review_recording(tmp_path / "missing.rrd")
    # a valid Rerun file that `sim record` did not write
    import rerun as rr

    foreign = tmp_path / "foreign.rrd"
    rec = rr.RecordingStream("someone_else", recording_id="foreign")
    rec.save(foreign)
    rec.log("points", rr.Points3D([[0.0, 0.0, 0.0]]), static=True)
    rec.flush()
    rec.disconnect()
    with pytest.raises(InputFileError, match="not one written by `sim record`"):
        review_recording(foreign)


def test_record_refuses_a_broken_run_directory(run_dir, tmp_path):
    """A schedule that does not reach the goal is named, not recorded."""
    broken = tmp_path / "broken"
    shutil.copytree(run_dir, broken)
    schedule = _schedule(broken)
    schedule["path"] = schedule["path"][:-1]
    schedule["makespan_steps"] -= 1
    (broken / "schedule.json").write_text(json.dumps(schedule))
    with pytest.raises(InputFileError, match="not at the goal"):
        record_run(broken, mode="scheduled")
    assert main(["record", str(broken)]) == 2
    # the unscheduled motion needs no schedule; the scheduled one says what is missing
    (broken / "schedule.json").unlink()
    assert record_run(broken, mode="unscheduled").is_file()
    with pytest.raises(InputFileError, match="schedule.json"):
        record_run(broken, mode="scheduled")


def test_three_robots_every_pair_and_wait_is_shown(tmp_path):
    """Three robots: one clearance series per pair, waits equal the schedule's stand-stills."""
    run3 = write_demo_run(tmp_path / "three", n_steps=(16, 14, 12))
    schedule = _schedule(run3)
    summary = review_recording(record_run(run3))
    assert summary["robots"] == ["robot0", "robot1", "robot2"]
    assert sorted(summary["min_clearance_m"]) == ["0_1", "0_2", "1_2"]
    assert summary["frames"] == schedule["makespan_steps"] + 1
    assert summary["violations"] == []
    path = np.array(schedule["path"])
    counts = np.array([16, 14, 12])
    stood = (np.diff(path, axis=0) == 0) & (path[:-1] < counts - 1)
    assert list(summary["waits_steps"].values()) == stood.sum(axis=0).tolist()
