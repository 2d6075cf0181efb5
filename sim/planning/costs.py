"""Piece costs of a plan: the planned transit between every two ways (direction and tool-roll
turn) of two courses, the best ways for an order, and an exact model of the units' work.

Every plan the optimiser reports is made of this planner's pieces: one job piece per course
in the way it is laid, the planned transit (:func:`jobs.pieces.transit_piece`) between
consecutive jobs, the park piece after the last. A unit's program is at least as long as the
sum of its pieces' steps (``n - 1`` each), and the makespan at least the longer unit's
program. So the work of any plan is a sum of per-piece costs that can be tabulated:

- :func:`transit_cost`: steps of the planned transit from the end of job piece ``a`` to the
  start of job piece ``b`` (the piece itself is not kept; the step count is, in
  :attr:`PieceStore.transit_steps`, saved with the store); unusable (-1) when that transit is
  unclean or a junction leaves the joint limits.
- :func:`best_ways`: for a fixed order, the way of each course that minimises the unit's work
  (a shortest path over the ways, exact for those pieces): the optimiser choosing directions
  and roll turns freely instead of by the pipeline's rule.
- :func:`work_model`: a CP-SAT model of the two units' work (each course to one unit that
  reaches it; per unit one circuit through its courses and a depot: depot -> first course,
  transits, last course -> park -> depot), every arc at the least cost of any way pair:
  planned transits where tabulated, else the jerk-limited bound of
  :func:`sim.planning.optimise.transit_bound_steps` (never above a planned transit). Its
  proven objective bound is a lower bound of the makespan of every plan made of these pieces;
  arcs its solution uses are tabulated and the model solved again until its solution uses
  tabulated arcs only (:func:`planned_bound`). Its solution is a plan (:func:`model_plan`).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from robots.errors import ConfigError

from .store import PieceStore, job_key, junction_within_limits, park_key, start_key

UNUSABLE = -1  # transit_cost of a transit that no valid plan can use
TURN_OPTIONS = (0, 1, -1)


def ways(store: PieceStore, k: int, job: int) -> list[str]:
    """Job piece keys of every way unit k can lay ``job`` (direction x tool-roll turn)."""
    return [job_key(job, r, t) for r in (False, True) for t in TURN_OPTIONS
            if store.job_piece(k, job, r, t) is not None]


def transit_cost(store: PieceStore, k: int, key_a: str, key_b: str) -> int:
    """Steps (``n - 1``) of unit k's planned transit from job piece ``key_a`` to ``key_b``
    (:data:`UNUSABLE` when it is unclean or a junction with either job leaves the joint
    limits); memoised in ``store.transit_steps`` (the piece is planned again when a plan
    uses it)."""
    from jobs.pieces import transit_piece

    memo = (k, key_a, key_b)
    if memo not in store.transit_steps:
        tkey = f"t{key_a[1:]}-{key_b[1:]}"
        a, b = store.piece(k, key_a), store.piece(k, key_b)
        t = store.pieces[k].get(tkey)
        if t is None:
            t = transit_piece(store.units[k], a, b, store.cfg, store.bodies)
        unit = store.units[k]
        ok = (t.clean and junction_within_limits(unit, store.cfg, a.q, t.q)
              and junction_within_limits(unit, store.cfg, t.q, b.q))
        store.transit_steps[memo] = t.n_steps - 1 if ok else UNUSABLE
    return store.transit_steps[memo]


LIFT_HEIGHTS_M = (0.05, 0.1, 0.2, 0.35)  # jobs.motion.plan_transit's back-off heights


def transit_value(store: PieceStore, k: int, key_a: str, key_b: str) -> tuple[int, bool]:
    """``(steps, exact)`` of unit k's planned transit from job piece ``key_a`` to ``key_b``
    without planning a lifted one: the planned steps when known (``store.transit_steps``)
    or when the direct Ruckig move is free of the cell (then it is the planned transit,
    :func:`jobs.motion.plan_transit`; memoised); else a lower bound (``exact`` False).

    When the direct move touches, every transit :func:`jobs.motion.plan_transit` returns
    begins with the head backing off along its tool axis by one of
    :data:`LIFT_HEIGHTS_M` (:func:`jobs.motion.cartesian_lift`) and ends coming down by the
    same height, and between them runs at rest-to-rest within the joint limits; so it takes
    at least, for the least of those heights, the two lifts' steps plus the jerk-limited
    bound between the lifted poses (:func:`sim.planning.optimise.transit_bound_steps`);
    :data:`UNUSABLE` when no height can be lifted (the planner then returns the touching
    direct move). Memoised in ``store.transit_lb``."""
    from jobs.motion import ruckig_transit
    from jobs.obstacles import transit_collides

    memo = (k, key_a, key_b)
    if memo in store.transit_steps:
        return store.transit_steps[memo], True
    lbs = store.transit_lb
    if memo in lbs:
        return lbs[memo], False
    unit, cfg = store.units[k], store.cfg
    a, b = store.piece(k, key_a), store.piece(k, key_b)
    direct = ruckig_transit(unit, a.q[-1], b.q[0], cfg)
    if len(direct) < 2:
        direct = np.array([a.q[-1], b.q[0]])
    if not transit_collides(unit, direct, cfg, store.bodies):
        ok = (junction_within_limits(unit, cfg, a.q, direct)
              and junction_within_limits(unit, cfg, direct, b.q))
        store.transit_steps[memo] = len(direct) - 1 if ok else UNUSABLE
        return store.transit_steps[memo], True
    lbs[memo] = lifted_bound(unit, cfg, a.q[-1], b.q[0], b.job_id)
    return lbs[memo], False


def lifted_bound(unit, cfg, q0: np.ndarray, q1: np.ndarray, job: int = 0) -> int:
    """Fewest steps of any transit ``q0 -> q1`` that :func:`jobs.motion.plan_transit` makes
    off the part (both ends lifted): for the least of :data:`LIFT_HEIGHTS_M`, the lift from
    ``q0`` and the one into ``q1`` plus the jerk-limited bound between the lifted poses;
    :data:`UNUSABLE` when no height can be lifted."""
    from jobs import UnreachableCourseError
    from jobs.motion import cartesian_lift

    from .optimise import transit_bound_steps

    jerk = getattr(cfg, "jerk_per_acc", None)
    best = None
    for height in LIFT_HEIGHTS_M:
        try:
            up = cartesian_lift(unit, q0, height, cfg, job, 0)
            down = cartesian_lift(unit, q1, height, cfg, job, 0)
        except UnreachableCourseError:
            continue
        lb = len(up) - 1 + len(down) - 1 + transit_bound_steps(unit, up[-1], down[-1], jerk)
        best = lb if best is None else min(best, lb)
    return UNUSABLE if best is None else int(best)


def park_cost(store: PieceStore, k: int, key: str) -> int:
    """Steps of the park piece after job piece ``key`` (:data:`UNUSABLE` when unclean or its
    junction leaves the joint limits)."""
    p = store.piece(k, park_key(key))
    ok = p.clean and store.junction_ok(k, key, park_key(key))
    return p.n_steps - 1 if ok else UNUSABLE


def start_cost(store: PieceStore, k: int, key: str) -> int:
    """Steps of the start piece into job piece ``key`` (``start = home``)."""
    p = store.piece(k, start_key(key))
    ok = p.clean and store.junction_ok(k, start_key(key), key)
    return p.n_steps - 1 if ok else UNUSABLE


def best_ways(store: PieceStore, k: int, order, from_home: bool | None = None
              ) -> tuple[tuple[str, ...], int]:
    """The way of each course of unit k's ``order`` that minimises its work (jobs, planned
    transits, park, and the start piece when it starts from home: ``from_home``, default
    ``store.with_start``), and that work [steps]; exact over the ways (a shortest path,
    every transit between consecutive ways tabulated). Raises :class:`ConfigError` when no
    way sequence has usable transits."""
    home = store.with_start if from_home is None else from_home
    options = [ways(store, k, j) for j in order]
    if any(not o for o in options):
        raise ConfigError(f"unit {store.units[k].name!r} cannot reach a course of {order}")
    while True:
        chosen, work = _cheapest_ways(store, k, order, options, home)
        loose = [(x, y) for x, y in zip(chosen, chosen[1:])
                 if (k, x, y) not in store.transit_steps]
        if not loose:
            return chosen, work
        for x, y in loose:  # valued by a bound: plan it, and search again
            transit_cost(store, k, x, y)


def _cheapest_ways(store, k, order, options, home) -> tuple[tuple[str, ...], int]:
    """One shortest path over the ways, transits valued by :func:`transit_value`."""
    big = 1 << 40

    def job(key):
        return store.piece(k, key).n_steps - 1

    cost = []
    for key in options[0]:
        c = job(key)
        if home:
            s = start_cost(store, k, key)
            c = big if s < 0 else c + s
        cost.append(c)
    back = []
    for n in range(1, len(order)):
        new, arg = [], []
        for key in options[n]:
            best, at = big, -1
            for i, prev in enumerate(options[n - 1]):
                if cost[i] >= big:
                    continue
                t = transit_value(store, k, prev, key)[0]
                if t >= 0 and cost[i] + t < best:
                    best, at = cost[i] + t, i
            new.append(best + job(key) if at >= 0 else big)
            arg.append(at)
        cost = new
        back.append(arg)
    final = []
    for i, key in enumerate(options[-1]):
        p = park_cost(store, k, key)
        final.append(big if (p < 0 or cost[i] >= big) else cost[i] + p)
    i = int(np.argmin(final))
    if final[i] >= big:
        raise ConfigError(f"unit {store.units[k].name!r}: no way to lay {list(order)} with "
                          "usable transits")
    chosen = [options[-1][i]]
    for n in range(len(order) - 2, -1, -1):
        i = back[n][i]
        chosen.append(options[n][i])
    return tuple(chosen[::-1]), int(final[int(np.argmin(final))])


def with_best_ways(store: PieceStore, plan):
    """``plan`` with each unit's ways chosen by :func:`best_ways` (unit 1 from home where
    the first poses touch, as :func:`sim.planning.evaluate.plan_keys` then starts it)."""
    from .evaluate import Plan

    chosen = [best_ways(store, k, plan.orders[k])[0] for k in range(2)]
    if not store.with_start and store.first_poses_touch(chosen[0][0], chosen[1][0]):
        chosen[1] = best_ways(store, 1, plan.orders[1], True)[0]
    return Plan(plan.orders, tuple(chosen))


class WorkBound(NamedTuple):
    """:func:`planned_bound`: the bound [steps], the model's best solution (a plan), its
    relaxed work, status, rounds of tabulating arcs, transits tabulated, seconds."""

    steps: int
    plan: object
    model_steps: int
    status: str
    rounds: int
    transits: int
    seconds: float


def _way_pair_bounds(store: PieceStore, k: int, a: int, b: int) -> list:
    """``[(jerk-limited bound, way of a, way of b)]`` of unit k's arc a -> b, ascending."""
    from .optimise import transit_bound_steps

    memo = getattr(store, "_way_pair_lb", None)
    if memo is None:
        memo = store._way_pair_lb = {}
    if (k, a, b) not in memo:
        jerk = getattr(store.cfg, "jerk_per_acc", None)
        memo[(k, a, b)] = sorted(
            (transit_bound_steps(store.units[k], store.piece(k, x).q[-1],
                                 store.piece(k, y).q[0], jerk), x, y)
            for x in ways(store, k, a) for y in ways(store, k, b))
    return memo[(k, a, b)]


def arc_cost(store: PieceStore, k: int, a: int, b: int, exact: bool = False
             ) -> tuple[int | None, bool]:
    """Least steps of unit k's transit from course a to course b over every two ways (a
    lower bound), and whether it is exact. The way pairs are taken in increasing order of
    their jerk-limited bound until that bound is no less than the best value found; each is
    valued by :func:`transit_value` (``exact``: a way pair valued by a bound is planned
    when it could be the least). Without ``exact`` only what is memoised is used, the other
    way pairs at their jerk-limited bound. None: no way pair has a usable transit."""
    best, is_exact = None, True
    for lb, x, y in _way_pair_bounds(store, k, a, b):
        if best is not None and lb >= best:
            break
        memo = (k, x, y)
        if memo in store.transit_steps:
            v, ok = store.transit_steps[memo], True
        elif not exact and memo not in store.transit_lb:
            v, ok = lb, False
        else:
            v, ok = transit_value(store, k, x, y)
            if exact and not ok and v >= 0 and (best is None or v < best):
                v, ok = transit_cost(store, k, x, y), True
        if v < 0:
            continue
        if best is None or v < best:
            best, is_exact = v, ok
        elif v == best:
            is_exact = is_exact and ok
    return best, is_exact


def arc_bound(store: PieceStore, k: int, a: int, b: int) -> int | None:
    """A lower bound of unit k's transit from course a to course b over every two ways
    without planning a lifted transit (:func:`transit_value`); None: none usable."""
    best = None
    for lb, x, y in _way_pair_bounds(store, k, a, b):
        if best is not None and lb >= best:
            break
        v, _ = transit_value(store, k, x, y)
        if v >= 0 and (best is None or v < best):
            best = v
    return best


def tabulate(store: PieceStore, k: int, a: int, b: int) -> None:
    """Value (and memoise) unit k's arc a -> b without planning lifted transits
    (:func:`arc_bound`)."""
    arc_bound(store, k, a, b)


def planned_bound(store: PieceStore, jobs=None, near: int = 2, time_limit_s: float = 60.0,
                  max_rounds: int = 20, hint=None, progress: bool = False,
                  on_round=None, max_jump: int | None = None) -> WorkBound:
    """The makespan no plan of these pieces can beat, from the CP-SAT work model.

    ``max_jump``: only plans whose consecutive courses of a unit are at most this many
    courses apart along the rail (the annealing's rule, :class:`PlanConfig.max_jump`): every
    arc of the model is then within it and made exact first (``near = max_jump``), and the
    bound holds for that search space. None: every plan of the pieces (arcs beyond ``near``
    at their lower bound, made exact lazily: a far same-direction transit lifts off the part
    and takes long to plan).

    First the arcs between courses at most ``near`` apart along the rail are made exact
    (:func:`tabulate`); every other arc costs its lower bound (:func:`arc_cost`). Then, in
    rounds (``time_limit_s`` each, one worker, seed 0), the cycle-cover relaxation and after
    it the circuit model (``hint``: a plan to start from) are solved; the inexact arcs a
    solution uses are made exact and the model solved again, until its solution uses exact
    arcs only (or ``max_rounds``). Every arc's cost is at most that of any plan's transit
    between those courses, and every plan is a solution of both models, so each round's
    proven objective bound is a lower bound on the longer unit's work, hence on the makespan,
    of every plan made of these pieces; the largest is returned. The circuit model's last
    solution is returned as a plan, its ways chosen by :func:`with_best_ways`.
    ``on_round(round, bound, status, inexact arcs used)`` is called after each solve (to
    report, or to save the store)."""
    from tqdm import tqdm

    from .evaluate import Plan
    from .optimise import _x_rank

    t0 = time.perf_counter()
    wanted = sorted(store.courses if jobs is None else jobs)
    rank = _x_rank(store)
    reach = {(k, j): store.reachable(k, j) for k in range(2) for j in wanted}
    for j in wanted:
        if not (reach[(0, j)] or reach[(1, j)]):
            raise ConfigError(f"job {j} is out of reach of both units")
    mine = [[j for j in wanted if reach[(k, j)]] for k in range(2)]
    if max_jump is not None:
        near = max_jump
    pairs = [(k, a, b) for k in range(2) for a in mine[k] for b in mine[k]
             if a != b and abs(rank[a] - rank[b]) <= near]
    valued = set()
    for k, a, b in tqdm(pairs, desc="tabulate transits", disable=not progress,
                        dynamic_ncols=True):
        tabulate(store, k, a, b)
        valued.add((k, a, b))

    def cost_of(k, a, b):
        if (k, a, b) in valued:
            return arc_bound(store, k, a, b)
        return _way_pair_bounds(store, k, a, b)[0][0]
    rounds, status, relax, best = 0, "UNKNOWN", 0, None
    for circuit in (False, True):  # the cycle-cover relaxation first (fast), then circuits
        for _ in range(max_rounds):
            rounds += 1
            bound, status, orders, arcs = _solve_work_model(store, mine, time_limit_s, hint,
                                                            circuit, rank, max_jump, cost_of)
            relax = max(relax, bound)
            untabulated = sorted({(k, a, b) for k, a, b in arcs
                                  if (k, a, b) not in valued})
            if on_round is not None:
                on_round(rounds, bound, f"{'circuit' if circuit else 'cover'} {status}",
                         len(untabulated))
            if orders is None:
                break
            if circuit:
                best = orders
                hint = Plan(tuple(tuple(o) for o in orders))
            if not untabulated:
                break
            for k, a, b in untabulated:
                tabulate(store, k, a, b)
                valued.add((k, a, b))
    plan = None
    model_steps = -1
    if best is not None and all(best):
        plan = with_best_ways(store, Plan(tuple(tuple(o) for o in best)))
        model_steps = _model_work(store, plan)
    n_tab = len(store.transit_steps)
    return WorkBound(int(relax), plan, model_steps, status, rounds, n_tab,
                     time.perf_counter() - t0)


def global_bound(store: PieceStore, jobs=None, near: int = 4, time_limit_s: float = 60.0,
                 far_budget_s: float | None = None, hint=None, progress: bool = False,
                 on_arc=None) -> WorkBound:
    """The makespan no plan of these pieces can beat, with any jump between consecutive
    courses (unlike ``planned_bound(max_jump=...)``), and without the lazy rounds.

    Arcs between courses at most ``near`` apart along the rail are valued first
    (:func:`tabulate`), then the arcs further apart in increasing order of their
    jerk-limited bound, until ``far_budget_s`` (None: all of them); the arcs not valued
    cost their jerk-limited bound. A valued arc costs :func:`arc_bound`: per way pair the
    direct Ruckig move when it is free of the cell (what :func:`jobs.motion.plan_transit`
    returns), else the lifted bound (every clean transit the planner makes for it backs off
    and comes down by one of its heights). Each arc's cost is thus at most any plan's
    transit between those courses, and the cycle-cover relaxation and the circuit model
    (``time_limit_s`` each, one worker, seed 0) give proven objective bounds on the longer
    unit's work of every plan of these pieces; the larger is returned (``model_steps``:
    the number of far arcs left at their jerk-limited bound, ``transits``: arcs valued).
    ``on_arc(n_valued, n_arcs)`` is called now and then (to report, or save the store)."""
    from tqdm import tqdm

    from .optimise import _x_rank

    t0 = time.perf_counter()
    wanted = sorted(store.courses if jobs is None else jobs)
    rank = _x_rank(store)
    mine = [[j for j in wanted if store.reachable(k, j)] for k in range(2)]
    for j in wanted:
        if not (j in mine[0] or j in mine[1]):
            raise ConfigError(f"job {j} is out of reach of both units")
    pairs = [(k, a, b) for k in range(2) for a in mine[k] for b in mine[k] if a != b]
    close = [p for p in pairs if abs(rank[p[1]] - rank[p[2]]) <= near]
    far = sorted((p for p in pairs if abs(rank[p[1]] - rank[p[2]]) > near),
                 key=lambda p: (_way_pair_bounds(store, *p)[0][0], p))
    valued = set()
    stop = None if far_budget_s is None else time.perf_counter() + far_budget_s
    bar = tqdm(close + far, desc="value transits", disable=not progress, dynamic_ncols=True)
    for n, p in enumerate(bar):
        if stop is not None and p in far and time.perf_counter() > stop:
            break
        tabulate(store, *p)
        valued.add(p)
        if on_arc is not None and n % 50 == 49:
            on_arc(len(valued), len(pairs))
    bar.close()

    def cost_of(k, a, b):
        if (k, a, b) in valued:
            return arc_bound(store, k, a, b)
        return _way_pair_bounds(store, k, a, b)[0][0]
    best, status, plan = 0, "UNKNOWN", None
    for circuit in (False, True):
        bound, status, orders, _ = _solve_work_model(store, mine, time_limit_s, hint, circuit,
                                                     rank, None, cost_of)
        best = max(best, bound)
    return WorkBound(int(best), plan, len(pairs) - len(valued), status, 2, len(valued),
                     time.perf_counter() - t0)


def _model_work(store, plan) -> int:
    from .evaluate import work_steps

    return max(work_steps(store, plan))


def _solve_work_model(store, mine, time_limit_s, hint, circuit: bool = True, rank=None,
                      max_jump: int | None = None, cost_of=None):
    """One CP-SAT solve of the work model: (proven bound, status name, orders or None, arcs
    used [(k, a, b)]). ``circuit``: each unit's arcs form one circuit through the depot and
    its courses (its orders); else a cycle cover (each laid course one arc in and one out,
    the depot one of each when the unit lays any: subtours allowed, a relaxation)."""
    from ortools.sat.python import cp_model

    model = cp_model.CpModel()
    x, arcs_of = {}, [{}, {}]
    work = []
    horizon = 0
    for k in range(2):
        unit_terms = []
        nodes = mine[k]
        if not nodes:
            continue
        for j in nodes:
            x[(k, j)] = model.NewBoolVar(f"x{k}_{j}")
        arcs = []
        index = {j: n + 1 for n, j in enumerate(nodes)}
        for j in nodes:
            job = min(store.piece(k, w).n_steps - 1 for w in ways(store, k, j))
            unit_terms.append(job * x[(k, j)])
            arcs.append((index[j], index[j], x[(k, j)].Not()))  # not laid by unit k
            start = 0
            if store.with_start:
                costs = [c for c in (start_cost(store, k, w) for w in ways(store, k, j))
                         if c >= 0]
                start = min(costs) if costs else None
            parks = [c for c in (park_cost(store, k, w) for w in ways(store, k, j)) if c >= 0]
            if start is not None:
                lit = model.NewBoolVar(f"s{k}_{j}")
                arcs.append((0, index[j], lit))
                arcs_of[k][("s", j)] = lit
                unit_terms.append(start * lit)
            if parks:
                lit = model.NewBoolVar(f"p{k}_{j}")
                arcs.append((index[j], 0, lit))
                arcs_of[k][("p", j)] = lit
                unit_terms.append(min(parks) * lit)
            horizon += job + max(parks, default=0) + (start or 0)
        for a in nodes:
            for b in nodes:
                if a == b or (max_jump is not None and abs(rank[a] - rank[b]) > max_jump):
                    continue
                cost = cost_of(k, a, b)
                if cost is None:
                    continue
                lit = model.NewBoolVar(f"t{k}_{a}_{b}")
                arcs.append((index[a], index[b], lit))
                arcs_of[k][(a, b)] = lit
                unit_terms.append(int(cost) * lit)
        if circuit:
            model.AddCircuit(arcs)
        else:
            used = model.NewBoolVar(f"used{k}")
            model.AddMaxEquality(used, [x[(k, j)] for j in nodes])
            for node in range(len(nodes) + 1):
                outs = [lit for a, b, lit in arcs if a == node and b != node]
                ins = [lit for a, b, lit in arcs if b == node and a != node]
                laid = used if node == 0 else x[(k, nodes[node - 1])]
                model.Add(sum(outs) == laid)
                model.Add(sum(ins) == laid)
        work.append(sum(unit_terms))
    for j in sorted({j for m in mine for j in m}):
        model.AddExactlyOne([x[(k, j)] for k in range(2) if (k, j) in x])
    T = model.NewIntVar(0, 10 * max(horizon, 1), "T")
    for w in work:
        model.Add(w <= T)
    model.Minimize(T)
    if hint is not None:
        for k, order in enumerate(hint.orders):
            laid = set(order)
            for j in mine[k]:
                model.AddHint(x[(k, j)], j in laid)
            used = {("s", order[0]), ("p", order[-1])} | set(zip(order, order[1:]))
            for key, lit in arcs_of[k].items():
                model.AddHint(lit, key in used)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit_s)
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = 0
    status = solver.Solve(model)
    name = solver.StatusName(status)
    bound = max(int(math.floor(solver.BestObjectiveBound() + 1e-6)), 0) if status in (
        cp_model.OPTIMAL, cp_model.FEASIBLE) else 0
    if status not in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        return bound, name, None, []
    orders, used = [], []
    for k in range(2):
        succ = {}
        first = None
        for key, lit in arcs_of[k].items():
            if not solver.BooleanValue(lit):
                continue
            if key[0] == "s":
                first = key[1]
            elif key[0] != "p":
                succ[key[0]] = key[1]
                used.append((k, key[0], key[1]))
        order = []
        while first is not None:
            order.append(first)
            first = succ.get(first)
        orders.append(order)
    return bound, name, orders, used
