"""``DDQNConfig``: every option of a training run; the defaults are the source's (Table 3.1).

The config is saved beside every checkpoint and policy (``to_dict``) and read back
(``from_dict``) with unknown or mistyped fields refused. Options beyond the source:

* ``network``: ``source`` (the source's CNN, 5.3 M parameters), ``lean`` (0.68 M), ``qmap``
  (fully convolutional: one forward pass gives the Q-values of every cell of a matrix, so a
  40-step episode costs one pass and one matrix gives ~1000 labelled states), ``scan`` (a
  Q-map from a learned recurrent scan from the goal corner: every cell sees its whole future
  quadrant; :class:`scheduler.rl.networks.ScanQNet`), ``local`` (the
  egocentric agent, any matrix size; needs ``env="local"``).
* ``pretrain_steps``: supervised steps on expert labels (the optimal actions of every state,
  from ``scheduler.cost_to_go_2d``) before Double DQN.
* ``margin_weight``/``margin``: DQfD's large-margin loss on those labels, kept during Double
  DQN fine-tuning (0 = the source's plain Double DQN).
* ``matrix_family``: ``source`` (the source's generator) or ``families``
  (:class:`scheduler.rl.families.TrainingFamilies`: shapes, densities up to 50 %, blocked or
  free diagonal) for the 40 x 40 environment and its pre-training.
* ``transitions_per_grid``: Q-map networks read a replay batch grouped by grid (one pass per
  grid, see :class:`scheduler.rl.replay.GridReplay`); 1 = the source's uniform sampling.
* ``aux_weight``: weight of the ``scan`` network's auxiliary per-cell targets in pre-training
  (whether a cell has a schedule, its remaining makespan; training labels only).
* ``dagger_weight``: Q-map pre-training weighs the cells of the learner's own greedy path
  ``1 + dagger_weight`` times (DAgger: the states it reaches; 0 = every live cell alike).
* ``pretrain_pool``: pre-training keeps this many labelled matrices and replaces
  ``pretrain_batch / 8`` per step (0 = fresh matrices every step).
* ``pretrain_lr_end``: pre-training's Adam rate falls linearly from ``pretrain_lr`` to this
  over ``pretrain_steps`` (negative: constant ``pretrain_lr``; a fine-tune's last steps settle).
* ``scan_hidden``: the scan network's hidden width (W1's outputs; 32 as first shipped); a warm
  start from a narrower scan policy widens it without changing its outputs
  (:func:`scheduler.rl.networks.widen_scan`).
* ``sparse_share``: the training families' share of open matrices (density between the
  source's level and twice it; :class:`scheduler.rl.families.TrainingFamilies`).
* ``eval_set``: the run's evaluation (model selection) matrices: ``train`` (drawn like the
  training matrices) or ``validation`` (half open training-family matrices, half the source's
  generator; never a held-out family), on seed stream ``[seed, 1]``.
* ``select_by``: which evaluation keeps ``policy_best.pt``: ``return`` (accuracy, then average
  return) or ``gap`` (accuracy, then the smallest mean step gap to the optimum).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from .errors import RLConfigError

NETWORKS = ("source", "lean", "qmap", "scan", "local")
MATRIX_FAMILIES = ("source", "families")
ENVS = ("source", "local")
EVAL_SETS = ("train", "validation")
SELECT_BY = ("return", "gap")


@dataclass(frozen=True)
class DDQNConfig:
    """Double DQN run: environment, network, the source's hyperparameters, our extensions."""

    # environment
    env: str = "source"
    n_min: int = 30
    n_max: int = 40
    max_steps: int = 80
    window: int = 16
    scales: tuple[int, ...] = (1, 4)
    relative_scales: tuple[float, ...] = (1 / 128, 1 / 32, 1 / 8)
    exact_reach: float = 1 / 8
    local_n_min: int = 64
    local_n_max: int = 768
    matrix_family: str = "source"
    # network
    network: str = "source"
    # the source's Double DQN (thesis Table 3.1 and section 3.7.2)
    iterations: int = 1_000_000
    replay_capacity: int = 100_000
    initial_collect_steps: int = 5000
    batch_size: int = 128
    gamma: float = 0.98
    lr: float = 1e-3
    rms_alpha: float = 0.9
    rms_momentum: float = 0.0
    rms_eps: float = 1e-6
    huber_delta: float = 1.0
    target_update_period: int = 1000
    epsilon_start: float = 1.0
    epsilon_end: float = 0.01
    epsilon_decay_steps: int = 250_000
    eval_interval: int = 1000
    eval_episodes: int = 100
    # extensions (0 / defaults = the source)
    pretrain_steps: int = 0
    pretrain_batch: int = 32
    pretrain_lr: float = 1e-3
    pretrain_lr_end: float = -1.0
    margin: float = 0.1
    margin_weight: float = 0.0
    dagger_interval: int = 0
    transitions_per_grid: int = 32
    pretrain_pool: int = 0
    aux_weight: float = 0.0
    dagger_weight: float = 0.0
    init_policy: str = ""
    scan_hidden: int = 32
    sparse_share: float = 0.25
    eval_set: str = "train"
    select_by: str = "return"
    checkpoint_interval: int = 5000
    seed: int = 0
    torch_threads: int = 1
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.network not in NETWORKS:
            raise RLConfigError(f"DDQNConfig.network: {self.network!r} not in {NETWORKS}")
        if self.env not in ENVS:
            raise RLConfigError(f"DDQNConfig.env: {self.env!r} not in {ENVS}")
        if (self.network == "local") != (self.env == "local"):
            raise RLConfigError(
                f"DDQNConfig: network {self.network!r} does not read env {self.env!r} "
                "(use network='local' with env='local')"
            )
        if self.matrix_family not in MATRIX_FAMILIES:
            raise RLConfigError(f"DDQNConfig.matrix_family: {self.matrix_family!r} not in "
                                f"{MATRIX_FAMILIES}")
        if self.eval_set not in EVAL_SETS:
            raise RLConfigError(f"DDQNConfig.eval_set: {self.eval_set!r} not in {EVAL_SETS}")
        if self.select_by not in SELECT_BY:
            raise RLConfigError(f"DDQNConfig.select_by: {self.select_by!r} not in {SELECT_BY}")
        if not 0.0 <= self.sparse_share <= 1.0:
            raise RLConfigError(f"DDQNConfig.sparse_share must be in [0, 1], got "
                                f"{self.sparse_share}")
        for name in ("iterations", "initial_collect_steps", "pretrain_steps", "pretrain_pool"):
            if getattr(self, name) < 0:
                raise RLConfigError(f"DDQNConfig.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("replay_capacity", "batch_size", "target_update_period", "eval_interval",
                     "eval_episodes", "epsilon_decay_steps", "checkpoint_interval",
                     "pretrain_batch", "torch_threads", "transitions_per_grid", "scan_hidden"):
            if getattr(self, name) < 1:
                raise RLConfigError(f"DDQNConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 0.0 <= self.gamma <= 1.0:
            raise RLConfigError(f"DDQNConfig.gamma must be in [0, 1], got {self.gamma}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["scales"] = list(self.scales)
        d["relative_scales"] = list(self.relative_scales)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> DDQNConfig:
        names = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise RLConfigError(f"{where}: unknown DDQNConfig field(s) {unknown}")
        kw = dict(d)
        if "scales" in kw:
            kw["scales"] = tuple(int(s) for s in kw["scales"])
        if "relative_scales" in kw:
            kw["relative_scales"] = tuple(float(s) for s in kw["relative_scales"])
        try:
            return cls(**kw)
        except TypeError as exc:
            raise RLConfigError(f"{where}: {exc}") from None

    def replace(self, **changes: Any) -> DDQNConfig:
        return dataclasses.replace(self, **changes)

    def epsilon(self, train_step: int) -> float:
        """The source's linear (PolynomialDecay power 1) epsilon at ``train_step``."""
        frac = min(max(train_step, 0) / self.epsilon_decay_steps, 1.0)
        return self.epsilon_start + (self.epsilon_end - self.epsilon_start) * frac
