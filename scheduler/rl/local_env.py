"""The egocentric collision-control environment: the source's task on matrices of any size.

Same actions and reward table as the source's environment, but the observation is the
multi-scale forward view of :mod:`scheduler.rl.local_view` (``window uint8 (2S, k, k)``:
collision fractions and reach marks, and
``goal float32 (5,)``), so one network reads a 40 x 40 or a 3000 x 3000 matrix. A move past
the matrix border is a collision (the border is a wall in the view); the -0.1 proximity term
counts real collision cells only. Matrices default to ``scheduler.reallike_matrix`` blobs of
64-512 steps per axis; ``matrices=`` takes a dataset like the source environment.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from .errors import RLConfigError
from .local_view import MatrixView, ViewSpec
from .matrices import RealLikeMatrices, as_matrix_source
from .rewards import MOVES, OUTCOME_COLLISION, OUTCOME_GOAL, RewardTable, optimal_action_mask

OUTCOMES = {0: "move", OUTCOME_COLLISION: "collision", OUTCOME_GOAL: "goal"}


def local_step(
    collision: np.ndarray, pos: np.ndarray, action: int, table: RewardTable = RewardTable()
) -> tuple[np.ndarray, float, int]:
    """One step on an unpadded matrix (pure): ``(new_pos (2,), reward, outcome)``."""
    n1, n2 = collision.shape
    new = pos + MOVES[int(action)]
    i, j = int(new[0]), int(new[1])
    if i >= n1 or j >= n2 or collision[i, j]:
        return new, table.collision, OUTCOME_COLLISION
    if i == n1 - 1 and j == n2 - 1:
        return new, table.goal, OUTCOME_GOAL
    near = collision[max(i - 1, 0) : i + 2, max(j - 1, 0) : j + 2].any()
    cost = table.diagonal if action == 2 else table.straight
    return new, cost + (table.near_collision if near else 0.0), 0


class EgocentricCollisionEnv(gym.Env):
    """Egocentric environment, id ``fibresim/EgocentricCollision-v0``.

    ``max_steps`` defaults to ``n1 + n2`` of each matrix (a monotone schedule needs at most
    ``n1 + n2 - 2`` moves). ``expert_labels=True`` adds ``info["optimal_actions"]`` and
    ``info["optimal_steps"]`` from ``scheduler.cost_to_go_2d``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        window: int = 16,
        scales: tuple[int, ...] = (1, 4),
        relative_scales: tuple[float, ...] = (1 / 128, 1 / 32, 1 / 8),
        matrices: object = None,
        max_steps: int | None = None,
        reward: RewardTable = RewardTable(),
        expert_labels: bool = False,
        exact_reach: float = 1 / 8,
    ) -> None:
        if window < 2 or not scales or min(scales) < 1:
            raise RLConfigError(
                f"EgocentricCollisionEnv: need window >= 2 and scales >= 1, got {window}, {scales}"
            )
        self.spec_view = ViewSpec(int(window), tuple(int(s) for s in scales),
                                  tuple(float(f) for f in relative_scales), float(exact_reach))
        self.matrices = as_matrix_source(matrices, RealLikeMatrices())
        self.max_steps = max_steps
        self.reward_table = reward
        self.expert_labels = bool(expert_labels)
        k, s = self.spec_view.window, self.spec_view.n_scales
        self.observation_space = gym.spaces.Dict(
            {
                "window": gym.spaces.Box(0, 255, (2 * s, k, k), np.uint8),
                "goal": gym.spaces.Box(-1.0, 1.0, (self.spec_view.n_goal_features,), np.float32),
            }
        )
        self.action_space = gym.spaces.Discrete(3)
        self._pos = np.zeros(2, dtype=np.int64)
        self._steps = 0
        self._view: MatrixView | None = None
        self._optimal: np.ndarray | None = None
        self._opt_steps = -1

    def _obs(self) -> dict[str, np.ndarray]:
        window, goal = self._view.observe(self._pos[None])
        return {"window": window[0], "goal": np.clip(goal[0], -1.0, 1.0)}

    def observe_states(self, pos: np.ndarray) -> dict[str, np.ndarray]:
        """The observations of many states ``pos int (B, 2)`` of the current matrix at once
        (``window (B, 2S, k, k)``, ``goal (B, 5)``): what :meth:`step` returns at each, in one
        batched view (for replaying known paths, e.g. the dataset's expert episodes)."""
        window, goal = self._view.observe(pos)
        return {"window": window, "goal": np.clip(goal, -1.0, 1.0)}

    def _info(self, outcome: int = 0) -> dict[str, Any]:
        info: dict[str, Any] = {
            "n1": self.matrix.shape[0],
            "n2": self.matrix.shape[1],
            "position": (int(self._pos[0]), int(self._pos[1])),
            "steps": self._steps,
            "outcome": OUTCOMES[int(outcome)],
        }
        if self._optimal is not None:
            i, j = self._pos
            inside = i < self.matrix.shape[0] and j < self.matrix.shape[1]
            info["optimal_steps"] = self._opt_steps
            info["optimal_actions"] = (
                self._optimal[:, i, j].copy() if inside else np.zeros(3, dtype=np.bool_)
            )
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        from .matrices import _check_matrix

        if options and "matrix" in options:
            m = _check_matrix(options["matrix"], "reset(options['matrix'])")
        else:
            m = _check_matrix(self.matrices.draw(self.np_random), "matrix")
        self.matrix = m
        self._view = MatrixView(m, self.spec_view)
        self._pos = np.zeros(2, dtype=np.int64)
        self._steps = 0
        self._limit = self.max_steps or (m.shape[0] + m.shape[1])
        if self.expert_labels:
            from scheduler import cost_to_go_2d

            ctg = cost_to_go_2d(m)
            self._optimal = optimal_action_mask(ctg)
            self._opt_steps = int(ctg[0, 0])
        return self._obs(), self._info()

    def step(self, action):
        if not self.action_space.contains(action):
            raise RLConfigError(f"EgocentricCollisionEnv.step: invalid action {action!r}")
        new, reward, outcome = local_step(self.matrix, self._pos, int(action), self.reward_table)
        self._steps += 1
        terminated = outcome != 0
        if not (outcome == OUTCOME_COLLISION and (new >= self.matrix.shape).any()):
            self._pos = new
        else:  # stayed on the border: keep a valid position for the observation
            self._pos = np.minimum(new, np.array(self.matrix.shape) - 1)
        truncated = (not terminated) and self._steps >= self._limit
        return self._obs(), float(reward), terminated, truncated, self._info(outcome)
