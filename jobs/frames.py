"""TCP frames on the part surface and rotation distances."""

from __future__ import annotations

import numpy as np


def tcp_frames(p: np.ndarray, n: np.ndarray, t: np.ndarray) -> np.ndarray:
    """TCP poses ``(N, 4, 4)`` on the surface: ``z`` = -normal (compaction into the part),
    ``x`` = layup direction, ``y = z x x`` (the roller axis), origin on the surface."""
    z = -n
    x = t - np.einsum("ij,ij->i", t, z)[:, None] * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    T = np.zeros((len(p), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2], T[:, :3, 3] = x, y, z, p
    T[:, 3, 3] = 1.0
    return T


def rotation_angle(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    c = (np.einsum("nij,nij->n", Ra, Rb) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))
