"""The shipped policies: manifest, checksums, schedules through policy_solve and the shield."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robots.files import sha256_file
from scheduler import cost_to_go_2d, reallike_matrix, source_random_matrix
from scheduler.rl.errors import RLConfigError
from scheduler.rl.policy import POLICY_DIR, default_policy_path, load_policy, policy_solve


def _valid(path: np.ndarray, m: np.ndarray) -> bool:
    steps = np.diff(path, axis=0)
    monotone = ((steps >= 0) & (steps <= 1)).all() and (steps.sum(axis=1) > 0).all()
    ends = path[0].tolist() == [0, 0] and path[-1].tolist() == [m.shape[0] - 1, m.shape[1] - 1]
    return bool(monotone and ends and not m[path[:, 0], path[:, 1]].any())


def test_manifest_matches_shipped_files():
    """Every shipped policy is listed with its sha256, seed, config and held-out metrics."""
    manifest = json.loads((POLICY_DIR / "manifest.json").read_text())
    assert set(manifest) == {"dqn", "dqn-local", "dqn-local-marks"}
    total = 0
    for algo, entry in manifest.items():
        path = default_policy_path(algo)
        assert path.name == entry["file"] and sha256_file(path) == entry["sha256"]
        assert isinstance(entry["seed"], int) and entry["train_wall_s"] > 0
        loaded = load_policy(path).config.to_dict()  # newer options take their defaults
        assert {k: loaded[k] for k in entry["config"]} == entry["config"]
        total += path.stat().st_size
    assert total < 20 * 2**20


def test_dqn_policy_solves_source_matrices():
    """`dqn` schedules held-out 40 x 40 matrices; the shielded schedules are always valid."""
    ok = 0
    for s in range(30):
        m = source_random_matrix(np.random.default_rng([99, s]))
        path, info = policy_solve(m, algo="dqn")
        ok += info["success"] and _valid(path, m)
        path, info = policy_solve(m, algo="dqn", shield=True)
        assert info["success"] and _valid(path, m)
        assert len(path) - 1 >= cost_to_go_2d(m)[0, 0]
    assert ok >= 28  # the floor is 99.5 % on 1000 matrices; see `sim evaluate dqn`
    with pytest.raises(RLConfigError, match="dqn-local"):
        policy_solve(np.zeros((50, 50), bool), algo="dqn")


def test_dqn_local_policy_solves_a_large_matrix():
    """`dqn-local` reads any size: a shielded 600 x 560 real-like matrix gives a valid path,
    with the shipped scan and with the egocentric marks policy (`dqn-local-marks`)."""
    m = reallike_matrix(np.random.default_rng(7), 600, 560)
    for marks in (False, True):
        where = default_policy_path("dqn-local-marks") if marks else None
        path, info = policy_solve(m, algo="dqn-local", shield=True, policy_path=where)
        assert info["success"] and _valid(path, m)
        assert info["steps"] <= 1.2 * cost_to_go_2d(m)[0, 0]
        assert info["policy"].endswith("dqn-local.pt" if marks else "dqn-scan.pt")


def test_shipped_policies_load_with_weights_only():
    """Both shipped files load with torch.load(weights_only=True) (no pickled code)."""
    import torch

    for algo in ("dqn", "dqn-local", "dqn-local-marks"):
        data = torch.load(default_policy_path(algo), weights_only=True, map_location="cpu")
        assert data["format"] == "fibresim-rl-policy" and data["state_dict"]


def test_dqn_on_heldout_families_small_sample():
    """`dqn` on 40 matrices of every held-out family, unshielded: the issue's success floor
    (>= 99 %, i.e. all 40) and its 1 % mean-gap floor (random-walk-7: 2 % on this small
    sample, 0.860 % on the 1000 of `sim evaluate dqn --families --episodes 1000`); with the
    shield as well."""
    from scheduler.rl.evaluation import FAMILY_FLOORS, evaluate_families

    policy = load_policy(default_policy_path("dqn"))
    plain = evaluate_families(policy, episodes=40, latency_episodes=1)
    shielded = evaluate_families(policy, episodes=40, shield=True, latency_episodes=1)
    gap_floor = {"random-walk-7": 0.02}
    for name, row in plain.items():
        assert row["success_rate"] >= FAMILY_FLOORS["success_rate"], name
        assert row["mean_gap"] <= gap_floor.get(name, FAMILY_FLOORS["mean_gap"]), name
        assert shielded[name]["success_rate"] >= FAMILY_FLOORS["success_rate"], name


def test_dqn_q_maps_are_equivariant_under_swapping_the_robots():
    """The shipped `dqn` reads a grid and its transpose and averages them: the Q-maps of the
    transposed grids are exactly the transposed maps with down and right swapped, and the
    schedules of a matrix and of its transpose mirror each other; one pass alone is not
    equivariant (the network is not symmetric by itself), so the test can fail."""
    from scheduler.rl.policy import TRANSPOSED_ACTIONS
    from scheduler.rl.rewards import pad_matrix

    policy = load_policy(default_policy_path("dqn"))
    mats = [source_random_matrix(np.random.default_rng([5, s])) for s in range(6)]
    grids = np.stack([pad_matrix(m, 40) for m in mats])
    grids_t = np.ascontiguousarray(np.swapaxes(grids, 1, 2))

    def mirrored(q):
        return np.swapaxes(q, 2, 3)[:, list(TRANSPOSED_ACTIONS)]

    assert np.array_equal(policy.q_maps(grids_t), mirrored(policy.q_maps(grids)))
    policy.symmetric = False
    one_pass, one_pass_t = policy.q_maps(grids), policy.q_maps(grids_t)
    assert not np.allclose(one_pass_t, mirrored(one_pass), atol=1e-3)
    policy.symmetric = True
    avg = 0.5 * (one_pass + mirrored(one_pass_t))
    np.testing.assert_allclose(policy.q_maps(grids), avg, rtol=0, atol=1e-6)
    for m in mats:
        path, info = policy_solve(m, algo="dqn")
        path_t, info_t = policy_solve(np.ascontiguousarray(m.T), algo="dqn")
        assert info["success"] == info_t["success"]
        assert np.array_equal(path_t, path[:, ::-1])
