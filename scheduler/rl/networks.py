"""Q-networks (torch): the source's CNN, a lean CNN, a fully convolutional Q-map, the local net.

All take a batch of observations as the environment gives them (``uint8 (B, P, P, 2)`` for the
source environment; ``{"window": uint8 (B, S, k, k), "goal": float32 (B, 5)}`` for the
egocentric one) and return ``float32 (B, 3)`` Q-values.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from .config import DDQNConfig


def _grid_input(obs: torch.Tensor) -> torch.Tensor:
    """``uint8 (B, P, P, 2)`` -> ``float32 (B, 2, P, P)`` (the source's cast-and-normalise)."""
    return obs.permute(0, 3, 1, 2).to(torch.float32)


class SourceQNet(nn.Module):
    """The source's Q-network (thesis Fig. 3.7): conv 32 4x4/2, conv 64 2x2/1, dense 256, 3."""

    def __init__(self, n_max: int = 40) -> None:
        super().__init__()
        s1 = (n_max - 4) // 2 + 1
        s2 = s1 - 1
        self.features = nn.Sequential(
            nn.Conv2d(2, 32, 4, stride=2), nn.ReLU(), nn.Conv2d(32, 64, 2, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(64 * s2 * s2, 256), nn.ReLU(), nn.Linear(256, 3))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(_grid_input(obs)))


class LeanQNet(nn.Module):
    """Leaner CNN (SPEC.md): conv 32 4x4/2, conv 64 3x3/2, dense 128, 3 (0.68 M parameters)."""

    def __init__(self, n_max: int = 40) -> None:
        super().__init__()
        s1 = (n_max - 4) // 2 + 1
        s2 = (s1 - 3) // 2 + 1
        self.features = nn.Sequential(
            nn.Conv2d(2, 32, 4, stride=2), nn.ReLU(), nn.Conv2d(32, 64, 3, stride=2), nn.ReLU(),
            nn.Flatten(),
        )
        self.head = nn.Sequential(nn.Linear(64 * s2 * s2, 128), nn.ReLU(), nn.Linear(128, 3))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(_grid_input(obs)))


class QMapNet(nn.Module):
    """Fully convolutional Q-network: a Q-map ``(B, 3, P, P)`` read at the position channel.

    The map depends on the collision channel (plus two fixed channels: the remaining steps of
    each robot to the goal corner) but not on the position, so one pass serves a whole episode
    and every state of a matrix at once. Dilated 3x3 convolutions give a receptive field of 35
    cells, i.e. nearly the whole 40 x 40 grid.
    """

    def __init__(self, n_max: int = 40, channels: int = 32,
                 dilations: tuple[int, ...] = (1, 1, 2, 4, 8, 1)) -> None:
        super().__init__()
        r = torch.arange(n_max, dtype=torch.float32)
        rem = (n_max - 1 - r) / n_max
        coords = torch.stack([rem[:, None].expand(n_max, n_max), rem[None, :].expand(n_max, n_max)])
        self.register_buffer("coords", coords, persistent=False)
        layers: list[nn.Module] = []
        c_in = 3
        for d in dilations:
            layers += [nn.Conv2d(c_in, channels, 3, padding=d, dilation=d), nn.ReLU()]
            c_in = channels
        layers.append(nn.Conv2d(channels, 3, 1))
        self.body = nn.Sequential(*layers)

    def q_map(self, collision: torch.Tensor) -> torch.Tensor:
        """``(B, P, P)`` collision grid (any dtype) -> ``float32 (B, 3, P, P)`` Q-values."""
        x = collision.to(torch.float32)[:, None]
        x = torch.cat([x, self.coords[None].expand(len(x), -1, -1, -1)], dim=1)
        return self.body(x)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        qmap = self.q_map(obs[..., 0])
        onehot = obs[..., 1].to(torch.float32)[:, None]
        return (qmap * onehot).sum(dim=(2, 3))


class LocalQNet(nn.Module):
    """Egocentric Q-network: CNN over the multi-scale window, goal features, dense 256, 3."""

    def __init__(self, n_scales: int = 5, window: int = 16, n_goal: int = 5) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(2 * n_scales, 32, 3, padding=1), nn.ReLU(),
            nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=2, padding=1), nn.ReLU(),
            nn.Flatten(),
        )
        s = (window + 1) // 2
        s = (s + 1) // 2
        self.head = nn.Sequential(nn.Linear(64 * s * s + n_goal, 256), nn.ReLU(),
                                  nn.Linear(256, 3))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        x = obs["window"].to(torch.float32)
        x = x * (1.0 / 255.0)  # collision fractions, reach marks
        return self.head(torch.cat([self.features(x), obs["goal"].to(torch.float32)], dim=1))


def build_network(config: DDQNConfig) -> nn.Module:
    """The Q-network named by ``config.network`` (weights seeded by the caller)."""
    if config.network == "source":
        return SourceQNet(config.n_max)
    if config.network == "lean":
        return LeanQNet(config.n_max)
    if config.network == "qmap":
        return QMapNet(config.n_max)
    return LocalQNet(len(config.scales) + len(config.relative_scales), config.window)


def obs_to_torch(obs: object) -> object:
    """numpy observation batch (array or dict of arrays) -> torch tensors (no copy if possible)."""
    if isinstance(obs, dict):
        return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in obs.items()}
    return torch.from_numpy(np.ascontiguousarray(obs))


def count_parameters(net: nn.Module) -> int:
    return sum(p.numel() for p in net.parameters())
