"""Dataset shards and manifest: round trips, same bytes, checksums, reading without fibresim."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from scheduler import reallike_matrix
from sim.export import formats
from sim.export.errors import CorruptShardError, DatasetFileError
from sim.export.scenario_record import (
    load_scenario_record,
    make_scenario_record,
    path_collides,
    save_scenario_record,
    scenario_record_from_npz_bytes,
    scenario_record_to_npz_bytes,
)


def _records(n: int = 3, seed: int = 0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        n0, n1 = int(rng.integers(40, 90)), int(rng.integers(40, 90))
        m = reallike_matrix(rng, n0, n1)
        wait0 = np.ones(n0, dtype=bool)
        wait0[5:9] = False  # robot 0 may not pause at steps 5-8 (as during a layup)
        out.append(make_scenario_record(f"{i:064x}", i, {"part": "coupon", "i": i}, (n0, n1),
                               {(0, 1): m}, (wait0, np.ones(n1, dtype=bool))))
    return out


def _write(tmp_path, records, fmt: str):
    info = formats.write_shard(records, tmp_path, 0, fmt)
    manifest = {"format": formats.FORMAT_NAME, "format_version": formats.FORMAT_VERSION,
                "formats": [fmt], "shards": [info.to_json()],
                "counts": {"scenarios": len(records)}}
    formats.write_manifest(tmp_path, manifest)
    return info


@pytest.mark.parametrize("fmt", formats.FORMATS)
def test_shard_round_trip_and_same_bytes(tmp_path, fmt):
    """A shard reads back bit-identical records, and the same records give the same bytes."""
    records = _records()
    info = _write(tmp_path, records, fmt)
    back = formats.read_shard(tmp_path / info.path)
    assert len(back) == len(records)
    assert all(a.same_bits(b) for a, b in zip(records, back, strict=True))
    again = formats.parquet_bytes(records) if fmt == "parquet" else formats.hdf5_bytes(records)
    assert again == (tmp_path / info.path).read_bytes()
    assert [r.scenario_id for r in formats.iter_dataset(tmp_path)] == list(info.scenario_ids)


def test_record_cache_file_round_trip(tmp_path):
    """The per-scenario cache file and its bytes form rebuild the same record."""
    record = _records(1)[0]
    path = save_scenario_record(record, tmp_path / "r.npz")
    assert load_scenario_record(path).same_bits(record)
    assert scenario_record_from_npz_bytes(scenario_record_to_npz_bytes(record)).same_bits(record)
    assert path.read_bytes() == scenario_record_to_npz_bytes(record)


def test_expert_paths_are_feasible_and_baselines_consistent():
    """Expert paths are monotone, collision-free, start/end at the corners; baselines agree."""
    for r in _records(4, seed=3):
        path = r.expert_path.astype(np.int64)
        assert tuple(path[0]) == (0, 0)
        assert tuple(path[-1]) == tuple(n - 1 for n in r.step_counts)
        steps = np.diff(path, axis=0)
        assert ((steps == 0) | (steps == 1)).all() and (steps.sum(axis=1) >= 1).all()
        assert not path_collides(path, r.pairs, r.matrices)
        stays = (steps == 0) & (steps.sum(axis=1, keepdims=True) > 0)
        for k, mask in enumerate(r.can_wait):
            assert mask[path[:-1, k][stays[:, k]]].all()
        assert r.makespan_steps == len(path) - 1
        assert r.sequential_makespan_steps == sum(r.step_counts) - 2
        assert max(r.step_counts) - 1 <= r.makespan_steps <= r.sequential_makespan_steps or \
            not r.sequential_free


@pytest.mark.parametrize("fmt", formats.FORMATS)
def test_corrupt_shard_is_detected_by_checksum(tmp_path, fmt):
    """Flipping one byte of a shard makes verification fail, naming the shard."""
    info = _write(tmp_path, _records(2), fmt)
    formats.verify_dataset(tmp_path)
    path = tmp_path / info.path
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptShardError, match=r"shard-00000.*corrupt shard: sha256"):
        formats.verify_dataset(tmp_path)
    with pytest.raises(CorruptShardError):
        list(formats.iter_dataset(tmp_path))
    path.unlink()
    with pytest.raises(CorruptShardError, match="missing"):
        formats.verify_dataset(tmp_path)


def test_bad_manifest_and_paths_are_refused(tmp_path):
    """A missing or foreign manifest and shard paths escaping the folder give clear errors."""
    with pytest.raises(DatasetFileError, match="no dataset manifest"):
        formats.load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(DatasetFileError, match="not a fibresim-scenarios manifest"):
        formats.load_manifest(tmp_path)
    _write(tmp_path, _records(1), "parquet")
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    manifest["shards"][0]["path"] = "../../etc/passwd"
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(DatasetFileError, match="escapes"):
        formats.verify_dataset(tmp_path)


READER = textwrap.dedent("""
    import hashlib, json, sys
    import numpy as np, pandas as pd, pyarrow.parquet as pq, h5py
    def bits(m):
        return hashlib.sha256(np.ascontiguousarray(m, dtype=np.uint8).tobytes()).hexdigest()
    root = sys.argv[1]
    manifest = json.load(open(f"{root}/manifest.json"))
    out = {}
    for shard in manifest["shards"]:
        path = f"{root}/{shard['path']}"
        if shard["format"] == "parquet":
            df = pd.read_parquet(path)
            for row in df.itertuples():
                a = np.frombuffer(row.matrix_packed[0], dtype=np.uint8)
                n = int(row.matrix_rows[0]) * int(row.matrix_cols[0])
                m = np.unpackbits(a, count=n).reshape(row.matrix_rows[0], row.matrix_cols[0])
                path_ = np.asarray(row.expert_path).reshape(-1, row.n_robots)
                out.setdefault(row.scenario_id, []).append(
                    [bits(m), list(m.shape), int(m[path_[:, 0], path_[:, 1]].sum()),
                     int(row.makespan_steps)])
        else:
            with h5py.File(path, "r") as f:
                for sid in f["scenario_ids"][()]:
                    g = f["scenarios"][sid.decode()]
                    m = g["collision_0_1"][()]
                    p = g["expert_path"][()]
                    out.setdefault(sid.decode(), []).append(
                        [bits(m), list(m.shape), int(m[p[:, 0], p[:, 1]].sum()),
                         int(g.attrs["makespan_steps"])])
    assert "sim" not in sys.modules and "scheduler" not in sys.modules
    print(json.dumps(out))
""")


def matrix_digest(m: np.ndarray) -> str:
    """sha256 of a bool matrix's bits, one byte per cell (what the plain reader prints)."""
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(m, dtype=np.uint8).tobytes()).hexdigest()


def read_without_fibresim(root) -> dict:
    """Run the README-style reader in an isolated interpreter that cannot import fibresim."""
    proc = subprocess.run([sys.executable, "-I", "-c", READER, str(root)], cwd=str(root),
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_shards_load_without_fibresim(tmp_path):
    """Parquet and HDF5 shards load with pandas/pyarrow and h5py alone and agree."""
    records = _records(2)
    p = formats.write_shard(records, tmp_path, 0, "parquet")
    h = formats.write_shard(records, tmp_path, 0, "hdf5")
    formats.write_manifest(tmp_path, {"format": formats.FORMAT_NAME, "format_version": 1,
                                      "formats": ["parquet", "hdf5"],
                                      "shards": [p.to_json(), h.to_json()]})
    got = read_without_fibresim(tmp_path)
    for r in records:
        m = r.matrices[0]
        expected = [matrix_digest(m), list(m.shape), 0, r.makespan_steps]
        assert got[r.scenario_id] == [expected, expected]


def test_batched_expert_episodes_equal_stepped_ones():
    """The egocentric expert episode built from one batched view equals stepping the env."""
    from scheduler import reallike_matrix
    from scheduler.rl import EgocentricCollisionEnv
    from sim.export.minari_export import optimal_actions, play_episode

    rng = np.random.default_rng(3)
    for _ in range(3):
        m = reallike_matrix(rng, int(rng.integers(80, 300)), int(rng.integers(80, 300)))
        actions = optimal_actions(m)
        if actions is None:
            continue
        env = EgocentricCollisionEnv()
        buf = play_episode(env, m, actions, {"window": [0, 0, *m.shape]}, 7)
        obs, info = env.reset(seed=7, options={"matrix": m})
        stepped = [(obs, 0.0, False, False, info)]
        for a in actions:
            stepped.append(env.step(int(a)))
        for key in ("window", "goal"):
            want = np.stack([s[0][key] for s in stepped])
            assert buf.observations[key].dtype == want.dtype
            np.testing.assert_array_equal(buf.observations[key], want)
        assert buf.rewards == [s[1] for s in stepped[1:]]
        assert buf.terminations == [s[2] for s in stepped[1:]]
        assert buf.truncations == [s[3] for s in stepped[1:]]
        np.testing.assert_array_equal(buf.infos["position"],
                                      np.array([s[4]["position"] for s in stepped]))


def test_shard_episodes_from_scenario_files_equal_computing_them(tmp_path):
    """A shard's episode files are byte-identical whether its scenarios' episodes come from
    the files their tasks wrote or are computed in the shard task; a damaged file and one of
    another seed are computed again, not trusted."""
    from sim.export.minari_export import (
        MINARI_KINDS,
        scenario_episodes_path,
        shard_episodes_path,
        write_scenario_episodes,
        write_shard_episodes,
    )

    records = _records(3, seed=2)
    alone = write_shard_episodes(records, tmp_path / "alone", 0, MINARI_KINDS, seed=4)
    cache = tmp_path / "cache"
    for r in records:
        write_scenario_episodes(r, cache, MINARI_KINDS, seed=4)
    damaged = scenario_episodes_path(cache, records[0].scenario_id, "egocentric")
    damaged.write_bytes(damaged.read_bytes()[:200])
    write_scenario_episodes(records[1], cache, ("source40",), seed=5)  # other crops
    cached = write_shard_episodes(records, tmp_path / "cached", 0, MINARI_KINDS, seed=4,
                                  scenario_folder=cache)
    assert cached == alone and all(v["episodes"] >= 3 for v in alone.values())
    for kind in MINARI_KINDS:
        assert shard_episodes_path(tmp_path / "cached", 0, kind).read_bytes() == \
            shard_episodes_path(tmp_path / "alone", 0, kind).read_bytes()
    write_shard_episodes(records, tmp_path / "other", 0, ("source40",), seed=5)
    assert shard_episodes_path(tmp_path / "other", 0, "source40").read_bytes() != \
        shard_episodes_path(tmp_path / "alone", 0, "source40").read_bytes()
