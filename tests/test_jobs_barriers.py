"""Ply barriers across units: the rule compiled from program phases, and enforced."""

from __future__ import annotations

import numpy as np

from jobs import PHASES, Program, broken_barriers, ply_barriers
from scheduler import CoordinationSpace, solve, with_barriers

APPROACH, LAYUP, RETRACT, TRANSIT = (PHASES.index(p) for p in
                                     ("approach", "layup", "retract", "transit"))


def _program(name: str, segments) -> Program:
    """A program of ``segments`` [(job_id, ply, transit, approach, layup, retract)] steps."""
    phase, job_id, jobs = [], [], []
    for job, ply, n_t, n_a, n_l, n_r in segments:
        for code, n in ((TRANSIT, n_t), (APPROACH, n_a), (LAYUP, n_l), (RETRACT, n_r)):
            phase += [code] * n
            job_id += [job] * n
        jobs.append([job, ply, job])
    phase = np.array(phase, np.int8)
    n = len(phase)
    return Program(name, np.arange(n) * 0.004, np.zeros((n, 7)),
                   np.repeat(np.eye(4)[None], n, axis=0), np.array(job_id, np.int32), phase,
                   phase != LAYUP, tuple(f"j{i}" for i in range(7)),
                   np.array(jobs, np.int32))


def _first_approach(prog: Program, ply: int) -> int:
    jobs = prog.jobs[prog.jobs[:, 1] == ply, 0]
    return int(np.flatnonzero(np.isin(prog.job_id, jobs) & (prog.phase == APPROACH))[0])


def _last_retract(prog: Program, ply: int) -> int:
    jobs = prog.jobs[prog.jobs[:, 1] == ply, 0]
    return int(np.flatnonzero(np.isin(prog.job_id, jobs) & (prog.phase == RETRACT))[-1])


def test_ply_barrier_holds_back_the_quick_unit():
    """robot0 finishes ply 0 early; its ply-1 approach waits for robot1's ply-0 retract,
    and without the barrier the optimum would break the rule."""
    quick = _program("robot0", [(0, 0, 0, 3, 5, 3), (2, 1, 4, 3, 5, 3)])
    slow = _program("robot1", [(1, 0, 0, 3, 30, 3), (3, 1, 4, 3, 5, 3)])
    programs = (quick, slow)
    bars = ply_barriers(programs, (0, 1))
    assert {(b.waiting, b.passing) for b in bars} == {(0, 1), (1, 0)}
    steps = tuple(p.n_steps for p in programs)
    # both running at once from the start (robot0 then waits at its end) breaks the rule
    t = np.arange(max(steps))
    parallel = np.stack([np.minimum(t, n - 1) for n in steps], axis=1)
    assert broken_barriers(parallel, bars) == [b for b in bars if b.waiting == 0]
    barred = solve(CoordinationSpace(steps, with_barriers(steps, {}, bars),
                                     [p.can_wait for p in programs]))
    assert barred.feasible and not broken_barriers(barred.path, bars)
    # the rule, read off the phases directly: no ply-1 approach step before the time at
    # which both units have finished their ply-0 retract
    path = barred.path
    done = max(int(np.flatnonzero(path[:, k] >= _last_retract(p, 0))[0])
               for k, p in enumerate(programs))
    for k, p in enumerate(programs):
        assert int(np.flatnonzero(path[:, k] >= _first_approach(p, 1))[0]) >= done
    # robot1's work decides: its own program, then it never waits
    assert barred.makespan_steps == slow.n_steps - 1


def test_barriers_skip_plies_a_unit_does_not_lay():
    """A unit with no ply-1 course: the next ply waits for its last earlier ply."""
    a = _program("robot0", [(0, 0, 0, 2, 4, 2), (3, 2, 3, 2, 4, 2)])
    b = _program("robot1", [(1, 0, 0, 2, 9, 2), (2, 1, 3, 2, 4, 2)])
    bars = ply_barriers((a, b), (0, 1, 2))
    # robot0's ply 2 waits for robot1's ply 1; robot1's ply 1 waits for robot0's ply 0
    assert (0, _first_approach(a, 2) - 1, 1, _last_retract(b, 1)) in bars
    assert (1, _first_approach(b, 1) - 1, 0, _last_retract(a, 0)) in bars
    assert len(bars) == 2
    assert ply_barriers((a, b), (0,)) == ()
