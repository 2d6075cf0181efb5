"""The source's collision-control environment (gymnasium), reproduced exactly.

Each episode draws a collision matrix (by default the source's generator: n1, n2 uniform in
[30, 40], ceil((n1+n2)/5) clusters of 7 points, always feasible), zero-pads it at top and left
to ``n_max x n_max`` and starts at its first cell. Observation ``uint8 (n_max, n_max, 2)``:
channel 0 the collision cells, channel 1 a one-hot of the current position. Three actions and
the reward table of :mod:`scheduler.rl.rewards`; the episode ends on collision or goal and is
truncated after ``max_steps`` (80) steps. ``reset`` draws a new matrix.

``matrices=`` replaces the generator by a dataset (any sequence of bool arrays, an ``.npz``, an
``.npy`` or a folder of ``.npy``), e.g. matrices exported by ``sim export``; every matrix must
fit ``n_max x n_max``. ``reset(options={"matrix": M})`` plays one given matrix.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .errors import MatrixDatasetError, RLConfigError
from .matrices import SourceRandomMatrices, as_matrix_source
from .rewards import (
    OUTCOME_COLLISION,
    OUTCOME_GOAL,
    RewardTable,
    near_collision_map,
    optimal_action_mask,
    pad_matrix,
    step_batch,
)

OUTCOMES = {0: "move", OUTCOME_COLLISION: "collision", OUTCOME_GOAL: "goal"}


def source_observation(collision_padded: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """``uint8 (B, P, P, 2)`` observations from ``bool (B, P, P)`` grids and ``int (B, 2)``."""
    b, p, _ = collision_padded.shape
    obs = np.zeros((b, p, p, 2), dtype=np.uint8)
    obs[..., 0] = collision_padded
    obs[np.arange(b), pos[:, 0], pos[:, 1], 1] = 1
    return obs


def padded_cost_to_go(collision: np.ndarray, n_pad: int) -> np.ndarray:
    """``int32 (n_pad, n_pad)``: ``cost_to_go_2d`` of the matrix in padded layout (-1 padding)."""
    from scheduler import cost_to_go_2d

    n1, n2 = collision.shape
    out = np.full((n_pad, n_pad), -1, dtype=np.int32)
    out[n_pad - n1 :, n_pad - n2 :] = cost_to_go_2d(collision)
    return out


class CollisionControlEnv(gym.Env):
    """The source's environment (thesis section 3.2), id ``fibresim/CollisionControl-v0``.

    ``expert_labels=True`` adds ``info["optimal_actions"]`` (``bool (3,)``, the actions that keep
    the makespan optimal, from ``scheduler.cost_to_go_2d``) and ``info["optimal_steps"]``.
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self,
        n_max: int = 40,
        n_min: int = 30,
        matrices: object = None,
        max_steps: int = 80,
        reward: RewardTable = RewardTable(),
        expert_labels: bool = False,
        render_mode: str | None = None,
    ) -> None:
        if not 3 <= n_min <= n_max:
            raise RLConfigError(
                f"CollisionControlEnv: need 3 <= n_min <= n_max, got {n_min}, {n_max}"
            )
        if max_steps < 1:
            raise RLConfigError(f"CollisionControlEnv: max_steps must be >= 1, got {max_steps}")
        self.n_max, self.n_min, self.max_steps = int(n_max), int(n_min), int(max_steps)
        self.reward_table = reward
        self.expert_labels = bool(expert_labels)
        self.render_mode = render_mode
        self.matrices = as_matrix_source(matrices, SourceRandomMatrices(n_min, n_max))
        if hasattr(self.matrices, "matrices"):
            for k, m in enumerate(self.matrices.matrices):
                self._check_fits(m, f"{self.matrices.origin}[{k}]")
        self.observation_space = gym.spaces.Box(0, 1, (self.n_max, self.n_max, 2), np.uint8)
        self.action_space = gym.spaces.Discrete(3)
        self._grid = np.zeros((1, self.n_max, self.n_max), dtype=np.bool_)
        self._near = np.zeros_like(self._grid)
        self._pos = np.zeros((1, 2), dtype=np.int64)
        self._ctg: np.ndarray | None = None
        self._steps = 0
        self.matrix = np.zeros((1, 1), dtype=np.bool_)

    def _check_fits(self, m: np.ndarray, where: str) -> None:
        if m.shape[0] > self.n_max or m.shape[1] > self.n_max:
            raise MatrixDatasetError(
                f"{where}: matrix {m.shape} does not fit the {self.n_max} x {self.n_max} "
                "observation; crop or downscale it, or use the egocentric environment "
                "(fibresim/EgocentricCollision-v0), which reads any size"
            )

    def _info(self, outcome: int = 0) -> dict[str, Any]:
        n1, n2 = self.matrix.shape
        p = self.n_max
        info: dict[str, Any] = {
            "n1": n1,
            "n2": n2,
            "position": (int(self._pos[0, 0] - (p - n1)), int(self._pos[0, 1] - (p - n2))),
            "steps": self._steps,
            "outcome": OUTCOMES[int(outcome)],
        }
        if self._ctg is not None:
            i, j = self._pos[0]
            info["optimal_steps"] = int(self._ctg[p - n1, p - n2])
            info["optimal_actions"] = self._optimal[:, i, j].copy()
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options and "matrix" in options:
            from .matrices import _check_matrix

            m = _check_matrix(options["matrix"], "reset(options['matrix'])")
        else:
            m = np.asarray(self.matrices.draw(self.np_random), dtype=np.bool_)
        self._check_fits(m, "matrix")
        self.matrix = m
        n1, n2 = m.shape
        self._grid[0] = pad_matrix(m, self.n_max)
        self._near[0] = near_collision_map(self._grid[0])
        self._pos[0] = (self.n_max - n1, self.n_max - n2)
        self._steps = 0
        self._ctg = padded_cost_to_go(m, self.n_max) if self.expert_labels else None
        if self._ctg is not None:
            self._optimal = optimal_action_mask(self._ctg)
        return self._obs(), self._info()

    def _obs(self) -> np.ndarray:
        return source_observation(self._grid, self._pos)[0]

    def step(self, action):
        if not self.action_space.contains(action):
            raise RLConfigError(f"CollisionControlEnv.step: invalid action {action!r} (0, 1 or 2)")
        new, reward, outcome = step_batch(
            self._grid, self._near, self._pos, np.array([int(action)]), self.reward_table
        )
        self._pos = new
        self._steps += 1
        terminated = bool(outcome[0] != 0)
        truncated = (not terminated) and self._steps >= self.max_steps
        return self._obs(), float(reward[0]), terminated, truncated, self._info(outcome[0])

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        rows = []
        for i in range(self.n_max):
            row = ["#" if c else "." for c in self._grid[0, i]]
            if i == self._pos[0, 0]:
                row[self._pos[0, 1]] = "@"
            rows.append("".join(row))
        return "\n".join(rows)
