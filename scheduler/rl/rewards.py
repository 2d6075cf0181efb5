"""The source's collision-control dynamics as pure, batched numpy functions.

State: the position ``(i, j)`` in the padded ``P x P`` grid (the matrix sits bottom-right,
zero-padded at top and left, so the goal is always ``(P-1, P-1)``). Robot 1 owns axis 0
(``i``), robot 2 owns axis 1 (``j``).

Actions (the source's names; it draws robot 1 along the x axis):

* 0 ``right``: robot 1 runs one step, robot 2 waits: ``(i+1, j)``
* 1 ``down``: robot 2 runs one step, robot 1 waits: ``(i, j+1)``
* 2 ``diagonal``: both run: ``(i+1, j+1)``

A move past the last step of a robot is clipped (that robot has finished and waits); the move
still costs one step, which is why the source needs its 80-step time limit.

Reward of one step (``RewardTable``, the source's figures): collision -1 (episode ends), goal
+1 (episode ends), otherwise the move's cost (-0.01 diagonal, -0.02 straight) plus -0.1 when
the new position is next to (8-neighbourhood) a collision cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ACTION_NAMES: tuple[str, ...] = ("right", "down", "diagonal")
#: ``MOVES[a]`` = (di, dj) of action ``a``.
MOVES = np.array([(1, 0), (0, 1), (1, 1)], dtype=np.int64)
#: outcome codes of a step
OUTCOME_MOVE, OUTCOME_COLLISION, OUTCOME_GOAL = 0, 1, 2


@dataclass(frozen=True)
class RewardTable:
    """The source's reward function (section 3.2.4)."""

    diagonal: float = -0.01
    straight: float = -0.02
    collision: float = -1.0
    near_collision: float = -0.1
    goal: float = 1.0

    def move_costs(self) -> np.ndarray:
        """``float64 (3,)``: cost of each action before proximity, collision and goal terms."""
        return np.array([self.straight, self.straight, self.diagonal], dtype=np.float64)


def pad_matrix(collision: np.ndarray, n_pad: int) -> np.ndarray:
    """``bool (n_pad, n_pad)``: the matrix zero-padded at top and left (the source's layout)."""
    n1, n2 = collision.shape
    out = np.zeros((n_pad, n_pad), dtype=np.bool_)
    out[n_pad - n1 :, n_pad - n2 :] = collision
    return out


def near_collision_map(collision: np.ndarray) -> np.ndarray:
    """``bool`` like ``collision`` (any leading batch axes): a collision in the 8-neighbourhood.

    Cells outside the grid do not count (the padding is free space).
    """
    c = np.asarray(collision, dtype=np.bool_)
    padded = np.pad(c, [(0, 0)] * (c.ndim - 2) + [(1, 1), (1, 1)])
    h, w = c.shape[-2:]
    near = np.zeros_like(c)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            near |= padded[..., 1 + di : 1 + di + h, 1 + dj : 1 + dj + w]
    return near


def step_batch(
    collision: np.ndarray,
    near: np.ndarray,
    pos: np.ndarray,
    action: np.ndarray,
    table: RewardTable = RewardTable(),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of ``B`` episodes at once (pure).

    ``collision``, ``near``: ``bool (B, H, W)`` (the goal is ``(H-1, W-1)``); ``pos``:
    ``int64 (B, 2)``; ``action``: ``int (B,)``. Returns ``(new_pos int64 (B, 2), reward
    float64 (B,), outcome int8 (B,))`` with the ``OUTCOME_*`` codes.
    """
    h, w = collision.shape[-2:]
    action = np.asarray(action, dtype=np.int64)
    new = pos + MOVES[action]
    np.minimum(new, [h - 1, w - 1], out=new)
    b = np.arange(len(pos))
    hit = collision[b, new[:, 0], new[:, 1]]
    goal = (new[:, 0] == h - 1) & (new[:, 1] == w - 1) & ~hit
    reward = table.move_costs()[action] + np.where(
        near[b, new[:, 0], new[:, 1]], table.near_collision, 0.0
    )
    reward = np.where(goal, table.goal, np.where(hit, table.collision, reward))
    outcome = np.where(hit, OUTCOME_COLLISION, np.where(goal, OUTCOME_GOAL, OUTCOME_MOVE))
    return new, reward, outcome.astype(np.int8)


def optimal_action_mask(cost_to_go: np.ndarray) -> np.ndarray:
    """``bool (..., 3, H, W)``: the actions that keep the remaining makespan optimal.

    ``cost_to_go``: ``int32 (..., H, W)`` from :func:`scheduler.cost_to_go_2d` (-1 where the goal
    is unreachable; padding cells must be -1 too). Action ``a`` is optimal at a live cell when
    it moves (without clipping) to a cell whose cost-to-go is exactly one less. Dead cells get
    no optimal action.
    """
    ctg = np.asarray(cost_to_go)
    h, w = ctg.shape[-2:]
    big = np.full(ctg.shape[:-2] + (h + 1, w + 1), -1, dtype=np.int64)
    big[..., :h, :w] = ctg
    masks = []
    for di, dj in MOVES:
        nxt = big[..., di : di + h, dj : dj + w]
        masks.append((ctg > 0) & (nxt >= 0) & (nxt == ctg.astype(np.int64) - 1))
    return np.stack(masks, axis=-3)
