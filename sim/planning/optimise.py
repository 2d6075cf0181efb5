"""The optimiser: assignments (within reach) and orders per unit that minimise the coordinated
makespan, with the ply rules kept (every course laid once; each unit lays a later ply only
after its courses of the earlier one).

- :func:`default_plan`: the rule-based plan (``zones`` assignment, ``outside_in`` order).
- :func:`lower_bound`: collisions relaxed, the best split of the work over the units (CP-SAT)
  with every job's own steps and one transit between consecutive courses (the order relaxed
  to an assignment of successors), each at the least time any move between them takes under
  the unit's velocity, acceleration and jerk limits; never above any plan's makespan.
- :func:`branch_and_bound`: exact for small instances: all plans in increasing order of the
  longer unit's work (a bound on their makespan), each solved exactly, until the bound
  reaches the best makespan found.
- :func:`anneal`: simulated annealing over whole plies; every candidate is solved exactly
  by the block-wise dp (:mod:`sim.planning.blockwise`, no composed matrix), sub-second on a
  whole ply.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import NamedTuple

import numpy as np

from robots.errors import ConfigError

from .evaluate import INFEASIBLE, Plan, check_plan, plan_keys
from .store import PieceStore, job_key, park_key, start_key


def _ply_sorted(store: PieceStore, order) -> tuple[int, ...]:
    plies = list(store.cfg.plies)
    return tuple(sorted(order, key=lambda j: plies.index(store.courses[j].ply_index)))


def default_plan(store: PieceStore, jobs=None) -> Plan:
    """Zones (each course to the unit of its default zone) and outside-in (farthest from the
    shared zone boundary first) for the courses ``jobs`` (default all)."""
    wanted = sorted(store.courses if jobs is None else jobs)
    t = store.tasks
    x = dict(zip([j for j, _ in t.courses], t.x_m, strict=True))
    zone = dict(zip([j for j, _ in t.courses], t.zone, strict=True))
    inner = float(t.bounds_m[1])
    orders = []
    for k in range(2):
        mine = [j for j in wanted if zone[j] == k]
        mine.sort(key=lambda j: (-abs(x[j] - inner), j))
        orders.append(_ply_sorted(store, mine))
    return Plan(tuple(orders))


def transit_bound_steps(unit, q0: np.ndarray, q1: np.ndarray,
                        jerk_per_acc: float | None = None) -> int:
    """Fewest 4 ms steps of any rest-to-rest move ``q0 -> q1`` within the unit's velocity and
    acceleration limits, and with ``jerk_per_acc`` its jerk limit (``jerk_per_acc`` x the
    acceleration limit, what validation checks; None: no jerk limit): per joint the
    time-optimal 1-D profile (trapezoid / triangle, or its S-curve), the slowest joint."""
    from jobs.timing import DT_S

    d = np.abs(np.asarray(q1, float) - np.asarray(q0, float))
    v, a = np.asarray(unit.vel_limit, float), np.asarray(unit.acc_limit, float)
    if jerk_per_acc is None:
        tri = d <= v * v / a
        t = np.where(tri, 2.0 * np.sqrt(d / a), d / v + v / a)
    else:
        t = np.array([_s_curve_time(float(x), float(vv), float(aa), float(aa * jerk_per_acc))
                      for x, vv, aa in zip(d, v, a, strict=True)])
    return int(math.floor(float(t.max()) / DT_S * (1 - 1e-9)))


def _s_curve_time(d: float, v: float, a: float, j: float) -> float:
    """Least time [s] of a rest-to-rest move over ``d`` with |velocity| <= v, |acceleration|
    <= a, |jerk| <= j (the symmetric time-optimal S-curve)."""
    if d <= 0.0:
        return 0.0
    a_top = min(a, math.sqrt(v * j))  # the peak acceleration on the way to full speed

    def ramp(vp: float, ap: float) -> float:  # time from rest to vp with peak accel ap
        return vp / ap + ap / j

    if d >= v * ramp(v, a_top):  # reaches full speed: ramp up, cruise, ramp down
        return 2.0 * ramp(v, a_top) + (d - v * ramp(v, a_top)) / v
    # no cruise: peak velocity vp with d = vp * ramp(vp)
    vp = 0.5 * a * (-(a / j) + math.sqrt((a / j) ** 2 + 4.0 * d / a))
    if vp >= a * a / j:  # the peak acceleration a is reached
        return 2.0 * ramp(vp, a)
    return 4.0 * (d / (2.0 * j)) ** (1.0 / 3.0)  # pure jerk ramps


class Bound(NamedTuple):
    """The lower bound [steps] and its parts."""

    steps: int
    relaxation_steps: int
    forced_work_steps: int
    status: str


def lower_bound(store: PieceStore, jobs=None, time_limit_s: float = 10.0) -> Bound:
    """A makespan no plan of the courses ``jobs`` can beat (collisions relaxed).

    The makespan is at least the longer unit's program. Unit k's program lays each of its
    courses once (at least ``job[k, c]`` steps: its fewest over the job's directions and
    tool-roll turns), makes one transit between each two consecutive courses and has one
    park piece (and one start piece with ``start = home``). The relaxation is a CP-SAT model
    of that work with the order relaxed to an assignment: each course of unit k has at most
    one successor and at most one predecessor among k's courses, unit k makes exactly
    ``n_k - 1`` transits, and the transit ``a -> b`` costs at least ``tau[k, a, b]``, the
    fewest steps of any rest-to-rest move from an end of ``a`` to a start of ``b`` within
    the unit's velocity, acceleration and jerk limits (:func:`transit_bound_steps`, over
    every pair of directions and turns; collisions of the move with the part are relaxed
    too). Every plan is a solution of the model (its order is a path, which the model
    allows, with subtours), so the model's proven bound (``relaxation_steps``) is never
    above any plan's longer unit work, hence never above its makespan. ``forced_work`` is
    the larger unit work of the courses only one unit reaches (each with its cheapest
    transit in, less the dearest first one).
    """
    from ortools.sat.python import cp_model

    wanted = sorted(store.courses if jobs is None else jobs)
    reach = {(k, j): store.reachable(k, j) for k in range(2) for j in wanted}
    for j in wanted:
        if not (reach[(0, j)] or reach[(1, j)]):
            raise ConfigError(f"job {j} is out of reach of both units")
    jerk = getattr(store.cfg, "jerk_per_acc", None)
    job_cost, into, tau, tau_max = {}, {}, {}, [0, 0]
    for k in range(2):
        unit = store.units[k]
        mine = [j for j in wanted if reach[(k, j)]]
        # every direction and tool-roll turn of each course the unit reaches
        ways = {j: [p for p in (store.job_piece(k, j, r, t)
                                for r in (False, True) for t in (0, 1, -1)) if p is not None]
                for j in mine}
        for b in mine:
            job_cost[(k, b)] = min(p.n_steps - 1 for p in ways[b])
            for a in mine:
                if a != b:
                    tau[(k, a, b)] = min(transit_bound_steps(unit, p.q[-1], q.q[0], jerk)
                                         for p in ways[a] for q in ways[b])
            into[(k, b)] = min((tau[(k, a, b)] for a in mine if a != b), default=0)
        tau_max[k] = max((into[(k, b)] for b in mine), default=0)
    # every unit's program has one park piece (and one start piece with ``start = home``):
    # the shortest of each it could use
    ends = []
    for k in range(2):
        keys = [job_key(j, r) for j in wanted if reach[(k, j)] for r in (False, True)
                if store.job_piece(k, j, r) is not None]
        if not keys:
            ends.append(0)
            continue
        starts = (min(store.piece(k, start_key(a)).n_steps - 1 for a in keys)
                  if store.with_start else 0)
        ends.append(starts + min(store.piece(k, park_key(a)).n_steps - 1 for a in keys))
    forced = [sum(job_cost[(k, j)] + into[(k, j)] for j in wanted
                  if reach[(k, j)] and not reach[(1 - k, j)]) - tau_max[k] + ends[k]
              for k in range(2)]
    model = cp_model.CpModel()
    x = {key: model.NewBoolVar("x%d_%d" % key) for key in job_cost}
    y = {key: model.NewBoolVar("y%d_%d_%d" % key) for key in tau}
    horizon = int(sum(job_cost.values()) + sum(tau.values()) + sum(ends))
    T = model.NewIntVar(0, horizon, "T")
    for j in wanted:
        model.AddExactlyOne([x[(k, j)] for k in range(2) if (k, j) in x])
    for k in range(2):
        mine = [j for j in wanted if (k, j) in x]
        if not mine:
            continue
        for a in mine:  # at most one successor and one predecessor
            model.Add(sum(y[(k, a, b)] for b in mine if b != a) <= x[(k, a)])
            model.Add(sum(y[(k, b, a)] for b in mine if b != a) <= x[(k, a)])
        used = model.NewBoolVar(f"used{k}")
        model.AddMaxEquality(used, [x[(k, j)] for j in mine])
        model.Add(sum(y[key] for key in y if key[0] == k)
                  >= sum(x[(k, j)] for j in mine) - used)  # n_k - 1 transits
        model.Add(sum(job_cost[(k, j)] * x[(k, j)] for j in mine)
                  + sum(t * y[key] for key, t in tau.items() if key[0] == k)
                  + ends[k] * used <= T)
    model.Minimize(T)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = float(time_limit_s)
    solver.parameters.num_workers = 1
    solver.parameters.random_seed = 0
    status = solver.Solve(model)
    relax = int(math.floor(solver.BestObjectiveBound())) if status in (
        cp_model.OPTIMAL, cp_model.FEASIBLE) else 0
    relax = max(relax, 0)
    steps = max(relax, *forced, 0)
    return Bound(steps, relax, max(*forced, 0), solver.StatusName(status))


class Result(NamedTuple):
    """The best plan found, solved exactly, and how the search went."""

    plan: Plan
    makespan_steps: int
    evaluations: int
    exact_evaluations: int
    seconds_to_best: float
    seconds: float
    history: list  # [(seconds, best exact makespan)]


def all_plans(store: PieceStore, jobs=None):
    """Every plan of the courses ``jobs``: each course to a unit that reaches it, every order
    per unit (ply order kept), both units with at least one course."""
    wanted = sorted(store.courses if jobs is None else jobs)
    options = [[k for k in range(2) if store.reachable(k, j)] for j in wanted]
    seen = set()
    for assign in itertools.product(*options):
        groups = [[j for j, k in zip(wanted, assign, strict=True) if k == u] for u in range(2)]
        if not groups[0] or not groups[1]:
            continue
        for o0 in itertools.permutations(groups[0]):
            if _ply_sorted(store, o0) != o0:
                continue
            for o1 in itertools.permutations(groups[1]):
                if _ply_sorted(store, o1) != o1:
                    continue
                plan = Plan((o0, o1))
                if plan not in seen:
                    seen.add(plan)
                    yield plan


def plan_work_bound(store: PieceStore, plan: Plan) -> int:
    """``max(n_0, n_1) - 1`` of the plan's composed programs: no schedule is shorter."""
    from .evaluate import work_steps

    return max(work_steps(store, plan))


def branch_and_bound(store: PieceStore, jobs=None, progress: bool = False) -> Result:
    """Exact optimum over :func:`all_plans` (for small instances: it plans every transit);
    each plan solved by the block-wise dp."""
    from tqdm import tqdm

    from .blockwise import BlockwiseEvaluator

    t0 = time.perf_counter()
    plans = list(all_plans(store, jobs))
    if not plans:
        raise ConfigError("no plan exists: some course is out of reach, or only one unit "
                          "reaches any course")
    bounds = sorted((plan_work_bound(store, p), n, p) for n, p in enumerate(plans))
    exact = BlockwiseEvaluator(store)
    best, best_mk, t_best, n_eval, history = None, INFEASIBLE, 0.0, 0, []
    bar = tqdm(total=len(bounds), desc="plan b&b", disable=not progress, dynamic_ncols=True)
    try:
        for bound, _, plan in bounds:
            if bound >= best_mk:
                break
            mk = exact.makespan(plan)
            if mk < 0 or not plan_clean(store, plan):
                mk = INFEASIBLE
            n_eval += 1
            bar.update(1)
            if mk < best_mk:
                best, best_mk, t_best = plan, mk, time.perf_counter() - t0
                history.append((t_best, mk))
                bar.set_postfix(best=mk)
    finally:
        bar.close()
    if best is None:
        raise ConfigError(f"none of the {len(plans)} plans has a collision-free schedule")
    return Result(best, best_mk, n_eval, n_eval, t_best, time.perf_counter() - t0, history)


def _x_rank(store: PieceStore) -> dict[int, int]:
    t = store.tasks
    order = np.argsort(t.x_m, kind="stable")
    jobs = [j for j, _ in t.courses]
    return {jobs[i]: r for r, i in enumerate(order)}


def _neighbour(store, plan: Plan, rng, rank, max_jump, jobs_reach) -> Plan | None:
    orders = [list(plan.orders[0]), list(plan.orders[1])]
    move = rng.integers(5)
    k = int(rng.integers(2))
    o = orders[k]
    if move == 4:  # a block of boundary courses to the other unit, next to its nearest one
        other = orders[1 - k]
        inner = float(store.tasks.bounds_m[1])
        x = dict(zip([j for j, _ in store.tasks.courses], store.tasks.x_m, strict=True))
        movable = sorted((c for c in o if jobs_reach[(1 - k, c)]),
                         key=lambda c: (abs(x[c] - inner), c))
        size = 1 + int(rng.integers(min(3, len(movable)))) if movable else 0
        if not size or len(o) - size < 1:
            return None
        block = movable[:size]
        for c in block:
            o.remove(c)
        near = min(range(len(other)), key=lambda i: (abs(x[other[i]] - inner), i))
        at = near + int(rng.integers(2))  # before or after it
        if rng.random() < 0.5:
            block = block[::-1]
        other[at:at] = block
        move = -1
    if move == -1:
        pass
    elif move == 0 and len(o) >= 2:  # swap two courses
        i, j = rng.choice(len(o), 2, replace=False)
        o[i], o[j] = o[j], o[i]
    elif move == 1 and len(o) >= 2:  # move one course elsewhere
        i, j = rng.choice(len(o), 2, replace=False)
        o.insert(int(j), o.pop(int(i)))
    elif move == 2 and len(o) >= 3:  # reverse a segment
        i, j = sorted(rng.choice(len(o) + 1, 2, replace=False))
        o[i:j] = o[i:j][::-1]
    else:  # give a course to the other unit
        movable = [c for c in o if jobs_reach[(1 - k, c)]]
        if not movable or len(o) < 2:
            return None
        c = movable[int(rng.integers(len(movable)))]
        o.remove(c)
        other = orders[1 - k]
        other.insert(int(rng.integers(len(other) + 1)), c)
    new = Plan((_ply_sorted(store, orders[0]), _ply_sorted(store, orders[1])))
    if new == plan:
        return None
    for order in new.orders:
        for a, b in itertools.pairwise(order):
            if abs(rank[a] - rank[b]) > max_jump:
                return None
    return new


def sweep_plans(store: PieceStore, plan: Plan, reach, sizes=(1, 2, 3)) -> list[Plan]:
    """Plans that hand the ``s`` (of ``sizes``) courses of ``plan``'s busier unit nearest the
    shared zone boundary (within the other's reach) to the other unit, which then lays its
    courses inside-out (from the boundary away) while the busier one keeps ``plan``'s order:
    the two units sweep the same way along the rail and meet nowhere. Single-ply plans only
    (empty otherwise)."""
    from .evaluate import work_steps

    if len({store.courses[j].ply_index for o in plan.orders for j in o}) > 1:
        return []
    t = store.tasks
    inner = float(t.bounds_m[1])
    x = dict(zip([j for j, _ in t.courses], t.x_m, strict=True))
    busy = int(np.argmax(work_steps(store, plan)))
    order = list(plan.orders[busy])
    movable = sorted((c for c in order if reach[(1 - busy, c)]),
                     key=lambda c: (abs(x[c] - inner), c))
    out = []
    for size in sizes:
        if size > len(movable) or size >= len(order):
            continue
        given = set(movable[:size])
        mine = tuple(c for c in order if c not in given)
        theirs = tuple(sorted(list(plan.orders[1 - busy]) + sorted(given),
                              key=lambda c: (abs(x[c] - inner), c)))
        orders = [None, None]
        orders[busy], orders[1 - busy] = mine, theirs
        out.append(Plan(tuple(orders)))
    return out


def plan_clean(store: PieceStore, plan: Plan) -> bool:
    """Whether every piece of ``plan`` is free of self and static collisions, and every
    junction of two pieces within the joint limits (:meth:`PieceStore.junction_ok`)."""
    return all(store.piece(k, key).clean for k, keys in enumerate(plan_keys(store, plan))
               for key in keys) and all(
        store.junction_ok(k, a, b) for k, keys in enumerate(plan_keys(store, plan))
        for a, b in itertools.pairwise(keys))


def anneal(store: PieceStore, start: Plan | None = None, jobs=None, budget_s: float = 300.0,
           seed: int = 0, max_jump: int = 4, max_evaluations: int | None = None,
           reassign: bool = True, solve_during_search: bool = True,
           progress: bool = True) -> Result:
    """Simulated annealing from ``start`` (default :func:`default_plan`) for ``budget_s``
    seconds or ``max_evaluations`` candidate plans, whichever ends first (the temperature
    follows the evaluation count when ``max_evaluations`` is given, so a run that ends by
    its count is the same for the same seed). Moves: swap, move, reverse a segment, and
    (``reassign``) give a course to the other unit within reach, or a block of up to 3
    courses nearest the zone boundary, put next to its own course nearest the boundary;
    consecutive courses of a unit at most ``max_jump`` apart in rail order (that bounds the
    transits to plan). With ``reassign`` the search first solves the :func:`sweep_plans`
    of ``start`` exactly and goes on from the best.

    A candidate is valued by the block-wise dp over the blocks known so far
    (:meth:`~sim.planning.blockwise.BlockwiseEvaluator.upper`): exact when it needs no
    other block, else the upper bound with every block not computed yet colliding (a
    makespan the plan is sure to reach). With ``solve_during_search``, a candidate whose
    value beats the best is solved exactly at once (computing the blocks its schedules can
    reach, which may take long); else the search runs on the bounds alone and only the best
    plan is solved exactly, after the budget. Either way the returned makespan is exact,
    and at most the value the search found."""
    from tqdm import tqdm

    from .blockwise import BlockwiseEvaluator

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    plan = start if start is not None else default_plan(store, jobs)
    check_plan(store, plan, jobs)
    rank = _x_rank(store)
    reach = {(k, j): store.reachable(k, j) and (reassign or j in plan.orders[k])
             for k in range(2) for j in store.courses}
    evaluator = BlockwiseEvaluator(store)
    exact: dict[Plan, int] = {}

    def solved(p: Plan) -> int:
        if p not in exact:
            mk = evaluator.makespan(p)
            exact[p] = INFEASIBLE if (mk < 0 or not plan_clean(store, p)) else mk
        return exact[p]

    def value(p: Plan) -> int:
        if p in exact:
            return exact[p]
        upper, is_exact = evaluator.upper(p)
        v = INFEASIBLE if (upper < 0 or not plan_clean(store, p)) else upper
        if is_exact:
            exact[p] = v
        return v

    cur = solved(plan)
    best_plan, best = plan, cur
    history = [(time.perf_counter() - t0, best)]
    t_best = history[0][0]
    n_eval = 1
    if reassign:  # structured starts: the busier unit hands boundary courses over
        for cand in sweep_plans(store, plan, reach):
            if time.perf_counter() - t0 >= budget_s:
                break
            val = solved(cand)
            n_eval += 1
            if val < cur:
                plan, cur = cand, val
            if val < best:
                best, best_plan = val, cand
                t_best = time.perf_counter() - t0
                history.append((t_best, best))
    temp0 = max(1.0, 0.02 * min(cur, INFEASIBLE - 1))
    bar = tqdm(total=max_evaluations, desc="plan anneal", disable=not progress,
               dynamic_ncols=True, unit="plans")
    bar.set_postfix(best=best)
    try:
        while time.perf_counter() - t0 < budget_s and (max_evaluations is None
                                                        or n_eval < max_evaluations):
            cand = _neighbour(store, plan, rng, rank, max_jump, reach)
            if cand is None:
                continue
            val = value(cand)
            if solve_during_search and val < best and cand not in exact:
                val = solved(cand)
            n_eval += 1
            bar.update(1)
            if max_evaluations is not None:
                frac = n_eval / max_evaluations
            else:
                frac = (time.perf_counter() - t0) / max(budget_s, 1e-9)
            temp = temp0 * (1.0 - min(1.0, frac)) + 1e-6
            if val <= cur or rng.random() < math.exp(-(val - cur) / temp):
                plan, cur = cand, val
                if val < best:
                    best, best_plan = val, plan
                    t_best = time.perf_counter() - t0
                    history.append((t_best, best))
                    bar.set_postfix(best=best)
    finally:
        bar.close()
    search_s = time.perf_counter() - t0
    check_plan(store, best_plan, jobs)
    found = best
    best = solved(best_plan)  # exact (<= the bound the search found it with)
    if best > found:
        raise AssertionError(f"exact makespan {best} above the bound {found} of {best_plan}")
    if history[-1][1] != best:
        history.append((history[-1][0], best))
    return Result(best_plan, best, n_eval, len(exact), t_best, search_s, history)
