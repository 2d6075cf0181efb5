"""Time warping: which program step each robot is at, frame by frame.

A schedule is a monotone path of *states* through the coordination space: ``path (S, k)``
int, ``path[0] = (0, ..., 0)``, ``path[-1] = (n_1 - 1, ..., n_k - 1)``, and between two
consecutive states every robot advances by 0 (waits) or 1 (runs one 4 ms step). The makespan
is the number of moves, ``S - 1``.

A recording shows one frame per state: frame ``f`` (timeline ``frame``) is state ``f`` and
lies at ``f * dt_s`` seconds (timeline ``time``). So a schedule with makespan ``M`` gives
``M + 1`` frames spanning ``M * dt_s`` seconds: frame 0 is the start, frame ``M`` the goal.

Pure functions on integer arrays; nothing here knows about geometry or Rerun.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from robots.errors import InputFileError


def validate_path(path: np.ndarray, step_counts: Sequence[int], where: str = "schedule") -> \
        np.ndarray:
    """Check a schedule path and return it as ``int64 (S, k)``.

    Raises :class:`InputFileError` naming the first bad state when the path does not start at
    the origin, end at the goal, or move each robot by 0 or 1 step per move (at least one).
    """
    counts = np.asarray(step_counts, dtype=np.int64)
    try:
        states = np.asarray(path, dtype=np.int64)
    except (TypeError, ValueError) as exc:
        raise InputFileError(f"{where}: path is not an integer array ({exc})") from None
    if states.ndim != 2 or states.shape[1] != counts.size or states.shape[0] < 1:
        raise InputFileError(
            f"{where}: path must have shape (S, {counts.size}) for {counts.size} robots, "
            f"got {states.shape}")
    if np.any(states[0] != 0):
        raise InputFileError(f"{where}: path starts at {states[0].tolist()}, not at the origin")
    if np.any(states[-1] != counts - 1):
        raise InputFileError(
            f"{where}: path ends at {states[-1].tolist()}, not at the goal "
            f"{(counts - 1).tolist()} (the programs' last steps)")
    moves = np.diff(states, axis=0)
    bad = np.flatnonzero(np.any((moves < 0) | (moves > 1), axis=1) | ~np.any(moves, axis=1))
    if bad.size:
        s = int(bad[0])
        raise InputFileError(
            f"{where}: move {s} goes from state {states[s].tolist()} to "
            f"{states[s + 1].tolist()}; every robot must advance by 0 or 1 step and at least "
            "one robot must advance")
    return states


def unscheduled_states(step_counts: Sequence[int]) -> np.ndarray:
    """All robots start together and never wait: ``int64 (max(n_k), k)``.

    A robot that has finished its program stands at its last step.
    """
    counts = np.asarray(step_counts, dtype=np.int64)
    frames = np.arange(int(counts.max()), dtype=np.int64)
    return np.minimum(frames[:, None], counts[None, :] - 1)


def sequential_states(step_counts: Sequence[int]) -> np.ndarray:
    """The sequential baseline: robot 0 runs its whole program, then robot 1, ...

    ``int64 (sum(n_k - 1) + 1, k)``; robots that have not started stand at step 0.
    """
    counts = np.asarray(step_counts, dtype=np.int64)
    rows = [np.zeros((1, counts.size), dtype=np.int64)]
    current = np.zeros(counts.size, dtype=np.int64)
    for k, n in enumerate(counts):
        block = np.repeat(current[None, :], int(n) - 1, axis=0)
        block[:, k] = np.arange(1, int(n), dtype=np.int64)
        rows.append(block)
        current = current.copy()
        current[k] = n - 1
    return np.concatenate(rows, axis=0)


def wait_mask(states: np.ndarray, step_counts: Sequence[int]) -> np.ndarray:
    """``bool (S, k)``: robot k waits at frame f (it did not advance into state f although it
    has not finished its program). Frame 0 waits for nobody."""
    counts = np.asarray(step_counts, dtype=np.int64)
    mask = np.zeros(states.shape, dtype=bool)
    if states.shape[0] > 1:
        still = np.diff(states, axis=0) == 0
        unfinished = states[:-1] < counts[None, :] - 1
        mask[1:] = still & unfinished
    return mask


def waits_per_robot(states: np.ndarray, step_counts: Sequence[int]) -> np.ndarray:
    """``int64 (k,)``: the number of moves (4 ms steps) each robot spends waiting."""
    return wait_mask(states, step_counts).sum(axis=0).astype(np.int64)
