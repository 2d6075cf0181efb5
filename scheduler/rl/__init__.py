"""Learned schedules: the source's collision-control environment, Double DQN and evaluation.

Importing this package registers the gymnasium environments ``fibresim/CollisionControl-v0``
(the source's, exact) and ``fibresim/EgocentricCollision-v0`` (any matrix size). It imports
gymnasium and numpy only; the torch parts (networks, agent, training, evaluation,
:func:`policy_solve`) load on first use.
"""

from __future__ import annotations

import importlib

import gymnasium as gym

from .env import CollisionControlEnv as CollisionControlEnv
from .errors import MatrixDatasetError as MatrixDatasetError
from .errors import PolicyFileError as PolicyFileError
from .errors import RLConfigError as RLConfigError
from .local_env import EgocentricCollisionEnv as EgocentricCollisionEnv
from .local_view import MatrixView as MatrixView
from .local_view import ViewSpec as ViewSpec
from .matrices import MatrixDataset as MatrixDataset
from .matrices import RealLikeMatrices as RealLikeMatrices
from .matrices import SourceRandomMatrices as SourceRandomMatrices
from .matrices import load_matrix_dataset as load_matrix_dataset
from .rewards import ACTION_NAMES as ACTION_NAMES
from .rewards import RewardTable as RewardTable

ENV_ID = "fibresim/CollisionControl-v0"
LOCAL_ENV_ID = "fibresim/EgocentricCollision-v0"

for _id, _entry in (
    (ENV_ID, "scheduler.rl.env:CollisionControlEnv"),
    (LOCAL_ENV_ID, "scheduler.rl.local_env:EgocentricCollisionEnv"),
):
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry)

# torch-backed names, imported on first access
_LAZY = {
    "DDQNConfig": "scheduler.rl.config",
    "build_network": "scheduler.rl.networks",
    "train": "scheduler.rl.training",
    "evaluate_policy": "scheduler.rl.evaluation",
    "load_policy": "scheduler.rl.policy",
    "save_policy": "scheduler.rl.policy",
    "Policy": "scheduler.rl.policy",
    "policy_solve": "scheduler.rl.policy",
    "default_policy_path": "scheduler.rl.policy",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'scheduler.rl' has no attribute {name!r}")
