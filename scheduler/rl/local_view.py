"""The egocentric, multi-scale view of a collision matrix of any size (for ``dqn-local``).

From state ``(i, j)`` only cells ahead can matter (moves are monotone), so the view looks
forward: at scale ``s`` a ``k x k`` grid of ``s x s`` blocks covering rows ``[i, i + k s)`` and
columns ``[j, j + k s)``. The scales are absolute (``scales``: 1 and 4 cells, the local
geometry) and relative to the matrix (``relative``: fractions of its longer side N, so the
coarse layout of a 3000 x 3000 matrix reads like that of a 300 x 300 one; the default top scale
N/8 covers the whole matrix). Each block holds its collision fraction (``uint8``, 255 = all
collide); cells beyond the matrix count as collisions, so the matrix border reads as a wall.
Scale 1 is the exact local window; the coarse scales show blobs far ahead. Five goal features
(``float32``) say where the goal is: ``r / N`` and ``min(r, k)/k`` for the remaining steps
``r`` of each robot, and the signed imbalance ``(r1 - r2) / max(r1, r2, 1)``.

A second set of channels, ``reach`` (``uint8`` 0/1), is computed from the view alone (no
global information): a block is marked when it is free (at most half of its cells inside the
matrix collide) and a monotone chain of free blocks leads from it to the window's far edge
(beyond which nothing is known, so that is optimistic) or to the goal. At scale 1 this is
exact inside the window: a move into an unmarked cell enters a dead end the agent can see.

Block sums come from one integral image, so a view costs O(scales x k^2) whatever the size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np


@dataclass(frozen=True)
class ViewSpec:
    """Shape of the egocentric view: window ``k`` and the block sizes of the scales."""

    window: int = 16
    scales: tuple[int, ...] = (1, 4)
    relative: tuple[float, ...] = (1 / 128, 1 / 32, 1 / 8)
    exact_reach: float = 1 / 8

    def reach_side(self, shape: tuple[int, int]) -> int:
        """Side of the forward region whose reach marks are exact (>= 64 cells)."""
        return max(64, round(self.exact_reach * max(shape)))

    @property
    def n_goal_features(self) -> int:
        return 5

    @property
    def n_scales(self) -> int:
        return len(self.scales) + len(self.relative)

    def block_sizes(self, shape: tuple[int, int]) -> np.ndarray:
        """``int64 (n_scales,)``: the block side of each scale for a matrix of ``shape``."""
        n = max(shape)
        rel = [max(1, round(f * n)) for f in self.relative]
        return np.array(list(self.scales) + rel, dtype=np.int64)


@numba.njit(cache=True, nogil=True)
def _fraction_kernel(integral, pos, scales, n1, n2, out, in_frac):  # pragma: no cover
    """Block collision fractions (0-255): ``out`` counts cells outside the matrix as
    collisions, ``in_frac`` judges the cells inside only (255 for blocks wholly outside)."""
    nb = pos.shape[0]
    k = out.shape[2]
    for b in range(nb):
        i = pos[b, 0]
        j = pos[b, 1]
        for si in range(scales.shape[0]):
            s = scales[si]
            full = s * s
            for a in range(k):
                r0 = min(i + a * s, n1)
                r1 = min(i + a * s + s, n1)
                for c in range(k):
                    c0 = min(j + c * s, n2)
                    c1 = min(j + c * s + s, n2)
                    inside = (integral[r1, c1] - integral[r0, c1] - integral[r1, c0]
                              + integral[r0, c0])
                    area = (r1 - r0) * (c1 - c0)
                    blocked = inside + (full - area)
                    out[b, si, a, c] = (blocked * 255 + full // 2) // full
                    in_frac[b, si, a, c] = (inside * 255) // area if area > 0 else 255


@numba.njit(cache=True, nogil=True)
def _reach_kernel(window, goal_block, out):  # pragma: no cover - compiled
    """``out[b, s]``: free blocks with a monotone free chain to the far edge or the goal.

    ``goal_block[b, s]``: the goal's block (may lie beyond the window); blocks past it on
    either axis are outside the matrix.
    """
    nb, ns, k, _ = window.shape
    for b in range(nb):
        for s in range(ns):
            gi = goal_block[b, s, 0]
            gj = goal_block[b, s, 1]
            for a in range(k - 1, -1, -1):
                for c in range(k - 1, -1, -1):
                    ok = False
                    if window[b, s, a, c] <= 127:
                        if a == gi and c == gj:
                            ok = True
                        for da, dc in ((1, 0), (0, 1), (1, 1)):
                            a2 = a + da
                            c2 = c + dc
                            if ok or a2 > gi or c2 > gj:
                                continue
                            if a2 >= k or c2 >= k or out[b, s, a2, c2]:
                                ok = True
                    out[b, s, a, c] = 1 if ok else 0


@numba.njit(cache=True, nogil=True)
def _exact_reach_kernel(collision, pos, side, scales, k, out):  # pragma: no cover
    """Exact reach marks in the ``side x side`` region ahead of each state, as the fraction
    (0-255) of each block's cells (inside region and matrix) that are free and have a monotone
    free path to the goal or out of the region (optimistic there). Blocks outside the region
    keep the value already in ``out``."""
    n1, n2 = collision.shape
    reach = np.zeros((side + 1, side + 1), dtype=np.uint8)
    # suffix sums: below[a, c] = marked cells in rows >= a, columns >= c of the region, built
    # in the same backward pass as the marks (one sweep of the region per state)
    suffix = np.zeros((side + 1, side + 1), dtype=np.int32)
    for b in range(pos.shape[0]):
        i0 = pos[b, 0]
        j0 = pos[b, 1]
        h = min(side, n1 - i0)
        w = min(side, n2 - j0)
        # one padding row (h) and column (w) hold what a move out of the region finds: 1
        # where the region ends inside the matrix (optimistic), 0 past the matrix's edge; the
        # corner (h, w) is read by the cell (h-1, w-1) only, so it also stands for the goal
        below = 1 if h < n1 - i0 else 0
        right = 1 if w < n2 - j0 else 0
        for c in range(w):
            reach[h, c] = below
            suffix[h, c] = 0
        for a in range(h + 1):
            reach[a, w] = right
            suffix[a, w] = 0
        goal_in = h == n1 - i0 and w == n2 - j0
        reach[h, w] = 1 if goal_in or (below and right) else 0
        for a in range(h - 1, -1, -1):
            row = collision[i0 + a]  # uint8 view of the bool matrix
            nxt = reach[a + 1]
            cur = reach[a]
            s_nxt = suffix[a + 1]
            s_cur = suffix[a]
            run = 0
            v = np.int64(cur[w])
            for c in range(w - 1, -1, -1):  # branch-free: the chain runs through v
                v = (np.int64(nxt[c]) | v | np.int64(nxt[c + 1])) & (np.int64(row[j0 + c]) ^ 1)
                cur[c] = v
                run += v
                s_cur[c] = s_nxt[c] + run
        for si in range(scales.shape[0]):
            s = scales[si]
            for a in range(k):
                r0 = a * s
                if r0 >= h:
                    break
                r1 = min(r0 + s, h)
                for c in range(k):
                    c0 = c * s
                    if c0 >= w:
                        break
                    c1 = min(c0 + s, w)
                    if r1 - r0 < s and r0 + s <= n1 - i0 or c1 - c0 < s and c0 + s <= n2 - j0:
                        continue  # block leaves the region inside the matrix: keep coarse mark
                    cnt = (suffix[r0, c0] - suffix[r1, c0] - suffix[r0, c1]
                           + suffix[r1, c1])
                    out[b, si, a, c] = (cnt * 255) // ((r1 - r0) * (c1 - c0))


@numba.njit(cache=True, nogil=True)
def _global_reach_integral(collision):  # pragma: no cover - compiled
    """Integral image ``int64 (n1 + 1, n2 + 1)`` of the cells that are free and have a monotone
    free path to the goal (the exact reach region when it covers the whole matrix)."""
    n1, n2 = collision.shape
    reach = np.zeros((n1 + 1, n2 + 1), dtype=np.uint8)
    for a in range(n1 - 1, -1, -1):
        for c in range(n2 - 1, -1, -1):
            if not collision[a, c]:
                if (a == n1 - 1 and c == n2 - 1) or reach[a + 1, c] or reach[a, c + 1] \
                        or reach[a + 1, c + 1]:
                    reach[a, c] = 1
    integral = np.zeros((n1 + 1, n2 + 1), dtype=np.int64)
    for a in range(n1):
        row = 0
        for c in range(n2):
            row += reach[a, c]
            integral[a + 1, c + 1] = integral[a, c + 1] + row
    return integral


@numba.njit(cache=True, nogil=True)
def _global_reach_kernel(reach_integral, pos, scales, k, out):  # pragma: no cover - compiled
    """What :func:`_exact_reach_kernel` gives when its region covers the rest of the matrix,
    read in O(1) per block from the whole matrix's reach integral image."""
    n1 = reach_integral.shape[0] - 1
    n2 = reach_integral.shape[1] - 1
    for b in range(pos.shape[0]):
        i0 = pos[b, 0]
        j0 = pos[b, 1]
        for si in range(scales.shape[0]):
            s = scales[si]
            for a in range(k):
                r0 = i0 + a * s
                if r0 >= n1:
                    break
                r1 = min(r0 + s, n1)
                for c in range(k):
                    c0 = j0 + c * s
                    if c0 >= n2:
                        break
                    c1 = min(c0 + s, n2)
                    cnt = (reach_integral[r1, c1] - reach_integral[r0, c1]
                           - reach_integral[r1, c0] + reach_integral[r0, c0])
                    out[b, si, a, c] = (cnt * 255) // ((r1 - r0) * (c1 - c0))


class MatrixView:
    """Integral image of one matrix; ``observe(pos)`` gives the views of many states at once."""

    def __init__(self, collision: np.ndarray, spec: ViewSpec = ViewSpec()) -> None:
        c = np.asarray(collision, dtype=np.bool_)
        self.collision = c
        self.shape = c.shape
        self.spec = spec
        integral = np.zeros((c.shape[0] + 1, c.shape[1] + 1), dtype=np.int64)
        np.cumsum(np.cumsum(c, axis=0, dtype=np.int64), axis=1, out=integral[1:, 1:])
        self.integral = integral
        self._scales = spec.block_sizes(c.shape)
        self._reach_side = spec.reach_side(c.shape)
        # exact region covering the whole matrix (``exact_reach >= 1``): one backward pass
        # per matrix instead of one per state, same marks
        self._reach_integral = (_global_reach_integral(c) if self._reach_side >= max(c.shape)
                                else None)

    def observe(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(view uint8 (B, 2S, k, k), goal float32 (B, 5))`` for ``pos int (B, 2)``.

        Channels ``[0, S)`` are the collision fractions, ``[S, 2S)`` the reach marks (0-255).
        """
        pos = np.asarray(pos, dtype=np.int64).reshape(-1, 2)
        n1, n2 = self.shape
        k = self.spec.window
        n_s = self.spec.n_scales
        out = np.empty((len(pos), 2 * n_s, k, k), dtype=np.uint8)
        in_frac = np.empty((len(pos), n_s, k, k), dtype=np.uint8)
        _fraction_kernel(self.integral, pos, self._scales, n1, n2, out, in_frac)
        scales = self._scales
        goal_block = np.stack([(n1 - 1 - pos[:, 0:1]) // scales, (n2 - 1 - pos[:, 1:2]) // scales],
                              axis=2)
        _reach_kernel(in_frac, goal_block, out[:, n_s:])
        out[:, n_s:] *= 255
        if self._reach_integral is not None:
            _global_reach_kernel(self._reach_integral, pos, scales, k, out[:, n_s:])
        else:
            _exact_reach_kernel(self.collision.view(np.uint8), pos, self._reach_side, scales, k,
                                out[:, n_s:])
        r1 = (n1 - 1 - pos[:, 0]).astype(np.float64)
        r2 = (n2 - 1 - pos[:, 1]).astype(np.float64)
        goal = np.stack(
            [
                r1 / max(n1, n2),
                r2 / max(n1, n2),
                np.minimum(r1, k) / k,
                np.minimum(r2, k) / k,
                (r1 - r2) / np.maximum(np.maximum(r1, r2), 1.0),
            ],
            axis=1,
        ).astype(np.float32)
        return out, goal
