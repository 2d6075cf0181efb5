"""Which unit lays which course: rail groups, spanwise zones, cuts at the zone boundaries,
selection and order of each unit's courses."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .config import JobConfig
from .courses import Course
from .parts import Part, place_on_mould


@dataclass(frozen=True)
class RailGroup:
    """Units on one rail working one part (its courses).

    When several rails work the same placed part (a part on a mould face that points up, e.g.
    the fuselage half-shell on its mandrel), ``facing_bases_m (G, 3)`` holds one arm base
    position per such rail (its first unit's, at home) and ``facing_index`` this rail's row:
    the group lays the surface points whose normal faces its arm base most (largest cosine
    between the normal and the direction to the base, both across the rail), so the rails
    share the part in bands that meet where two bases are faced equally. Otherwise both are
    None and the layup window is the part's ``max_tilt_deg`` cone."""

    unit_indices: tuple[int, ...]  # sorted by home rail position
    part: Part
    facing_bases_m: np.ndarray | None = None
    facing_index: int | None = None


def rail_axis(unit) -> tuple[np.ndarray, np.ndarray]:
    chain = unit.chain
    origin = chain.T_prev_joint[0][:3, 3]
    direction = chain.T_prev_joint[0][:3, :3] @ chain.axis[0]
    return origin, direction / np.linalg.norm(direction)


def rail_groups(cell_model, part: Part) -> list[RailGroup]:
    cell = cell_model.config
    by_rail: dict[str, list[int]] = {}
    for i, unit in enumerate(cell_model.units):
        by_rail.setdefault(unit.rail_name, []).append(i)
    groups = []
    placed: dict[int, Part] = {}  # one placement per mould face, shared by its rails
    for on_rail in by_rail.values():
        indices = sorted(on_rail, key=lambda i: cell_model.units[i].home_q[0])
        unit_part = part
        if part.mould_side != 0:
            side = cell.unit_side(indices[0])
            if side not in placed:
                on_face = place_on_mould(part, side, cell.mould)
                same = side == part.mould_side and np.allclose(on_face.T_world_part,
                                                               part.T_world_part)
                placed[side] = part if same else on_face
            unit_part = placed[side]
        groups.append(RailGroup(tuple(indices), unit_part))
    shared = [g for g in groups if sum(h.part is g.part for h in groups) > 1]
    if not shared:
        return groups
    bases = np.array([arm_base_position(cell_model, g.unit_indices[0]) for g in shared])
    return [RailGroup(g.unit_indices, g.part, bases,
                      next(j for j, h in enumerate(shared) if h is g))
            if any(g is h for h in shared) else g for g in groups]


def arm_base_position(cell_model, unit_index: int) -> np.ndarray:
    """World position ``(3,)`` of unit ``unit_index``'s arm base at its home rail position."""
    unit = cell_model.units[unit_index]
    rail = cell_model.config.rail(unit.config.rail)
    return np.array([unit.config.home_rail_m, rail.y_m, unit.config.arm_base_height_m(rail)])


def facing_group(points: np.ndarray, normals: np.ndarray, bases: np.ndarray,
                 direction: np.ndarray) -> np.ndarray:
    """Index ``(N,)`` of the arm base in ``bases (G, 3)`` that each surface point ``(N, 3)``
    with unit normal ``(N, 3)`` faces most, measured across the rail ``direction (3,)``."""
    d = bases[None, :, :] - points[:, None, :]
    d -= (d @ direction)[..., None] * direction
    n = normals - (normals @ direction)[:, None] * direction
    cos = np.einsum("ngk,nk->ng", d, n) / (np.linalg.norm(d, axis=2)
                                           * np.linalg.norm(n, axis=1)[:, None] + 1e-12)
    return np.argmax(cos, axis=1)


def cell_parts(cell_model, part: Part) -> tuple[Part, ...]:
    """The parts the cell's units lay: ``part`` and, on a double-sided mould with units on
    both rails, its mirror image on the other face (what :func:`plan_programs` uses; show
    and collision-check all of them)."""
    out: list[Part] = []
    for group in rail_groups(cell_model, part):
        if not any(g is group.part for g in out):
            out.append(group.part)
    return tuple(out)


def split_zones(x: np.ndarray, lengths: np.ndarray, n_units: int, mode: str,
                 x_lo: float, x_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """Zone of each course ``(C,)`` and zone boundaries ``(n_units + 1,)`` along the rail."""
    if mode == "zones" or len(x) < n_units:
        bounds = np.linspace(x_lo, x_hi, n_units + 1)
    else:  # balanced: contiguous groups of about equal total length
        order = np.argsort(x, kind="stable")
        cum = np.cumsum(lengths[order])
        bounds = [x_lo]
        for k in range(1, n_units):
            # the cut whose left share is nearest to k / n of the total
            j = int(np.argmin(np.abs(cum[:-1] - cum[-1] * k / n_units)))
            bounds.append(0.5 * (x[order[j]] + x[order[j + 1]]))
        bounds.append(x_hi)
        bounds = np.asarray(bounds)
    zone = np.clip(np.searchsorted(bounds, x, side="right") - 1, 0, n_units - 1)
    return zone, bounds


def absorb_slivers(label: np.ndarray, s_m: np.ndarray, min_length_m: float) -> np.ndarray:
    """``label (N,)`` (which band each sample of a course at arc lengths ``s_m (N,)`` is in)
    with every run shorter than ``min_length_m`` given to its longer neighbouring run, so a
    course that only grazes a band is laid by the band next to it instead of being dropped
    as a sliver (every rail computes the same labels, so the pieces still tile the course)."""
    label = np.asarray(label).copy()
    while True:
        cuts = np.flatnonzero(np.diff(label) != 0) + 1
        runs = np.split(np.arange(len(label)), cuts)
        if len(runs) < 2:
            return label
        lengths = [float(s_m[r[-1]] - s_m[r[0]]) + (float(s_m[r[-1] + 1] - s_m[r[-1]])
                                                    if r[-1] + 1 < len(s_m) else 0.0)
                   for r in runs]
        k = int(np.argmin(lengths))
        if lengths[k] >= min_length_m:
            return label
        nbrs = [j for j in (k - 1, k + 1) if 0 <= j < len(runs)]
        j = max(nbrs, key=lambda j: (lengths[j], -j))
        label[runs[k]] = label[runs[j][0]]


def cut_courses(courses: list[Course], part: Part, cfg: JobConfig, origin: np.ndarray,
                 direction: np.ndarray, inner_bounds, group: RailGroup | None = None
                 ) -> list[Course]:
    """Course pieces inside the layup window (normal within ``max_tilt_deg`` of the part's
    layup direction; for a ``group`` sharing its part with other rails, the band whose
    normals face its arm base most, :func:`facing_group`) and on one side of every zone
    boundary; pieces shorter than ``min_course_length_m`` are dropped."""
    axis = part.T_world_part[:3, 2]
    cos_max = math.cos(math.radians(cfg.max_tilt_deg))
    out = []
    for c in courses:
        if group is not None and group.facing_bases_m is not None:
            band = facing_group(c.p, c.n, group.facing_bases_m, direction)
            ok = absorb_slivers(band, c.s_m, cfg.min_course_length_m) == group.facing_index
        else:
            ok = c.n @ axis >= cos_max
        x = (c.p - origin) @ direction
        side = np.searchsorted(np.asarray(inner_bounds, dtype=float), x)
        label = np.where(ok, side, -1)
        cuts = np.flatnonzero(np.diff(label) != 0) + 1
        for run in np.split(np.arange(len(label)), cuts):
            if label[run[0]] < 0 or len(run) < 2:
                continue
            piece = c.piece(int(run[0]), int(run[-1]))
            if piece.length_m >= cfg.min_course_length_m:
                out.append(piece)
    return out


def select_courses(courses: list[tuple[int, Course]], boundary_x: list[float], cfg: JobConfig,
            x_of, rng) -> list[tuple[int, Course]]:
    """Pick and order one unit's courses: ``[(job_id, course), ...]``."""
    if not courses:
        return []
    def dist(c):
        return min(abs(x_of(c[1]) - b) for b in boundary_x)
    near_first = sorted(courses, key=lambda c: (dist(c), c[0]))
    if not cfg.full_ply and cfg.courses_per_unit is not None:
        if boundary_x:
            near_first = [c for c in near_first if dist(c) >= cfg.boundary_margin_m] or near_first
        away = [c for c in near_first if dist(c) >= cfg.boundary_gap_m]
        picked = away or near_first
        if len(boundary_x) > 1:  # a unit between two others: take turns at its boundaries
            sides = [[c for c in picked if int(np.argmin([abs(x_of(c[1]) - b)
                                                          for b in boundary_x])) == k]
                     for k in range(len(boundary_x))]
            sides = [side[::cfg.course_stride] for side in sides]
            picked = [c for group in itertools.zip_longest(*sides) for c in group
                      if c is not None]
            near_first = picked[:cfg.courses_per_unit]
        else:
            near_first = picked[::cfg.course_stride][:cfg.courses_per_unit]
    if cfg.order == "outside_in":
        chosen = near_first[::-1]
    elif cfg.order == "inside_out":
        chosen = near_first
    else:
        chosen = [near_first[i] for i in rng.permutation(len(near_first))]
    # plies in book order: a later ply is laid only after the earlier one
    return sorted(chosen, key=lambda c: cfg.plies.index(c[1].ply_index))
