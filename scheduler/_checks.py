"""Boundary checks shared by every solver: collision matrices and wait masks."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ScheduleInputError


def as_collision_matrix(matrix: object, what: str = "collision matrix") -> np.ndarray:
    """``matrix`` as a C-contiguous ``bool (n1, n2)`` array (True = collision), or a clear error.

    Accepts bool arrays and integer arrays holding only 0 and 1; refuses floats, other shapes,
    empty axes. A :class:`~scheduler.tiled.TiledMatrix` (checked when built) passes as it is.
    """
    from .tiled import TiledMatrix

    if isinstance(matrix, TiledMatrix):
        return matrix
    arr = np.asarray(matrix)
    if arr.ndim != 2:
        raise ScheduleInputError(f"{what}: expected a 2-D array (n1, n2), got shape {arr.shape}")
    if arr.shape[0] < 1 or arr.shape[1] < 1:
        raise ScheduleInputError(f"{what}: empty axis in shape {arr.shape}")
    if arr.dtype != np.bool_:
        if not np.issubdtype(arr.dtype, np.integer):
            raise ScheduleInputError(
                f"{what}: expected dtype bool (True = collision), got {arr.dtype}"
            )
        if arr.size and (arr.min() < 0 or arr.max() > 1):
            raise ScheduleInputError(
                f"{what}: integer matrix must hold only 0 and 1 (found values in "
                f"[{arr.min()}, {arr.max()}])"
            )
        arr = arr.astype(np.bool_)
    return np.ascontiguousarray(arr)


def wait_masks(
    can_wait: Sequence[object] | None, step_counts: Sequence[int]
) -> tuple[np.ndarray, ...]:
    """One ``bool (n_k,)`` wait mask per robot (default: waiting allowed everywhere).

    ``can_wait[k][s]`` says whether robot k may pause at its step s while others move. A robot
    at its last step has finished its program, so it may always wait there: that entry is
    forced to True (otherwise a robot that finishes first could never let the others finish).
    """
    counts = tuple(int(n) for n in step_counts)
    if can_wait is None:
        return tuple(np.ones(n, dtype=np.bool_) for n in counts)
    if len(can_wait) != len(counts):
        raise ScheduleInputError(
            f"can_wait: expected one mask per robot ({len(counts)}), got {len(can_wait)}"
        )
    out = []
    for k, (mask, n) in enumerate(zip(can_wait, counts, strict=True)):
        if mask is None:
            out.append(np.ones(n, dtype=np.bool_))
            continue
        m = np.asarray(mask)
        if m.shape != (n,):
            raise ScheduleInputError(
                f"can_wait[{k}] (robot {k}): expected shape ({n},), got {m.shape}"
            )
        if m.dtype != np.bool_:
            if not np.issubdtype(m.dtype, np.integer) or (m.size and (m.min() < 0 or m.max() > 1)):
                raise ScheduleInputError(
                    f"can_wait[{k}] (robot {k}): expected bool values, got dtype {m.dtype}"
                )
        m = np.array(m, dtype=np.bool_, copy=True)
        m[-1] = True
        out.append(np.ascontiguousarray(m))
    return tuple(out)
