"""Scoring a policy against the exact optimum on held-out matrices, and the source's Table 5.1.

Held-out matrices come from a seed stream that training never draws from. The optimum of each
matrix is ``scheduler.cost_to_go_2d`` at the start (the ``dp`` makespan). Step gap =
agent steps / optimal steps - 1 over the successful episodes. Inference time is the wall time
of one episode played alone (network calls included), the figure the source reports (0.1984 s).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .policy import Policy, load_policy
from .training import episode_metrics, play

#: the source's Table 5.1 (DDQN column; Dijkstra's optimum) for 100 matrices of 37 x 40
SOURCE_TABLE_5_1 = {"accuracy": 0.98, "mean_steps": 41.15, "mean_optimal_steps": 39.44,
                    "mean_weighted_cost": 48.45, "optimal_weighted_cost": 43.32,
                    "inference_s_per_episode": 0.1984}


def weighted_cost(path: np.ndarray) -> int:
    """The source's edge weights of a path: 1 per diagonal move, 2 per other move."""
    d = np.diff(path, axis=0)
    diag = (d[:, 0] > 0) & (d[:, 1] > 0)
    return int(np.where(diag, 1, 2).sum())


def heldout_matrices(policy: Policy, episodes: int, seed: int,
                     sizes: tuple[int, int] = (1000, 3000)) -> list[np.ndarray]:
    """Held-out matrices: source-style for 40 x 40 policies, real-like ``sizes`` for local ones."""
    from scheduler import reallike_matrix, source_random_matrix

    rng = np.random.default_rng([seed, 2])
    if not policy.is_local:
        cfg = policy.config
        return [source_random_matrix(rng, n_min=cfg.n_min, n_max=cfg.n_max)
                for _ in range(episodes)]
    out = []
    for _ in range(episodes):
        n1, n2 = (int(v) for v in rng.integers(sizes[0], sizes[1] + 1, size=2))
        out.append(reallike_matrix(rng, n1, n2, collision_fraction=float(rng.uniform(0.3, 0.5))))
    return out


def latency(policy: Policy, matrices: list[np.ndarray], shield: bool = False) -> float:
    """Mean wall seconds of one episode played alone."""
    t0 = time.perf_counter()
    for m in matrices:
        play(policy, [m], shield=shield)
    return (time.perf_counter() - t0) / max(len(matrices), 1)


def evaluate_policy(policy: Policy | str, *, episodes: int = 1000, seed: int = 12345,
                    shield: bool = False, matrices: list[np.ndarray] | None = None,
                    latency_episodes: int = 50, table_5_1: bool = True,
                    sizes: tuple[int, int] = (1000, 3000)) -> dict[str, Any]:
    """Success rate, mean/max step gap, returns, inference s/episode, shield use, Table 5.1."""
    from scheduler import cost_to_go_2d, source_random_matrix

    if not isinstance(policy, Policy):
        policy = load_policy(policy)
    mats = matrices if matrices is not None else heldout_matrices(policy, episodes, seed, sizes)
    optimal = np.array([cost_to_go_2d(m)[0, 0] for m in mats], dtype=np.float64)
    t0 = time.perf_counter()
    eps = play(policy, mats, shield=shield)
    batched = (time.perf_counter() - t0) / len(mats)
    out: dict[str, Any] = {"episodes": len(mats), "shield": shield, "policy": policy.path}
    out.update(episode_metrics(eps, optimal))
    out["success_rate"] = out.pop("accuracy")
    out["shield_interventions"] = int(sum(e.interventions for e in eps))
    out["collisions"] = int(sum(e.outcome == "collision" for e in eps))
    out["time_limits"] = int(sum(e.outcome == "time limit" for e in eps))
    out["batched_s_per_episode"] = batched
    out["inference_s_per_episode"] = latency(policy, mats[:latency_episodes], shield)
    out["sizes"] = [int(min(min(m.shape) for m in mats)), int(max(max(m.shape) for m in mats))]
    if table_5_1:
        rng = np.random.default_rng([seed, 3])
        t_mats = [source_random_matrix(rng, 37, 40) for _ in range(100)]
        t_opt = np.array([cost_to_go_2d(m)[0, 0] for m in t_mats], dtype=np.float64)
        t_eps = play(policy, t_mats, shield=shield)
        tm = episode_metrics(t_eps, t_opt)
        ok = [e for e in t_eps if e.success]
        from scheduler.rl.expert import greedy_expert_path
        from scheduler.rl.rewards import optimal_action_mask

        opt_w = [weighted_cost(greedy_expert_path(c, optimal_action_mask(c)))
                 for c in (cost_to_go_2d(m) for m in t_mats)]
        out["table_5_1"] = {
            "ours": {
                "accuracy": tm["accuracy"], "mean_steps": tm["mean_steps"],
                "mean_optimal_steps": tm["mean_optimal_steps"],
                "mean_weighted_cost": float(np.mean([weighted_cost(e.path) for e in ok]))
                if ok else float("nan"),
                "optimal_weighted_cost": float(np.mean(opt_w)),
                "inference_s_per_episode": latency(policy, t_mats[:latency_episodes], shield),
            },
            "source": dict(SOURCE_TABLE_5_1),
        }
    return out


def format_report(result: dict[str, Any]) -> str:
    """Human-readable evaluation report (the ``sim evaluate`` output)."""
    lines = [
        f"policy: {result['policy']}  (shield: {'on' if result['shield'] else 'off'})",
        f"held-out episodes: {result['episodes']}  sizes {result['sizes']}",
        f"success rate:        {100 * result['success_rate']:.2f} %  "
        f"(collisions {result['collisions']}, time limits {result['time_limits']})",
        f"step gap to dp:      mean {100 * result['mean_gap']:.3f} %, "
        f"max {100 * result['max_gap']:.2f} %",
        f"average return:      {result['avg_return']:.4f}  (max {result['max_return']:.4f})",
        f"inference:           {1e3 * result['inference_s_per_episode']:.2f} ms/episode alone, "
        f"{1e3 * result['batched_s_per_episode']:.2f} ms/episode batched",
    ]
    if result["shield"]:
        lines.append(f"shield interventions: {result['shield_interventions']}")
    t = result.get("table_5_1")
    if t:
        o, s = t["ours"], t["source"]
        lines += [
            "",
            "Table 5.1 row (100 matrices, n1 = 37, n2 = 40)   ours        source",
            f"  accuracy                                  {100 * o['accuracy']:6.1f} %    "
            f"{100 * s['accuracy']:.0f} %",
            f"  average steps (agent / optimal)           {o['mean_steps']:.2f} / "
            f"{o['mean_optimal_steps']:.2f}   {s['mean_steps']} / {s['mean_optimal_steps']}",
            f"  average weighted cost (agent / optimal)   {o['mean_weighted_cost']:.2f} / "
            f"{o['optimal_weighted_cost']:.2f}   {s['mean_weighted_cost']} / "
            f"{s['optimal_weighted_cost']}",
            f"  inference per episode                     {o['inference_s_per_episode']:.4f} s"
            f"    {s['inference_s_per_episode']} s",
        ]
    return "\n".join(lines)
