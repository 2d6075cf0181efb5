"""The egocentric, multi-scale view of a collision matrix of any size (for ``dqn-local``).

From state ``(i, j)`` only cells ahead can matter (moves are monotone), so the view looks
forward: at scale ``s`` a ``k x k`` grid of ``s x s`` blocks covering rows ``[i, i + k s)`` and
columns ``[j, j + k s)``. Each block holds its collision fraction (``uint8``, 255 = all
collide); cells beyond the matrix count as collisions, so the matrix border reads as a wall.
Scale 1 is the exact local window; the coarse scales show blobs far ahead. Five goal features
(``float32``) say where the goal is: ``log2(1 + r)/16`` and ``min(r, k)/k`` for the remaining
steps ``r`` of each robot, and the signed imbalance ``(r1 - r2) / max(r1, r2, 1)``.

Block sums come from one integral image, so a view costs O(scales x k^2) whatever the size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewSpec:
    """Shape of the egocentric view: window ``k`` and the block sizes of the scales."""

    window: int = 16
    scales: tuple[int, ...] = (1, 4, 16, 64, 256)

    @property
    def n_goal_features(self) -> int:
        return 5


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
        k = spec.window
        self._offsets = [np.arange(k + 1, dtype=np.int64) * s for s in spec.scales]

    def observe(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(window uint8 (B, S, k, k), goal float32 (B, 5))`` for ``pos int (B, 2)``."""
        pos = np.asarray(pos, dtype=np.int64).reshape(-1, 2)
        n1, n2 = self.shape
        k = self.spec.window
        integral = self.integral
        out = np.empty((len(pos), len(self.spec.scales), k, k), dtype=np.uint8)
        for si, (s, off) in enumerate(zip(self.spec.scales, self._offsets, strict=True)):
            r = np.minimum(pos[:, 0:1] + off, n1)  # (B, k+1) clipped block edges
            c = np.minimum(pos[:, 1:2] + off, n2)
            ii = integral[r[:, :, None], c[:, None, :]]  # (B, k+1, k+1)
            inside = ii[:, 1:, 1:] - ii[:, :-1, 1:] - ii[:, 1:, :-1] + ii[:, :-1, :-1]
            area = (r[:, 1:] - r[:, :-1])[:, :, None] * (c[:, 1:] - c[:, :-1])[:, None, :]
            blocked = inside + (s * s - area)
            out[:, si] = (blocked * 255 + (s * s) // 2) // (s * s)
        r1 = (n1 - 1 - pos[:, 0]).astype(np.float64)
        r2 = (n2 - 1 - pos[:, 1]).astype(np.float64)
        goal = np.stack(
            [
                np.log2(1.0 + r1) / 16.0,
                np.log2(1.0 + r2) / 16.0,
                np.minimum(r1, k) / k,
                np.minimum(r2, k) / k,
                (r1 - r2) / np.maximum(np.maximum(r1, r2), 1.0),
            ],
            axis=1,
        ).astype(np.float32)
        return out, goal
