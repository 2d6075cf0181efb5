"""The brute-force oracle: FCL on every cell (python-fcl BVH models of the collision meshes).

A cell ``(i, j)`` is True when some link of robot a at step i and some link of robot b at
step j are closer than the clearance: at clearance 0, ``fcl.collide`` (the meshes touch or
intersect); otherwise ``fcl.distance < clearance`` (FCL returns 0 for intersecting meshes).
Link pairs whose world AABBs (of the transformed vertices) are farther apart than the
clearance are skipped, as an FCL broadphase manager would skip them; the AABB gap is a lower
bound of the mesh distance, so the skip never changes the answer.
"""

from __future__ import annotations

import numpy as np

from .geometry import LinkSet

AABB_EPS_M = 1e-7


class FclRobot:
    """FCL collision objects of one robot's links (built once per process)."""

    def __init__(self, links: LinkSet):
        import fcl

        self._fcl = fcl
        self.links = links
        self.objects = []
        self.link_vertices = []
        for k in range(links.n_links):
            v, f = links.link_mesh(k)
            model = fcl.BVHModel()
            model.beginModel(len(v), len(f))
            model.addSubModel(v, f)
            model.endModel()
            self.objects.append(fcl.CollisionObject(model, fcl.Transform()))
            self.link_vertices.append(v)

    def place(self, T_world_link: np.ndarray) -> None:
        """Move every link to its world pose ``T_world_link (L, 4, 4)``."""
        for obj, T in zip(self.objects, T_world_link, strict=True):
            obj.setTransform(self._fcl.Transform(T[:3, :3], T[:3, 3]))

    def aabbs(self, T_world_link: np.ndarray) -> np.ndarray:
        """World AABBs ``(L, 2, 3)`` (min, max) of every link's vertices at one step."""
        out = np.empty((len(self.objects), 2, 3))
        for k, (v, T) in enumerate(zip(self.link_vertices, T_world_link, strict=True)):
            w = v @ T[:3, :3].T + T[:3, 3]
            out[k, 0] = w.min(axis=0)
            out[k, 1] = w.max(axis=0)
        return out


def aabb_gaps(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Euclidean gaps ``(La, Lb)`` m between AABBs ``(La, 2, 3)`` and ``(Lb, 2, 3)``."""
    lo = boxes_b[None, :, 0] - boxes_a[:, None, 1]
    hi = boxes_a[:, None, 0] - boxes_b[None, :, 1]
    return np.linalg.norm(np.maximum(np.maximum(lo, hi), 0.0), axis=-1)


def pair_close(fcl, obj_a, obj_b, clearance_m: float) -> bool:
    """The exact predicate for one link pair (objects already placed)."""
    if clearance_m == 0.0:
        return bool(fcl.collide(obj_a, obj_b, fcl.CollisionRequest(), fcl.CollisionResult()))
    return fcl.distance(obj_a, obj_b, fcl.DistanceRequest(), fcl.DistanceResult()) < clearance_m


def cell_close(robot_a: FclRobot, robot_b: FclRobot, boxes_a: np.ndarray, boxes_b: np.ndarray,
               clearance_m: float) -> bool:
    """One cell with both robots already placed and their AABBs given."""
    gaps = aabb_gaps(boxes_a, boxes_b)
    fcl = robot_a._fcl
    for la, lb in zip(*np.nonzero(gaps <= clearance_m + AABB_EPS_M), strict=True):
        if pair_close(fcl, robot_a.objects[la], robot_b.objects[lb], clearance_m):
            return True
    return False


def brute_cells(robot_a: FclRobot, TA: np.ndarray, robot_b: FclRobot, TB: np.ndarray,
                cells: np.ndarray, clearance_m: float) -> np.ndarray:
    """Evaluate the listed cells ``(N, 2)`` (step of a, step of b) -> bool ``(N,)``."""
    out = np.zeros(len(cells), dtype=bool)
    order = np.lexsort((cells[:, 1], cells[:, 0]))
    last_i = -1
    boxes_a = None
    for n in order:
        i, j = int(cells[n, 0]), int(cells[n, 1])
        if i != last_i:
            robot_a.place(TA[i])
            boxes_a = robot_a.aabbs(TA[i])
            last_i = i
        robot_b.place(TB[j])
        out[n] = cell_close(robot_a, robot_b, boxes_a, robot_b.aabbs(TB[j]), clearance_m)
    return out


def brute_tile(robot_a: FclRobot, TA: np.ndarray, robot_b: FclRobot, TB: np.ndarray,
               i0: int, i1: int, j0: int, j1: int, clearance_m: float) -> np.ndarray:
    """Every cell of ``[i0, i1) x [j0, j1)`` by FCL -> bool ``(i1 - i0, j1 - j0)``."""
    out = np.zeros((i1 - i0, j1 - j0), dtype=bool)
    boxes_b = [robot_b.aabbs(TB[j]) for j in range(j0, j1)]
    for i in range(i0, i1):
        robot_a.place(TA[i])
        boxes_a = robot_a.aabbs(TA[i])
        for j in range(j0, j1):
            robot_b.place(TB[j])
            out[i - i0, j - j0] = cell_close(robot_a, robot_b, boxes_a, boxes_b[j - j0],
                                             clearance_m)
    return out
