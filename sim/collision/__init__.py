"""The collision core: exact collision matrices between robots from their meshes and poses.

Works on plain arrays (links with ``vertices``/``faces``, poses ``T_world_link (T, L, 4, 4)``):
:func:`collision_matrix` (one pair), :func:`pair_matrices` (n robots), :func:`dense_tensor`
(their OR, refused when too large), :func:`step_motion` / :func:`between_steps` (between-step
safety), :func:`audit_pair` (PyBullet re-check). Light to import: numba, FCL, Ray and PyBullet
load only when a function needs them.
"""

from __future__ import annotations

from .errors import BetweenStepsWarning as BetweenStepsWarning
from .errors import CheckpointError as CheckpointError
from .errors import CollisionInputError as CollisionInputError
from .errors import TensorTooLargeError as TensorTooLargeError

_LAZY = {
    "collision_matrix": "matrix", "pair_matrices": "matrix", "dense_tensor": "matrix",
    "PackedMatrix": "matrix", "LinkSet": "geometry", "prepare_links": "geometry",
    "step_motion": "motion_bound", "between_steps": "motion_bound",
    "BetweenSteps": "motion_bound", "audit_pair": "audit", "AuditReport": "audit",
    "audit_run": "audit",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
