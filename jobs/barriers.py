"""Ply barriers across units: no course of a ply starts before every earlier ply is laid.

The rule (the one :func:`ply_barriers` compiles, for plies laid in ply-book order, the order
of ``JobConfig.plies``): unit ``a`` may not begin the approach of its first course of ply
``m`` before every other unit ``b`` has finished the retract of its last course of any ply
laid before ``m``. Each unit already lays its own courses ply by ply, so only pairs of
different units need a barrier. The transit to that first course is allowed: a unit that has
finished ply ``m - 1`` moves to the approach start of its first ply-``m`` course and waits
there (the head clear of the surface; :attr:`Program.can_wait` holds there).

A barrier is a coordination constraint between two programs, in program steps only:
:class:`Barrier` ``(waiting, wait_step, passing, pass_step)`` says that robot ``waiting``
may not go beyond its step ``wait_step`` while robot ``passing`` is before its step
``pass_step``. In the pair's coordination space these are the cells
``(s_waiting > wait_step) & (s_passing < pass_step)``: one rectangle per barrier, which
:func:`scheduler.with_barriers` ORs into the pair matrices (exact, and no solver changes).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .phases import APPROACH, RETRACT


class Barrier(NamedTuple):
    """Robot ``waiting`` stays at or before its step ``wait_step`` until robot ``passing``
    has reached its step ``pass_step`` (robot indices in cell order, 0-based steps)."""

    waiting: int
    wait_step: int
    passing: int
    pass_step: int

    def sentence(self, names: Sequence[str] | None = None) -> str:
        w = names[self.waiting] if names else f"robot{self.waiting}"
        p = names[self.passing] if names else f"robot{self.passing}"
        return (f"{w} waits at its step {self.wait_step} until {p} reaches its step "
                f"{self.pass_step}")


def ply_spans(program, plies: Sequence[int]) -> dict[int, tuple[int, int]]:
    """``{ply: (first approach step - 1, last retract step)}`` of one program's courses of
    each ply it lays. The first value is the approach start pose (where the unit waits at a
    barrier), the second the step at which its last course of the ply has been retracted."""
    jobs = np.asarray(program.jobs, dtype=np.int64).reshape(-1, 3)
    ply_of_job = {int(j): int(p) for j, p, _ in jobs}
    job_ply = np.array([ply_of_job.get(int(j), -1) for j in program.job_id], dtype=np.int64)
    phase = np.asarray(program.phase)
    out: dict[int, tuple[int, int]] = {}
    for ply in plies:
        approach = np.flatnonzero((job_ply == ply) & (phase == APPROACH))
        retract = np.flatnonzero((job_ply == ply) & (phase == RETRACT))
        if len(approach) and len(retract):
            out[int(ply)] = (max(int(approach[0]) - 1, 0), int(retract[-1]))
    return out


def ply_barriers(programs: Sequence, plies: Sequence[int] | None = None) -> tuple[Barrier, ...]:
    """The barriers of the rule above for ``programs`` (cell order) laying ``plies`` in that
    order (default: the plies of their jobs, ascending). One barrier per (unit, ply it lays
    after another ply, other unit that lays an earlier ply): against the other unit's last
    earlier ply, which implies the rest (its plies end in order)."""
    if plies is None:
        plies = sorted({int(p) for prog in programs
                        for p in np.asarray(prog.jobs).reshape(-1, 3)[:, 1]})
    order = [int(p) for p in plies]
    spans = [ply_spans(prog, order) for prog in programs]
    out = []
    for a, span_a in enumerate(spans):
        for m_pos, ply in enumerate(order):
            if ply not in span_a:
                continue
            wait_step = span_a[ply][0]
            earlier = order[:m_pos]
            for b, span_b in enumerate(spans):
                if b == a:
                    continue
                done = [span_b[p][1] for p in earlier if p in span_b]
                if done:
                    out.append(Barrier(a, wait_step, b, max(done)))
    return tuple(out)


def broken_barriers(path: np.ndarray, barriers: Sequence[Barrier]) -> list[Barrier]:
    """The barriers that the joint path ``int (S, k)`` breaks (empty: all respected)."""
    path = np.asarray(path, dtype=np.int64)
    broken = []
    for bar in barriers:
        if np.any((path[:, bar.waiting] > bar.wait_step) & (path[:, bar.passing] < bar.pass_step)):
            broken.append(bar)
    return broken
