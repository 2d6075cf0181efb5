"""Expert labels from the exact solver: the optimal actions of every state of a matrix.

``scheduler.cost_to_go_2d`` gives the exact remaining makespan of every cell in microseconds;
an action is optimal where it moves to a cell exactly one step closer (see
:func:`scheduler.rl.rewards.optimal_action_mask`). These labels drive the supervised
pre-training and DQfD's margin loss, and the evaluator's optimum.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .env import padded_cost_to_go, source_observation
from .local_view import MatrixView, ViewSpec
from .rewards import optimal_action_mask, pad_matrix


class GridBatch(NamedTuple):
    """Labelled padded grids: ``collision bool (B, P, P)``, ``optimal bool (B, 3, P, P)``,
    ``live bool (B, P, P)`` (cells with a schedule that are not the goal), ``cost_to_go
    int32 (B, P, P)`` (-1: no schedule or padding) and ``inside bool (B, P, P)`` (the matrix's
    cells, not the padding)."""

    collision: np.ndarray
    optimal: np.ndarray
    live: np.ndarray
    cost_to_go: np.ndarray
    inside: np.ndarray


def grid_batch(matrices: list[np.ndarray], n_pad: int) -> GridBatch:
    """Pad and label a list of matrices."""
    grids = np.stack([pad_matrix(m, n_pad) for m in matrices])
    ctg = np.stack([padded_cost_to_go(m, n_pad) for m in matrices])
    inside = np.zeros(grids.shape, dtype=np.bool_)
    for b, m in enumerate(matrices):
        inside[b, n_pad - m.shape[0]:, n_pad - m.shape[1]:] = True
    return GridBatch(grids, optimal_action_mask(ctg), ctg > 0, ctg, inside)


def states_from_grids(batch: GridBatch, rng: np.random.Generator, per_grid: int):
    """Random live states of each grid: ``(obs uint8 (N, P, P, 2), optimal bool (N, 3))``."""
    obs, opt = [], []
    for b in range(len(batch.collision)):
        cells = np.argwhere(batch.live[b])
        pick = cells[rng.integers(len(cells), size=per_grid)]
        grid = np.broadcast_to(batch.collision[b], (per_grid,) + batch.collision[b].shape)
        obs.append(source_observation(grid, pick))
        opt.append(batch.optimal[b][:, pick[:, 0], pick[:, 1]].T)
    return np.concatenate(obs), np.concatenate(opt)


def local_states(matrix: np.ndarray, rng: np.random.Generator, spec: ViewSpec, count: int,
                 path_share: float = 0.5):
    """Labelled egocentric states of one matrix: ``(window, goal, optimal bool (N, 3))``.

    Half (``path_share``) lie on or beside an optimal schedule (where a good policy is), the
    rest anywhere a schedule still exists (where a mistaken policy may end up).
    """
    from scheduler import cost_to_go_2d

    ctg = cost_to_go_2d(matrix)
    optimal = optimal_action_mask(ctg)
    live = np.argwhere(ctg > 0)
    n_path = int(count * path_share)
    path = greedy_expert_path(ctg, optimal)[:-1]
    pick_path = path[rng.integers(len(path), size=n_path)]
    jitter = rng.integers(-3, 4, size=pick_path.shape)
    near = np.clip(pick_path + jitter, 0, np.array(matrix.shape) - 1)
    near = np.where((ctg[near[:, 0], near[:, 1]] > 0)[:, None], near, pick_path)
    pick = np.concatenate([near, live[rng.integers(len(live), size=count - n_path)]])
    window, goal = MatrixView(matrix, spec).observe(pick)
    return window, goal, optimal[:, pick[:, 0], pick[:, 1]].T


def greedy_expert_path(ctg: np.ndarray, optimal: np.ndarray) -> np.ndarray:
    """One optimal schedule ``int64 (S, 2)`` (prefers the diagonal) from the labels."""
    n1, n2 = ctg.shape
    i = j = 0
    out = [(0, 0)]
    moves = ((2, 1, 1), (0, 1, 0), (1, 0, 1))
    while (i, j) != (n1 - 1, n2 - 1):
        for a, di, dj in moves:
            if optimal[a, i, j]:
                i, j = i + di, j + dj
                break
        else:  # pragma: no cover - ctg[0, 0] >= 0 guarantees a label on the way
            raise RuntimeError("expert path: no optimal action at a live cell")
        out.append((i, j))
    return np.array(out, dtype=np.int64)


class LocalExpertPool:
    """A rolling pool of labelled matrices for egocentric pre-training.

    Labelling a fresh real-like matrix (generator, exact cost-to-go, one optimal schedule)
    costs milliseconds, so the pool keeps ``size`` of them and replaces ``refresh`` per batch;
    each batch takes states from ``per_batch`` pool matrices: on or beside the expert's
    schedule, anywhere a schedule still exists, and (DAgger) where the learner itself went
    (``add_visited``), in equal shares.
    """

    def __init__(self, source, rng: np.random.Generator, spec: ViewSpec, size: int = 96,
                 refresh: int = 2, per_batch: int = 8) -> None:
        self.source, self.rng, self.spec = source, rng, spec
        self.size, self.refresh, self.per_batch = size, refresh, per_batch
        self.items: list[tuple] = [self._label(np.asarray(source.draw(rng))) for _ in range(size)]
        self.visited: list[np.ndarray | None] = [None] * size
        self.cursor = 0

    def _label(self, matrix: np.ndarray) -> tuple:
        from scheduler import cost_to_go_2d

        ctg = cost_to_go_2d(matrix)
        optimal = optimal_action_mask(ctg)
        path = greedy_expert_path(ctg, optimal)[:-1]
        return MatrixView(matrix, self.spec), optimal, np.argwhere(ctg > 0), path, ctg

    def batch(self, count: int):
        """``(window, goal, optimal bool (count, 3))`` drawn from the pool."""
        for _ in range(self.refresh):
            self.items[self.cursor] = self._label(np.asarray(self.source.draw(self.rng)))
            self.visited[self.cursor] = None
            self.cursor = (self.cursor + 1) % self.size
        picks = self.rng.integers(self.size, size=self.per_batch)
        per = max(1, count // self.per_batch)
        windows, goals, labels = [], [], []
        for k in picks:
            view, optimal, live, path, ctg = self.items[k]
            seen = self.visited[k]
            n_seen = per // 3 if seen is not None else 0
            n_path = (per - n_seen) // 2
            on = path[self.rng.integers(len(path), size=n_path)]
            near = np.clip(on + self.rng.integers(-3, 4, size=on.shape), 0,
                           np.array(view.shape) - 1)
            near = np.where((ctg[near[:, 0], near[:, 1]] > 0)[:, None], near, on)
            parts = [near, live[self.rng.integers(len(live), size=per - n_path - n_seen)]]
            if n_seen:
                parts.append(seen[self.rng.integers(len(seen), size=n_seen)])
            pos = np.concatenate(parts)
            w, g = view.observe(pos)
            windows.append(w)
            goals.append(g)
            labels.append(optimal[:, pos[:, 0], pos[:, 1]].T)
        return (np.concatenate(windows), np.clip(np.concatenate(goals), -1.0, 1.0),
                np.concatenate(labels))

    def add_visited(self, k: int, path: np.ndarray) -> None:
        """Record the learner's states ``int64 (S, 2)`` on pool matrix ``k`` (live ones only)."""
        ctg = self.items[k][4]
        path = path[(path[:, 0] < ctg.shape[0]) & (path[:, 1] < ctg.shape[1])]
        path = path[ctg[path[:, 0], path[:, 1]] > 0]
        if len(path):
            old = self.visited[k]
            self.visited[k] = path if old is None else np.concatenate([old, path])[-4096:]

    def matrix(self, k: int) -> np.ndarray:
        return self.items[k][0].collision
