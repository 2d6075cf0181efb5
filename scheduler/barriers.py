"""Ordering constraints between robots' programs as blocked cells of the pair matrices.

A barrier ``(waiting, wait_step, passing, pass_step)`` (plain ints; e.g. ``jobs.Barrier``)
says: robot ``waiting`` may not go beyond its step ``wait_step`` while robot ``passing`` is
before its step ``pass_step``. In the pair's coordination space that forbids exactly the
cells ``(s_waiting > wait_step) & (s_passing < pass_step)``, a rectangle; ORing it into the
pair matrix keeps every solver unchanged and exact (the schedule's path never enters it).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from .errors import ScheduleInputError
from .tiled import TiledMatrix


def with_barriers(step_counts: Sequence[int],
                  pair_matrices: Mapping[tuple[int, int], np.ndarray],
                  barriers: Iterable[Sequence[int]]) -> dict[tuple[int, int], np.ndarray]:
    """``pair_matrices`` ``{(a, b): bool (n_a, n_b)}`` (a < b) with every barrier's cells
    blocked. Pairs without a barrier are passed through (not copied); a pair with one is a
    new array (the inputs are never changed); a missing pair gets a matrix of its own. A
    :class:`~scheduler.tiled.TiledMatrix` stays tiled (its stored tiles get the cells)."""
    counts = [int(n) for n in step_counts]
    out = dict(pair_matrices)
    copied: set[tuple[int, int]] = set()
    tiled: dict[tuple[int, int], list] = {}
    for bar in barriers:
        w, ws, p, ps = (int(v) for v in bar)
        if not (0 <= w < len(counts) and 0 <= p < len(counts)) or w == p:
            raise ScheduleInputError(f"barrier {tuple(bar)}: robots must differ and lie in "
                                     f"[0, {len(counts)})")
        if not (0 <= ws < counts[w] and 0 <= ps < counts[p]):
            raise ScheduleInputError(f"barrier {tuple(bar)}: steps outside the programs "
                                     f"({counts[w]} and {counts[p]} steps)")
        key = (min(w, p), max(w, p))
        if isinstance(out.get(key), TiledMatrix):
            tiled.setdefault(key, []).append(_rectangle(w < p, ws, ps))
            continue
        if key not in copied:
            m = out.get(key)
            out[key] = (np.zeros((counts[key[0]], counts[key[1]]), dtype=np.bool_) if m is None
                        else np.array(m, dtype=np.bool_, copy=True))
            copied.add(key)
        if w < p:  # rows are the waiting robot's steps
            out[key][ws + 1:, :ps] = True
        else:
            out[key][:ps, ws + 1:] = True
    for key, rects in tiled.items():
        out[key] = out[key].with_rectangles(rects)
    return out


def _rectangle(rows_wait: bool, ws: int, ps: int) -> tuple[int, int, int, int]:
    """The blocked cells of one barrier in its pair's matrix, ``(i0, i1, j0, j1)`` half-open
    (``rows_wait``: the waiting robot's steps are the rows)."""
    big = 1 << 62
    return (ws + 1, big, 0, ps) if rows_wait else (0, ps, ws + 1, big)


def pair_barriers(barriers: Iterable[Sequence[int]], a: int, b: int) -> list[tuple[int, ...]]:
    """The barriers between robots ``a`` and ``b`` (either waiting)."""
    return [tuple(int(v) for v in bar) for bar in barriers
            if {int(bar[0]), int(bar[2])} == {int(a), int(b)}]


def barrier_rows(shape: tuple[int, int], barriers: Iterable[Sequence[int]], a: int, b: int
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per row of pair ``(a, b)``'s matrix (a < b, rows: robot a), the columns that no barrier
    blocks: ``[lo, hi)`` as ``int64 (n_a,)`` each (empty when ``lo >= hi``). Every barrier
    blocks a column prefix of the rows after its wait step (robot a waits) or a column suffix
    of the rows before its pass step (robot b waits), so the union is exactly the cells
    outside ``[lo, hi)``; both bounds rise with the row (the staircase of ply blocks)."""
    n_a, n_b = (int(x) for x in shape)
    lo = np.zeros(n_a, dtype=np.int64)
    hi = np.full(n_a, n_b, dtype=np.int64)
    for w, ws, p, ps in pair_barriers(barriers, a, b):
        if w == a:  # rows > ws: columns < ps blocked
            lo[ws + 1:] = np.maximum(lo[ws + 1:], ps)
        else:  # rows < ps: columns > ws blocked
            hi[:ps] = np.minimum(hi[:ps], ws + 1)
    return lo, hi


def barrier_tiles(shape: tuple[int, int], barriers: Iterable[Sequence[int]], a: int, b: int,
                  tile: int) -> np.ndarray:
    """``bool (R, C)`` over the ``tile x tile`` grid of pair ``(a, b)``'s matrix: True where
    every cell of the tile is blocked by the barriers (a collision stage need not compute
    it: its cells are True by rule, whatever the geometry)."""
    n_a, n_b = (int(x) for x in shape)
    lo, hi = barrier_rows(shape, barriers, a, b)
    rows, cols = -(-n_a // tile), -(-n_b // tile)
    j0 = np.arange(cols, dtype=np.int64) * tile
    j1 = np.minimum(j0 + tile, n_b)
    out = np.ones((rows, cols), dtype=bool)
    for r in range(rows):
        seg_lo, seg_hi = lo[r * tile:(r + 1) * tile], hi[r * tile:(r + 1) * tile]
        # tile column c has a free cell in row i iff max(lo_i, j0) < min(hi_i, j1); with
        # lo and hi non-decreasing in i this is tested on every row of the segment
        free = (np.maximum(seg_lo[:, None], j0[None, :])
                < np.minimum(seg_hi[:, None], j1[None, :])).any(axis=0)
        out[r] = ~free
    return out
