"""The evaluator scores against dp: an always-optimal policy gets 100 % and 0 %; the shield."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from scheduler import cost_to_go_2d, source_random_matrix
from scheduler.rl.config import DDQNConfig
from scheduler.rl.evaluation import evaluate_policy, format_report
from scheduler.rl.policy import Policy


class _Oracle(nn.Module):
    """Q = 1 on the actions the exact cost-to-go calls optimal (reads the observation only)."""

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = np.zeros((len(obs), 3), dtype=np.float32)
        for b, o in enumerate(obs.numpy()):
            ctg = cost_to_go_2d(o[..., 0].astype(bool))
            i, j = np.argwhere(o[..., 1])[0]
            for a, (di, dj) in enumerate(((1, 0), (0, 1), (1, 1))):
                if i + di < 40 and j + dj < 40 and ctg[i + di, j + dj] == ctg[i, j] - 1:
                    out[b, a] = 1.0 + 0.1 * (a == 2)
        return torch.from_numpy(out)


class _AlwaysRight(nn.Module):
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tensor([[1.0, 0.0, 0.0]]).expand(len(obs), 3)


def test_optimal_policy_scores_100_percent_and_zero_gap():
    """A policy playing the dp's optimal actions: success 1.0, mean and max gap 0."""
    res = evaluate_policy(Policy(DDQNConfig(network="lean"), _Oracle()), episodes=40,
                          latency_episodes=2, table_5_1=True)
    assert res["success_rate"] == 1.0
    assert res["mean_gap"] == 0.0 and res["max_gap"] == 0.0
    t = res["table_5_1"]["ours"]
    assert t["accuracy"] == 1.0 and t["mean_steps"] == t["mean_optimal_steps"]
    assert t["mean_weighted_cost"] == pytest.approx(t["optimal_weighted_cost"])
    assert "Table 5.1" in format_report(res)


def test_bad_policy_fails_and_shield_rescues_it():
    """Always 'right' never reaches the goal; the shield makes every episode succeed."""
    policy = Policy(DDQNConfig(network="lean"), _AlwaysRight())
    mats = [source_random_matrix(np.random.default_rng(s)) for s in range(30)]
    res = evaluate_policy(policy, matrices=mats, latency_episodes=1, table_5_1=False)
    assert res["success_rate"] == 0.0 and np.isnan(res["mean_gap"])
    shielded = evaluate_policy(policy, matrices=mats, shield=True, latency_episodes=1,
                               table_5_1=False)
    assert shielded["success_rate"] == 1.0 and shielded["shield_interventions"] >= 30
    assert shielded["collisions"] == 0 and shielded["mean_gap"] > 0
