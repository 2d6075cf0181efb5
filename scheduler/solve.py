"""``solve``: one entry point for every solver, returning a ``Schedule``."""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from .errors import (
    NoScheduleError,
    ScheduleInputError,
    SpaceTooLargeError,
    UnsupportedOptionError,
)
from .groups import interaction_groups, solve_groups
from .schedule import Schedule, make_schedule, path_problem
from .space import CoordinationSpace

GRAPH_ALGOS = ("dijkstra", "astar", "bidijkstra", "biastar")
EXACT_ALGOS = ("dp", *GRAPH_ALGOS, "dijkstra-matrix")
LEARNED_ALGOS = ("dqn", "dqn-local")
ALGOS = (*EXACT_ALGOS, *LEARNED_ALGOS)
# the n-robot A*'s budget (scheduler.astar_nd_budgeted): states expanded by the exact search
# (deterministic), and wall seconds as a safety net (half for the exact search)
DEFAULT_MAX_EXPANSIONS = 4_000_000
DEFAULT_TIME_BUDGET_S = 60.0
MATRIX_MAX_VERTICES = 6000  # dense (V, V) float64 adjacency: 288 MB at this size


def as_space(space_or_matrix: Any, can_wait=None) -> CoordinationSpace:
    """A ``CoordinationSpace`` from a space or a 2-D collision matrix (with optional masks)."""
    if isinstance(space_or_matrix, CoordinationSpace):
        if can_wait is not None:
            return CoordinationSpace(space_or_matrix.step_counts,
                                     space_or_matrix.pair_matrices, can_wait)
        return space_or_matrix
    return CoordinationSpace.from_matrix(space_or_matrix, can_wait)


def _infeasible(space: CoordinationSpace, algo: str, far, detail: str = "") -> NoScheduleError:
    counts = "x".join(map(str, space.step_counts))
    if far is None:
        where = f"the start {list(space.origin)} is in collision"
    elif tuple(far) == space.goal:
        where = ("the restricted band holds no schedule although the full matrix does; "
                 "increase --band C or drop --band")
    else:
        where = (f"the farthest collision-free state reachable from the start is {list(far)} "
                 f"(goal {list(space.goal)})")
    if space.collides(space.goal):
        where = f"the goal {list(space.goal)} is in collision"
    return NoScheduleError(
        f"no collision-free schedule exists in the {counts} coordination space ({algo}): "
        f"{where}{detail}; change the programs, the clearance or the wait masks",
        farthest_state=None if far is None else tuple(far), step_counts=space.step_counts,
    )


def solve(
    space_or_matrix: Any,
    algo: str = "dp",
    *,
    can_wait=None,
    band: int | None = None,
    drop_collision_vertices: bool = False,
    allow_infeasible: bool = False,
    shield: bool = False,
    policy_path: str | None = None,
    max_bytes: int = 3 << 30,
    moving=None,
    time_budget_s: float | None = DEFAULT_TIME_BUDGET_S,
    max_expansions: int | None = DEFAULT_MAX_EXPANSIONS,
) -> Schedule:
    """Fastest collision-free schedule of a coordination space or a 2-D ``bool`` matrix.

    ``algo``: ``dp`` (numba dynamic programming, 2-D and n-D), ``astar`` (2-D: on the chosen
    graph representation; n-D: implicit space with the pairwise-dp heuristic), ``dijkstra``
    (2-D graph; n-D implicit), ``bidijkstra``, ``biastar`` (2-D), ``dijkstra-matrix`` (2-D,
    dense adjacency matrix, small only), or the learned ``dqn`` / ``dqn-local`` (from
    ``scheduler.rl``; not exact). ``band`` (the source's c) and ``drop_collision_vertices``
    choose the graph representation of the 2-D graph solvers. ``can_wait``: per-robot wait
    masks (honoured by every exact solver). For 3 or more robots the space is first split
    into independent groups (``scheduler.groups``: robots linked by pairs with reachable
    collision cells), each solved alone and merged (makespan = the largest group's); the
    schedule's ``groups`` lists them. When no schedule exists, raises
    ``NoScheduleError`` (exit status 3) naming the farthest reachable state, or returns a
    ``Schedule`` with ``feasible=False`` when ``allow_infeasible``.

    ``moving``: per-robot ``bool (n_r,)`` masks, True where the robot's program is in motion.
    Given (``dp`` and ``astar`` only), the solver returns, among the schedules of optimal
    makespan, one with the fewest waits at moving steps and then the fewest switches between
    running and waiting (``scheduler.tiebreak``); the makespan is the same.

    ``max_expansions`` (states expanded; deterministic), ``time_budget_s`` (wall seconds, a
    safety net) and ``max_bytes`` bound the n-robot A* (``astar``, or ``dp`` above the dense
    table); None: no limit. When the exact search runs out, a weighted search follows
    (:func:`scheduler.astar_nd.astar_nd_budgeted`). Then
    the schedule is feasible but ``optimal`` False, with a proven ``lower_bound_steps`` and
    ``gap``; the tie-break is skipped for it. Exact results are the same as without budget.
    """
    if algo not in ALGOS:
        raise ScheduleInputError(f"algo {algo!r}: expected one of {', '.join(ALGOS)}")
    space = as_space(space_or_matrix, can_wait)
    k = space.n_robots
    if algo in LEARNED_ALGOS:
        return _solve_learned(space, algo, shield=shield, policy_path=policy_path,
                              allow_infeasible=allow_infeasible)
    if (band is not None or drop_collision_vertices) and (k != 2 or algo == "dp"):
        raise UnsupportedOptionError(
            f"--band / --drop-collision-vertices choose a 2-D graph representation; they do "
            f"not apply to {algo} on {k} robots"
        )
    if band is not None and int(band) < 0:
        raise ScheduleInputError(f"band c must be >= 0, got {band}")
    representation = ""
    if k > 2 and algo not in ("dp", "astar", "dijkstra"):
        raise UnsupportedOptionError(
            f"{algo} is a 2-D graph solver; for {k} robots use dp, astar or dijkstra"
        )
    tiled = [key for key, m in space.pair_matrices.items() if not isinstance(m, np.ndarray)]
    if tiled and k == 2 and algo != "dp":
        raise UnsupportedOptionError(
            f"pair {tiled[0]} is a tiled matrix (only its tiles outside the ply barriers are "
            f"stored): on 2 robots only dp solves it, not {algo}")
    if moving is not None:
        if tiled and k > 2:  # the n-D tie-break's tables: one byte per cell of the space
            raise SpaceTooLargeError(
                f"the tie-break needs {space.n_cells / 2**30:.1f} GiB of tables for the tiled "
                f"{'x'.join(map(str, space.step_counts))} space; solve without moving masks")
        return _solve_tie(space, algo, moving, allow_infeasible, max_bytes, time_budget_s,
                          max_expansions)
    _load_kernels(algo, k == 2)
    t0 = time.perf_counter()
    groups = interaction_groups(space) if k > 2 else ((tuple(range(k))),)
    # per group: (lower bound or optimum, w or None, how the budgeted schedule was found)
    bounds: list[tuple[int, float | None, str | None]] = []
    if len(groups) > 1:
        def solve_group(sub: CoordinationSpace):
            # a 2-robot group of a tiled pair: the 2-D graph solvers need it dense, dp reads
            # it tiled (the same optimum)
            tiled_pair = sub.n_robots == 2 and not isinstance(sub.matrix, np.ndarray)
            out = _solve_exact(sub, "dp" if tiled_pair else algo, band,
                               drop_collision_vertices, max_bytes, time_budget_s,
                               max_expansions)
            if out[0] is not None:
                bounds.append(out[4] or (len(out[0]) - 1, None, None))
            return out[:3]

        path, visited, far = solve_groups(space, groups, solve_group)
    else:
        path, visited, far, representation, bound = _solve_exact(
            space, algo, band, drop_collision_vertices, max_bytes, time_budget_s,
            max_expansions)
        if path is not None:
            bounds.append(bound or (len(path) - 1, None, None))
    elapsed = time.perf_counter() - t0
    if path is not None and len(groups) > 1:
        # the merge is optimal by construction (see scheduler.groups); check it anyway
        problem = path_problem(space, path)
        if problem is not None:  # pragma: no cover - would be a solver bug
            raise RuntimeError(f"{algo}: merged schedule of groups {groups} is invalid: "
                               f"{problem}")
    if path is None:
        if not allow_infeasible:
            raise _infeasible(space, algo, far)
        return make_schedule(space, None, algo=algo, solve_seconds=elapsed, visited=visited,
                             representation=representation, farthest_state=far,
                             groups=groups)
    sched = make_schedule(space, path, algo=algo, solve_seconds=elapsed, visited=visited,
                          representation=representation, groups=groups)
    weights = [w for _, w, _ in bounds if w is not None]
    if weights:
        # every group's optimum is a lower bound of the joint one (its projection), and the
        # joint makespan is the slowest group's: <= max_g w_g opt_g <= max w x optimum
        lower = max(b for b, _, _ in bounds)
        if lower < sched.makespan_steps:
            how = "; ".join(h for _, _, h in bounds if h)
            sched = dataclasses.replace(sched, optimal=False, lower_bound_steps=int(lower),
                                        weight=float(max(weights)), fallback=how or None)
    return sched


def _solve_exact(space: CoordinationSpace, algo: str, band, drop_collision_vertices: bool,
                 max_bytes: int, time_budget_s: float | None = None,
                 max_expansions: int | None = None):
    """One group: ``(path or None, visited, farthest state or None, representation,
    None or (lower bound, w, how) where the n-robot A* ran out of its budget)``.

    For 3 or more robots ``dp`` uses the dense n-D table when it fits ``max_bytes`` (and no
    pair is tiled) and the (equally exact) implicit A* otherwise, so that no product of step
    counts bars a run: the A* reads the pairs bit-packed, dense or tiled alike.
    """
    k = space.n_robots
    representation = ""
    bound = None
    if algo == "dp":
        from .dp import dp_2d, dp_nd, dp_nd_table_bytes
        from .tiled import TiledMatrix, dp_tiled

        if k == 2 and isinstance(space.matrix, TiledMatrix):
            path, _, far = dp_tiled(space.matrix, *space.can_wait)
            visited = space.matrix.stored_cells()
        elif k == 2:
            path, _, far = dp_2d(space.matrix, *space.can_wait)
            visited = space.n_cells
        elif dp_nd_table_bytes(space.step_counts) <= max_bytes and all(
                isinstance(m, np.ndarray) for m in space.pair_matrices.values()):
            path, _, far = dp_nd(space.step_counts, space.pair_matrices, space.can_wait,
                                 max_bytes=max_bytes)
            visited = space.n_cells
        else:
            path, visited, far, bound = _astar(space, True, max_bytes, time_budget_s,
                                               max_expansions)
    elif k != 2:
        path, visited, far, bound = _astar(space, algo == "astar", max_bytes, time_budget_s,
                                           max_expansions)
    else:
        from .graph import representation_name

        representation = representation_name(band, drop_collision_vertices)
        path, visited, far = _solve_graph(space, algo, representation, band, max_bytes)
    return path, visited, far, representation, bound


def _astar(space: CoordinationSpace, use_heuristic: bool, max_bytes: int,
           time_budget_s: float | None, max_expansions: int | None):
    """The n-robot A*: ``(path, visited, farthest, None or (lower bound, w, how the path was
    found))``; within the
    budget when it has a heuristic and a time budget (Dijkstra stays unbudgeted)."""
    from .astar_nd import astar_nd, astar_nd_budgeted

    if use_heuristic and (time_budget_s is not None or max_expansions is not None):
        from .prioritized import prioritized

        found = {}

        def fallback(lower: int):
            # prioritized planning (every order of the units), the weighted searches' first
            # incumbent; stops early at a schedule that meets the exact search's bound
            found["prioritized"] = res = prioritized(
                space.step_counts, space.pair_matrices, space.can_wait, lower=lower)
            return res.path

        path, visited, far, lower, w = astar_nd_budgeted(
            space.step_counts, space.pair_matrices, space.can_wait,
            time_budget_s=time_budget_s, max_expansions=max_expansions, max_bytes=max_bytes,
            fallback=fallback)
        res = found.get("prioritized")
        how = None
        if res is not None and path is not None and path is res.path:
            how = f"prioritized planning, order {list(res.order)}, waits {res.trace}"
        elif res is not None and res.path is not None:
            how = (f"weighted A* (w = 5/4) below prioritized planning's {res.makespan} "
                   "steps")
        if w == float("inf"):  # pragma: no cover - prioritized planning in the order
            # 0, 1, ... finds the one-after-the-other schedule where that is free
            from .schedule import sequential_free, sequential_path

            if not sequential_free(space):
                raise SpaceTooLargeError(
                    f"astar over {'x'.join(map(str, space.step_counts))}: neither the exact "
                    f"nor the weighted searches ended within {time_budget_s} s / "
                    f"{max_expansions} expansions / {max_bytes / 2**30:.1f} GiB, prioritized "
                    "planning found no schedule in any order, and running the robots one "
                    "after the other collides; raise the budget")
            # one robot after the other: sum(n_r - 1) <= k max(n_r - 1) <= k x optimum
            path = sequential_path(space.step_counts)
            k = space.n_robots
            lower = max(lower, -(-(len(path) - 1) // k))
            return path, visited, space.goal, (lower, float(k), "one robot after the other")
        if w is None:
            return path, visited, far, None
        return path, visited, far, (lower, w, how or f"weighted A* (w = {w:g})")
    path, visited, far = astar_nd(space.step_counts, space.pair_matrices, space.can_wait,
                                  use_heuristic=use_heuristic, max_bytes=max_bytes)
    return path, visited, far, None


def _solve_tie(space: CoordinationSpace, algo: str, moving, allow_infeasible: bool,
               max_bytes: int, time_budget_s: float | None = None,
               max_expansions: int | None = None) -> Schedule:
    """``dp`` / ``astar`` with the tie-break among shortest schedules (``scheduler.tiebreak``)."""
    from .tiebreak import (
        astar_tie,
        dp_2d_tie,
        dp_nd_tie,
        dp_nd_tie_bytes,
        dp_tiled_tie,
        moving_masks,
    )

    if algo not in ("dp", "astar"):
        raise UnsupportedOptionError(
            f"the tie-break (moving masks) is part of dp and astar, not of {algo}")
    masks = moving_masks(moving, space.step_counts)
    shortcut = _pure_parallel_tie(space, algo, masks)
    if shortcut is not None:
        return shortcut
    plain = solve(space, algo, allow_infeasible=True, max_bytes=max_bytes,
                  time_budget_s=time_budget_s, max_expansions=max_expansions)
    if not plain.feasible:
        if not allow_infeasible:
            raise _infeasible(space, algo, plain.farthest_state)
        return plain
    if not plain.optimal:  # the budget ran out: the tie-break's search would not end sooner
        return plain
    if (algo, "tie") not in _LOADED:
        _LOADED.add((algo, "tie"))
        tiny = CoordinationSpace((3, 3), {(0, 1): np.zeros((3, 3), bool)})
        _solve_tie(tiny, algo, None, False, max_bytes)
        if algo == "dp":
            _solve_tie(CoordinationSpace((2, 3, 2), {(0, 1): np.zeros((2, 3), bool)}), algo,
                       None, False, max_bytes)
    t0 = time.perf_counter()
    bound = plain.makespan_steps
    if algo == "dp" and space.n_robots == 2 and not isinstance(space.matrix, np.ndarray):
        # a tiled pair (a whole part): 1 byte per cell within the bound, never dense
        path, cost = dp_tiled_tie(space.matrix, *space.can_wait, *masks, bound)
        visited = plain.visited
    elif algo == "dp" and space.n_robots == 2:
        path, cost = dp_2d_tie(space.matrix, *space.can_wait, *masks, bound)
        visited = space.n_cells
    elif algo == "dp" and dp_nd_tie_bytes(space.step_counts) <= max_bytes:
        path, cost = dp_nd_tie(space.step_counts, space.pair_matrices, space.can_wait, masks,
                               bound, max_bytes=max_bytes)
        visited = space.n_cells
    else:
        path, visited, cost = astar_tie(space.step_counts, space.pair_matrices,
                                        space.can_wait, masks, max_bytes=max_bytes,
                                        bound=bound)
    elapsed = time.perf_counter() - t0 + plain.solve_seconds
    if path is None or cost[0] != bound:  # pragma: no cover - would be a solver bug
        raise RuntimeError(f"tie-break {algo} lost the optimum ({cost[0]} vs {bound})")
    sched = make_schedule(space, path, algo=algo, solve_seconds=elapsed, visited=visited,
                          groups=plain.groups)
    return dataclasses.replace(sched, waits_in_motion=int(cost[1]), switches=int(cost[2]))


def _pure_parallel_tie(space: CoordinationSpace, algo: str, masks) -> Schedule | None:
    """The tie-break's optimum without a search when the pure-parallel schedule (every robot
    runs from the start until it has finished) is free: its cost (max(n) - 1, 0, 0) is the
    lower bound of every term (no schedule is shorter; it never waits, so it has no wait in
    motion and no switch), and it is the only schedule with no switch (a robot that waits
    while unfinished must switch to run again), so every exact solver returns it. O(sum n)
    instead of a pass over the band of optimal cells (a whole ply: 2 x 10^8 cells)."""
    from .schedule import diagonal_free, diagonal_path
    from .tiebreak import path_cost

    t0 = time.perf_counter()
    if not diagonal_free(space):
        return None
    path = diagonal_path(space.step_counts)
    cost = path_cost(path, space.step_counts, masks)
    if cost != (max(space.step_counts) - 1, 0, 0):  # pragma: no cover - would be a bug
        raise RuntimeError(f"pure-parallel schedule costs {cost}")
    groups = interaction_groups(space) if space.n_robots > 2 else None
    sched = make_schedule(space, path, algo=algo, solve_seconds=time.perf_counter() - t0,
                          visited=len(path), groups=groups)
    return dataclasses.replace(sched, waits_in_motion=0, switches=0)


_LOADED: set[tuple[str, object]] = set()


def _load_kernels(algo: str, two_d: bool) -> None:
    """Run ``algo`` once on a tiny space so that ``solve_seconds`` excludes numba's one-off
    compilation or cache loading (hundreds of ms in a fresh process)."""
    if (algo, two_d) in _LOADED:
        return
    _LOADED.add((algo, two_d))
    tiny = np.zeros((3, 3), dtype=np.bool_)
    if two_d:
        solve(tiny, algo)
        if algo in GRAPH_ALGOS:
            solve(tiny, algo, band=1, drop_collision_vertices=True)
    else:
        # one group of three robots (each pair has a reachable collision cell)
        c01, c12 = np.zeros((2, 3), bool), np.zeros((3, 2), bool)
        c01[1, 1] = c12[1, 1] = True
        solve(CoordinationSpace((2, 3, 2), {(0, 1): c01, (1, 2): c12}), algo)


def _solve_graph(space: CoordinationSpace, algo: str, representation: str, band, max_bytes):
    """2-D graph solvers: ``(path or None, settled vertices, farthest state or None)``."""
    from .graph import build_graph
    from .search import astar_kernel, bidi_kernel, chain, matrix_dijkstra_kernel

    collision = space.matrix
    n1, n2 = collision.shape
    if collision[0, 0] or collision[-1, -1]:
        return None, 0, _farthest(space)
    graph = build_graph(collision, *space.can_wait, representation, band,
                        reverse=algo.startswith("bi"), max_bytes=max_bytes)
    src, dst = graph.source, graph.target
    args = (graph.blocked, graph.cells, n2, n1 - 1, n2 - 1, src, dst)
    if algo in ("dijkstra", "astar"):
        cost, parent, settled = astar_kernel(graph.succ, *args, algo == "astar")
        vertices = chain(parent, dst, src)[::-1] if np.isfinite(cost) else None
    elif algo in ("bidijkstra", "biastar"):
        meet, par_f, par_b, settled = bidi_kernel(graph.succ, graph.pred, *args,
                                                  algo == "biastar")
        if meet < 0:
            vertices = None
        else:
            vertices = chain(par_f, int(meet), src)[::-1] + chain(par_b, int(meet), dst)[1:]
    else:  # dijkstra-matrix
        V = graph.n_vertices
        if V > MATRIX_MAX_VERTICES:
            from .errors import SpaceTooLargeError

            raise SpaceTooLargeError(
                f"dijkstra-matrix: {V} vertices need a {V} x {V} adjacency matrix "
                f"({V * V * 8 / 2**30:.1f} GiB); it is the source's slow baseline, for up to "
                f"{MATRIX_MAX_VERTICES} vertices; use dijkstra or dp"
            )
        from .search import _W

        adjacency = np.full((V, V), np.inf)
        for slot in range(3):
            u = np.flatnonzero(graph.succ[:, slot] >= 0)
            v = graph.succ[u, slot]
            adjacency[u, v] = np.where(graph.blocked[v], np.inf, _W[slot])
        cost, parent, settled = matrix_dijkstra_kernel(adjacency, src, dst)
        vertices = chain(parent, dst, src)[::-1] if np.isfinite(cost) else None
    if vertices is None:
        return None, int(settled), _farthest(space)
    cells = graph.cells[np.array(vertices, dtype=np.int64)]
    path = np.stack([cells // n2, cells % n2], axis=1).astype(np.int64)
    return path, int(settled), (n1 - 1, n2 - 1)


def _farthest(space: CoordinationSpace):
    """Farthest reachable state (via the dp), or None when the start collides."""
    from .dp import dp_2d

    _, _, far = dp_2d(space.matrix, *space.can_wait)
    return far


def _solve_learned(space: CoordinationSpace, algo: str, *, shield: bool,
                   policy_path: str | None, allow_infeasible: bool) -> Schedule:
    """Play the trained policy (``scheduler.rl.policy_solve``; imports torch only now)."""
    if space.n_robots != 2:
        raise UnsupportedOptionError(f"{algo} schedules 2 robots, this space has {space.n_robots}")
    if any(not m.all() for m in space.can_wait):
        raise UnsupportedOptionError(
            f"{algo}: the learned policies do not know wait masks; use --algo dp or astar"
        )
    try:
        from .rl import policy_solve
    except ImportError as exc:
        raise UnsupportedOptionError(
            f"{algo}: the learned scheduler (scheduler.rl.policy_solve) is not available "
            f"({exc}); use an exact solver such as --algo dp"
        ) from None
    t0 = time.perf_counter()
    path, info = policy_solve(space.matrix, algo=algo, shield=shield, policy_path=policy_path)
    elapsed = time.perf_counter() - t0
    path = np.asarray(path, dtype=np.int64)
    problem = path_problem(space, path) if info.get("success") else "did not reach the goal"
    visited = len(path)
    if problem is None:
        return make_schedule(space, path, algo=algo, solve_seconds=elapsed, visited=visited)
    far = tuple(int(x) for x in path[-1]) if len(path) else None
    if allow_infeasible:
        return make_schedule(space, None, algo=algo, solve_seconds=elapsed, visited=visited,
                             farthest_state=far)
    raise NoScheduleError(
        f"the learned policy ({algo}{', shielded' if shield else ''}) found no collision-free "
        f"schedule: {problem} (outcome {info.get('outcome')!r}, stopped at {list(far or ())}); "
        "a schedule may still exist: the exact solvers (--algo dp) are complete",
        farthest_state=far, step_counts=space.step_counts,
    )
