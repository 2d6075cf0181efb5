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


def with_barriers(step_counts: Sequence[int],
                  pair_matrices: Mapping[tuple[int, int], np.ndarray],
                  barriers: Iterable[Sequence[int]]) -> dict[tuple[int, int], np.ndarray]:
    """``pair_matrices`` ``{(a, b): bool (n_a, n_b)}`` (a < b) with every barrier's cells
    blocked. Pairs without a barrier are passed through (not copied); a pair with one is a
    new array (the inputs are never changed); a missing pair gets a matrix of its own."""
    counts = [int(n) for n in step_counts]
    out = dict(pair_matrices)
    copied: set[tuple[int, int]] = set()
    for bar in barriers:
        w, ws, p, ps = (int(v) for v in bar)
        if not (0 <= w < len(counts) and 0 <= p < len(counts)) or w == p:
            raise ScheduleInputError(f"barrier {tuple(bar)}: robots must differ and lie in "
                                     f"[0, {len(counts)})")
        if not (0 <= ws < counts[w] and 0 <= ps < counts[p]):
            raise ScheduleInputError(f"barrier {tuple(bar)}: steps outside the programs "
                                     f"({counts[w]} and {counts[p]} steps)")
        key = (min(w, p), max(w, p))
        if key not in copied:
            m = out.get(key)
            out[key] = (np.zeros((counts[key[0]], counts[key[1]]), dtype=np.bool_) if m is None
                        else np.array(m, dtype=np.bool_, copy=True))
            copied.add(key)
        if w < p:  # rows are the waiting robot's steps
            out[key][ws + 1:, :ps] = True
        else:
            out[key][:ps, ws + 1:] = True
    return out
