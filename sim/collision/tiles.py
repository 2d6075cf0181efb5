"""Tiles of a collision matrix and the per-process worker that computes them.

A pair problem (two robots' links and poses, the clearance) is cut into square tiles of
``tile`` steps on each axis. A :class:`TileWorker` holds everything a process needs (flat
geometry arrays, capsule endpoints and block bounds, FCL objects built on first use) and
returns each finished tile bit-packed (``np.packbits`` of the row-major bool tile), so
results stay small whatever the executor.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .geometry import LinkSet, obb_corners, world_capsules, world_obbs
from .motion_bound import cumulative_link_motion

METHODS = ("fast", "brute")


class Tile(NamedTuple):
    """Cells ``[i0, i1) x [j0, j1)`` of the matrix; ``index`` in the tile grid (row-major)."""

    index: int
    i0: int
    i1: int
    j0: int
    j1: int

    @property
    def shape(self) -> tuple[int, int]:
        return (self.i1 - self.i0, self.j1 - self.j0)


def tile_grid(n_a: int, n_b: int, tile: int) -> list[Tile]:
    """All tiles of an ``(n_a, n_b)`` matrix, row-major."""
    tiles = []
    for i0 in range(0, n_a, tile):
        for j0 in range(0, n_b, tile):
            tiles.append(Tile(len(tiles), i0, min(i0 + tile, n_a), j0, min(j0 + tile, n_b)))
    return tiles


@dataclass(frozen=True)
class PairProblem:
    """One pair of robots: links and world poses ``T_a (Ta, La, 4, 4)``, ``T_b (Tb, Lb, 4, 4)``,
    the clearance (m) and the method. Plain arrays only: it travels to worker processes."""

    links_a: LinkSet
    T_a: np.ndarray
    links_b: LinkSet
    T_b: np.ndarray
    clearance_m: float
    method: str

    @property
    def shape(self) -> tuple[int, int]:
        return (self.T_a.shape[0], self.T_b.shape[0])

    def digest(self) -> str:
        """sha256 of everything that determines the bits (not the method: both agree)."""
        h = hashlib.sha256()
        for part in (self.links_a.fingerprint(), np.ascontiguousarray(self.T_a).tobytes(),
                     self.links_b.fingerprint(), np.ascontiguousarray(self.T_b).tobytes(),
                     repr((self.shape, float(self.clearance_m))).encode()):
            h.update(hashlib.sha256(part).digest())
        return h.hexdigest()


def pack_tile(tile_bool: np.ndarray) -> np.ndarray:
    """Bit-pack a bool tile (row-major) -> uint8 ``(ceil(n / 8),)``."""
    return np.packbits(np.ascontiguousarray(tile_bool, dtype=bool).ravel())


def unpack_tile(packed: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Inverse of :func:`pack_tile`."""
    n = shape[0] * shape[1]
    return np.unpackbits(packed, count=n).astype(bool).reshape(shape)


class TileWorker:
    """Computes tiles of one :class:`PairProblem` in the current process."""

    def __init__(self, problem: PairProblem):
        from . import fast

        self.problem = problem
        self._fcl_robots = None
        if problem.method == "fast":
            caps = []
            for links, T in ((problem.links_a, problem.T_a), (problem.links_b, problem.T_b)):
                P0, P1 = world_capsules(links, T)
                ends = np.stack([links.cap_p0, links.cap_p1], axis=1)  # (L, 2, 3)
                coarse, fine = (fast.block_refs(len(T), block)
                                for block in (fast.BLOCK_COARSE, fast.BLOCK_FINE))
                coarse = (coarse, fast.pose_deviation(T, ends, coarse, fast.BLOCK_COARSE))
                fine = (fine, fast.pose_deviation(T, ends, fine, fast.BLOCK_FINE))
                C, Ax = world_obbs(links, T)
                corners = obb_corners(links)
                boxes = (C, Ax, np.ascontiguousarray(links.obb_half),
                         fast.pose_deviation(T, corners, coarse[0], fast.BLOCK_COARSE),
                         fast.pose_deviation(T, corners, fine[0], fast.BLOCK_FINE))
                caps.append((np.ascontiguousarray(np.stack([P0, P1], axis=2)), coarse, fine,
                             boxes, cumulative_link_motion(links, T)))
            self._caps = caps

    def _robots(self):
        if self._fcl_robots is None:
            from .brute import FclRobot

            self._fcl_robots = (FclRobot(self.problem.links_a), FclRobot(self.problem.links_b))
        return self._fcl_robots

    def compute_bool(self, tile: Tile) -> np.ndarray:
        """The bool tile ``(i1 - i0, j1 - j0)``."""
        p = self.problem
        if p.method == "brute":
            from .brute import brute_tile

            ra, rb = self._robots()
            return brute_tile(ra, p.T_a, rb, p.T_b, *tile[1:], p.clearance_m)
        from . import fast
        from .brute import brute_cells

        (capA, (refAc, devAc), (refAf, devAf), boxA, cumA), \
            (capB, (refBc, devBc), (refBf, devBf), boxB, cumB) = self._caps
        A, B = p.links_a, p.links_b
        state = fast.classify_tile(
            tile.i0, tile.i1, tile.j0, tile.j1, capA, capB, A.cap_radius, B.cap_radius,
            refAc, devAc, refBc, devBc, refAf, devAf, refBf, devBf, p.T_a, p.T_b, *boxA, *boxB,
            A.vertices, A.faces, A.node_p0, A.node_p1, A.node_radius, A.node_left, A.node_right,
            A.node_first, A.node_count, A.tri_order, A.link_root, A.tri_p0, A.tri_p1, A.tri_radius,
            B.vertices, B.faces, B.node_p0, B.node_p1, B.node_radius, B.node_left, B.node_right,
            B.node_first, B.node_count, B.tri_order, B.link_root, B.tri_p0, B.tri_p1, B.tri_radius,
            float(p.clearance_m), cumA, cumB, fast.MEMORY_REACH_M,
            A.part_start, A.part_node, A.part_hull, A.hull_vertices,
            B.part_start, B.part_node, B.part_hull, B.hull_vertices)
        out = state == fast.HIT
        # nearly every tile has no UNSURE cell: test before listing them (argwhere's
        # nonzero over 262 k cells was an eighth of the tile's time)
        unsure_mask = state == fast.UNSURE
        unsure = np.argwhere(unsure_mask) if unsure_mask.any() else np.empty((0, 2), np.int64)
        if len(unsure):
            ra, rb = self._robots()
            cells = unsure + np.array([tile.i0, tile.j0])
            out[unsure[:, 0], unsure[:, 1]] = brute_cells(ra, p.T_a, rb, p.T_b, cells,
                                                          p.clearance_m)
        self.last_unsure = len(unsure)
        return out

    def compute(self, tile: Tile) -> np.ndarray:
        """The bit-packed tile (see :func:`pack_tile`)."""
        return pack_tile(self.compute_bool(tile))
