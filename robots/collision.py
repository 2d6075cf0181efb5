"""Self-collision and unit-vs-static checks with FCL, and exact distances between units.

Allowed contacts: two meshes of one unit may touch when they move with the same joint (one
rigid body, e.g. carriage and riser, or the head parts and wrist 3) or with neighbouring
joints (links adjacent in the chain: their meshes overlap at the joint by construction). The
carriage may touch its own rail. Everything else within ``clearance_m`` is reported.

Each check first compares world axis-aligned boxes (the 8 corners of each mesh's local
bounding box mapped by its pose, a conservative bound), then runs FCL's narrow phase
(``collide`` when ``clearance_m == 0``, else ``distance``) on the pairs that survive.
"""

from __future__ import annotations

import threading
import weakref
from typing import NamedTuple

import numpy as np

from .errors import ConfigError
from .kinematics import fk_links
from .model import MeshBody, UnitModel

_BVH_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class PairDistance(NamedTuple):
    """Smallest distance between two sets of meshes and the pair that attains it."""

    distance_m: float
    body_a: str
    body_b: str


def fcl_geometry(body: MeshBody):
    """FCL BVH model (OBBRSS) of a mesh, built once per :class:`MeshBody`."""
    geom = _BVH_CACHE.get(body)
    if geom is None:
        import fcl

        geom = fcl.BVHModel()
        geom.beginModel(len(body.vertices), len(body.faces))
        geom.addSubModel(np.ascontiguousarray(body.vertices), np.ascontiguousarray(body.faces))
        geom.endModel()
        _BVH_CACHE[body] = geom
    return geom


def local_corners(body: MeshBody) -> np.ndarray:
    """The 8 corners ``(8, 3)`` of a mesh's bounding box in its own frame."""
    lo, hi = body.vertices.min(axis=0), body.vertices.max(axis=0)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                     for z in (lo[2], hi[2])])


def box_gaps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean gaps between AABBs ``a (..., 2, 3)`` and ``b (..., 2, 3)`` (broadcast; 0
    where they overlap). A lower bound of the distance between whatever the boxes hold."""
    d = np.maximum(0.0, np.maximum(a[..., 0, :] - b[..., 1, :], b[..., 0, :] - a[..., 1, :]))
    return np.sqrt((d * d).sum(axis=-1))


def objects_closer_than(obj_a, obj_b, clearance_m: float) -> bool:
    """The exact predicate for two placed FCL objects: touching or intersecting at clearance
    0 (``collide``), else FCL distance below the clearance (0 for intersecting meshes)."""
    import fcl

    if clearance_m <= 0.0:
        return bool(fcl.collide(obj_a, obj_b, fcl.CollisionRequest(), fcl.CollisionResult()))
    return fcl.distance(obj_a, obj_b, fcl.DistanceRequest(), fcl.DistanceResult()) < clearance_m


def objects_distance(obj_a, obj_b) -> float:
    """FCL distance [m] between two placed objects; 0.0 when they touch or intersect."""
    import fcl

    if fcl.collide(obj_a, obj_b, fcl.CollisionRequest(), fcl.CollisionResult()):
        return 0.0
    return max(0.0, float(fcl.distance(obj_a, obj_b, fcl.DistanceRequest(),
                                       fcl.DistanceResult())))


class PosedBodies:
    """The one set of posable FCL bodies: one collision object per mesh (BVH built once per
    :class:`MeshBody`), moved together by world poses ``T_world (N, 4, 4)``.

    A thin wrapper around engine state (FCL objects and, on demand, a broadphase manager);
    every FCL user (unit checks here, ``jobs.collide``, ``sim.collision.brute``, the
    recording's clearance) goes through it.
    """

    def __init__(self, bodies) -> None:
        import fcl

        self._fcl = fcl
        self.bodies = tuple(bodies)
        self.objects = [fcl.CollisionObject(fcl_geometry(b), fcl.Transform())
                        for b in self.bodies]
        self.corners = (np.stack([local_corners(b) for b in self.bodies]) if self.bodies
                        else np.zeros((0, 8, 3)))
        self._manager = None

    def __len__(self) -> int:
        return len(self.bodies)

    def place(self, T_world: np.ndarray) -> None:
        """Move body ``i`` to the world pose ``T_world[i]`` (``(N, 4, 4)``)."""
        for obj, T in zip(self.objects, T_world, strict=True):
            obj.setTransform(self._fcl.Transform(T[:3, :3], T[:3, 3]))
        if self._manager is not None:
            self._manager.update()

    def corner_boxes(self, T_world: np.ndarray) -> np.ndarray:
        """Conservative world AABBs ``(..., N, 2, 3)`` from the local boxes' corners, for poses
        ``T_world (..., N, 4, 4)`` (any leading step axes)."""
        world = np.einsum("...nij,nkj->...nki", T_world[..., :3, :3], self.corners)
        world += T_world[..., :, None, :3, 3]
        return np.stack([world.min(axis=-2), world.max(axis=-2)], axis=-2)

    def vertex_boxes(self, T_world: np.ndarray) -> np.ndarray:
        """Tight world AABBs ``(N, 2, 3)`` of every body's transformed vertices at one pose."""
        out = np.empty((len(self.bodies), 2, 3))
        for k, (body, T) in enumerate(zip(self.bodies, T_world, strict=True)):
            w = body.vertices @ T[:3, :3].T + T[:3, 3]
            out[k, 0] = w.min(axis=0)
            out[k, 1] = w.max(axis=0)
        return out

    def min_distance(self, other: PosedBodies) -> float:
        """Smallest FCL distance [m] between the placed bodies of ``self`` and ``other``
        (broadphase managers; 0 when touching)."""
        fcl = self._fcl
        data = fcl.DistanceData(request=fcl.DistanceRequest())
        self.manager().distance(other.manager(), data, fcl.defaultDistanceCallback)
        return max(float(data.result.min_distance), 0.0)

    def manager(self):
        """A dynamic AABB-tree broadphase manager over the objects (kept in step by place)."""
        if self._manager is None:
            self._manager = self._fcl.DynamicAABBTreeCollisionManager()
            self._manager.registerObjects(self.objects)
            self._manager.setup()
        return self._manager


def _world_boxes(bodies, T_world: np.ndarray) -> np.ndarray:
    """World AABBs ``(N, 2, 3)`` of meshes posed by ``T_world (N, 4, 4)`` (corner boxes)."""
    out = np.empty((len(bodies), 2, 3))
    for i, (body, T) in enumerate(zip(bodies, T_world)):
        c = local_corners(body) @ T[:3, :3].T + T[:3, 3]
        out[i, 0], out[i, 1] = c.min(axis=0), c.max(axis=0)
    return out


def _box_gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(box_gaps(a, b))


_PLACED = threading.local()  # per thread: {MeshBody: [FCL object, FCL object]}


def _placed(body: MeshBody, T: np.ndarray, slot: int = 0):
    """The FCL object of ``body`` in ``slot`` (0 or 1: two poses of one mesh), moved to the
    world pose ``T (4, 4)``. The narrow phase's hot path: an object is made once per body,
    slot and thread and then only moved (making one walks every vertex for its local box,
    0.1-0.4 ms for an arm link, against 10 us for a move); no box corners."""
    import fcl

    cache = getattr(_PLACED, "objects", None)
    if cache is None:
        cache = _PLACED.objects = weakref.WeakKeyDictionary()
    objects = cache.get(body)
    if objects is None:
        objects = cache[body] = [None, None]
    tf = fcl.Transform(T[:3, :3], T[:3, 3])
    obj = objects[slot]
    if obj is None:
        obj = objects[slot] = fcl.CollisionObject(fcl_geometry(body), tf)
    else:
        obj.setTransform(tf)
    return obj


def mesh_distance(a: MeshBody, T_a: np.ndarray, b: MeshBody, T_b: np.ndarray) -> float:
    """FCL distance [m] between two posed meshes; 0.0 when they touch or intersect."""
    return objects_distance(_placed(a, T_a), _placed(b, T_b, 1))


def meshes_closer_than(a: MeshBody, T_a: np.ndarray, b: MeshBody, T_b: np.ndarray,
                       clearance_m: float) -> bool:
    """Whether two posed meshes touch (clearance 0) or come closer than ``clearance_m``."""
    oa, ob = _placed(a, T_a), _placed(b, T_b, 1)
    if clearance_m <= 0.0:
        return objects_closer_than(oa, ob, 0.0)
    return objects_distance(oa, ob) < clearance_m


_closer_than = meshes_closer_than


def allowed_self_pairs(unit: UnitModel) -> frozenset[tuple[int, int]]:
    """Index pairs ``(i, j), i < j`` of ``unit.collision_links`` allowed to touch."""
    frames = unit.chain.mesh_frame
    n = len(frames)
    return frozenset((i, j) for i in range(n) for j in range(i + 1, n)
                     if abs(int(frames[i]) - int(frames[j])) <= 1)


def _check_q(unit: UnitModel, q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (unit.dof,):
        raise ConfigError(f"unit {unit.name!r}: q must be ({unit.dof},), got {q.shape}")
    return q


def unit_collisions(unit: UnitModel, q, static_bodies: tuple[MeshBody, ...] = (),
                    clearance_m: float = 0.0,
                    self_clearance_m: float = 0.0) -> tuple[tuple[str, str], ...]:
    """Mesh pairs too close at ``q (7,)``: self pairs closer than ``self_clearance_m``, then
    unit-vs-static pairs closer than ``clearance_m``.

    Returns ``((mesh_a, mesh_b), ...)`` (names; empty when free). Static bodies are in the
    world frame; the carriage may touch the unit's own rail. The self clearance defaults to
    contact: a UR's links two joints apart pass within a few centimetres by design.
    """
    q = _check_q(unit, q)
    links = unit.collision_links
    T_links = fk_links(unit, q)
    boxes = _world_boxes(links, T_links)
    allowed = allowed_self_pairs(unit)
    hits = []
    n = len(links)
    for i in range(n):
        for j in range(i + 1, n):
            if (i, j) in allowed or _box_gap(boxes[i], boxes[j]) > self_clearance_m:
                continue
            if _closer_than(links[i], T_links[i], links[j], T_links[j], self_clearance_m):
                hits.append((links[i].name, links[j].name))
    eye = np.eye(4)
    static_boxes = _world_boxes(static_bodies, np.broadcast_to(eye, (len(static_bodies), 4, 4)))
    for s, body in enumerate(static_bodies):
        for i in range(n):
            if body.name == unit.rail_name and unit.chain.mesh_frame[i] == 0:
                continue
            if _box_gap(boxes[i], static_boxes[s]) > clearance_m:
                continue
            if _closer_than(links[i], T_links[i], body, eye, clearance_m):
                hits.append((links[i].name, body.name))
    return tuple(hits)


def unit_collision_mask(unit: UnitModel, q, static_bodies: tuple[MeshBody, ...] = (),
                        clearance_m: float = 0.0, self_clearance_m: float = 0.0) -> np.ndarray:
    """``q (T, 7) -> bool (T,)``: True where :func:`unit_collisions` finds any pair."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != unit.dof:
        raise ConfigError(f"unit {unit.name!r}: q must be (T, {unit.dof}), got {q.shape}")
    return np.array([bool(unit_collisions(unit, qt, static_bodies, clearance_m, self_clearance_m))
                     for qt in q], dtype=bool)


def unit_pair_distance(unit_a: UnitModel, q_a, unit_b: UnitModel, q_b) -> PairDistance:
    """Smallest FCL distance [m] between any mesh of unit a at ``q_a (7,)`` and of unit b."""
    q_a, q_b = _check_q(unit_a, q_a), _check_q(unit_b, q_b)
    T_a, T_b = fk_links(unit_a, q_a), fk_links(unit_b, q_b)
    return bodies_distance(unit_a.collision_links, T_a, unit_b.collision_links, T_b)


def unit_distance(unit: UnitModel, q, static_bodies: tuple[MeshBody, ...]) -> PairDistance:
    """Smallest FCL distance [m] between the unit at ``q (7,)`` and the static bodies (its
    carriage against its own rail excluded)."""
    q = _check_q(unit, q)
    T = fk_links(unit, q)
    keep = range(len(unit.collision_links))
    best = PairDistance(float("inf"), "", "")
    eye = np.eye(4)
    for body in static_bodies:
        idx = [i for i in keep if not (body.name == unit.rail_name
                                        and unit.chain.mesh_frame[i] == 0)]
        d = bodies_distance([unit.collision_links[i] for i in idx], T[idx], [body], eye[None])
        if d.distance_m < best.distance_m:
            best = d
    return best


def bodies_distance(bodies_a, T_a: np.ndarray, bodies_b, T_b: np.ndarray) -> PairDistance:
    """Smallest FCL distance between posed meshes ``bodies_a`` (poses ``(A, 4, 4)``) and
    ``bodies_b`` (``(B, 4, 4)``); pairs are visited nearest-box first and pruned by box gap."""
    boxes_a, boxes_b = _world_boxes(bodies_a, T_a), _world_boxes(bodies_b, T_b)
    pairs = sorted((_box_gap(boxes_a[i], boxes_b[j]), i, j)
                   for i in range(len(bodies_a)) for j in range(len(bodies_b)))
    best = PairDistance(float("inf"), "", "")
    for gap, i, j in pairs:
        if gap >= best.distance_m:
            break
        d = mesh_distance(bodies_a[i], T_a[i], bodies_b[j], T_b[j])
        if d < best.distance_m:
            best = PairDistance(d, bodies_a[i].name, bodies_b[j].name)
    return best
