"""Interlocks: a schedule compiled into a few synchronisation points a cell controller runs.

``Interlock(waiter=a, enter_step=s, signaller=b, passed_step=t)`` reads "robot a may not
enter its step s (it holds at s - 1) until robot b has passed its step t (b is at t + 1 or
later)". This is how multi-robot controllers coordinate (ABB MultiMove ``WaitSyncTask``, KUKA
workspace semaphores, Fanuc interference zones): each robot runs its own program and waits
for its partner's signal at a few points.

Derivation (the temporal plan graph of the path, compressed). For each robot pair (a, b) and
each collision cell (i, j) of their matrix, the schedule passes the cell on one side: either
b had already passed j when a entered i (``j < first_b(i)``, b's step when a first reaches
i) or a had left i before b reached j. The first case needs "a enters i only after b passed
j", the second "b enters j only after a passed i". Every execution in which each robot moves
monotonically along its own program and all these constraints hold avoids every collision
cell, whatever the robots' speeds, delays and pauses: the order in which the robots pass each
collision region, i.e. the schedule's homotopy class, is all that matters.

Robots advance monotonically, so "a enters i after b passed t" implies the same for every
later step of a; per pair and waiter the requirements form a staircase, and one interlock
covers all requirements up to its ``passed_step``. The compiler walks the staircase greedily
and makes each interlock as strong as the schedule allows at its step (``passed_step =
first_b(s) - 1``), so a crossing of one collision region gives one interlock when the waiter
waits for the whole region, and a few when the robots pass it side by side. The hold step
``s - 1`` is moved back to the nearest standstill step of the waiter when the schedule allows
it, so that a robot that must wait under a disturbance waits where it is at rest.

Execution semantics for continuous progress ``sigma`` (steps, fractional while moving):
robot r occupies step ``floor(sigma_r)``; the interlocked execution keeps every pair's
``(floor sigma_a, floor sigma_b)`` off the collision cells. With a matrix computed at a
clearance that covers both robots' per-step motion, the configurations in between are clear.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import numba
import numpy as np

from .errors import ScheduleInputError


class Interlock(NamedTuple):
    """Robot ``waiter`` may not enter its step ``enter_step`` (holds at ``enter_step - 1``)
    until robot ``signaller`` has passed its step ``passed_step``."""

    waiter: int
    enter_step: int
    signaller: int
    passed_step: int

    def to_json(self) -> dict:
        return {"waiter": self.waiter, "hold_step": self.enter_step - 1,
                "enter_step": self.enter_step, "signaller": self.signaller,
                "passed_step": self.passed_step}


def first_steps(path: np.ndarray, a: int, b: int, n_a: int) -> np.ndarray:
    """``int64 (n_a,)``: robot b's step when robot a first reaches each of its steps."""
    p = np.asarray(path, dtype=np.int64)
    pa = p[:, a]
    first = np.searchsorted(pa, np.arange(n_a), side="left")
    return p[np.minimum(first, len(p) - 1), b]


@numba.njit(cache=True, nogil=True)
def _requirements_rows(collision, rows, first_b, first_a):  # pragma: no cover - compiled
    """:func:`interlock_requirements` over the rows ``rows`` (those holding a collision cell,
    ascending), one branch per cell (a loop LLVM compiles to about 1 ns per cell)."""
    n_a, n_b = collision.shape
    req_a = np.full(n_a, -1, dtype=np.int64)
    req_b = np.full(n_b, -1, dtype=np.int64)
    for i in rows:
        fb = first_b[i]
        row = collision[i]
        for j in range(n_b):
            if row[j]:
                if j < fb:
                    req_a[i] = j
                if i < first_a[j]:
                    req_b[j] = i
    return req_a, req_b


def interlock_requirements(collision: np.ndarray, first_b: np.ndarray, first_a: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """One row-major pass: ``req_a (n_a,)``, per step i of robot a the largest collision
    column j < first_b(i) (a may enter i only once b has passed it), and ``req_b (n_b,)``,
    per step j of robot b the largest collision row i < first_a(j); -1 when none.

    Only the rows holding a collision cell are read cell by cell; numpy's vectorised
    ``any`` and row maxima find them first at memory speed (a pair that never collides, as
    units on other rails: one pass; a whole ply: 1 row in 10). A
    :class:`~scheduler.tiled.TiledMatrix` is read tile by tile (never dense)."""
    from .tiled import TiledMatrix, tiled_interlock_requirements

    if isinstance(collision, TiledMatrix):
        return tiled_interlock_requirements(collision, first_b, first_a)
    m = np.ascontiguousarray(collision, dtype=np.bool_)
    n_a, n_b = m.shape
    if not m.any():
        return np.full(n_a, -1, dtype=np.int64), np.full(n_b, -1, dtype=np.int64)
    rows = np.flatnonzero(m.view(np.uint8).max(axis=1)).astype(np.int64)
    return _requirements_rows(m, rows, np.asarray(first_b, np.int64),
                              np.asarray(first_a, np.int64))


def _compress(req: np.ndarray, first_b: np.ndarray, standstill: np.ndarray | None,
              search: int) -> list[tuple[int, int]]:
    """Greedy staircase cover: ``[(enter_step, passed_step)]``."""
    out: list[tuple[int, int]] = []
    cov = -1
    last_enter = 0
    for i_ in np.flatnonzero(req > np.maximum.accumulate(np.concatenate([[-1], req[:-1]]))):
        i = int(i_)
        if req[i] <= cov:
            continue
        s = i
        if standstill is not None and not standstill[i - 1]:
            lo = max(last_enter + 1, i - search, 1)
            for cand in range(i - 1, lo - 1, -1):
                if standstill[cand - 1] and first_b[cand] - 1 >= req[i]:
                    s = cand
                    break
        t = int(first_b[s]) - 1
        if t < req[i]:  # pragma: no cover - the path itself would collide
            raise ScheduleInputError(f"interlocks: the schedule collides at step {i}")
        out.append((s, t))
        cov = t
        last_enter = s
    return out


def compile_interlocks(path: np.ndarray, pair_matrices: Mapping[tuple[int, int], np.ndarray],
                       standstill: Sequence[np.ndarray] | None = None,
                       search_steps: int = 2000, keep_waits: bool = True) -> list[Interlock]:
    """The interlocks of a collision-free schedule ``path int (S, k)`` (see the module text).

    ``pair_matrices[(a, b)]``: ``bool (n_a, n_b)``, True = collision. ``standstill[r]``:
    optional ``bool (n_r,)``, True where robot r's program is at rest; hold steps move back
    to such steps (at most ``search_steps`` back) when the schedule satisfies the stronger
    interlock there. ``keep_waits``: also turn every wait of the schedule into an interlock
    that releases it at the schedule's own tick (:func:`release_signallers`: robot a leaves
    its wait step when a robot of its group that moves on in that very tick of the schedule
    has entered the step it enters there), unless one already implies it; without them a
    robot would start as soon as it may and meet its partners at other, possibly moving,
    steps (with ``standstill`` given, only the waits at standstill steps are kept). Sorted
    by (waiter, enter_step, signaller).
    """
    p = np.asarray(path, dtype=np.int64)
    if p.ndim != 2 or len(p) < 1:
        raise ScheduleInputError(f"interlocks: path must be (S, k), got shape {p.shape}")
    out: list[Interlock] = []
    partners: dict[int, set[int]] = {}
    for (a, b), given in sorted(pair_matrices.items()):
        m = _as_matrix(given)
        n_a, n_b = m.shape
        fb = first_steps(p, a, b, n_a)
        fa = first_steps(p, b, a, n_b)
        req_a, req_b = interlock_requirements(m, fb, fa)
        if req_a.max() < 0 and req_b.max() < 0:  # every collision cell sorts into one
            continue
        partners.setdefault(a, set()).add(b)
        partners.setdefault(b, set()).add(a)
        for waiter, signaller, req, first in ((a, b, req_a, fb), (b, a, req_b, fa)):
            still = None if standstill is None else np.asarray(standstill[waiter], bool)
            for s, t in _compress(req, first, still, search_steps):
                out.append(Interlock(int(waiter), int(s), int(signaller), int(t)))
    if keep_waits and len(p) > 1:
        d = np.diff(p, axis=0)
        counts = p[-1]
        group = _groups(partners)
        for a, others in sorted(partners.items()):
            # moves where robot a starts again after waiting (not after its last step)
            restart = np.flatnonzero((d[1:, a] == 1) & (d[:-1, a] == 0)) + 1
            for e in restart.tolist():
                enter = int(p[e + 1, a])
                if enter > counts[a]:
                    continue
                if standstill is not None and not standstill[a][enter - 1]:
                    continue  # a wait in motion: its collision interlock holds it anyway
                for b in release_signallers(a, others, group[a], d[e]):
                    t = int(p[e + 1, b]) - 1  # b where it is when a arrives
                    if t < 0:
                        continue
                    if any(x.waiter == a and x.signaller == b and x.enter_step <= enter
                           and x.passed_step >= t for x in out):
                        continue
                    out.append(Interlock(int(a), enter, int(b), t))
    out.sort(key=lambda x: (x.waiter, x.enter_step, x.signaller, x.passed_step))
    return out


def _as_matrix(m):
    """A pair matrix as bool ndarray, or as it is when tiled (too large to hold dense)."""
    from .tiled import TiledMatrix

    return m if isinstance(m, TiledMatrix) else np.asarray(m, dtype=bool)


def _linked(pair_matrices: Mapping[tuple[int, int], np.ndarray]) -> dict[int, set[int]]:
    """Per robot, the robots it shares a collision cell with."""
    partners: dict[int, set[int]] = {}
    for (a, b), m in pair_matrices.items():
        if _as_matrix(m).any():
            partners.setdefault(a, set()).add(b)
            partners.setdefault(b, set()).add(a)
    return partners


def unaccompanied_restarts(path: np.ndarray, pair_matrices: Mapping[tuple[int, int], np.ndarray],
                           standstill: Sequence[np.ndarray] | None = None
                           ) -> list[tuple[int, int]]:
    """``[(robot, move)]``: the schedule's restarts after a wait (at standstill, where
    ``standstill`` is given) in whose move (``path[move] -> path[move + 1]``) no other robot
    of the restarting robot's group moves: no interlock on the group's steps tells that
    move from the one before, so the execution releases them a tick or more early."""
    partners = _linked(pair_matrices)
    return _unaccompanied(np.asarray(path, np.int64), partners, _groups(partners), standstill)


def _unaccompanied(p: np.ndarray, partners, group, standstill) -> list[tuple[int, int]]:
    """:func:`unaccompanied_restarts` with the partners and groups at hand."""
    if len(p) < 3:
        return []
    d = np.diff(p, axis=0)
    out = []
    for a in sorted(partners):
        others = sorted(group[a] - {a})
        for e in (np.flatnonzero((d[1:, a] == 1) & (d[:-1, a] == 0)) + 1).tolist():
            if standstill is not None and not standstill[a][int(p[e, a])]:
                continue
            if not d[e, others].any():
                out.append((a, e))
    return out


def _shifted(p: np.ndarray, a: int, e: int, by: int) -> np.ndarray:
    """Robot a's moves from move ``e`` up to its next wait (or its end) one tick earlier
    (``by = -1``: the wait before them one tick shorter, the next one a tick longer) or
    later (``by = +1``: the other way round; a row more where the robot ends moving)."""
    x = p[:, a]
    d = np.diff(x)
    nxt = np.flatnonzero(d[e:] == 0)
    f = e + int(nxt[0]) if nxt.size else len(d)  # moves e .. f-1, then a wait (or the end)
    q = p.copy()
    if by < 0:
        q[e:f, a] = x[e + 1:f + 1]
    else:
        if f >= len(d):
            q = np.vstack([q, q[-1:]])
        q[e + 1:f + 2, a] = x[e:f + 1]
    return q


def align_restarts(path: np.ndarray, pair_matrices: Mapping[tuple[int, int], np.ndarray],
                   standstill: Sequence[np.ndarray] | None = None) -> np.ndarray:
    """The schedule with each of its :func:`unaccompanied_restarts` moved one tick earlier,
    or else later, into the neighbouring move where another robot of the group moves, where
    the result stays collision-free and ends where the schedule ends; the waits around it
    absorb the tick (the makespan stays or shrinks by a tick). The interlocks of the
    result release every wait at its own tick, so that the nominal execution is the result.
    The same path where there is no such restart (the usual case); a restart that cannot
    be moved so stays (the execution releases it early)."""
    p = np.asarray(path, dtype=np.int64)
    if len(p) < 3:
        return p
    d = np.diff(p, axis=0)
    restart = (d[1:] == 1) & (d[:-1] == 0)
    alone = restart & (d[1:].sum(axis=1, keepdims=True) == 1)  # no other robot moves
    if p.shape[1] == 2 and not alone.any():  # a pair: no restart to move (no matrix read)
        return p
    partners = _linked(pair_matrices)
    if not partners:
        return p
    group = _groups(partners)
    tried: set[tuple[int, int]] = set()
    for _ in range(4 * len(p)):
        todo = [x for x in _unaccompanied(p, partners, group, standstill) if x not in tried]
        if not todo:
            break
        a, e = todo[0]
        tried.add((a, e))
        pairs = {k: m for k, m in pair_matrices.items() if a in k}
        for by in (-1, 1):
            q = _shifted(p, a, e, by)
            if (q[-1] != p[-1]).any() or collisions(q.astype(np.float64), pairs):
                continue
            if (a, e + by) in _unaccompanied(q, partners, group, standstill):
                continue
            while len(q) > 1 and (q[-1] == q[-2]).all():  # idle rows at the end
                q = q[:-1]
            p = q
            break
    return p


def _groups(partners: Mapping[int, set[int]]) -> dict[int, frozenset[int]]:
    """Per robot, the robots linked to it by a chain of partners (itself included)."""
    from .groups import linked_groups

    links = [(a, b) for a, others in partners.items() for b in others]
    n_robots = 1 + max([*partners, *(b for _, b in links)], default=-1)
    return {r: frozenset(g) for g in linked_groups(n_robots, links) for r in g
            if r in partners}


def release_signallers(waiter: int, partners: set[int], group: frozenset[int],
                       move: np.ndarray) -> list[int]:
    """The robots whose progress releases ``waiter``'s wait at the schedule's tick, given the
    schedule's ``move int (k,)`` in the tick where the waiter starts again: a partner that
    moves on in that tick (the first), else another robot of its group that does (a wait
    the schedule makes for a third robot: 3 units in a row, the outer one waits while the
    middle one waits too); an interlock on it is released exactly in that tick, not when a
    partner that stands still arrived at its step earlier. Where no robot of the group
    moves in that tick, every partner (released one tick or more early: no step of the
    group tells that tick from the one before)."""
    for pool in (sorted(partners), sorted(group - {waiter})):
        movers = [b for b in pool if move[b] > 0]
        if movers:
            return movers[:1]
    return sorted(partners)


def violations(progress: np.ndarray, interlocks: Sequence[Interlock]) -> list[tuple[int, int]]:
    """``[(sample, interlock index)]`` where ``progress float (T, k)`` (steps) breaks an
    interlock: the waiter is at or past ``enter_step`` while the signaller has not reached
    ``passed_step + 1``."""
    sig = np.asarray(progress, dtype=np.float64)
    out = []
    for n, il in enumerate(interlocks):
        bad = (sig[:, il.waiter] >= il.enter_step) & (sig[:, il.signaller] < il.passed_step + 1)
        for t in np.flatnonzero(bad)[:1]:
            out.append((int(t), n))
    return out


def collisions(progress: np.ndarray, pair_matrices: Mapping[tuple[int, int], np.ndarray]
               ) -> list[tuple[int, int, int, int, int]]:
    """``[(sample, a, b, step_a, step_b)]``: samples of ``progress float (T, k)`` whose
    occupied steps ``floor(progress)`` collide (the first one per pair)."""
    sig = np.floor(np.asarray(progress, dtype=np.float64) + 1e-9).astype(np.int64)
    out = []
    for (a, b), m in sorted(pair_matrices.items()):
        ia = np.clip(sig[:, a], 0, m.shape[0] - 1)
        ib = np.clip(sig[:, b], 0, m.shape[1] - 1)
        hit = np.flatnonzero(m[ia, ib])
        if hit.size:
            t = int(hit[0])
            out.append((t, a, b, int(ia[t]), int(ib[t])))
    return out
