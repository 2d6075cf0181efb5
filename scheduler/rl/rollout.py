"""Greedy episodes of a trained policy, many at once (batched network calls), with the shield.

The dynamics are the environments' own pure functions (:func:`rewards.step_batch` for the
source's grid, :func:`local_env.local_step` for the egocentric one), so an evaluation plays
exactly the game the agent was trained on. The optional shield masks every action that would
collide, leave the matrix, stay in place or enter a cell from which the goal is unreachable
(``cost_to_go_2d`` = -1), and counts the steps where it overrode the agent.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from .env import padded_cost_to_go
from .local_env import local_step
from .local_view import MatrixView
from .rewards import (
    MOVES,
    OUTCOME_COLLISION,
    OUTCOME_GOAL,
    RewardTable,
    near_collision_map,
    pad_matrix,
    step_batch,
)

OUTCOME_NAMES = {OUTCOME_COLLISION: "collision", OUTCOME_GOAL: "goal", -1: "time limit"}


class Episode(NamedTuple):
    """One greedy episode: ``path int64 (S, 2)`` in matrix coordinates, from (0, 0)."""

    success: bool
    outcome: str
    steps: int
    episode_return: float
    path: np.ndarray
    interventions: int


def _shield_mask(ctg: np.ndarray, pos: np.ndarray, clip: bool) -> np.ndarray:
    """``bool (B, 3)``: actions that move to a live cell (``ctg >= 0``)."""
    h, w = ctg.shape[-2:]
    nxt = pos[:, None, :] + MOVES[None]
    inside = (nxt[..., 0] < h) & (nxt[..., 1] < w)
    if clip:
        nxt = np.minimum(nxt, [h - 1, w - 1])
    nxt_c = np.minimum(nxt, [h - 1, w - 1])
    b = np.arange(len(pos))[:, None]
    live = ctg[b, nxt_c[..., 0], nxt_c[..., 1]] >= 0
    return live & inside


def _choose(q: np.ndarray, allowed: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    greedy = q.argmax(axis=1)
    if allowed is None:
        return greedy, np.zeros(len(q), dtype=bool)
    masked = np.where(allowed, q, -np.inf).argmax(axis=1)
    overridden = ~allowed[np.arange(len(q)), greedy] & allowed.any(axis=1)
    return np.where(overridden, masked, greedy), overridden


def _walk_map(qmap: np.ndarray, grid: np.ndarray, near: np.ndarray, start: tuple[int, int],
              max_steps: int, table: RewardTable, ctg: np.ndarray | None) -> Episode:
    """One greedy episode on a precomputed Q-map ``(3, P, P)``: plain Python, no array ops.

    The same dynamics as :func:`rewards.step_batch` (clipped moves, the reward table).
    """
    p = grid.shape[0]
    i, j = start
    moves = ((1, 0), (0, 1), (1, 1))
    costs = table.move_costs().tolist()
    path = [(i, j)]
    ret, interventions, outcome = 0.0, 0, -1
    for _ in range(max_steps):
        q = qmap[:, i, j]
        a = int(q.argmax())
        if ctg is not None:
            ok = []
            for b, (di, dj) in enumerate(moves):
                ni, nj = min(i + di, p - 1), min(j + dj, p - 1)
                ok.append((ni, nj) != (i, j) and ctg[ni, nj] >= 0)
            if not ok[a] and any(ok):
                a = max((b for b in range(3) if ok[b]), key=lambda b: q[b])
                interventions += 1
        i, j = min(i + moves[a][0], p - 1), min(j + moves[a][1], p - 1)
        path.append((i, j))
        if grid[i, j]:
            ret += table.collision
            outcome = OUTCOME_COLLISION
            break
        if i == p - 1 and j == p - 1:
            ret += table.goal
            outcome = OUTCOME_GOAL
            break
        ret += costs[a] + (table.near_collision if near[i, j] else 0.0)
    return Episode(outcome == OUTCOME_GOAL, OUTCOME_NAMES[outcome], len(path) - 1, ret,
                   np.array(path, dtype=np.int64) - np.array(path[0]), interventions)


def run_grid_episodes(policy, matrices: list[np.ndarray], *, shield: bool = False,
                      table: RewardTable = RewardTable()) -> list[Episode]:
    """Greedy episodes of a source-environment policy on the given matrices (batched)."""
    cfg = policy.config
    p, max_steps = cfg.n_max, cfg.max_steps
    b_all = len(matrices)
    grids = np.stack([pad_matrix(m, p) for m in matrices])
    near = near_collision_map(grids)
    ctg = np.stack([padded_cost_to_go(m, p) for m in matrices]) if shield else None
    offs = np.array([(p - m.shape[0], p - m.shape[1]) for m in matrices], dtype=np.int64)
    pos = offs.copy()
    maps = policy.q_maps(grids)  # None unless the network is a Q-map
    if maps is not None:  # one network pass for all episodes, then walk each map
        return [_walk_map(maps[b], grids[b], near[b], (int(offs[b, 0]), int(offs[b, 1])),
                          max_steps, table, None if ctg is None else ctg[b])
                for b in range(b_all)]
    active = np.ones(b_all, dtype=bool)
    returns = np.zeros(b_all)
    steps = np.zeros(b_all, dtype=np.int64)
    outcome = np.full(b_all, -1)
    interventions = np.zeros(b_all, dtype=np.int64)
    paths = [[tuple(pos[b])] for b in range(b_all)]
    for _ in range(max_steps):
        idx = np.flatnonzero(active)
        if len(idx) == 0:
            break
        if maps is not None:
            q = maps[idx, :, pos[idx, 0], pos[idx, 1]]
        else:
            from .env import source_observation

            q = policy.q_batch(source_observation(grids[idx], pos[idx]))
        allowed = _shield_mask(ctg[idx], pos[idx], clip=True) if shield else None
        if allowed is not None:  # a clipped move that stays in place is never useful
            stay = (np.minimum(pos[idx, None, :] + MOVES[None], p - 1) == pos[idx, None, :]).all(-1)
            allowed &= ~stay
        action, overridden = _choose(q, allowed)
        interventions[idx] += overridden
        new, reward, out = step_batch(grids[idx], near[idx], pos[idx], action, table)
        pos[idx] = new
        returns[idx] += reward
        steps[idx] += 1
        for k, b in enumerate(idx):
            paths[b].append(tuple(new[k]))
        ended = out != 0
        outcome[idx[ended]] = out[ended]
        active[idx[ended]] = False
    episodes = []
    for b in range(b_all):
        path = np.array(paths[b], dtype=np.int64) - offs[b]
        episodes.append(Episode(bool(outcome[b] == OUTCOME_GOAL), OUTCOME_NAMES[int(outcome[b])],
                                int(steps[b]), float(returns[b]), path, int(interventions[b])))
    return episodes


def run_local_episodes(policy, matrices: list[np.ndarray], *, shield: bool = False,
                       table: RewardTable = RewardTable(), max_steps: int | None = None
                       ) -> list[Episode]:
    """Greedy episodes of an egocentric policy on matrices of any size (lockstep batches)."""
    from scheduler import cost_to_go_2d

    spec = policy.view_spec
    views = [MatrixView(m, spec) for m in matrices]
    ctgs = [cost_to_go_2d(m) for m in matrices] if shield else None
    b_all = len(matrices)
    pos = np.zeros((b_all, 2), dtype=np.int64)
    active = np.ones(b_all, dtype=bool)
    limit = np.array([max_steps or (m.shape[0] + m.shape[1]) for m in matrices])
    returns = np.zeros(b_all)
    steps = np.zeros(b_all, dtype=np.int64)
    outcome = np.full(b_all, -1)
    interventions = np.zeros(b_all, dtype=np.int64)
    paths = [[(0, 0)] for _ in range(b_all)]
    while active.any():
        idx = np.flatnonzero(active)
        obs = [views[b].observe(pos[b][None]) for b in idx]
        window = np.concatenate([o[0] for o in obs])
        goal = np.clip(np.concatenate([o[1] for o in obs]), -1.0, 1.0)
        q = policy.q_batch({"window": window, "goal": goal})
        allowed = (np.concatenate([_shield_mask(ctgs[b][None], pos[b][None], clip=False)
                                   for b in idx]) if shield else None)
        action, overridden = _choose(q, allowed)
        for k, b in enumerate(idx):
            interventions[b] += overridden[k]
            new, r, out = local_step(matrices[b], pos[b], int(action[k]), table)
            returns[b] += r
            steps[b] += 1
            if out == OUTCOME_COLLISION:
                outcome[b], active[b] = out, False
                continue
            pos[b] = new
            paths[b].append((int(new[0]), int(new[1])))
            if out == OUTCOME_GOAL or steps[b] >= limit[b]:
                outcome[b] = out if out == OUTCOME_GOAL else -1
                active[b] = False
    return [Episode(bool(outcome[b] == OUTCOME_GOAL), OUTCOME_NAMES[int(outcome[b])],
                    int(steps[b]), float(returns[b]), np.array(paths[b], dtype=np.int64),
                    int(interventions[b])) for b in range(b_all)]


def timed(fn, *args, **kwargs):
    """``(result, seconds)`` of one call."""
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0
