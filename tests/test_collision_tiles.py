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
from sim.collision import collision_matrix
from sim.collision.checkpoint import TileCheckpoint
from scenes import demo_pair

save = TileCheckpoint.save
saved = []

def save_then_die(self, tile, packed):
    # SIGKILL right after the third finished tile: a hard kill at a known point, no race
    save(self, tile, packed)
    saved.append(tile.index)
    if len(saved) == 3:
        os.kill(os.getpid(), signal.SIGKILL)

TileCheckpoint.save = save_then_die
arm_a, _, T_a, arm_b, _, T_b = demo_pair(96, 96, distance_m=0.9, seed=3)
collision_matrix(arm_a.collision_links, T_a, arm_b.collision_links, T_b, method="brute",
                 executor="serial", tile=16, checkpoint_dir=sys.argv[1], progress=False)
"""


def test_resume_after_kill_keeps_finished_tiles(tmp_path):
    """Kill a run (SIGKILL) after some tiles; the rerun reuses them and gives the same bits."""
    ckpt = tmp_path / "ckpt"
    child = subprocess.run([sys.executable, "-c", _CHILD, str(ckpt),
                            str(Path(__file__).resolve().parent)],
                           capture_output=True, text=True, timeout=600, check=False)
    assert child.returncode == -signal.SIGKILL, child.stderr
    finished = {p.name: p.read_bytes() for p in ckpt.glob("tile_*.npz")}
    assert len(finished) == 3
    scene = _scene(96, 96)
    resumed = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                               progress=False)
    for name, data in finished.items():  # no finished tile was lost or rewritten
        assert (ckpt / name).read_bytes() == data
    assert len(list(ckpt.glob("tile_*.npz"))) == 36
    fresh = collision_matrix(*scene, executor="serial", tile=16, progress=False)
    np.testing.assert_array_equal(resumed, fresh)


def test_bad_checkpoints_give_clear_errors(tmp_path):
    """A corrupt tile, a checkpoint of other inputs and another tile size are refused by name;
    restart=True recomputes."""
    scene = _scene(32, 32)
    ckpt = tmp_path / "ckpt"
    ref = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                           progress=False)
    tile = ckpt / "tile_000002.npz"
    tile.write_bytes(tile.read_bytes()[:-20] + b"x" * 20)
    with pytest.raises(CheckpointError, match="tile_000002.npz"):
        collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                         progress=False)
    with pytest.raises(CheckpointError, match="other inputs"):
        collision_matrix(*scene[:3], scene[3][::-1].copy(), executor="serial", tile=16,
                         checkpoint_dir=ckpt, progress=False)
    with pytest.raises(CheckpointError, match="tile size"):
        collision_matrix(*scene, executor="serial", tile=8, checkpoint_dir=ckpt,
                         progress=False)
    again = collision_matrix(*scene, executor="serial", tile=16, checkpoint_dir=ckpt,
                             progress=False, restart=True)
    np.testing.assert_array_equal(again, ref)
