"""The training loop: expert pre-training (optional), the source's Double DQN, evaluation,
best-policy keeping and resumable checkpoints.

Run directory ``out/``: ``config.json`` (config, seed, command, versions), ``metrics.csv``
(one row per evaluation: phase, step, accuracy, average and max return, mean step gap to the
optimum, loss, epsilon, wall seconds), ``policy_best.pt`` (best by accuracy, then average
return), ``policy_last.pt``, ``ckpt_last.pt`` + ``replay.npz`` (everything needed to resume:
networks, optimiser, replay, every random state, the collecting episode), ``summary.json``.
Re-running the same command resumes from ``ckpt_last.pt``.

Phases: ``pretrain`` (``pretrain_steps`` supervised steps: DQfD's margin loss on the optimal
actions of states of fresh matrices; the Q-map network learns every live cell of each matrix
at once), ``collect`` (``initial_collect_steps`` random steps), ``ddqn`` (``iterations`` of
one epsilon-greedy step and one Double DQN update on a batch, with the margin loss when
``margin_weight > 0``).
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from robots.files import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    package_versions,
    sha256_file,
)

from .config import DDQNConfig
from .ddqn import DoubleDQN, margin_loss
from .env import CollisionControlEnv
from .errors import PolicyFileError, RLConfigError
from .expert import GridBatch, LocalExpertPool, grid_batch, states_from_grids
from .families import TrainingFamilies
from .local_env import EgocentricCollisionEnv
from .local_view import ViewSpec
from .matrices import RealLikeMatrices, SourceRandomMatrices
from .networks import GridQMap, ScanQNet, build_network, obs_to_torch
from .policy import Policy, save_policy, torch_load_untrusted
from .replay import GridReplay, ReplayBuffer
from .rollout import run_grid_episodes, run_local_episodes

CHECKPOINT_FORMAT = "fibresim-rl-checkpoint"
CSV_FIELDS = ("phase", "step", "train_steps", "epsilon", "accuracy", "avg_return", "max_return",
              "mean_gap", "loss", "wall_s")


def _matrix_source(config: DDQNConfig):
    if config.env == "local":
        return RealLikeMatrices(config.local_n_min, config.local_n_max)
    if config.matrix_family == "families":
        return TrainingFamilies(config.n_min, config.n_max, sparse_share=config.sparse_share)
    return SourceRandomMatrices(config.n_min, config.n_max)


def eval_matrices(config: DDQNConfig, count: int, stream: int = 1) -> list[np.ndarray]:
    """Fixed evaluation matrices of a run (seed stream ``stream``, disjoint from training):
    drawn like the training matrices, or (``eval_set="validation"``, 40 x 40 only) the first
    half open training-family matrices (``sparse_share`` 1), the rest the source's generator."""
    rng = np.random.default_rng([config.seed, stream])
    if config.eval_set == "validation" and config.env == "source":
        sparse = TrainingFamilies(config.n_min, config.n_max, sparse_share=1.0)
        source = SourceRandomMatrices(config.n_min, config.n_max)
        half = count // 2
        return [np.asarray(sparse.draw(rng)) for _ in range(half)] + [
            np.asarray(source.draw(rng)) for _ in range(count - half)]
    src = _matrix_source(config)
    return [np.asarray(src.draw(rng)) for _ in range(count)]


def episode_metrics(episodes, optimal_steps: np.ndarray) -> dict[str, float]:
    """Accuracy, average/max return and mean/max step gap (successful episodes) of episodes."""
    success = np.array([e.success for e in episodes])
    steps = np.array([e.steps for e in episodes], dtype=np.float64)
    gaps = steps[success] / optimal_steps[success] - 1.0
    returns = np.array([e.episode_return for e in episodes])
    return {
        "accuracy": float(success.mean()),
        "avg_return": float(returns.mean()),
        "max_return": float(returns.max()),
        "mean_gap": float(gaps.mean()) if len(gaps) else float("nan"),
        "max_gap": float(gaps.max()) if len(gaps) else float("nan"),
        "mean_steps": float(steps[success].mean()) if success.any() else float("nan"),
        "mean_optimal_steps": float(optimal_steps.mean()),
    }


def greedy_visits(qmap: np.ndarray, batch: GridBatch) -> np.ndarray:
    """``float32 (B, P, P)``: 1 on the live cells a greedy walk on each Q-map visits from the
    matrix's first cell (until it leaves the live cells or reaches the goal), else 0 (DAgger:
    the states the learner reaches weigh more in its loss)."""
    b_all, _, p, _ = qmap.shape
    out = np.zeros((b_all, p, p), dtype=np.float32)
    for b in range(b_all):
        rows, cols = np.nonzero(batch.inside[b])
        i, j = int(rows.min()), int(cols.min())
        for _ in range(2 * p):
            if not batch.live[b, i, j]:
                break
            out[b, i, j] = 1.0
            di, dj = ((1, 0), (0, 1), (1, 1))[int(qmap[b, :, i, j].argmax())]
            i, j = min(i + di, p - 1), min(j + dj, p - 1)
    return out


def scan_aux_loss(aux: torch.Tensor, batch: GridBatch, n_max: int) -> torch.Tensor:
    """The scan network's auxiliary targets (training only): whether each cell of the matrix
    has a schedule (logistic loss) and its remaining makespan / ``n_max`` (Huber, where it has
    one). Dense per-cell targets teach the recurrence its local rule quickly."""
    inside = torch.from_numpy(batch.inside)
    ctg = torch.from_numpy(batch.cost_to_go).to(torch.float32)
    feasible = (ctg >= 0).to(torch.float32)
    bce = torch.nn.functional.binary_cross_entropy_with_logits(aux[:, 0], feasible,
                                                               reduction="none")
    l_feas = (bce * inside).sum() / inside.sum().clamp(min=1)
    has = (ctg >= 0) & inside
    err = torch.nn.functional.smooth_l1_loss(aux[:, 1], ctg / n_max, reduction="none", beta=0.05)
    l_ctg = (err * has).sum() / has.sum().clamp(min=1)
    return l_feas + l_ctg


def play(policy: Policy, matrices: list[np.ndarray], shield: bool = False):
    if getattr(policy, "window", None) is not None:
        from .window_walk import run_window_episodes

        return run_window_episodes(policy, matrices, shield=shield)
    if getattr(policy, "any_size", False):
        from .scan_walk import run_scan_episodes

        return run_scan_episodes(policy, matrices, shield=shield)
    if policy.is_local:
        return run_local_episodes(policy, matrices, shield=shield)
    return run_grid_episodes(policy, matrices, shield=shield)


class _Run:
    """State of one training run (everything a checkpoint holds)."""

    def __init__(self, config: DDQNConfig, out: Path) -> None:
        self.config = config
        self.out = out
        torch.manual_seed(config.seed)
        network = build_network(config)
        if config.init_policy:  # warm start from another run's policy (same network)
            from .policy import load_policy

            init = load_policy(config.init_policy).net
            if isinstance(init, ScanQNet) and isinstance(network, ScanQNet) and \
                    init.hidden < network.hidden:
                from .networks import widen_scan

                init = widen_scan(init, network.hidden)
            try:
                network.load_state_dict(init.state_dict())
            except RuntimeError as exc:
                raise RLConfigError(f"init_policy {config.init_policy}: other network "
                                    f"({str(exc)[:160]})") from None
        self.agent = DoubleDQN(config, network)
        self.pre_opt = torch.optim.Adam(self.agent.online.parameters(), lr=config.pretrain_lr)
        self.rng = np.random.default_rng([config.seed, 0])
        labels = config.margin_weight > 0
        if config.env == "local":
            self.env = EgocentricCollisionEnv(config.window, config.scales, config.relative_scales,
                                              matrices=_matrix_source(config), expert_labels=labels,
                                              exact_reach=config.exact_reach)
        else:
            self.env = CollisionControlEnv(config.n_max, config.n_min, max_steps=config.max_steps,
                                           matrices=_matrix_source(config),
                                           expert_labels=labels)
        self.obs, self.info = self.env.reset(seed=config.seed)
        self.grid_replay = config.network in ("qmap", "scan")
        self.replay: ReplayBuffer | GridReplay = (
            GridReplay(config.replay_capacity, config.n_max) if self.grid_replay
            else ReplayBuffer(config.replay_capacity, self.obs, packed=config.env == "source"))
        self.grid_pool: GridBatch | None = None  # pre-training pool (rebuilt on resume)
        self.grid_pool_cursor = 0
        self.pool: LocalExpertPool | None = None  # rebuilt on resume (its rng state is saved)
        self.pretrain_done = 0
        self.collect_done = 0
        self.iteration = 0
        self.rows: list[dict[str, Any]] = []
        self.best: dict[str, Any] | None = None
        self.wall_s = 0.0
        self.eval_set = eval_matrices(config, config.eval_episodes)
        from scheduler import cost_to_go_2d

        self.eval_opt = np.array([cost_to_go_2d(m)[0, 0] for m in self.eval_set], np.float64)

    # -- checkpoints -------------------------------------------------------------------------
    def save(self) -> None:
        env_state = {
            "matrix": torch.from_numpy(np.ascontiguousarray(self.env.matrix)),
            "rng": json.dumps(self.env.np_random.bit_generator.state),
        }
        if isinstance(self.env, CollisionControlEnv):
            env_state["pos"] = torch.from_numpy(self.env._pos.copy())
        else:
            env_state["pos"] = torch.from_numpy(self.env._pos.copy())
        env_state["steps"] = int(self.env._steps)
        # The pair (ckpt_last.pt, replay.npz) changes as one: the new replay goes to
        # replay.next.npz, the checkpoint names its sha256, and only then is it renamed into
        # place; whenever the process dies, load() finds a replay matching the checkpoint.
        replay_next = self.out / "replay.next.npz"
        self.replay.save(replay_next)
        buf = io.BytesIO()
        torch.save({
            "format": CHECKPOINT_FORMAT,
            "replay_sha256": sha256_file(replay_next),
            "config": json.dumps(self.config.to_dict(), sort_keys=True),
            "agent": self.agent.state_dict(),
            "pre_opt": self.pre_opt.state_dict(),
            "counters": [self.pretrain_done, self.collect_done, self.iteration],
            "rng": json.dumps(self.rng.bit_generator.state),
            "torch_rng": torch.get_rng_state(),
            "env": env_state,
            "rows": json.dumps(self.rows),
            "best": json.dumps(self.best),
            "wall_s": self.wall_s,
        }, buf)
        atomic_write_bytes(self.out / "ckpt_last.pt", buf.getvalue())
        os.replace(replay_next, self.out / "replay.npz")

    def load(self, path: Path) -> None:
        data = torch_load_untrusted(path, "checkpoint")
        if data.get("format") != CHECKPOINT_FORMAT:
            raise PolicyFileError(f"{path}: not a training checkpoint (format "
                                  f"{data.get('format')!r})")
        saved = json.loads(data["config"])
        mine = self.config.to_dict()
        # more iterations or pre-training steps (or another checkpoint cadence) extend a run;
        # fewer pre-training steps end pre-training where the run is; nothing else may change
        extendable = {"iterations", "pretrain_steps", "checkpoint_interval"}
        # a field newer than the checkpoint takes its default there
        defaults = DDQNConfig().to_dict()
        diff = sorted(k for k in set(saved) | set(mine) if k not in extendable
                      and saved.get(k, defaults.get(k)) != mine.get(k, defaults.get(k)))
        if diff:
            raise RLConfigError(
                f"{path}: the run was started with other options ({diff}); use another --out "
                "or the same options to resume"
            )
        try:
            self.agent.load_state_dict(data["agent"])
            self.pre_opt.load_state_dict(data["pre_opt"])
            self.pretrain_done, self.collect_done, self.iteration = data["counters"]
            self.rng.bit_generator.state = json.loads(data["rng"])
            torch.set_rng_state(data["torch_rng"])
            env = data["env"]
            self.obs, self.info = self.env.reset(options={"matrix": env["matrix"].numpy()})
            self.env.np_random.bit_generator.state = json.loads(env["rng"])
            pos = env["pos"].numpy().astype(np.int64)
            if isinstance(self.env, CollisionControlEnv):
                self.env._pos[:] = pos
                self.obs = self.env._obs()
            else:
                self.env._pos = pos
                self.obs = self.env._obs()
            self.env._steps = int(env["steps"])
            self.info = self.env._info()
            self.rows = json.loads(data["rows"])
            self.best = json.loads(data["best"])
            self.wall_s = float(data["wall_s"])
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise PolicyFileError(f"{path}: checkpoint inconsistent ({exc}); delete it to "
                                  "restart the run") from None
        replay, replay_next = self.out / "replay.npz", self.out / "replay.next.npz"
        want = data.get("replay_sha256")
        if want is not None and not (replay.is_file() and sha256_file(replay) == want):
            if replay_next.is_file() and sha256_file(replay_next) == want:
                os.replace(replay_next, replay)  # the save was cut short after the checkpoint
            else:
                raise PolicyFileError(f"{replay}: does not belong to {path} (sha256 differs); "
                                      "delete both to restart the run")
        self.replay.load(replay)

    # -- evaluation --------------------------------------------------------------------------
    def evaluate(self, phase: str, step: int, loss: float) -> dict[str, Any]:
        policy = Policy(self.config, self.agent.online)
        m = episode_metrics(play(policy, self.eval_set), self.eval_opt)
        self.agent.online.train()
        row = {
            "phase": phase, "step": step, "train_steps": self.agent.train_steps,
            "epsilon": round(self.config.epsilon(self.agent.train_steps), 6),
            "accuracy": m["accuracy"], "avg_return": round(m["avg_return"], 6),
            "max_return": round(m["max_return"], 6), "mean_gap": round(m["mean_gap"], 6),
            "loss": round(float(loss), 8), "wall_s": round(self.wall_s, 1),
        }
        self.rows.append(row)
        if self.config.select_by == "gap":
            def key_of(r):
                return (r["accuracy"], -r["mean_gap"])
        else:
            def key_of(r):
                return (r["accuracy"], r["avg_return"])
        if self.best is None or key_of(row) > key_of(self.best):
            self.best = dict(row)
            # no wall time inside the policy: the same seed gives the same bytes
            save_policy(self.out / "policy_best.pt", self.config, self.agent.online,
                        {k: v for k, v in row.items() if k != "wall_s"})
        self._write_csv()
        return row

    def _write_csv(self) -> None:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, lineterminator="\n")
        w.writeheader()
        w.writerows(self.rows)
        atomic_write_text(self.out / "metrics.csv", buf.getvalue())

    # -- phases ------------------------------------------------------------------------------
    def pretrain_step(self) -> float:
        cfg = self.config
        net = self.agent.online
        if cfg.env == "local":
            if self.pool is None:
                self.pool = LocalExpertPool(_matrix_source(cfg), self.rng,
                                            ViewSpec(cfg.window, tuple(cfg.scales),
                                                     tuple(cfg.relative_scales), cfg.exact_reach),
                                            per_batch=cfg.pretrain_batch, size=64)
            if cfg.dagger_interval and self.pretrain_done % cfg.dagger_interval == 0 \
                    and self.pretrain_done > 0:
                self.dagger_round()
            window, goal, optimal = self.pool.batch(cfg.batch_size)
            q = net(obs_to_torch({"window": window, "goal": goal}))
            loss = margin_loss(q, torch.from_numpy(optimal), cfg.margin).mean()
        else:
            batch = self.pretrain_grids()
            if isinstance(net, ScanQNet):
                q, aux = net.q_and_aux(torch.from_numpy(batch.collision))
                live = torch.from_numpy(batch.live).to(torch.float32)
                if cfg.dagger_weight > 0:  # the learner's own greedy paths weigh more
                    live = live * (1.0 + cfg.dagger_weight * torch.from_numpy(
                        greedy_visits(q.detach().numpy(), batch)))
                per_cell = margin_loss(q, torch.from_numpy(batch.optimal), cfg.margin)
                loss = (per_cell * live).sum() / live.sum().clamp(min=1)
                if cfg.aux_weight > 0:
                    loss = loss + cfg.aux_weight * scan_aux_loss(aux, batch, cfg.n_max)
            elif isinstance(net, GridQMap):
                q = net.q_map(torch.from_numpy(batch.collision))
                live = torch.from_numpy(batch.live)
                per_cell = margin_loss(q, torch.from_numpy(batch.optimal), cfg.margin)
                loss = (per_cell * live).sum() / live.sum().clamp(min=1)
            else:
                per = max(1, cfg.batch_size // cfg.pretrain_batch)
                obs, optimal = states_from_grids(batch, self.rng, per)
                q = net(obs_to_torch(obs))
                loss = margin_loss(q, torch.from_numpy(optimal), cfg.margin).mean()
        if cfg.pretrain_lr_end >= 0:
            frac = self.pretrain_done / max(cfg.pretrain_steps, 1)
            for group in self.pre_opt.param_groups:
                group["lr"] = cfg.pretrain_lr + (cfg.pretrain_lr_end - cfg.pretrain_lr) * frac
        self.pre_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.pre_opt.step()
        return float(loss.detach())

    def pretrain_grids(self) -> GridBatch:
        """``pretrain_batch`` labelled grids: fresh ones, or from the rolling pool."""
        cfg = self.config
        src = _matrix_source(cfg)
        if cfg.pretrain_pool <= 0:
            return grid_batch([np.asarray(src.draw(self.rng)) for _ in range(cfg.pretrain_batch)],
                              cfg.n_max)
        if self.grid_pool is None:
            self.grid_pool = grid_batch([np.asarray(src.draw(self.rng))
                                         for _ in range(cfg.pretrain_pool)], cfg.n_max)
        refresh = max(1, cfg.pretrain_batch // 8)
        fresh = grid_batch([np.asarray(src.draw(self.rng)) for _ in range(refresh)], cfg.n_max)
        for k in range(refresh):
            c = (self.grid_pool_cursor + k) % cfg.pretrain_pool
            for arr, new in zip(self.grid_pool, fresh, strict=True):
                arr[c] = new[k]
        self.grid_pool_cursor = (self.grid_pool_cursor + refresh) % cfg.pretrain_pool
        pick = self.rng.integers(cfg.pretrain_pool, size=cfg.pretrain_batch)
        return GridBatch(*(arr[pick] for arr in self.grid_pool))

    def dagger_round(self, count: int = 4) -> None:
        """Play the learner greedily on pool matrices; its states join the training mix."""
        picks = [int(k) for k in self.rng.integers(self.pool.size, size=count)]
        policy = Policy(self.config, self.agent.online)
        with torch.no_grad():
            episodes = run_local_episodes(policy, [self.pool.matrix(k) for k in picks])
        self.agent.online.train()
        for k, ep in zip(picks, episodes, strict=True):
            self.pool.add_visited(k, ep.path)

    def env_step(self, action: int) -> None:
        pos = self.env._pos.reshape(-1)[:2].copy()
        obs2, reward, terminated, truncated, info2 = self.env.step(int(action))
        if self.grid_replay:
            self.replay.add(self.env._grid[0], pos, int(action), reward,
                            self.env._pos.reshape(-1)[:2], terminated,
                            self.info.get("optimal_actions"))
        else:
            self.replay.add(self.obs, int(action), reward, obs2, terminated,
                            self.info.get("optimal_actions"))
        if terminated or truncated:
            self.obs, self.info = self.env.reset()
        else:
            self.obs, self.info = obs2, info2

    def greedy_action(self, epsilon: float) -> int:
        if self.config.env == "local":
            obs = {k: v[None] for k, v in self.obs.items()}
        else:
            obs = self.obs[None]
        return int(self.agent.act(obs, epsilon, self.rng)[0])


def _bar(total: int, initial: int, enabled: bool, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, disable=not enabled, desc=desc, unit="it",
                dynamic_ncols=True, file=sys.stderr, mininterval=1.0)


def train(config: DDQNConfig, out_dir: str | Path, *, resume: bool = True,
          progress: bool = True, command: str | None = None,
          log=None) -> dict[str, Any]:
    """Train (or resume) a run into ``out_dir``; returns the summary (also ``summary.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.torch_threads)
    run = _Run(config, out)
    ckpt = out / "ckpt_last.pt"
    if ckpt.exists():
        if not resume:
            raise RLConfigError(f"{out}: holds a run already; pass another --out or resume it")
        run.load(ckpt)
    else:
        atomic_write_json(out / "config.json", {
            "config": config.to_dict(), "seed": config.seed, "command": command,
            "versions": package_versions(("numpy", "torch", "gymnasium", "fibresim")),
        })
    say = log or (lambda msg: None)
    t_start = time.perf_counter() - run.wall_s
    last_loss = float("nan")

    def tick() -> None:
        run.wall_s = time.perf_counter() - t_start

    # pre-training on expert labels
    if run.pretrain_done < config.pretrain_steps:
        with _bar(config.pretrain_steps, run.pretrain_done, progress, "pretrain") as bar:
            while run.pretrain_done < config.pretrain_steps:
                last_loss = run.pretrain_step()
                run.pretrain_done += 1
                bar.update(1)
                if run.pretrain_done % config.eval_interval == 0 or \
                        run.pretrain_done == config.pretrain_steps:
                    tick()
                    row = run.evaluate("pretrain", run.pretrain_done, last_loss)
                    bar.set_postfix(acc=row["accuracy"], gap=row["mean_gap"])
                    say(f"pretrain {run.pretrain_done}: {row}")
                if run.pretrain_done % config.checkpoint_interval == 0:
                    tick()
                    run.save()
        run.agent.sync_target()
        tick()
        run.save()
    # the source's initial random collection
    if run.collect_done < config.initial_collect_steps and config.iterations > 0:
        for _ in range(run.collect_done, config.initial_collect_steps):
            run.env_step(int(run.rng.integers(3)))
            run.collect_done += 1
    # Double DQN
    if run.iteration < config.iterations:
        with _bar(config.iterations, run.iteration, progress, "ddqn") as bar:
            while run.iteration < config.iterations:
                eps = config.epsilon(run.agent.train_steps)
                run.env_step(run.greedy_action(eps))
                if run.replay.size >= 1:
                    batch = (run.replay.sample_grouped(run.rng, config.batch_size,
                                                       config.transitions_per_grid)
                             if run.grid_replay else run.replay.sample(run.rng, config.batch_size))
                    info = run.agent.update(batch)
                    last_loss = info["loss"]
                run.iteration += 1
                bar.update(1)
                if run.iteration % config.eval_interval == 0 or \
                        run.iteration == config.iterations:
                    tick()
                    row = run.evaluate("ddqn", run.iteration, last_loss)
                    bar.set_postfix(acc=row["accuracy"], ret=row["avg_return"], eps=round(eps, 3))
                    say(f"ddqn {run.iteration}: {row}")
                if run.iteration % config.checkpoint_interval == 0:
                    tick()
                    run.save()
    tick()
    if not run.rows:
        run.evaluate("final", run.iteration, last_loss)
    run.save()
    save_policy(out / "policy_last.pt", config, run.agent.online,
                {k: v for k, v in run.rows[-1].items() if k != "wall_s"})
    summary = {"best": run.best, "last": run.rows[-1], "wall_s": round(run.wall_s, 1),
               "pretrain_steps": run.pretrain_done, "iterations": run.iteration,
               "train_steps": run.agent.train_steps, "seed": config.seed}
    atomic_write_json(out / "summary.json", summary)
    return summary
