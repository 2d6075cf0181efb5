"""Brute-force references for the scheduler tests (independent of the solvers)."""

from __future__ import annotations

import itertools
from collections import deque

import numpy as np


def moves(k: int):
    return [m for m in itertools.product((0, 1), repeat=k) if any(m)]


def allowed(state, move, counts, collide, can_wait) -> tuple | None:
    nxt = tuple(s + d for s, d in zip(state, move, strict=True))
    if any(n >= c for n, c in zip(nxt, counts, strict=True)):
        return None
    for r, d in enumerate(move):
        if d == 0 and can_wait is not None and not (can_wait[r][state[r]] or
                                                    state[r] == counts[r] - 1):
            return None
    if collide(nxt):
        return None
    return nxt


def all_paths_2d(collision: np.ndarray, can_wait=None):
    """Every collision-free monotone path (list of states) of a small 2-D matrix."""
    counts = collision.shape
    goal = (counts[0] - 1, counts[1] - 1)

    def collide(s):
        return bool(collision[s])

    if collide((0, 0)):
        return []
    out = []

    def rec(path):
        s = path[-1]
        if s == goal:
            out.append(list(path))
            return
        for m in moves(2):
            nxt = allowed(s, m, counts, collide, can_wait)
            if nxt is not None:
                path.append(nxt)
                rec(path)
                path.pop()

    rec([(0, 0)])
    return out


def brute_makespan_2d(collision: np.ndarray, can_wait=None) -> int:
    paths = all_paths_2d(collision, can_wait)
    return min((len(p) - 1 for p in paths), default=-1)


def brute_weighted_2d(collision: np.ndarray, can_wait=None) -> int:
    """The source's weight (diagonal 1, straight 2), minimised over all paths."""
    best = -1
    for p in all_paths_2d(collision, can_wait):
        w = sum(1 if (b[0] - a[0]) + (b[1] - a[1]) == 2 else 2 for a, b in zip(p, p[1:]))
        best = w if best < 0 else min(best, w)
    return best


def bfs_makespan(counts, collide, can_wait=None) -> int:
    """Breadth-first search over the dense space (unit moves): the exact makespan."""
    counts = tuple(counts)
    k = len(counts)
    start = (0,) * k
    goal = tuple(c - 1 for c in counts)
    if collide(start):
        return -1
    seen = {start: 0}
    queue = deque([start])
    while queue:
        s = queue.popleft()
        if s == goal:
            return seen[s]
        for m in moves(k):
            nxt = allowed(s, m, counts, collide, can_wait)
            if nxt is not None and nxt not in seen:
                seen[nxt] = seen[s] + 1
                queue.append(nxt)
    return -1
