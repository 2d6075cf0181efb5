"""The brute-force oracle: FCL on every cell (the posable bodies of :mod:`robots.collision`).

A cell ``(i, j)`` is True when some link of robot a at step i and some link of robot b at
step j are closer than the clearance: at clearance 0, ``fcl.collide`` (the meshes touch or
intersect); otherwise ``fcl.distance < clearance`` (FCL returns 0 for intersecting meshes).
Link pairs whose world AABBs (of the transformed vertices) are farther apart than the
clearance are skipped, as an FCL broadphase manager would skip them; the AABB gap is a lower
bound of the mesh distance, so the skip never changes the answer.
"""

from __future__ import annotations

import numpy as np

from robots.collision import PosedBodies, box_gaps, objects_closer_than
from robots.model import MeshBody

from .geometry import LinkSet

AABB_EPS_M = 1e-7


class FclRobot:
    """One robot's links as :class:`robots.collision.PosedBodies` (built once per process)."""

    def __init__(self, links: LinkSet):
        self.links = links
        self.bodies = PosedBodies([MeshBody(links.names[k], *links.link_mesh(k))
                                   for k in range(links.n_links)])
        self.objects = self.bodies.objects

    def place(self, T_world_link: np.ndarray) -> None:
        """Move every link to its world pose ``T_world_link (L, 4, 4)``."""
        self.bodies.place(T_world_link)

    def aabbs(self, T_world_link: np.ndarray) -> np.ndarray:
        """World AABBs ``(L, 2, 3)`` (min, max) of every link's vertices at one step."""
        return self.bodies.vertex_boxes(T_world_link)


def aabb_gaps(boxes_a: np.ndarray, boxes_b: np.ndarray) -> np.ndarray:
    """Euclidean gaps ``(La, Lb)`` m between AABBs ``(La, 2, 3)`` and ``(Lb, 2, 3)``."""
    return box_gaps(boxes_a[:, None], boxes_b[None, :])


def cell_close(robot_a: FclRobot, robot_b: FclRobot, boxes_a: np.ndarray, boxes_b: np.ndarray,
               clearance_m: float) -> bool:
    """One cell with both robots already placed and their AABBs given."""
    gaps = aabb_gaps(boxes_a, boxes_b)
    for la, lb in zip(*np.nonzero(gaps <= clearance_m + AABB_EPS_M), strict=True):
        if objects_closer_than(robot_a.objects[la], robot_b.objects[lb], clearance_m):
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
