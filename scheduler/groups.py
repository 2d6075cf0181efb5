"""Independent groups of robots: split a coordination space, solve each group, merge.

Two robots interact only through their pair matrix. A pair *binds* when some collision cell of
it can be reached: some monotone, wait-respecting path of the two robots alone, starting at
(0, 0) and running over free cells of that matrix, steps onto it. A pair with no collision
cell never binds, nor does one whose collision cells all lie beyond the region of free cells
that such paths can reach from the start (the first collision cell on the projection of any
schedule would have a free, reachable predecessor). The robots linked by binding pairs form
the groups (connected components).

Every joint schedule projects onto a schedule of each group, so the joint makespan is at least
the largest group optimum. Running each group's optimal schedule from time 0, a finished group
waiting at its last step (always allowed), reaches that bound; no non-binding pair is ever hit
(the projection argument above), so the merged path is an optimal joint schedule. The merged
path is still checked against every pair before it is returned.

Cost: one union-find over the pairs, plus (for a pair that has collision cells) one pass over
its matrix that stops at the first reachable collision cell. Memory is that of the inputs: the
product of step counts of robots in different groups never appears anywhere.
"""

from __future__ import annotations

from collections.abc import Callable

import numba
import numpy as np

from .space import CoordinationSpace


@numba.njit(cache=True, nogil=True)
def _reaches_collision(collision, wait0, wait1):  # pragma: no cover - compiled
    """True when a monotone wait-respecting path over free cells from (0, 0) can step onto a
    collision cell (or (0, 0) itself collides). One pass, stops at the first such cell."""
    n1, n2 = collision.shape
    if collision[0, 0]:
        return True
    prev = np.zeros(n2, dtype=np.bool_)
    cur = np.zeros(n2, dtype=np.bool_)
    for i in range(n1):
        any_reached = False
        for j in range(n2):
            if i == 0 and j == 0:
                cur[0] = True
                any_reached = True
                continue
            # robot 0 runs (i-1 -> i) while robot 1 waits at j; robot 1 runs while robot 0
            # waits at i; or both run
            reach = (i > 0 and prev[j] and wait1[j]) or (j > 0 and cur[j - 1] and wait0[i]) \
                or (i > 0 and j > 0 and prev[j - 1])
            if collision[i, j]:
                if reach:
                    return True
                cur[j] = False
            else:
                cur[j] = reach
                any_reached = any_reached or reach
        if not any_reached:
            return False  # nothing of this row is reachable, nothing below it either
        prev, cur = cur, prev
    return False


def binding_pairs(space: CoordinationSpace) -> list[tuple[int, int]]:
    """The pairs (a < b) whose collision cells a schedule of the two robots can reach."""
    out = []
    for (a, b), m in space.pair_matrices.items():
        if not m.any():
            continue
        # a tiled matrix (scheduler.TiledMatrix) counts as binding when it has a True cell:
        # joining two groups that need not be joined only costs time, never the optimum
        if not isinstance(m, np.ndarray) or _reaches_collision(m, space.can_wait[a],
                                                               space.can_wait[b]):
            out.append((a, b))
    return out


def interaction_groups(space: CoordinationSpace) -> tuple[tuple[int, ...], ...]:
    """Robots linked by binding pairs, as sorted tuples ordered by their first robot."""
    return linked_groups(space.n_robots, binding_pairs(space))


def linked_groups(n_robots: int, links) -> tuple[tuple[int, ...], ...]:
    """Robots ``0 .. n_robots - 1`` joined by chains of ``links`` (pairs ``(a, b)``): the
    connected components, as sorted tuples ordered by their first robot (a robot without
    links is a group of its own)."""
    parent = list(range(n_robots))

    def root(r: int) -> int:
        while parent[r] != r:
            parent[r] = parent[parent[r]]
            r = parent[r]
        return r

    for a, b in links:
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    groups: dict[int, list[int]] = {}
    for r in range(n_robots):
        groups.setdefault(root(r), []).append(r)
    return tuple(tuple(g) for g in sorted(groups.values()))


def subspace(space: CoordinationSpace, robots: tuple[int, ...]) -> CoordinationSpace:
    """The coordination space of ``robots`` (>= 2) alone: their steps, pairs and wait masks."""
    index = {r: k for k, r in enumerate(robots)}
    pairs = {(index[a], index[b]): m for (a, b), m in space.pair_matrices.items()
             if a in index and b in index}
    return CoordinationSpace(tuple(space.step_counts[r] for r in robots), pairs,
                             tuple(space.can_wait[r] for r in robots))


GroupSolver = Callable[[CoordinationSpace], tuple[np.ndarray | None, int, tuple | None]]


def solve_groups(space: CoordinationSpace, groups: tuple[tuple[int, ...], ...],
                 solve_group: GroupSolver):
    """Solve each group with ``solve_group(subspace) -> (path or None, visited, farthest)`` and
    merge: ``(joint path int64 (S, k) or None, visited, farthest joint state or None)``.

    A robot alone in its group runs its program without waiting. When a group has no schedule,
    the farthest joint state is that group's farthest state with every other robot at its goal
    (the others can always finish); None when that group's start collides.
    """
    k = space.n_robots
    paths: list[tuple[tuple[int, ...], np.ndarray]] = []
    visited = 0
    blocked: tuple[tuple[int, ...], tuple | None] | None = None
    for robots in groups:
        if len(robots) == 1:
            n = space.step_counts[robots[0]]
            paths.append((robots, np.arange(n, dtype=np.int64)[:, None]))
            visited += n
            continue
        path, seen, far = solve_group(subspace(space, robots))
        visited += int(seen)
        if path is None:
            if blocked is None:
                blocked = (robots, far)
            continue
        paths.append((robots, np.asarray(path, dtype=np.int64)))
    if blocked is not None:
        robots, far = blocked
        if far is None:
            return None, visited, None
        state = list(space.goal)
        for r, s in zip(robots, far, strict=True):
            state[r] = int(s)
        return None, visited, tuple(state)
    length = max(len(p) for _, p in paths)
    joint = np.empty((length, k), dtype=np.int64)
    for robots, p in paths:
        joint[:len(p), list(robots)] = p
        joint[len(p):, list(robots)] = p[-1]  # finished: waits at its last step
    return joint, visited, space.goal
