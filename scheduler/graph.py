"""The source's graph representations of a 2-D collision matrix, as fixed-degree adjacency lists.

Vertices are cells; every vertex has at most three out-edges (slot 0: robot 0 runs, weight 2;
slot 1: robot 1 runs, weight 2; slot 2: both run, weight 1 — the source's weights). The weight
is implied by the slot, so the lists hold only vertex ids (``int32``). Four representations:

- ``full``: every cell; edges into collision cells weigh infinity (the source's first graph).
- ``free``: collision cells removed (the source's first speed-up).
- ``band``: only cells with ``|j - i| <= |n2 - n1| + c``, a band of width 2 x (|n2 - n1| + c)
  around the diagonal that always holds start and goal (the source's restricted graph).
- ``band-free``: both speed-ups combined.

``pred`` (the reversed graph, for the backward half of bidirectional searches) is built only
on request, as the source had to do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ScheduleInputError, SpaceTooLargeError

REPRESENTATIONS = ("full", "free", "band", "band-free")
SLOT_MOVES = np.array([(1, 0), (0, 1), (1, 1)], dtype=np.int64)  # (di, dj) per slot
SLOT_WEIGHTS = np.array([2.0, 2.0, 1.0])
BYTES_PER_VERTEX = 40  # ids, cell index, succ, pred, blocked flag and search arrays (approx.)


def representation_name(band: int | None, drop_collision_vertices: bool) -> str:
    """``full``, ``free``, ``band`` or ``band-free`` from the CLI's two switches."""
    if band is None:
        return "free" if drop_collision_vertices else "full"
    return "band-free" if drop_collision_vertices else "band"


@dataclass(frozen=True)
class GridGraph:
    """Adjacency lists of one representation. ``cells (V,)``: cell index i * n2 + j per vertex;
    ``succ``/``pred (V, 3) int32``: neighbour vertex per slot or -1; ``blocked (V,)``: the
    vertex is a collision cell (only in ``full``/``band``); ``source``/``target``: vertex ids."""

    n1: int
    n2: int
    representation: str
    band_halfwidth: int
    cells: np.ndarray
    succ: np.ndarray
    pred: np.ndarray | None
    blocked: np.ndarray
    source: int
    target: int

    @property
    def n_vertices(self) -> int:
        return int(self.cells.shape[0])

    @property
    def n_edges(self) -> int:
        return int(np.count_nonzero(self.succ >= 0))


def build_graph(collision: np.ndarray, wait0: np.ndarray, wait1: np.ndarray,
                representation: str = "full", band: int | None = None, *,
                reverse: bool = False, max_bytes: int = 3 << 30) -> GridGraph:
    """Build one representation (``REPRESENTATIONS``) of the checked matrix and wait masks.

    ``band`` is the source's c (required for the band representations). Wait masks drop the
    straight edges in which a robot would pause where it may not. ``reverse`` also builds the
    predecessor lists.
    """
    if representation not in REPRESENTATIONS:
        raise ScheduleInputError(
            f"representation {representation!r}: expected one of {', '.join(REPRESENTATIONS)}"
        )
    n1, n2 = collision.shape
    banded = representation.startswith("band")
    if banded:
        if band is None or int(band) < 0:
            raise ScheduleInputError(f"representation {representation}: needs a band c >= 0")
        halfwidth = abs(n2 - n1) + int(band)
    else:
        halfwidth = max(n1, n2)
    drop = representation in ("free", "band-free")
    ii = np.arange(n1, dtype=np.int64)[:, None]
    jj = np.arange(n2, dtype=np.int64)[None, :]
    if banded:
        keep = np.abs(jj - ii) <= halfwidth
        n_keep = int(np.count_nonzero(keep))
    else:
        keep = None
        n_keep = n1 * n2
    if drop:
        keep = ~collision if keep is None else keep & ~collision
        n_keep = int(np.count_nonzero(keep))
    need = n_keep * BYTES_PER_VERTEX + n1 * n2 * 4
    if need > max_bytes:
        raise SpaceTooLargeError(
            f"{representation} graph of a {n1} x {n2} matrix needs about {need / 2**30:.1f} GiB "
            f"(limit {max_bytes / 2**30:.1f} GiB); use --algo dp, which needs 2 bits per cell"
        )
    if keep is None:
        cells = np.arange(n1 * n2, dtype=np.int64)
    else:
        cells = np.flatnonzero(keep.ravel())
    vertex_of_cell = np.full(n1 * n2, -1, dtype=np.int32)
    vertex_of_cell[cells] = np.arange(cells.size, dtype=np.int32)
    ci, cj = cells // n2, cells % n2
    flat_collision = collision.ravel()
    blocked = flat_collision[cells] if not drop else np.zeros(cells.size, dtype=np.bool_)

    def neighbours(sign: int) -> np.ndarray:
        table = np.full((cells.size, 3), -1, dtype=np.int32)
        for slot, (di, dj) in enumerate(SLOT_MOVES):
            ti, tj = ci + sign * di, cj + sign * dj
            ok = (ti >= 0) & (ti < n1) & (tj >= 0) & (tj < n2)
            # a straight move makes the other robot wait at its (unchanged) step
            if slot == 0:
                ok &= wait1[cj]
            elif slot == 1:
                ok &= wait0[ci]
            idx = np.flatnonzero(ok)
            table[idx, slot] = vertex_of_cell[ti[idx] * n2 + tj[idx]]
        return table

    succ = neighbours(+1)
    pred = neighbours(-1) if reverse else None
    return GridGraph(
        n1=n1, n2=n2, representation=representation, band_halfwidth=int(halfwidth),
        cells=cells, succ=succ, pred=pred, blocked=np.ascontiguousarray(blocked),
        source=int(vertex_of_cell[0]), target=int(vertex_of_cell[n1 * n2 - 1]),
    )
