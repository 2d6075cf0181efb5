"""Dataset statistics: matrix sizes, collision fractions, optimal vs uncoordinated makespans.

Pure functions over :class:`~sim.export.scenario_record.ScenarioRecord` sequences; the result
is a plain JSON-able dict (saved as ``stats.json`` beside the manifest) and a printable table.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np

from robots.clock import DT_S

from .scenario_record import ScenarioRecord


def _summary(values: Sequence[float]) -> dict:
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {"min": None, "mean": None, "median": None, "max": None}
    return {"min": float(a.min()), "mean": float(a.mean()), "median": float(np.median(a)),
            "max": float(a.max())}


def dataset_stats(records: Sequence[ScenarioRecord]) -> dict:
    """Statistics of a dataset (sizes in steps of 4 ms, fractions in [0, 1]).

    ``optimal_over_sequential``: optimal makespan / makespan of running the robots one after
    the other (the saving coordination buys over a sequential cell). ``diagonal_free_share``:
    share of scenarios where all robots can simply start together without waiting.
    """
    n = len(records)
    steps = [c for r in records for c in r.step_counts]
    cells = [m.size for r in records for m in r.matrices]
    fractions = [f for r in records for f in r.collision_fractions]
    ratio_seq = [r.makespan_steps / r.sequential_makespan_steps for r in records
                 if r.sequential_makespan_steps > 0]
    ratio_diag = [r.makespan_steps / r.diagonal_makespan_steps for r in records
                  if r.diagonal_makespan_steps > 0]
    parts = Counter(str(r.config.get("part", "")) for r in records)
    robots = Counter(r.n_robots for r in records)
    return {
        "scenarios": n,
        "parts": dict(sorted(parts.items())),
        "robots": {str(k): v for k, v in sorted(robots.items())},
        "step_counts": _summary(steps),
        "program_seconds": _summary([s * DT_S * int(r.config.get("step_stride", 1))
                                     for r in records for s in r.step_counts]),
        "matrix_cells": _summary(cells),
        "matrix_cells_total": int(sum(cells)),
        "collision_fraction": _summary(fractions),
        "optimal_makespan_steps": _summary([r.makespan_steps for r in records]),
        "sequential_makespan_steps": _summary([r.sequential_makespan_steps for r in records]),
        "optimal_over_sequential": _summary(ratio_seq),
        "optimal_over_diagonal": _summary(ratio_diag),
        "diagonal_free_share": float(np.mean([r.diagonal_free for r in records])) if n else None,
        "sequential_free_share": float(np.mean([r.sequential_free for r in records]))
        if n else None,
    }


def format_stats(stats: dict) -> str:
    """A short printable table of :func:`dataset_stats`."""
    def row(name: str, s: dict, fmt: str = "{:.0f}") -> str:
        if s["mean"] is None:
            return f"  {name:<28} -"
        vals = [fmt.format(s[k]) for k in ("min", "median", "mean", "max")]
        return f"  {name:<28} " + " ".join(f"{v:>10}" for v in vals)

    lines = [
        f"dataset: {stats['scenarios']} scenarios, parts {stats['parts']}, "
        f"robots {stats['robots']}",
        f"  {'':<28} " + " ".join(f"{h:>10}" for h in ("min", "median", "mean", "max")),
        row("steps per program", stats["step_counts"]),
        row("matrix cells", stats["matrix_cells"]),
        row("collision fraction", stats["collision_fraction"], "{:.3f}"),
        row("optimal makespan [steps]", stats["optimal_makespan_steps"]),
        row("sequential makespan [steps]", stats["sequential_makespan_steps"]),
        row("optimal / sequential", stats["optimal_over_sequential"], "{:.3f}"),
        row("optimal / pure diagonal", stats["optimal_over_diagonal"], "{:.3f}"),
    ]
    share = stats["diagonal_free_share"]
    lines.append("  pure diagonal free in        "
                 + ("-" if share is None else f"{100 * share:.1f} % of scenarios"))
    return "\n".join(lines)
