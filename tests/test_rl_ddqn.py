"""Double DQN pieces: the target, the margin loss, target syncing, the replay buffer."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from scheduler.rl.config import DDQNConfig
from scheduler.rl.ddqn import DoubleDQN, margin_loss
from scheduler.rl.errors import RLConfigError
from scheduler.rl.networks import build_network, count_parameters
from scheduler.rl.replay import ReplayBuffer


class _Linear(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.fc = nn.Linear(4, 3)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(x)


def _batch(rng: np.random.Generator, n: int = 16) -> dict:
    return {
        "obs": rng.normal(size=(n, 4)).astype(np.float32),
        "next_obs": rng.normal(size=(n, 4)).astype(np.float32),
        "action": rng.integers(3, size=n),
        "reward": rng.normal(size=n).astype(np.float32),
        "done": (rng.random(n) < 0.3).astype(np.float32),
        "optimal": rng.random((n, 3)) < 0.5,
    }


def test_double_dqn_target_matches_hand_computation():
    """y = r + gamma (1 - done) Q_target(s', argmax Q_online(s')), Huber on Q(s, a) - y."""
    torch.manual_seed(0)
    cfg = DDQNConfig(gamma=0.9)
    agent = DoubleDQN(cfg, _Linear())
    with torch.no_grad():
        agent.target.fc.weight.add_(torch.randn_like(agent.target.fc.weight))
    b = _batch(np.random.default_rng(1))
    loss, _ = agent.loss(b)
    with torch.no_grad():
        s, s2 = torch.from_numpy(b["obs"]), torch.from_numpy(b["next_obs"])
        a_star = agent.online(s2).argmax(1)
        q_next = agent.target(s2)[torch.arange(16), a_star]
        y = torch.from_numpy(b["reward"]) + 0.9 * (1 - torch.from_numpy(b["done"])) * q_next
        q = agent.online(s)[torch.arange(16), torch.from_numpy(b["action"])]
        d = (q - y).abs()
        expected = torch.where(d < 1, 0.5 * d**2, d - 0.5).mean()
    assert float(loss.detach()) == pytest.approx(float(expected), rel=1e-6)


def test_target_network_synced_every_period():
    """The target network changes only every target_update_period train steps."""
    torch.manual_seed(0)
    agent = DoubleDQN(DDQNConfig(target_update_period=3), _Linear())
    rng = np.random.default_rng(0)
    before = agent.target.fc.weight.clone()
    agent.update(_batch(rng))
    agent.update(_batch(rng))
    assert torch.equal(agent.target.fc.weight, before)
    agent.update(_batch(rng))
    assert torch.equal(agent.target.fc.weight, agent.online.fc.weight)


def test_margin_loss_known_values():
    """Zero when an optimal action leads by the margin; the shortfall otherwise."""
    q = torch.tensor([[1.0, 0.0, 0.5], [0.0, 0.0, 0.0], [3.0, 1.0, 2.0]])
    opt = torch.tensor([[True, False, False], [False, True, True], [False, False, False]])
    out = margin_loss(q, opt, margin=0.8)
    torch.testing.assert_close(out, torch.tensor([0.3, 0.8, 0.0]))


def test_replay_packed_roundtrip_and_resume(tmp_path):
    """Bit-packed grids come back exactly; a saved buffer samples the same batch."""
    rng = np.random.default_rng(0)
    obs = (rng.random((40, 40, 2)) < 0.2).astype(np.uint8)
    buf = ReplayBuffer(5, obs, packed=True)
    stored = []
    for k in range(7):  # wraps around
        o = (rng.random((40, 40, 2)) < 0.2).astype(np.uint8)
        buf.add(o, k % 3, -0.01 * k, o, k == 6, np.array([k % 2 == 0, True, False]))
        stored.append(o)
    assert buf.size == 5 and buf.cursor == 2
    batch = buf.sample(np.random.default_rng(3), 8)
    for o, a in zip(batch["obs"], batch["action"], strict=True):
        assert any(np.array_equal(o, s) for s in stored[2:])
        assert a in (0, 1, 2)
    buf.save(tmp_path / "r.npz")
    again = ReplayBuffer(5, obs, packed=True)
    again.load(tmp_path / "r.npz")
    b2 = again.sample(np.random.default_rng(3), 8)
    for key in ("action", "reward", "done", "optimal"):
        np.testing.assert_array_equal(batch[key], b2[key])
    np.testing.assert_array_equal(batch["obs"], b2["obs"])


def test_source_network_and_defaults_match_the_source():
    """The source's CNN has 5.3 M parameters; the defaults are the source's Table 3.1."""
    cfg = DDQNConfig()
    assert count_parameters(build_network(cfg)) == 5_318_755
    assert (cfg.replay_capacity, cfg.initial_collect_steps, cfg.batch_size) == (100_000, 5000, 128)
    assert (cfg.gamma, cfg.lr, cfg.rms_alpha, cfg.rms_eps) == (0.98, 1e-3, 0.9, 1e-6)
    assert (cfg.target_update_period, cfg.iterations, cfg.eval_interval) == (1000, 10**6, 1000)
    assert cfg.epsilon(0) == 1.0 and cfg.epsilon(250_000) == pytest.approx(0.01)
    assert cfg.epsilon(125_000) == pytest.approx(0.505)
    assert DDQNConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(RLConfigError, match="unknown"):
        DDQNConfig.from_dict({"learning_rate": 1})
    with pytest.raises(RLConfigError, match="network"):
        DDQNConfig(network="resnet")


def _grid_replay(rng: np.random.Generator, transitions: int = 300):
    from scheduler.rl.env import CollisionControlEnv
    from scheduler.rl.replay import GridReplay

    env = CollisionControlEnv(expert_labels=True)
    obs, info = env.reset(seed=1)
    buf = GridReplay(1000, 40)
    obs_list = []
    for _ in range(transitions):
        a = int(rng.integers(3))
        pos = env._pos[0].copy()
        o2, r, term, trunc, i2 = env.step(a)
        buf.add(env._grid[0], pos, a, r, env._pos[0], term, info["optimal_actions"])
        obs_list.append((obs, o2))
        obs, info = env.reset() if term or trunc else (o2, i2)
    return buf, obs_list


def test_grouped_qmap_loss_equals_per_transition_loss():
    """The grid-grouped Q-map loss equals the per-transition Double DQN + margin loss."""
    from scheduler.rl.env import source_observation

    rng = np.random.default_rng(0)
    buf, _ = _grid_replay(rng)
    cfg = DDQNConfig(network="qmap", margin_weight=0.5, gamma=0.9)
    torch.manual_seed(0)
    agent = DoubleDQN(cfg, build_network(cfg))
    with torch.no_grad():  # a target different from the online net
        for p in agent.target.parameters():
            p.add_(0.05 * torch.randn_like(p))
    for per_grid in (1, 16):
        batch = buf.sample_grouped(rng, 64, per_grid)
        grids = batch["grids"][batch["group"]]
        flat = dict(batch, obs=source_observation(grids, batch["pos"]),
                    next_obs=source_observation(grids, batch["next_pos"]))
        grouped, _ = agent.loss_grouped(batch)
        plain, _ = agent.loss(flat)
        assert torch.allclose(grouped, plain, rtol=1e-5, atol=1e-6)
        assert len(batch["grids"]) <= 64 // per_grid or per_grid == 1


def test_grid_replay_groups_by_grid_and_resumes(tmp_path):
    """Grouped batches share a grid per group; save/load gives the same batches."""
    from scheduler.rl.replay import GridReplay

    rng = np.random.default_rng(2)
    buf, _ = _grid_replay(rng)
    batch = buf.sample_grouped(np.random.default_rng(5), 128, 32)
    assert batch["grids"].shape == (4, 40, 40) and batch["pos"].shape == (128, 2)
    for g in range(4):  # every transition of a group lies on its grid's free cells or a hit
        sel = batch["group"] == g
        assert (np.abs(batch["next_pos"][sel] - batch["pos"][sel]) <= 1).all()
    buf.save(tmp_path / "replay.npz")
    other = GridReplay(1000, 40)
    other.load(tmp_path / "replay.npz")
    again = other.sample_grouped(np.random.default_rng(5), 128, 32)
    assert all(np.array_equal(batch[k], again[k]) for k in batch)
