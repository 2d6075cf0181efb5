"""The result of every solver (``Schedule``), its costs and baselines, and the path checker."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.clock import DT_S

from .errors import ScheduleInputError
from .space import CoordinationSpace


@dataclass(frozen=True)
class Schedule:
    """A collision-free schedule (or the record that none exists).

    ``path``: ``int64 (S, k)`` states from the origin (0, ..., 0) to the goal; consecutive
    states differ by one move (each robot advances 0 or 1 step, at least one advances).
    ``makespan_steps`` = S - 1 moves of 4 ms; ``seconds`` = makespan x 0.004.
    ``weighted_cost``: the source's weight, 1 per move plus 1 per waiting robot (2-D: diagonal
    1, straight 2). ``visited``: vertices settled (graph search), states expanded (n-D A*),
    cells of the table (dp) or states played (learned policies). ``sequential_steps``:
    makespan of running the robots one after the other; ``sequential_free`` whether that is
    collision-free. ``diagonal_free``: whether all robots running from the start without
    waiting is collision-free. ``groups``: the independent robot groups solved one by one
    (``scheduler.groups``; one group of all robots when nothing split). ``feasible`` False (with
    an empty path, makespan -1 and ``farthest_state``) only when asked not to raise.
    ``waits_in_motion``, ``switches``: the tie-break's secondary costs (robot-steps waited at
    moving steps; run/wait switches), set when the solver was given the ``moving`` masks.
    ``optimal`` False when the exact n-robot A* ran out of its budget (``solve``'s
    ``time_budget_s`` or ``max_bytes``) and a fallback found the path: then
    ``lower_bound_steps`` <= the optimum <= ``makespan_steps`` is proven and ``gap`` =
    makespan / lower bound - 1 (``weight``: the w of that search, makespan <= w x optimum;
    for prioritized planning, its makespan / lower bound). ``fallback``: how that schedule
    was found (prioritized planning and its order, a weighted A*, one robot after the other).
    """

    path: np.ndarray
    makespan_steps: int
    weighted_cost: int
    seconds: float
    solve_seconds: float
    visited: int
    algo: str
    sequential_steps: int
    sequential_free: bool
    diagonal_free: bool
    feasible: bool
    representation: str = ""
    farthest_state: tuple[int, ...] | None = None
    groups: tuple[tuple[int, ...], ...] = ()
    waits_in_motion: int | None = None
    switches: int | None = None
    optimal: bool = True
    lower_bound_steps: int | None = None
    weight: float | None = None
    fallback: str | None = None

    @property
    def gap(self) -> float | None:
        """``makespan / lower bound - 1`` of a budgeted (not proven optimal) schedule."""
        if self.optimal or self.lower_bound_steps is None:
            return None
        return self.makespan_steps / max(1, self.lower_bound_steps) - 1.0

    def to_json(self) -> dict:
        """Plain JSON-able dict (the keys of ``sim schedule --json``)."""
        return {
            "algo": self.algo,
            "representation": self.representation,
            "feasible": self.feasible,
            "makespan_steps": self.makespan_steps,
            "weighted_cost": self.weighted_cost,
            "seconds": self.seconds if self.feasible else None,
            "solve_seconds": self.solve_seconds,
            "visited": self.visited,
            "sequential_steps": self.sequential_steps,
            "sequential_free": self.sequential_free,
            "diagonal_free": self.diagonal_free,
            "farthest_state": None if self.farthest_state is None else list(self.farthest_state),
            "groups": [list(g) for g in self.groups],
            "waits_in_motion": self.waits_in_motion,
            "switches": self.switches,
        } | ({} if self.optimal else {
            # only where the budget ran out, so that exact results keep their bytes
            "optimal": False, "lower_bound_steps": self.lower_bound_steps,
            "gap": round(self.gap, 6), "weight": self.weight,
            "fallback": self.fallback}) | {
            "path": self.path.tolist(),
        }


def weighted_cost(path: np.ndarray) -> int:
    """Sum over moves of 1 + the number of robots that wait (2-D: diagonal 1, straight 2)."""
    if len(path) < 2:
        return 0
    # the robots' advances telescope: sum over moves = last state - first state
    k = path.shape[1]
    return int((len(path) - 1) * (1 + k) - int(np.sum(path[-1]) - np.sum(path[0])))


def sequential_path(step_counts: tuple[int, ...]) -> np.ndarray:
    """Robot 0 runs all its steps, then robot 1, ... (the others wait): ``int64 (S, k)``."""
    counts = np.array(step_counts, dtype=np.int64)
    k = counts.size
    total = int((counts - 1).sum())
    t = np.arange(total + 1, dtype=np.int64)[:, None]
    before = np.concatenate([[0], np.cumsum(counts - 1)[:-1]])[None, :]  # moves of earlier robots
    return np.clip(t - before, 0, (counts - 1)[None, :]).reshape(total + 1, k)


def diagonal_path(step_counts: tuple[int, ...]) -> np.ndarray:
    """All robots start together and never wait (a finished robot stays at its last step)."""
    t = np.arange(max(step_counts), dtype=np.int64)[:, None]
    return np.minimum(t, np.array(step_counts, dtype=np.int64)[None, :] - 1)


def sequential_free(space: CoordinationSpace) -> bool:
    """Whether ``sequential_path`` is a valid schedule of ``space``, from the cells it visits.

    Robot a runs while b > a waits at step 0, then waits at its last step while b runs: per
    pair that is column 0 and the last row of the pair's matrix. Robot r waits at its step 0
    while earlier robots run (its last step always allows waiting).
    """
    for m in space.pair_matrices.values():
        if m[:, 0].any() or m[-1, :].any():
            return False
    moved = 0
    for n, mask in zip(space.step_counts, space.can_wait, strict=True):
        if moved and not mask[0]:
            return False
        moved += n - 1
    return True


def diagonal_free(space: CoordinationSpace) -> bool:
    """Whether ``diagonal_path`` is a valid schedule of ``space`` (robots only wait at their
    last step, which is always allowed): per pair, the cells (min(t, n_a-1), min(t, n_b-1))."""
    for (a, b), m in space.pair_matrices.items():
        na, nb = m.shape
        t = np.arange(max(na, nb))
        if m[np.minimum(t, na - 1), np.minimum(t, nb - 1)].any():
            return False
    return True


def path_problem(space: CoordinationSpace, path: np.ndarray) -> str | None:
    """Why ``path`` is not a valid schedule of ``space`` (a sentence), or None when it is."""
    p = np.asarray(path)
    k = space.n_robots
    if p.ndim != 2 or p.shape[1] != k or p.shape[0] < 1:
        return f"path must have shape (S, {k}), got {p.shape}"
    if not np.issubdtype(p.dtype, np.integer):
        return f"path must hold integers, got {p.dtype}"
    counts = np.array(space.step_counts)
    if (p < 0).any() or (p >= counts).any():
        s = int(np.flatnonzero(((p < 0) | (p >= counts)).any(axis=1))[0])
        return f"state {s} {p[s].tolist()} is out of bounds {space.step_counts}"
    if tuple(p[0]) != space.origin:
        return f"path starts at {p[0].tolist()}, not at the origin {list(space.origin)}"
    if tuple(p[-1]) != space.goal:
        return f"path ends at {p[-1].tolist()}, not at the goal {list(space.goal)}"
    d = np.diff(p, axis=0)
    bad = np.flatnonzero(((d != 0) & (d != 1)).any(axis=1) | (d.sum(axis=1) == 0))
    if bad.size:
        s = int(bad[0])
        return f"move {s} from {p[s].tolist()} to {p[s + 1].tolist()} is not a unit move"
    hit = space.collides_many(p)
    if hit.any():
        s = int(np.flatnonzero(hit)[0])
        return f"state {s} {p[s].tolist()} is in collision"
    for r, mask in enumerate(space.can_wait):
        waiting = d[:, r] == 0
        bad_wait = waiting & ~mask[p[:-1, r]]
        if bad_wait.any():
            s = int(np.flatnonzero(bad_wait)[0])
            return f"robot {r} waits at its step {int(p[s, r])} (move {s}) where it may not"
    return None


def check_path(space: CoordinationSpace, path: np.ndarray) -> None:
    """Raise ``ScheduleInputError`` naming the first problem when ``path`` is not valid."""
    problem = path_problem(space, path)
    if problem is not None:
        raise ScheduleInputError(f"invalid schedule: {problem}")


def make_schedule(space: CoordinationSpace, path: np.ndarray | None, *, algo: str,
                  solve_seconds: float, visited: int, representation: str = "",
                  farthest_state: tuple[int, ...] | None = None,
                  groups: tuple[tuple[int, ...], ...] | None = None) -> Schedule:
    """Assemble a ``Schedule`` with costs and baselines (``path`` None = infeasible)."""
    common = dict(
        solve_seconds=float(solve_seconds), visited=int(visited), algo=algo,
        sequential_steps=sum(space.step_counts) - space.n_robots,
        sequential_free=sequential_free(space),
        diagonal_free=diagonal_free(space),
        representation=representation,
        groups=(tuple(range(space.n_robots)),) if groups is None else tuple(groups),
    )
    if path is None:
        return Schedule(path=np.zeros((0, space.n_robots), dtype=np.int64), makespan_steps=-1,
                        weighted_cost=-1, seconds=float("nan"), feasible=False,
                        farthest_state=farthest_state, **common)
    path = np.ascontiguousarray(path, dtype=np.int64)
    makespan = len(path) - 1
    return Schedule(path=path, makespan_steps=makespan, weighted_cost=weighted_cost(path),
                    seconds=makespan * DT_S, feasible=True, farthest_state=space.goal, **common)
