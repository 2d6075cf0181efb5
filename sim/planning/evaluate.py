"""The evaluator: a plan (which unit lays which course, in what order) -> its programs, its
collision matrix composed from the stored piece-pair blocks, and its exact ``dp`` makespan.

A plan's program for unit k is the piece sequence ``j c1, t c1-c2, j c2, ..., j cm, p cm``
(jobs, each in the direction the pipeline's rule picks, the transits between them, park;
a start piece first with ``start = home``)
(:func:`piece_keys`). Consecutive pieces share one sample, so piece ``s > 0`` contributes its
rows ``1:``; the composed matrix is the block matrix of the stored blocks cut that way, which is
exactly the matrix of the composed programs (every cell depends only on the two poses).

:func:`evaluate` composes the matrix and solves it densely (the reported plan's schedule);
the optimiser's many evaluations use the block-wise dp of :mod:`sim.planning.blockwise`,
which gives the same makespan without composing the matrix.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from robots.errors import ConfigError

from .store import PieceStore, park_key, start_key, transit_key

INFEASIBLE = 1 << 40  # the optimiser's value of a plan without a collision-free schedule


@dataclass(frozen=True)
class Plan:
    """``orders[k]``: the job ids unit k lays, in lay order (unit k = position in the rail
    group, 0 nearer the rail's start). ``ways[k]`` (optional, empty: the pipeline's rule of
    :meth:`PieceStore.job_keys`): the job piece key of each course of ``orders[k]``, i.e. the
    direction and tool-roll turn the unit lays it in (chosen freely by the optimiser,
    :func:`sim.planning.costs.best_ways`)."""

    orders: tuple[tuple[int, ...], tuple[int, ...]]
    ways: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self):
        from .store import key_job

        orders = tuple(tuple(int(j) for j in o) for o in self.orders)
        if len(orders) != 2:
            raise ConfigError(f"a plan has one order per unit (2), got {len(orders)}")
        object.__setattr__(self, "orders", orders)
        ways = tuple(tuple(str(w) for w in o) for o in self.ways)
        if ways and (len(ways) != 2 or any(
                len(w) != len(o) or any(not key.startswith("j") or key_job(key[1:]) != j
                                        for key, j in zip(w, o, strict=True))
                for w, o in zip(ways, orders, strict=True))):
            raise ConfigError(f"plan ways {ways}: one job piece key (j{{job}}[r][u|d]) per "
                              f"course of each order {orders}")
        object.__setattr__(self, "ways", ways)

    def to_json(self) -> dict:
        out = {"orders": [list(o) for o in self.orders]}
        if self.ways:
            out["ways"] = [list(w) for w in self.ways]
        return out

    @classmethod
    def from_json(cls, data: dict) -> Plan:
        """The plan of :meth:`to_json`."""
        return cls(tuple(tuple(o) for o in data["orders"]),
                   tuple(tuple(w) for w in data.get("ways", ())))


def piece_keys(store, k: int, order, from_home: bool | None = None, ways=()) -> list[str]:
    """Piece keys of unit k's program for ``order``: a start piece when the unit starts from
    home (``from_home``; default ``store.with_start``), the jobs (each in the direction of
    ``ways``, the job keys, if given, else of :meth:`PieceStore.job_keys`) and the transits
    between them, park."""
    if not order:
        raise ConfigError("every unit of a plan needs at least one course")
    home = store.with_start if from_home is None else from_home
    jobs = list(ways) if ways else store.job_keys(k, order, home)
    keys = [start_key(jobs[0])] if home else []
    for n, job in enumerate(jobs):
        if n:
            keys.append(transit_key(jobs[n - 1], job))
        keys.append(job)
    keys.append(park_key(jobs[-1]))
    return keys


def plan_keys(store, plan: Plan) -> tuple[list[str], list[str]]:
    """Both units' piece keys (:func:`piece_keys`). With ``start = first_course`` a program
    begins at its first approach point, except where the two units' first poses touch
    (:meth:`PieceStore.first_poses_touch`): then unit 1 starts from home, as
    :func:`jobs.plan_programs` re-plans it."""
    ways = plan.ways or ((), ())
    if store.with_start:
        return (piece_keys(store, 0, plan.orders[0], ways=ways[0]),
                piece_keys(store, 1, plan.orders[1], ways=ways[1]))
    first = [ways[k][0] if ways[k] else store.job_keys(k, plan.orders[k][:1], False)[0]
             for k in range(2)]
    home = store.first_poses_touch(first[0], first[1])
    return (piece_keys(store, 0, plan.orders[0], False, ways[0]),
            piece_keys(store, 1, plan.orders[1], home, ways[1]))


def _layout(store: PieceStore, k: int, keys) -> tuple[np.ndarray, np.ndarray]:
    """Start row of each piece in the composed program ``(S,)`` and the first row used of
    each piece ``(S,)`` (0 for the first piece, 1 after)."""
    lengths = np.array([store.piece(k, key).n_steps for key in keys])
    skip = np.ones(len(keys), dtype=np.int64)
    skip[0] = 0
    starts = np.concatenate([[0], np.cumsum(lengths - skip)[:-1]])
    return starts, skip


def check_plan(store: PieceStore, plan: Plan, jobs=None) -> None:
    """Raise :class:`ConfigError` unless every course (of ``jobs``, default all of the store's)
    is laid exactly once, by a unit that reaches it."""
    wanted = sorted(store.courses if jobs is None else jobs)
    laid = sorted(j for o in plan.orders for j in o)
    if laid != wanted:
        missing = sorted(set(wanted) - set(laid))
        twice = sorted({j for j in laid if laid.count(j) > 1})
        extra = sorted(set(laid) - set(wanted))
        raise ConfigError(f"plan does not lay every course exactly once: missing {missing}, "
                          f"twice {twice}, unknown {extra}")
    for k, order in enumerate(plan.orders):
        for j in order:
            if not store.reachable(k, j):
                raise ConfigError(f"plan gives job {j} to unit {store.units[k].name!r}, "
                                  "which cannot reach it")
        for key in (plan.ways[k] if plan.ways else ()):
            if store.piece_or_none(k, key) is None:
                raise ConfigError(f"plan lays {key} with unit {store.units[k].name!r}, "
                                  "which cannot reach it that way (direction / tool roll)")


def pair_list(store, plan: Plan) -> list[tuple[str, str]]:
    """Every (unit-0 piece, unit-1 piece) pair the plan's matrix is made of."""
    ka, kb = plan_keys(store, plan)
    return [(a, b) for a in ka for b in kb]


def plan_barriers(store: PieceStore, plan: Plan) -> tuple:
    """The ply barriers of ``plan`` (:func:`jobs.ply_barriers`, the rule the pipeline
    schedules with: no unit begins the approach of a course of a ply before every other
    unit has retracted from its last course of an earlier ply), in composed program steps;
    empty when its courses are of one ply."""
    from types import SimpleNamespace

    import jobs

    plies = {store.courses[j].ply_index for o in plan.orders for j in o}
    if len(plies) < 2:
        return ()
    light = []
    for k, keys in enumerate(plan_keys(store, plan)):
        pieces = [store.piece(k, key) for key in keys]
        job_id = np.concatenate([np.full(p.n_steps - (1 if s else 0), p.job_id, np.int64)
                                 for s, p in enumerate(pieces)])
        phase = np.concatenate([p.phase[1 if s else 0:] for s, p in enumerate(pieces)])
        done = [(j, store.courses[j].ply_index, store.courses[j].index)
                for j in plan.orders[k]]
        light.append(SimpleNamespace(job_id=job_id, phase=phase,
                                     jobs=np.asarray(done, np.int64).reshape(-1, 3)))
    return jobs.ply_barriers(light, [p for p in store.cfg.plies if p in plies])


class Composed(NamedTuple):
    """A plan's coordination problem: ``matrix bool (n0, n1)``, wait masks, piece keys."""

    matrix: np.ndarray
    can_wait: tuple[np.ndarray, np.ndarray]
    keys: tuple[list[str], list[str]]


def compose(store: PieceStore, plan: Plan, barriers: bool = True) -> Composed:
    """The collision matrix and wait masks of ``plan`` from the stored blocks (blocks not
    stored yet are computed first; nothing stored is recomputed), with the cells of its ply
    barriers blocked (:func:`plan_barriers`) unless ``barriers`` is False (the collision
    matrix alone)."""
    from jobs.phases import LAYUP

    keys = plan_keys(store, plan)
    store.ensure([(a, b) for a in keys[0] for b in keys[1]])
    layouts = [_layout(store, k, keys[k]) for k in range(2)]
    n = [int(layouts[k][0][-1] + store.piece(k, keys[k][-1]).n_steps - layouts[k][1][-1])
         for k in range(2)]
    matrix = np.zeros((n[0], n[1]), dtype=bool)
    (sa, ra), (sb, rb) = layouts
    for i, a in enumerate(keys[0]):
        for j, b in enumerate(keys[1]):
            block = store.unpacked(a, b)
            if block is None:
                continue
            part = block[ra[i]:, rb[j]:]
            matrix[sa[i]:sa[i] + part.shape[0], sb[j]:sb[j] + part.shape[1]] = part
    waits = []
    for k in range(2):
        phase = np.concatenate([store.piece(k, key).phase[layouts[k][1][s]:]
                                for s, key in enumerate(keys[k])])
        waits.append(phase != LAYUP)
    found = plan_barriers(store, plan) if barriers else ()
    if found:
        import scheduler

        matrix = scheduler.with_barriers(matrix.shape, {(0, 1): matrix}, found)[(0, 1)]
    return Composed(matrix, (waits[0], waits[1]), keys)


class Evaluation(NamedTuple):
    """Exact result of one plan (makespans in 4 ms steps; -1 when infeasible)."""

    plan: Plan
    makespan_steps: int
    feasible: bool
    step_counts: tuple[int, int]
    sequential_steps: int
    clean: bool
    schedule: object


def evaluate(store: PieceStore, plan: Plan) -> Evaluation:
    """Compose ``plan`` and solve it exactly with ``dp``."""
    import scheduler

    c = compose(store, plan)
    space = scheduler.CoordinationSpace(c.matrix.shape, {(0, 1): c.matrix}, c.can_wait)
    sched = scheduler.solve(space, algo="dp", allow_infeasible=True)
    clean = all(store.piece(k, key).clean for k in range(2) for key in c.keys[k]) and all(
        store.junction_ok(k, a, b) for k in range(2) for a, b in zip(c.keys[k], c.keys[k][1:]))
    return Evaluation(plan, int(sched.makespan_steps), bool(sched.feasible),
                      tuple(int(x) for x in c.matrix.shape), int(sched.sequential_steps), clean,
                      sched)


def programs(store: PieceStore, plan: Plan):
    """The two :class:`jobs.Program` of ``plan`` (robot order of the rail group)."""
    from jobs.pieces import compose_program

    out = []
    for k, keys in enumerate(plan_keys(store, plan)):
        jobs = [(j, store.courses[j].ply_index, store.courses[j].index)
                for j in plan.orders[k]]
        out.append(compose_program(store.units[k], [store.piece(k, key) for key in keys],
                                   jobs))
    return tuple(out)


def work_steps(store: PieceStore, plan: Plan) -> tuple[int, int]:
    """Steps of each unit's composed program minus one (its makespan alone)."""
    out = []
    for k, keys in enumerate(plan_keys(store, plan)):
        out.append(sum(store.piece(k, key).n_steps - 1 for key in keys))
    return out[0], out[1]
