"""`dqn-scan` (the whole-matrix `dqn-local` of before): the scan network read on whole
matrices: equality with the padded pass, the issue's floors on a small sample of true
geometry matrices, and a harness that can fail."""

from __future__ import annotations

import numpy as np
import torch

from scheduler import cost_to_go_2d, reallike_matrix
from scheduler.rl.families import geometry_large_matrices, heldout_family
from scheduler.rl.networks import ScanQNet
from scheduler.rl.policy import load_shipped_policy, policy_solve
from scheduler.rl.rewards import pad_matrix
from scheduler.rl.scan_walk import run_scan_episodes, scan_value_map


def _valid(path: np.ndarray, m: np.ndarray) -> bool:
    steps = np.diff(path, axis=0)
    monotone = ((steps >= 0) & (steps <= 1)).all() and (steps.sum(axis=1) > 0).all()
    ends = path[0].tolist() == [0, 0] and path[-1].tolist() == [m.shape[0] - 1, m.shape[1] - 1]
    return bool(monotone and ends and not m[path[:, 0], path[:, 1]].any())


def test_scan_values_equal_the_padded_q_map():
    """On 30-40 matrices the rectangular scan gives the padded 40 x 40 pass's Q-values."""
    net = load_shipped_policy("dqn").net
    bias = net.move_bias.detach().numpy()[:, None, None]
    for m in heldout_family("random-walk-7").matrices(4) + heldout_family(
            "detour-walls").matrices(2):
        n1, n2 = m.shape
        v = scan_value_map(net, m)
        with torch.no_grad():
            q = net.q_map(torch.from_numpy(pad_matrix(m, 40)[None]))[0].numpy()
        mine = np.stack([v[1:, :-1], v[:-1, 1:], v[1:, 1:]]) + bias
        np.testing.assert_allclose(q[:, 40 - n1:, 40 - n2:], mine, atol=1e-5)


def test_dqn_local_meets_the_floors_on_geometry_matrices_small_sample():
    """`dqn-scan` (no solver information, no shield) on 3 held-out true geometry matrices of
    1000-1300 steps: every one solved, mean gap within the 5 % floor (40 of 40 and 0.19 % on
    `sim evaluate dqn-scan --geometry`)."""
    policy = load_shipped_policy("dqn-scan")
    assert policy.any_size and policy.is_local
    mats = geometry_large_matrices(3, sizes=(1000, 1300))
    eps = run_scan_episodes(policy, mats)
    gaps = []
    for m, ep in zip(mats, eps, strict=True):
        assert ep.success and _valid(ep.path, m) and ep.interventions == 0
        gaps.append(ep.steps / cost_to_go_2d(m)[0, 0] - 1)
    assert np.mean(gaps) <= 0.05


def test_dqn_local_through_policy_solve():
    """`policy_solve(m, "dqn-scan")` reads a 600 x 560 real-like matrix unshielded."""
    m = reallike_matrix(np.random.default_rng(7), 600, 560)
    path, info = policy_solve(m, algo="dqn-scan")
    assert info["success"] and _valid(path, m) and info["shield_interventions"] == 0
    assert info["steps"] <= 1.05 * cost_to_go_2d(m)[0, 0]


def test_untrained_scan_fails_so_the_harness_can_fail():
    """A scan network with random weights fails most real-like matrices (the score is real)."""
    torch.manual_seed(0)
    net = ScanQNet(40).eval()

    class Untrained:
        any_size = True
        is_local = True

    Untrained.net = net
    mats = [reallike_matrix(np.random.default_rng([3, k]), 200, 190, collision_fraction=0.4)
            for k in range(8)]
    eps = run_scan_episodes(Untrained(), mats)
    assert sum(e.success for e in eps) <= 2
    # and the shield rescues it: every shielded episode ends at the goal
    assert all(e.success for e in run_scan_episodes(Untrained(), mats, shield=True))
