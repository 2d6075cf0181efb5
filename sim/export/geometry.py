"""Scenario -> collision matrices from geometry, with the building blocks of `sim generate`.

The same stages as :func:`sim.pipeline.generate_run` (cell -> programs -> pairwise collision
matrices), run in memory in one worker process and parameterised by a :class:`Scenario`: each
unit's arm model and home position along its rail change the preset cell; the ply angles, the
layup speed, the course assignment, order, stride and count, and where the programs start and
end change the job; the clearance changes the collision matrices. Only the composed URDFs touch
the disk, in a temporary folder.

A draw that cannot make a coordination problem is rejected with :class:`ScenarioRejected`
before its matrices are computed in full: a robot without any course, or a start or goal state
in collision (checked on the corner cells first, which costs one FCL query per pair instead
of millions).
"""

from __future__ import annotations

import dataclasses
import tempfile
import warnings

import numpy as np

from .errors import DatasetFileError, EndpointCollision, ScenarioRejected
from .scenarios import Scenario

ARM_URDFS = {
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
}


def scenario_cell(scenario: Scenario):
    """The preset cell of ``scenario.robots`` units with the scenario's arms and rail insets."""
    from robots import preset_cell

    cell = preset_cell(scenario.robots)
    centre = float(cell.mould.centre_m[0])
    units = []
    for k, unit in enumerate(cell.units):
        lo, hi = unit.rail_travel_m
        towards = -np.sign(unit.home_rail_m - centre)
        home = float(np.clip(unit.home_rail_m + towards * scenario.rail_insets_m[k], lo, hi))
        units.append(dataclasses.replace(unit, arm_urdf=ARM_URDFS[scenario.arm_models[k]],
                                         home_rail_m=home))
    return dataclasses.replace(cell, name=f"{cell.name}_export", units=tuple(units))


def scenario_job(scenario: Scenario):
    """``(PlyBook, JobConfig)`` of the scenario."""
    import jobs

    plybook = jobs.PlyBook.from_angles(scenario.ply_angles_deg, stagger_m=0.0254)
    config = jobs.JobConfig(
        speed_mps=scenario.layup_speed_m_s,
        plies=tuple(range(len(scenario.ply_angles_deg))),
        courses_per_unit=scenario.courses_per_robot,
        course_stride=scenario.course_stride,
        full_ply=scenario.courses_per_robot is None,
        assignment=scenario.course_assignment,
        order=scenario.course_order,
        start=scenario.start,
        end=scenario.end,
    )
    return plybook, config


def scenario_programs(scenario: Scenario, workdir: str):
    """``(cell_model, programs)`` of a scenario (composed URDFs under ``workdir``)."""
    import jobs
    from robots import build_cell

    cell = scenario_cell(scenario)
    plybook, job_config = scenario_job(scenario)
    cell_model = build_cell(cell, workdir)
    part = jobs.make_part(scenario.part)
    programs = jobs.plan_programs(cell_model, part, plybook, job_config,
                                  seed=scenario.shuffle_seed)
    return cell_model, programs


_LINK_CACHE: dict[str, object] = {}


def _prepared_links(unit, robot: str):
    """``sim.collision.prepare_links`` of a unit, cached per worker process by the meshes'
    bytes: the capsule/OBB trees of an arm and head (40 % of a scenario's time when rebuilt)
    are the same in every scenario with the same arm model."""
    import hashlib

    from sim.collision import prepare_links

    h = hashlib.sha256(robot.encode())
    for link in unit.collision_links:
        h.update(str(getattr(link, "name", "")).encode())
        for arr in (np.ascontiguousarray(link.vertices, dtype=np.float64),
                    np.ascontiguousarray(link.faces, dtype=np.int64)):
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
    key = h.hexdigest()
    if key not in _LINK_CACHE:
        if len(_LINK_CACHE) >= 16:
            _LINK_CACHE.pop(next(iter(_LINK_CACHE)))
        _LINK_CACHE[key] = prepare_links(unit.collision_links, robot)
    return _LINK_CACHE[key]


@dataclasses.dataclass(frozen=True, eq=False)
class LayoutGeometry:
    """What every scenario of one layout (:func:`~.scenarios.layout_id`) shares, whatever its
    clearance: per robot k the kept steps' count ``n_k``, the world pose of every collision
    link ``poses[k] (n_k, L_k, 4, 4)`` (``robots.fk_links``), ``can_wait[k] bool (n_k,)`` and
    the prepared link trees ``links[k]`` (``sim.collision.LinkSet``)."""

    step_counts: tuple[int, ...]
    poses: tuple[np.ndarray, ...]
    can_wait: tuple[np.ndarray, ...]
    links: tuple


def layout_geometry(scenario: Scenario, cell_model, programs) -> LayoutGeometry:
    """The :class:`LayoutGeometry` of planned programs (``scenario`` gives the step stride).

    Raises :class:`ScenarioRejected` when a robot got no course."""
    from robots import fk_links

    for k, p in enumerate(programs):
        if p.can_wait.all():
            raise ScenarioRejected(f"robot{k} got no course (program of {len(p.t)} steps "
                                   "without layup)")
    # every step_stride-th step and the last: exact sub-matrices on a coarser time grid
    keep = [np.unique(np.r_[0:len(p.t):scenario.step_stride, len(p.t) - 1]) for p in programs]
    poses = tuple(fk_links(unit, p.q[idx]) for unit, p, idx in zip(cell_model.units, programs,
                                                                   keep, strict=True))
    links = tuple(_prepared_links(unit, f"robot{k}") for k, unit in enumerate(cell_model.units))
    waits = tuple(np.asarray(p.can_wait[idx], dtype=np.bool_) for p, idx in zip(programs, keep,
                                                                               strict=True))
    return LayoutGeometry(tuple(len(idx) for idx in keep), poses, waits, links)


def scenario_arrays(scenario: Scenario, method: str = "fast", timings: dict | None = None,
                    planned: tuple | None = None, geometry: LayoutGeometry | None = None):
    """``(step_counts, {(a, b): bool (n_a, n_b)}, can_wait)`` of a scenario, and per pair
    whether the clearance covers both robots' largest motion between two steps.

    ``planned``: ``(cell_model, programs)`` of :func:`scenario_programs` for a scenario of the
    same layout (:func:`~.scenarios.layout_id`), reused instead of planned again;
    ``geometry``: that layout's :class:`LayoutGeometry`, reused instead of computed again.

    ``timings`` (a dict), when given, gets the seconds of ``"cell + programs"`` and
    ``"matrices"`` (poses, link trees, corner checks, matrices, between-step bound).

    Raises :class:`ScenarioRejected` (a robot without a course, start or goal in collision),
    ``robots.UnreachableError`` and the jobs package's ``ProgramError`` subclasses (a program
    that leaves the joint limits or hits the static cell); the exporter records such draws as
    rejected.
    """
    import time

    from sim.collision import between_steps, collision_matrix

    t0 = time.perf_counter()
    if geometry is None:
        if planned is None:
            with tempfile.TemporaryDirectory(prefix="fibresim_export_") as work:
                cell_model, programs = scenario_programs(scenario, work)
        else:
            cell_model, programs = planned
    t1 = time.perf_counter()
    if timings is not None:
        timings["cell + programs"] = t1 - t0
    if geometry is None:
        geometry = layout_geometry(scenario, cell_model, programs)
    poses, links = geometry.poses, geometry.links
    n = len(poses)
    pairs = [(a, b) for a in range(n) for b in range(a + 1, n)]
    options = {"clearance_m": scenario.clearance_m, "method": method, "executor": "serial",
               "progress": False}
    with warnings.catch_warnings():
        # the between-step report is stored with the scenario instead of warned per pair
        warnings.simplefilter("ignore")
        for a, b in pairs:
            corners = np.asarray(collision_matrix(links[a], poses[a][[0, -1]], links[b],
                                                  poses[b][[0, -1]], **options))
            if corners[0, 0] or corners[1, 1]:
                which = "start" if corners[0, 0] else "goal"
                raise EndpointCollision(f"robot{a} and robot{b} collide at the {which} "
                                       f"(clearance {scenario.clearance_m} m)")
        matrices = {(a, b): np.asarray(collision_matrix(
            links[a], poses[a], links[b], poses[b], names=(f"robot{a}", f"robot{b}"),
            **options), dtype=np.bool_) for a, b in pairs}
    safe = tuple(bool(between_steps(links[a], poses[a], links[b], poses[b],
                                    scenario.clearance_m).safe) for a, b in pairs)
    if timings is not None:
        timings["matrices"] = time.perf_counter() - t1
    return geometry.step_counts, matrices, geometry.can_wait, safe


# ---------------------------------------------------------------------------------------------
# a layout's geometry as files (shared by the workers of one export, checked by sha256)
# ---------------------------------------------------------------------------------------------
def linkset_npz_bytes(links) -> bytes:
    """A ``LinkSet`` as ``.npz`` bytes (every field; same links -> same bytes)."""
    from robots.files import npz_bytes

    arrays = {f.name: np.asarray(getattr(links, f.name)) for f in dataclasses.fields(links)
              if f.name != "names"}
    arrays["names"] = np.array(links.names, dtype=np.str_)
    return npz_bytes(arrays)


def load_linkset(path):
    """A ``LinkSet`` from :func:`linkset_npz_bytes` (no pickle)."""
    from robots.files import load_npz
    from sim.collision.geometry import LinkSet

    names = [f.name for f in dataclasses.fields(LinkSet)]
    data = load_npz(path, required=tuple(names))
    return LinkSet(**{k: (tuple(str(x) for x in data[k].tolist()) if k == "names"
                          else data[k]) for k in names})


def geometry_npz_bytes(geometry: LayoutGeometry) -> bytes:
    """Poses and wait masks of a :class:`LayoutGeometry` as ``.npz`` bytes (the link trees go
    in files of their own, :func:`linkset_npz_bytes`)."""
    from robots.files import npz_bytes

    arrays = {"step_counts": np.asarray(geometry.step_counts, dtype=np.int64)}
    for k, (poses, wait) in enumerate(zip(geometry.poses, geometry.can_wait, strict=True)):
        arrays[f"poses{k}"] = poses
        arrays[f"can_wait{k}"] = wait
    return npz_bytes(arrays, compress=False)


def load_geometry(path, links: tuple) -> LayoutGeometry:
    """A :class:`LayoutGeometry` from :func:`geometry_npz_bytes` and its link trees."""
    from robots.files import load_npz

    data = load_npz(path, required=("step_counts",))
    counts = tuple(int(n) for n in data["step_counts"])
    poses = tuple(data[f"poses{k}"] for k in range(len(counts)))
    waits = tuple(data[f"can_wait{k}"] for k in range(len(counts)))
    for k, (n, T, w) in enumerate(zip(counts, poses, waits, strict=True)):
        if T.shape != (n, links[k].n_links, 4, 4) or w.shape != (n,) or w.dtype != np.bool_:
            raise DatasetFileError(f"{path}: robot{k}'s poses or wait mask have the wrong "
                                   "shape; delete the export's layouts/ folder")
    return LayoutGeometry(counts, poses, waits, links)
