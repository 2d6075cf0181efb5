"""Self-consistency audit: re-check sampled matrix cells with PyBullet's own engine.

Independent of our pipeline on both counts: PyBullet computes the kinematics (the unit URDFs
loaded as they are, joint states set by name) and the distances (``getClosestPoints``).
Each collision mesh is given to PyBullet as convex hulls of its connected components (Bullet
hulls a mesh; the components of the UR10 and head meshes are convex to within a millimetre or
so), boxes as boxes; Bullet's 1 mm collision margin around each convex mesh is measured once
and added back. A cell disagrees when PyBullet's distance and our bit differ; disagreements
are tolerated only when PyBullet's distance is within ``tolerance_m`` of the clearance.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from robots.errors import InputFileError

from .errors import CollisionInputError

DEFAULT_TOLERANCE_M = 1e-3
_SEARCH_M = 0.05


@dataclass(frozen=True)
class AuditReport:
    """Outcome for one robot pair: counts and, per checked cell, ``(i, j, ours, pybullet,
    distance_m)`` where ``distance_m`` is PyBullet's (margin-corrected) minimum distance."""

    pair: tuple[int, int]
    clearance_m: float
    tolerance_m: float
    cells: tuple[tuple[int, int, bool, bool, float], ...] = field(repr=False)

    @property
    def n_checked(self) -> int:
        return len(self.cells)

    @property
    def n_agree(self) -> int:
        return sum(c[2] == c[3] for c in self.cells)

    @property
    def n_within_tolerance(self) -> int:
        return sum(c[2] != c[3] and abs(c[4] - self.clearance_m) <= self.tolerance_m
                   for c in self.cells)

    @property
    def n_beyond_tolerance(self) -> int:
        return self.n_checked - self.n_agree - self.n_within_tolerance

    @property
    def ok(self) -> bool:
        return self.n_beyond_tolerance == 0

    def as_dict(self) -> dict:
        return {
            "pair": list(self.pair), "clearance_m": self.clearance_m,
            "tolerance_m": self.tolerance_m, "checked": self.n_checked,
            "agree": self.n_agree, "disagree_within_tolerance": self.n_within_tolerance,
            "disagree_beyond_tolerance": self.n_beyond_tolerance, "ok": self.ok,
            "disagreements": [
                {"i": i, "j": j, "matrix": ours, "pybullet": pb, "pybullet_distance_m": d}
                for i, j, ours, pb, d in self.cells if ours != pb],
        }


def sample_cells(matrix: np.ndarray, samples: int, seed: int,
                 computed: np.ndarray | None = None) -> np.ndarray:
    """``(N, 2)`` cells: a third colliding, a third free, a third on region boundaries (where
    errors would show), topped up uniformly; no cell twice. ``computed``: optional bool mask
    of the cells a collision check computed (a tiled pair's other cells are True by a ply
    barrier's rule, not by geometry, and are never sampled)."""
    rng = np.random.default_rng(seed)
    m = np.asarray(matrix, dtype=bool)
    if computed is not None:
        return _sample_computed(rng, m, samples, np.asarray(computed, dtype=bool))
    boundary = np.zeros_like(m)
    boundary[:-1] |= m[:-1] != m[1:]
    boundary[1:] |= m[:-1] != m[1:]
    boundary[:, :-1] |= m[:, :-1] != m[:, 1:]
    boundary[:, 1:] |= m[:, :-1] != m[:, 1:]
    chosen: list[int] = []
    for pool in (np.flatnonzero(m & ~boundary), np.flatnonzero(~m & ~boundary),
                 np.flatnonzero(boundary)):
        k = min(len(pool), samples // 3)
        chosen.extend(rng.choice(pool, size=k, replace=False).tolist())
    taken = np.zeros(m.size, dtype=bool)  # not np.setdiff1d(np.arange(m.size), chosen):
    taken[chosen] = True  # the same sorted cells, without np.unique of every cell index
    rest = np.flatnonzero(~taken)
    k = min(len(rest), samples - len(chosen))
    chosen.extend(rng.choice(rest, size=k, replace=False).tolist())
    return np.stack(np.unravel_index(np.sort(np.asarray(chosen, dtype=np.int64)), m.shape), 1)


def sample_tiled_cells(matrix, samples: int, seed: int, max_tiles: int = 64) -> np.ndarray:
    """``(N, 2)`` cells of a tiled pair (:class:`scheduler.TiledMatrix`) too large to read
    dense: :func:`sample_cells` within up to ``max_tiles`` stored tiles, drawn at random with
    the tiles that hold both colliding and free cells first (region boundaries are inside
    them). Only stored tiles are sampled: they are the computed cells. No cell twice."""
    rng = np.random.default_rng(seed)
    stored = np.argwhere(matrix.stored)
    if len(stored) == 0 or samples <= 0:
        return np.zeros((0, 2), dtype=np.int64)
    candidates = stored[rng.permutation(len(stored))[:4 * max_tiles]]
    mixed, plain = [], []
    for r, c in candidates:
        block = matrix.tile_bool(int(r), int(c))
        (mixed if block.any() and not block.all() else plain).append((int(r), int(c), block))
    chosen = (mixed + plain)[:max_tiles]
    per_tile = -(-samples // len(chosen))
    cells = []
    for k, (r, c, block) in enumerate(chosen):
        local = sample_cells(block, min(per_tile, block.size), seed + 1 + k)
        cells.append(local + np.array([r * matrix.tile, c * matrix.tile], dtype=np.int64))
    cells = np.concatenate(cells)
    cells = cells[np.sort(rng.permutation(len(cells))[:samples])]
    return cells[np.lexsort((cells[:, 1], cells[:, 0]))]


def _sample_computed(rng, m: np.ndarray, samples: int, computed: np.ndarray) -> np.ndarray:
    """:func:`sample_cells` among the ``computed`` cells only (boundaries within them)."""
    boundary = np.zeros_like(m)
    both = computed[:-1] & computed[1:]
    boundary[:-1] |= (m[:-1] != m[1:]) & both
    boundary[1:] |= (m[:-1] != m[1:]) & both
    both = computed[:, :-1] & computed[:, 1:]
    boundary[:, :-1] |= (m[:, :-1] != m[:, 1:]) & both
    boundary[:, 1:] |= (m[:, :-1] != m[:, 1:]) & both
    chosen: list[int] = []
    for pool in (np.flatnonzero(m & ~boundary & computed),
                 np.flatnonzero(~m & ~boundary & computed), np.flatnonzero(boundary)):
        k = min(len(pool), samples // 3)
        chosen.extend(rng.choice(pool, size=k, replace=False).tolist())
    left = computed.ravel().copy()  # the computed cells not chosen, sorted (as setdiff1d)
    left[chosen] = False
    rest = np.flatnonzero(left)
    k = min(len(rest), samples - len(chosen))
    chosen.extend(rng.choice(rest, size=k, replace=False).tolist())
    return np.stack(np.unravel_index(np.sort(np.asarray(chosen, dtype=np.int64)), m.shape), 1)


def _element_meshes(urdf_path: Path):
    """``{link name: [(T_link_geom (4, 4), trimesh)]}`` of a URDF's collision elements."""
    import trimesh
    import yourdfpy

    try:
        urdf = yourdfpy.URDF.load(str(urdf_path), load_meshes=False, build_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as exc:  # noqa: BLE001 - yourdfpy/lxml raise many types on bad files
        raise InputFileError(f"{urdf_path}: cannot read URDF ({exc})") from None
    out = {}
    for link in urdf.robot.links:
        for col in link.collisions:
            g = col.geometry
            if g.mesh is not None:
                path = Path(g.mesh.filename.removeprefix("file://"))
                if not path.is_absolute():
                    path = urdf_path.parent / path
                mesh = trimesh.load(str(path), force="mesh", process=False)
                if g.mesh.scale is not None:
                    mesh.apply_scale(np.broadcast_to(np.asarray(g.mesh.scale, float), (3,)))
            elif g.box is not None:
                mesh = trimesh.creation.box(extents=np.asarray(g.box.size, float))
            elif g.cylinder is not None:
                mesh = trimesh.creation.cylinder(radius=g.cylinder.radius,
                                                 height=g.cylinder.length, sections=32)
            elif g.sphere is not None:
                mesh = trimesh.creation.icosphere(subdivisions=2, radius=g.sphere.radius)
            else:
                continue
            origin = np.eye(4) if col.origin is None else np.asarray(col.origin, float)
            out.setdefault(link.name, []).append((origin, mesh))
    return out


class _PyBulletUnit:
    """One unit in a PyBullet client: the URDF for kinematics, hull proxies for distances."""

    def __init__(self, p, client: int, urdf_path: Path, joint_names, where: str):
        import trimesh

        self.p, self.client = p, client
        try:
            self.body = p.loadURDF(str(urdf_path), useFixedBase=True, physicsClientId=client)
        except p.error as exc:
            raise InputFileError(f"{where}: PyBullet cannot load {urdf_path} ({exc})") from None
        by_joint, link_index = {}, {p.getBodyInfo(self.body, physicsClientId=client)[0]
                                    .decode(): -1}
        for k in range(p.getNumJoints(self.body, physicsClientId=client)):
            info = p.getJointInfo(self.body, k, physicsClientId=client)
            by_joint[info[1].decode()] = k
            link_index[info[12].decode()] = k
        missing = [n for n in joint_names if n not in by_joint]
        if missing:
            raise CollisionInputError(f"{where}: joints {missing} of the program are not in "
                                      f"{urdf_path}")
        self.joints = [by_joint[n] for n in joint_names]
        self.proxies = []  # (link index, T_link_geom, body)
        for link_name, elements in _element_meshes(urdf_path).items():
            for T_link_geom, mesh in elements:
                merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
                for part in merged.split(only_watertight=False) or [merged]:
                    shape = p.createCollisionShape(p.GEOM_MESH,
                                                   vertices=np.asarray(part.vertices).tolist(),
                                                   physicsClientId=client)
                    proxy = p.createMultiBody(0, shape, physicsClientId=client)
                    self.proxies.append((link_index[link_name], T_link_geom, proxy))

    def place(self, q: np.ndarray) -> None:
        from scipy.spatial.transform import Rotation

        p, c = self.p, self.client
        for k, value in zip(self.joints, q, strict=True):
            p.resetJointState(self.body, k, float(value), physicsClientId=c)
        for link, T_link_geom, proxy in self.proxies:
            if link < 0:
                pos, orn = p.getBasePositionAndOrientation(self.body, physicsClientId=c)
            else:
                state = p.getLinkState(self.body, link, computeForwardKinematics=True,
                                       physicsClientId=c)
                pos, orn = state[4], state[5]
            T = np.eye(4)
            T[:3, :3] = Rotation.from_quat(orn).as_matrix()
            T[:3, 3] = pos
            T = T @ T_link_geom
            p.resetBasePositionAndOrientation(
                proxy, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
                physicsClientId=c)


def _hull_margin_m(p, client: int) -> float:
    """Bullet's collision margin around a convex mesh, measured on two unit cubes 0.5 m apart."""
    import trimesh

    v = trimesh.creation.box(extents=(1.0, 1.0, 1.0)).vertices.tolist()
    shape = p.createCollisionShape(p.GEOM_MESH, vertices=v, physicsClientId=client)
    b1 = p.createMultiBody(0, shape, basePosition=[0, 0, 0], physicsClientId=client)
    b2 = p.createMultiBody(0, shape, basePosition=[1.5, 0, 0], physicsClientId=client)
    d = min(x[8] for x in p.getClosestPoints(b1, b2, 1.0, physicsClientId=client))
    p.removeBody(b1, physicsClientId=client)
    p.removeBody(b2, physicsClientId=client)
    return (0.5 - d) / 2.0


def audit_pair(urdf_a: str | Path, q_a: np.ndarray, joint_names_a, urdf_b: str | Path,
               q_b: np.ndarray, joint_names_b, matrix: np.ndarray, clearance_m: float,
               samples: int = 100, seed: int = 0, tolerance_m: float = DEFAULT_TOLERANCE_M,
               pair: tuple[int, int] = (0, 1), computed: np.ndarray | None = None
               ) -> AuditReport:
    """Re-check ``samples`` cells of ``matrix (Ta, Tb)`` with PyBullet. ``q_a (Ta, dof)`` in the
    order of ``joint_names_a`` (joint names of ``urdf_a``), likewise for b. ``computed``:
    the cells that were computed (see :func:`sample_cells`), default all. A
    :class:`scheduler.TiledMatrix` ``matrix`` is sampled tile by tile
    (:func:`sample_tiled_cells`), never read dense."""
    import pybullet as p

    q_a, q_b = np.asarray(q_a, float), np.asarray(q_b, float)
    from scheduler import TiledMatrix

    tiled = isinstance(matrix, TiledMatrix)  # too large to read dense
    m = matrix if tiled else np.asarray(matrix, bool)
    if m.shape != (len(q_a), len(q_b)):
        raise CollisionInputError(f"pair {pair}: matrix shape {m.shape} does not match the "
                                  f"programs' step counts ({len(q_a)}, {len(q_b)})")
    for q, names, k in ((q_a, joint_names_a, pair[0]), (q_b, joint_names_b, pair[1])):
        if q.ndim != 2 or q.shape[1] != len(names):
            raise CollisionInputError(f"robot {k}: q has shape {q.shape} but there are "
                                      f"{len(names)} joint names")
    client = p.connect(p.DIRECT)
    try:
        margin = _hull_margin_m(p, client)
        unit_a = _PyBulletUnit(p, client, Path(urdf_a), list(joint_names_a), f"robot {pair[0]}")
        unit_b = _PyBulletUnit(p, client, Path(urdf_b), list(joint_names_b), f"robot {pair[1]}")
        reach = clearance_m + _SEARCH_M
        cells = []
        last_i = -1
        picked = (sample_tiled_cells(m, samples, seed) if tiled
                  else sample_cells(m, samples, seed, computed))
        for i, j in picked:
            if i != last_i:
                unit_a.place(q_a[i])
                last_i = i
            unit_b.place(q_b[j])
            d = np.inf
            for (_, _, ba), (_, _, bb) in itertools.product(unit_a.proxies, unit_b.proxies):
                for contact in p.getClosestPoints(ba, bb, reach, physicsClientId=client):
                    d = min(d, contact[8] + 2.0 * margin)
            ours = bool(m.cells(i, j)) if tiled else bool(m[i, j])
            cells.append((int(i), int(j), ours, bool(d < clearance_m), float(d)))
    finally:
        p.disconnect(client)
    return AuditReport(pair, float(clearance_m), float(tolerance_m), tuple(cells))


def audit_run(run_dir: str | Path, samples: int = 100, seed: int = 0,
              clearance_m: float | None = None,
              tolerance_m: float = DEFAULT_TOLERANCE_M) -> list[AuditReport]:
    """Audit every ``collision/pair_{a}_{b}.npy`` (or ``.tiles.npz``: computed cells only) of
    a run directory (:mod:`sim.rundir`); the clearance comes from ``manifest.json`` unless
    given."""
    from scheduler import TiledMatrix
    from sim import rundir

    run = Path(run_dir)
    if not run.is_dir():
        raise InputFileError(f"{run}: run directory not found")
    rundir.verify(run)
    if clearance_m is None:
        clearance_m = rundir.read_clearance_m(run)
    reports = []
    for a, b in rundir.pair_indices(run):
        programs = []
        for k in (a, b):
            prog = rundir.load_run_program(run, k)
            programs.append((rundir.urdf_path(run, k), prog.q, list(prog.joint_names)))
        matrix = rundir.load_pair_matrix(run, a, b)
        computed = (None if isinstance(matrix, TiledMatrix)
                    else rundir.load_pair_computed(run, a, b))
        (ua, qa, na), (ub, qb, nbn) = programs
        reports.append(audit_pair(ua, qa, na, ub, qb, nbn, matrix, clearance_m, samples, seed,
                                  tolerance_m, (a, b), computed))
    return reports
