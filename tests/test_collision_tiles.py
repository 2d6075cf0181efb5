"""Tiles, executors and checkpoints: the local pool and Ray give the serial bits, an
interrupted run resumes without losing finished tiles, bad checkpoints are refused."""

from __future__ import annotations

import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenes import demo_pair

from sim.collision import BetweenStepsWarning, CheckpointError, collision_matrix

warnings.filterwarnings("ignore", category=BetweenStepsWarning)


def _scene(n_a=64, n_b=48):
    arm_a, _, T_a, arm_b, _, T_b = demo_pair(n_a, n_b, distance_m=0.9, seed=3)
    return arm_a.collision_links, T_a, arm_b.collision_links, T_b


def test_local_pool_equals_serial():
    """The process pool (2 workers, 6 tiles) gives the same bits as one process."""
    scene = _scene()
    serial = collision_matrix(*scene, executor="serial", tile=24, progress=False)
    pooled = collision_matrix(*scene, executor="local", workers=2, tile=24, progress=False)
    assert serial.any()
    np.testing.assert_array_equal(pooled, serial)


def test_ray_equals_local_pool():
    """A real local Ray instance (actors holding the geometry) gives the same bits."""
    pytest.importorskip("ray")
    import ray

    scene = _scene(40, 40)
    serial = collision_matrix(*scene, executor="serial", tile=16, progress=False)
    on_ray = collision_matrix(*scene, executor="ray", workers=2, tile=16, progress=False)
    assert not ray.is_initialized()  # the private instance was shut down again
    np.testing.assert_array_equal(on_ray, serial)


_CHILD = """
import os, signal, sys, warnings
sys.path.insert(0, sys.argv[2])  # the tests folder, for the scene
warnings.simplefilter("ignore")
from sim.collision import checkpoint, collision_matrix
from scenes import demo_pair

checkpoint.FLUSH_TILES = 3  # a batch file every 3 finished tiles
flush = checkpoint.TileCheckpoint.flush
batches = []

def flush_then_die(self):
    # SIGKILL right after the second batch (6 tiles) is written: a hard kill at a known point
    flush(self)
    batches.append(1)
    if len(batches) == 2:
        os.kill(os.getpid(), signal.SIGKILL)

checkpoint.TileCheckpoint.flush = flush_then_die
arm_a, _, T_a, arm_b, _, T_b = demo_pair(96, 96, distance_m=0.9, seed=3)
collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b, method="brute",
                 executor="serial", tile=16, checkpoint_dir=sys.argv[1], progress=False)
"""


def _stored_tiles(ckpt: Path) -> list[int]:
    """Tile indices held by the batch files of a checkpoint folder."""
    out = []
    for path in sorted(ckpt.glob("batch_*.npz")):
        with np.load(path, allow_pickle=False) as data:
            out += data["place"][:, 0].tolist()
    return out


def test_resume_after_kill_keeps_finished_tiles(tmp_path):
    """Kill a run (SIGKILL) after two batches of tiles; the rerun reuses them, computes only
    the others and gives the same bits."""
    ckpt = tmp_path / "ckpt"
    child = subprocess.run([sys.executable, "-c", _CHILD, str(ckpt),
                            str(Path(__file__).resolve().parent)],
                           capture_output=True, text=True, timeout=600, check=False)
    assert child.returncode == -signal.SIGKILL, child.stderr
    finished = {p.name: p.read_bytes() for p in ckpt.glob("batch_*.npz")}
    assert len(finished) == 2 and _stored_tiles(ckpt) == list(range(6))
    scene = _scene(96, 96)
    resumed = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                               progress=False)
    for name, data in finished.items():  # no finished tile was lost or rewritten
        assert (ckpt / name).read_bytes() == data
    assert sorted(_stored_tiles(ckpt)) == list(range(36))  # each tile stored once
    fresh = collision_matrix(*scene, executor="serial", tile=16, progress=False)
    np.testing.assert_array_equal(resumed, fresh)


def test_pool_resume_gives_serial_bits(tmp_path, monkeypatch):
    """An interrupted pool run (an exception after some chunks) keeps the tiles finished so
    far; the resumed pool run computes only the others; both give the serial bits."""
    from sim.collision import checkpoint, executors

    monkeypatch.setattr(executors, "MAX_CHUNK_TILES", 2)
    scene = _scene(96, 96)
    serial = collision_matrix(*scene, executor="serial", tile=16, progress=False)
    ckpt = tmp_path / "ckpt"
    save, seen = checkpoint.TileCheckpoint.save, []

    def save_then_fail(self, tile, packed):
        save(self, tile, packed)
        seen.append(tile.index)
        if len(seen) == 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(checkpoint.TileCheckpoint, "save", save_then_fail)
    with pytest.raises(KeyboardInterrupt):
        collision_matrix(*scene, executor="local", workers=2, tile=16, checkpoint_dir=ckpt,
                         progress=False)
    assert sorted(_stored_tiles(ckpt)) == sorted(seen)  # flushed on the way out
    monkeypatch.setattr(checkpoint.TileCheckpoint, "save", save)
    resumed = collision_matrix(*scene, executor="local", workers=2, tile=16,
                               checkpoint_dir=ckpt, progress=False)
    assert sorted(_stored_tiles(ckpt)) == list(range(36))
    np.testing.assert_array_equal(resumed, serial)


def test_legacy_tile_files_are_reused(tmp_path):
    """Tiles of the first checkpoint layout (one ``tile_{index}.npz`` each) are still read."""
    import hashlib

    from robots.files import atomic_save_npz
    from sim.collision.tiles import tile_grid

    scene = _scene(32, 32)
    ckpt = tmp_path / "ckpt"
    ref = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                           progress=False)
    (batch,) = ckpt.glob("batch_*.npz")
    batch.unlink()
    digest = __import__("json").loads((ckpt / "header.json").read_text())["digest"]
    wrong = np.zeros(32, dtype=np.uint8)  # all free: a legacy tile is taken as it is
    atomic_save_npz(ckpt / "tile_000001.npz", {
        "bits": wrong, "place": np.asarray(tile_grid(32, 32, 16)[1], dtype=np.int64),
        "digest": np.frombuffer(bytes.fromhex(digest), dtype=np.uint8),
        "sha256": np.frombuffer(hashlib.sha256(wrong.tobytes()).digest(), dtype=np.uint8)})
    again = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                             progress=False)
    expect = ref.copy()
    expect[:16, 16:] = False
    np.testing.assert_array_equal(again, expect)
    assert sorted(_stored_tiles(ckpt)) == [0, 2, 3]


def test_bad_checkpoints_give_clear_errors(tmp_path):
    """A corrupt tile, a checkpoint of other inputs and another tile size are refused by name;
    restart=True recomputes."""
    scene = _scene(32, 32)
    ckpt = tmp_path / "ckpt"
    ref = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                           progress=False)
    (batch,) = ckpt.glob("batch_*.npz")
    good = batch.read_bytes()
    batch.write_bytes(good[:-20] + b"x" * 20)
    with pytest.raises(CheckpointError, match="batch_000000.npz"):
        collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                         progress=False)
    batch.write_bytes(good)
    with pytest.raises(CheckpointError, match="other inputs"):
        collision_matrix(*scene[:3], scene[3][::-1].copy(), executor="serial", tile=16,
                         checkpoint_dir=ckpt, progress=False)
    with pytest.raises(CheckpointError, match="tile size"):
        collision_matrix(*scene, executor="serial", tile=8, checkpoint_dir=ckpt,
                         progress=False)
    again = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                             progress=False, restart=True)
    np.testing.assert_array_equal(again, ref)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 3000), st.integers(1, 8))
def test_chunks_partition_the_dispatch_order(n, workers):
    """Chunks cover the shuffled tiles once each, in order, and shrink to single tiles."""
    from sim.collision.executors import MAX_CHUNK_TILES, dispatch_order, tile_chunks
    from sim.collision.tiles import Tile

    tiles = [Tile(k, k, k + 1, 0, 1) for k in range(n)]
    order = dispatch_order(tiles)
    assert sorted(order) == tiles and order == dispatch_order(tiles)
    chunks = list(tile_chunks(order, workers))
    assert [t for c in chunks for t in c] == order
    sizes = [len(c) for c in chunks]
    assert all(1 <= s <= MAX_CHUNK_TILES for s in sizes)
    assert sizes == sorted(sizes, reverse=True)
    assert not sizes or sizes[-1] == 1


def test_pool_chunks_equal_serial_on_many_tiles():
    """144 tiles of 8 steps on a 2-worker pool (shuffled, chunked) give the serial bits."""
    scene = _scene(96, 96)
    serial = collision_matrix(*scene, executor="serial", tile=8, progress=False)
    pooled = collision_matrix(*scene, executor="local", workers=2, tile=8, progress=False)
    assert serial.any() and not serial.all()
    np.testing.assert_array_equal(pooled, serial)
