"""Double DQN (van Hasselt et al. 2016) as the source ran it with TF-Agents, plus DQfD's margin.

Target: ``y = r + gamma (1 - done) Q_target(s', argmax_a Q_online(s', a))``; Huber loss on
``Q_online(s, a) - y`` averaged over the batch; RMSprop; the target network is a hard copy of
the online one every ``target_update_period`` train steps. With ``margin_weight > 0`` the
loss adds DQfD's large-margin term on states that carry expert labels: ``max_a [Q(s, a) +
margin [a not optimal]] - max_{a optimal} Q(s, a)`` (several actions may be optimal).
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .config import DDQNConfig
from .networks import obs_to_torch


def margin_loss(q: torch.Tensor, optimal: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss per state; ``q float (N, 3, ...)``, ``optimal bool`` alike.

    Rows without any optimal action give 0.
    """
    has = optimal.any(dim=1)
    best_expert = torch.where(optimal, q, torch.full_like(q, -1e9)).amax(dim=1)
    augmented = (q + margin * (~optimal).to(q.dtype)).amax(dim=1)
    return torch.where(has, augmented - best_expert, torch.zeros_like(best_expert))


class DoubleDQN:
    """Online and target Q-networks with the source's optimiser."""

    def __init__(self, config: DDQNConfig, network: nn.Module) -> None:
        self.config = config
        self.online = network
        self.target = copy.deepcopy(network)
        for p in self.target.parameters():
            p.requires_grad_(False)
        self.optimizer = torch.optim.RMSprop(
            self.online.parameters(), lr=config.lr, alpha=config.rms_alpha,
            momentum=config.rms_momentum, eps=config.rms_eps,
        )
        self.train_steps = 0

    @torch.no_grad()
    def q_values(self, obs: object) -> np.ndarray:
        """``float32 (B, 3)`` online Q-values of a numpy observation batch."""
        return self.online(obs_to_torch(obs)).numpy()

    def act(self, obs: object, epsilon: float, rng: np.random.Generator) -> np.ndarray:
        """Epsilon-greedy actions ``int64 (B,)`` for a batch."""
        greedy = self.q_values(obs).argmax(axis=1)
        explore = rng.random(len(greedy)) < epsilon
        return np.where(explore, rng.integers(3, size=len(greedy)), greedy).astype(np.int64)

    def loss(self, batch: dict[str, object]) -> tuple[torch.Tensor, dict[str, float]]:
        cfg = self.config
        obs, nxt = obs_to_torch(batch["obs"]), obs_to_torch(batch["next_obs"])
        action = torch.from_numpy(batch["action"])
        reward = torch.from_numpy(batch["reward"])
        done = torch.from_numpy(batch["done"])
        q = self.online(obs)
        q_sa = q.gather(1, action[:, None])[:, 0]
        with torch.no_grad():
            a_next = self.online(nxt).argmax(dim=1, keepdim=True)
            q_next = self.target(nxt).gather(1, a_next)[:, 0]
            y = reward + cfg.gamma * (1.0 - done) * q_next
        td = F.huber_loss(q_sa, y, delta=cfg.huber_delta)
        total = td
        info = {"td_loss": float(td.detach())}
        if cfg.margin_weight > 0:
            m = margin_loss(q, torch.from_numpy(batch["optimal"]), cfg.margin).mean()
            total = total + cfg.margin_weight * m
            info["margin_loss"] = float(m.detach())
        info["loss"] = float(total.detach())
        return total, info

    def loss_grouped(self, batch: dict[str, np.ndarray]) -> tuple[torch.Tensor, dict[str, float]]:
        """The same Double DQN (+ margin) loss on a grid-grouped batch of a Q-map network.

        ``batch`` from :meth:`GridReplay.sample_grouped`: one online pass per grid gives
        ``Q(s, .)`` and the online argmax at ``s'`` (state and next state share the grid), one
        target pass per grid gives ``Q_target(s', .)``: 2 passes per grid instead of 3 per
        transition.
        """
        cfg = self.config
        grids = torch.from_numpy(batch["grids"])
        g = torch.from_numpy(batch["group"])
        i, j = torch.from_numpy(batch["pos"]).unbind(1)
        i2, j2 = torch.from_numpy(batch["next_pos"]).unbind(1)
        action = torch.from_numpy(batch["action"])
        reward = torch.from_numpy(batch["reward"])
        done = torch.from_numpy(batch["done"])
        qmap = self.online.q_map(grids)  # (G, 3, P, P)
        q = qmap.permute(0, 2, 3, 1)[g, i, j]  # (B, 3)
        q_sa = q.gather(1, action[:, None])[:, 0]
        with torch.no_grad():
            a_next = qmap.detach().permute(0, 2, 3, 1)[g, i2, j2].argmax(dim=1, keepdim=True)
            tmap = self.target.q_map(grids).permute(0, 2, 3, 1)
            q_next = tmap[g, i2, j2].gather(1, a_next)[:, 0]
            y = reward + cfg.gamma * (1.0 - done) * q_next
        td = F.huber_loss(q_sa, y, delta=cfg.huber_delta)
        total = td
        info = {"td_loss": float(td.detach())}
        if cfg.margin_weight > 0:
            m = margin_loss(q, torch.from_numpy(batch["optimal"]), cfg.margin).mean()
            total = total + cfg.margin_weight * m
            info["margin_loss"] = float(m.detach())
        info["loss"] = float(total.detach())
        return total, info

    def update(self, batch: dict[str, object]) -> dict[str, float]:
        """One train step; syncs the target network every ``target_update_period`` steps."""
        loss, info = self.loss_grouped(batch) if "grids" in batch else self.loss(batch)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.train_steps += 1
        if self.train_steps % self.config.target_update_period == 0:
            self.sync_target()
        return info

    def sync_target(self) -> None:
        self.target.load_state_dict(self.online.state_dict())

    def state_dict(self) -> dict[str, object]:
        return {
            "online": self.online.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "train_steps": self.train_steps,
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.train_steps = int(state["train_steps"])
