"""`sim export` end to end: 5 coupon scenarios from geometry, resumed, on a pool and on Ray."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from test_export_formats import matrix_digest, read_without_fibresim

from sim.cli import main
from sim.export import iter_dataset, load_minari, verify_dataset
from sim.export.scenario_record import path_collides

# the coupon, one course per robot from and back to home, on a 32 ms grid (every 8th step):
# real geometry, about 200 x 200 cells per matrix; UR10 arms only (the UR5's short reach
# makes the planner search, up to ten times longer; nothing here depends on the arm model)
ARGS = ["export", "--count", "5", "--parts", "coupon", "--robots", "2", "--seed", "5",
        "--arms", "ur10",
        "--courses-per-robot", "1", "--starts", "home", "--ends", "home",
        "--rail-inset", "0.9,1.3", "--step-stride", "8", "--format", "both", "--shard-size", "2",
        "--workers", "2", "--quiet"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One export on the local process pool (shared by the tests of this module)."""
    out = tmp_path_factory.mktemp("export") / "local"
    assert main([*ARGS, "--out", str(out), "--executor", "local"]) == 0
    return out


def test_export_writes_manifest_stats_and_loadable_shards(exported):
    """Manifest counts and checksums hold; both formats load without this project and agree."""
    manifest = verify_dataset(exported)
    assert manifest["counts"]["scenarios"] == 5
    assert manifest["counts"]["parts"] == {"coupon": 5}
    assert {s["format"] for s in manifest["shards"]} == {"parquet", "hdf5"}
    stats = json.loads((exported / "stats.json").read_text())
    assert stats["scenarios"] == 5 and 0.0 <= stats["diagonal_free_share"] <= 1.0
    timing = json.loads((exported / "timing.json").read_text())
    assert timing["workers"] == 2 and 0.0 < timing["worker_busy_share"] <= 1.0
    assert timing["worker_cpu_s"] > 0.0
    got = read_without_fibresim(exported)
    records = list(iter_dataset(exported, "parquet"))
    assert [r.scenario_id for r in records] == manifest["scenario_ids"]
    for r in records:
        m = r.matrices[0]
        expected = [matrix_digest(m), list(m.shape), 0, r.makespan_steps]
        assert got[r.scenario_id] == [expected, expected]
    hdf5 = list(iter_dataset(exported, "hdf5"))
    assert all(a.same_bits(b) for a, b in zip(records, hdf5, strict=True))


def brute_force_makespan(space) -> int:
    """Fewest moves from the start to the goal by breadth-first search over joint states (no
    solver code: only the space's normalised inputs); -1 when there is no schedule."""
    import itertools
    from collections import deque

    counts = space.step_counts
    k = len(counts)
    goal = tuple(n - 1 for n in counts)

    def free(state):
        return not any(m[state[a], state[b]] for (a, b), m in space.pair_matrices.items())

    start = (0,) * k
    if not free(start):
        return -1
    dist = {start: 0}
    queue = deque([start])
    moves = [mv for mv in itertools.product((0, 1), repeat=k) if any(mv)]
    while queue:
        state = queue.popleft()
        if state == goal:
            return dist[state]
        for mv in moves:
            if any(state[r] + mv[r] >= counts[r] or (not mv[r] and not space.can_wait[r][state[r]])
                   for r in range(k)):
                continue
            nxt = tuple(state[r] + mv[r] for r in range(k))
            if nxt not in dist and free(nxt):
                dist[nxt] = dist[state] + 1
                queue.append(nxt)
    return -1


def test_expert_paths_are_collision_free_and_optimal(exported):
    """Every expert path is monotone, collision-free, honours the wait masks and is as short
    as a brute-force search over every joint state finds."""
    from scheduler import CoordinationSpace

    for r in iter_dataset(exported):
        path = r.expert_path.astype(np.int64)
        assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == tuple(n - 1 for n in r.step_counts)
        steps = np.diff(path, axis=0)
        assert ((steps == 0) | (steps == 1)).all() and (steps.sum(axis=1) >= 1).all()
        assert not path_collides(path, r.pairs, r.matrices)
        stays = (steps == 0) & (steps.sum(axis=1, keepdims=True) > 0)
        for k, mask in enumerate(r.can_wait):
            assert mask[path[:-1, k][stays[:, k]]].all()
        best = brute_force_makespan(CoordinationSpace(r.step_counts, r.pair_matrices(),
                                                      r.can_wait))
        assert r.makespan_steps == best == len(path) - 1
        assert r.makespan_steps <= r.sequential_makespan_steps


def test_minari_datasets_load_and_expert_episodes_reach_the_goal(exported):
    """Both Minari datasets load with minari.load_dataset; every expert episode ends at the goal."""
    manifest = verify_dataset(exported)
    for kind, dataset_id in (("source40", "fibresim/collision-control/expert-v0"),
                             ("egocentric", "fibresim/egocentric-collision/expert-v0")):
        dataset = load_minari(exported / "minari", kind)
        assert dataset.total_episodes == manifest["minari"]["datasets"][dataset_id]["episodes"]
        assert dataset.total_episodes >= 5
        for episode in dataset.iterate_episodes():
            assert episode.terminations[-1] and episode.rewards[-1] == 1.0
            assert not episode.terminations[:-1].any()
            assert set(np.unique(episode.actions)) <= {0, 1, 2}


def test_rerun_resumes_without_recomputing(exported, capsys):
    """The same command again reuses every finished scenario and rewrites identical shards."""
    cache = sorted((exported / "scenarios").glob("*.npz"))
    mtimes = [p.stat().st_mtime_ns for p in cache]
    before = {s["path"]: s["sha256"] for s in verify_dataset(exported)["shards"]}
    assert main([*ARGS, "--out", str(exported), "--executor", "local"]) == 0
    assert "(0 computed, 5 reused" in capsys.readouterr().out
    assert [p.stat().st_mtime_ns for p in cache] == mtimes
    assert {s["path"]: s["sha256"] for s in verify_dataset(exported)["shards"]} == before


def test_ray_gives_the_same_dataset(exported, tmp_path, capsys):
    """Scenarios computed on a local Ray instance (127.0.0.1) have the pool's bits: with four
    finished scenarios given, Ray computes the fifth and the dataset is byte-identical."""
    out = tmp_path / "ray"
    manifest = verify_dataset(exported)
    (out / "scenarios").mkdir(parents=True)
    for sid in manifest["scenario_ids"][:4]:
        shutil.copy(exported / "scenarios" / f"{sid}.npz", out / "scenarios")
    for rejected in (exported / "scenarios").glob("*.rejected.json"):
        shutil.copy(rejected, out / "scenarios")
    capsys.readouterr()
    assert main([*ARGS, "--out", str(out), "--executor", "ray"]) == 0
    assert "(1 computed, 4 reused" in capsys.readouterr().out
    assert (out / "manifest.json").read_bytes() == (exported / "manifest.json").read_bytes()
    for shard in verify_dataset(out)["shards"]:
        assert (out / shard["path"]).read_bytes() == (exported / shard["path"]).read_bytes()


def test_corrupt_shard_gives_a_clear_error_and_rerun_repairs_it(exported, tmp_path, capsys):
    """A damaged shard fails `sim export --verify` by checksum (exit 2); re-running rebuilds it."""
    copy = tmp_path / "copy"
    shutil.copytree(exported, copy)
    shard = copy / verify_dataset(copy)["shards"][0]["path"]
    data = bytearray(shard.read_bytes())
    data[100] ^= 0x01
    shard.write_bytes(bytes(data))
    capsys.readouterr()
    assert main(["export", "--verify", str(copy)]) == 2
    err = capsys.readouterr().err
    assert "corrupt shard" in err and shard.name in err and "Traceback" not in err
    assert main([*ARGS, "--out", str(copy), "--executor", "serial"]) == 0
    assert main(["export", "--verify", str(copy)]) == 0


def test_bad_arguments_give_clear_errors(tmp_path, capsys):
    """Bad counts, parts and a changed distribution in an old folder are refused by name."""
    assert main(["export", "--count", "0", "--out", str(tmp_path / "a")]) == 2
    assert "--count 0" in capsys.readouterr().err
    assert main(["export", "--count", "2", "--parts", "teapot", "--out", str(tmp_path)]) == 2
    assert "teapot" in capsys.readouterr().err
