"""Forward kinematics on plain arrays.

``fk_links(unit, q (T, 7)) -> T_world_link (T, L, 4, 4)`` gives the world pose of every
collision mesh frame (order of ``unit.collision_links``), ``fk_tcp`` the TCP pose. Both run a
compiled (numba) loop over steps and read only ``unit.chain`` (arrays taken from the composed
URDF); ``fk_links_numpy`` is the vectorised numpy reference. They agree with PyBullet to
1e-6 m and with yourdfpy to 1e-9 m (``tests/test_robots_kinematics.py``).
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError
from .model import KinematicChain, UnitModel


def _as_q(unit: UnitModel, q) -> tuple[np.ndarray, bool]:
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q2 = q[None, :] if single else q
    if q2.ndim != 2 or q2.shape[1] != unit.dof:
        raise ConfigError(f"unit {unit.name!r}: q must be ({unit.dof},) or (T, {unit.dof}), "
                          f"got shape {q.shape}")
    return q2, single


def _rotations(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues: rotations (T, 3, 3) by ``angle (T,)`` about the unit ``axis (3,)``."""
    c, s = np.cos(angle), np.sin(angle)
    x, y, z = axis
    C = 1.0 - c
    R = np.empty((len(angle), 3, 3))
    R[:, 0, 0] = c + x * x * C
    R[:, 0, 1] = x * y * C - z * s
    R[:, 0, 2] = x * z * C + y * s
    R[:, 1, 0] = y * x * C + z * s
    R[:, 1, 1] = c + y * y * C
    R[:, 1, 2] = y * z * C - x * s
    R[:, 2, 0] = z * x * C - y * s
    R[:, 2, 1] = z * y * C + x * s
    R[:, 2, 2] = c + z * z * C
    return R


def fk_frames(chain: KinematicChain, q: np.ndarray) -> np.ndarray:
    """World pose of each actuated joint's child frame: ``q (T, 7) -> (T, 7, 4, 4)``."""
    n_steps, n_joints = q.shape
    frames = np.empty((n_steps, n_joints, 4, 4))
    P = np.broadcast_to(chain.T_prev_joint[0], (n_steps, 4, 4))
    for k in range(n_joints):
        if k > 0:
            P = frames[:, k - 1] @ chain.T_prev_joint[k]
        F = frames[:, k]
        F[:] = P
        if chain.is_prismatic[k]:
            F[:, :3, 3] += (P[:, :3, :3] @ chain.axis[k]) * q[:, k, None]
        else:
            F[:, :3, :3] = P[:, :3, :3] @ _rotations(chain.axis[k], q[:, k])
    return frames


def _frame_or_world(frames: np.ndarray, f: int) -> np.ndarray:
    if f < 0:
        return np.broadcast_to(np.eye(4), (frames.shape[0], 4, 4))
    return frames[:, f]


def _chain_poses(chain: KinematicChain, mesh_frame: np.ndarray, T_frame_mesh: np.ndarray,
                 q2: np.ndarray) -> np.ndarray:
    """World poses ``(T, M, 4, 4)`` of frames offset ``T_frame_mesh`` from ``mesh_frame``."""
    from ._kernels import fk_meshes_batch

    out = np.empty((q2.shape[0], len(mesh_frame), 4, 4))
    fk_meshes_batch(np.ascontiguousarray(chain.T_prev_joint), np.ascontiguousarray(chain.axis),
                    np.ascontiguousarray(chain.is_prismatic),
                    np.ascontiguousarray(mesh_frame, dtype=np.int64),
                    np.ascontiguousarray(T_frame_mesh), np.ascontiguousarray(q2), out)
    return out


def fk_chain_links(chain: KinematicChain, q: np.ndarray) -> np.ndarray:
    """World pose of every collision mesh of ``chain``: ``q (T, 7) -> (T, L, 4, 4)``; the FK
    of any :class:`robots.ChainModel` (a unit's, or a URDF read by :func:`read_chain_model`)."""
    q2 = np.asarray(q, dtype=np.float64)
    if q2.ndim != 2 or q2.shape[1] != len(chain.axis):
        raise ConfigError(f"q must be (T, {len(chain.axis)}), got shape {q2.shape}")
    return _chain_poses(chain, chain.mesh_frame, chain.T_frame_mesh, q2)


def fk_chain_tcp(chain: KinematicChain, q: np.ndarray) -> np.ndarray:
    """World pose of the chain's tool frame: ``q (T, 7) -> (T, 4, 4)``."""
    q2 = np.asarray(q, dtype=np.float64)
    if q2.ndim != 2 or q2.shape[1] != len(chain.axis):
        raise ConfigError(f"q must be (T, {len(chain.axis)}), got shape {q2.shape}")
    return _chain_poses(chain, np.array([chain.tcp_frame]), chain.T_frame_tcp[None], q2)[:, 0]


def program_columns(model_joint_names, program_joint_names, where: str = "") -> np.ndarray:
    """Column ``i`` of a program's ``q`` for each of the model's joints (int ``(7,)``);
    :class:`RobotModelError` naming the joints the program does not drive."""
    from .errors import RobotModelError

    column = {name: i for i, name in enumerate(program_joint_names)}
    missing = [n for n in model_joint_names if n not in column]
    if missing:
        raise RobotModelError(f"{where}: the program does not drive joint(s) {missing}; "
                              f"program joints are {list(program_joint_names)}")
    return np.array([column[n] for n in model_joint_names], dtype=np.int64)


def fk_kernels() -> tuple:
    """The numba dispatchers that :func:`compile_fk_kernels` compiles."""
    from ._kernels import fk_meshes_batch

    return (fk_meshes_batch,)


def compile_fk_kernels(unit: UnitModel) -> None:
    """Compile (or load from numba's disk cache) the FK kernel for the argument types that
    :func:`fk_links` and :func:`fk_tcp` pass (a writable ``q``, as programs have), on one
    step of ``unit``'s home pose."""
    fk_links(unit, np.array(unit.home_q, dtype=np.float64)[None])


def fk_links(unit: UnitModel, q) -> np.ndarray:
    """World pose of every collision mesh: ``q (T, 7) -> T_world_link (T, L, 4, 4)``.

    ``q (7,)`` gives ``(L, 4, 4)``. Order and mesh frames are those of
    ``unit.collision_links`` (vertices of mesh ``m`` map to the world by ``T[:, m]``).
    Compiled (numba) loop over steps; :func:`fk_links_numpy` is the vectorised reference.
    """
    q2, single = _as_q(unit, q)
    out = _chain_poses(unit.chain, unit.chain.mesh_frame, unit.chain.T_frame_mesh, q2)
    return out[0] if single else out


def fk_tcp(unit: UnitModel, q) -> np.ndarray:
    """World pose of the TCP: ``q (T, 7) -> T_world_tcp (T, 4, 4)`` (``(7,)`` -> ``(4, 4)``)."""
    q2, single = _as_q(unit, q)
    chain = unit.chain
    out = _chain_poses(chain, np.array([chain.tcp_frame]), chain.T_frame_tcp[None], q2)[:, 0]
    return out[0] if single else out


def fk_links_numpy(unit: UnitModel, q) -> np.ndarray:
    """Same as :func:`fk_links`, vectorised numpy over steps (reference implementation)."""
    q2, single = _as_q(unit, q)
    chain = unit.chain
    frames = fk_frames(chain, q2)
    out = np.empty((q2.shape[0], len(chain.mesh_frame), 4, 4))
    for m, f in enumerate(chain.mesh_frame):
        out[:, m] = _frame_or_world(frames, int(f)) @ chain.T_frame_mesh[m]
    return out[0] if single else out


def jacobian_tcp(unit: UnitModel, q) -> np.ndarray:
    """Geometric Jacobian of the TCP in the world frame: ``q (7,) -> (6, 7)``.

    Rows 0-2: linear velocity of the TCP origin [m per unit q]; rows 3-5: angular velocity.
    """
    q2, _ = _as_q(unit, np.asarray(q, dtype=float).reshape(-1))
    chain = unit.chain
    frames = fk_frames(chain, q2)[0]
    p_tcp = (_frame_or_world(frames[None], chain.tcp_frame)[0] @ chain.T_frame_tcp)[:3, 3]
    J = np.zeros((6, unit.dof))
    for k in range(min(unit.dof, chain.tcp_frame + 1)):
        z = frames[k, :3, :3] @ chain.axis[k]
        if chain.is_prismatic[k]:
            J[:3, k] = z
        else:
            J[:3, k] = np.cross(z, p_tcp - frames[k, :3, 3])
            J[3:, k] = z
    return J
