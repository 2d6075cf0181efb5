"""numba kernels shared by FK and IK: 4x4 products, joint motions, the chain for one q and
for a whole trajectory. Compiled on first use and cached on disk (``cache=True``); written
as scalar loops (no slice assignments or array expressions), which keeps numba's compile of
a fresh cache short (:func:`jobs.compile_kernels` compiles them before planning)."""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def _copy44(A, out):
    """``out[:, :] = A`` as a loop (a slice assignment compiles numba's broadcast checks and
    their error messages: seconds of compile time on a fresh cache)."""
    for i in range(4):
        for j in range(4):
            out[i, j] = A[i, j]


@numba.njit(cache=True)
def _mul44(A, B, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = (A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
                         + A[i, 3] * B[3, j])


@numba.njit(cache=True)
def _motion(axis, is_prismatic, value, out):
    for i in range(4):
        for j in range(4):
            out[i, j] = 1.0 if i == j else 0.0
    if is_prismatic:
        out[0, 3] = axis[0] * value
        out[1, 3] = axis[1] * value
        out[2, 3] = axis[2] * value
        return
    c, s = math.cos(value), math.sin(value)
    C = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + x * x * C
    out[0, 1] = x * y * C - z * s
    out[0, 2] = x * z * C + y * s
    out[1, 0] = y * x * C + z * s
    out[1, 1] = c + y * y * C
    out[1, 2] = y * z * C - x * s
    out[2, 0] = z * x * C - y * s
    out[2, 1] = z * y * C + x * s
    out[2, 2] = c + z * z * C


@numba.njit(cache=True)
def _fk(T_prev, axis, is_prismatic, T_frame_tcp, q, frames, tcp):
    """Frames (7, 4, 4) of the actuated joints' children and the TCP (4, 4), for one q."""
    n = q.shape[0]
    P = np.empty((4, 4))
    M = np.empty((4, 4))
    for k in range(n):
        if k == 0:
            _copy44(T_prev[0], P)
        else:
            _mul44(frames[k - 1], T_prev[k], P)
        _motion(axis[k], is_prismatic[k], q[k], M)
        _mul44(P, M, frames[k])
    _mul44(frames[n - 1], T_frame_tcp, tcp)


@numba.njit(cache=True)
def fk_meshes_batch(T_prev, axis, is_prismatic, mesh_frame, T_frame_mesh, q, out):
    """World pose of every mesh for every step: ``q (T, 7)`` -> ``out (T, L, 4, 4)``."""
    n_steps, n = q.shape
    frames = np.empty((n, 4, 4))
    P = np.empty((4, 4))
    M = np.empty((4, 4))
    for t in range(n_steps):
        for k in range(n):
            if k == 0:
                _copy44(T_prev[0], P)
            else:
                _mul44(frames[k - 1], T_prev[k], P)
            _motion(axis[k], is_prismatic[k], q[t, k], M)
            _mul44(P, M, frames[k])
        for m in range(mesh_frame.shape[0]):
            f = mesh_frame[m]
            if f < 0:
                _copy44(T_frame_mesh[m], out[t, m])
            else:
                _mul44(frames[f], T_frame_mesh[m], out[t, m])
