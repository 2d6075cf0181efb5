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


def latency(policy: Policy, matrices: list[np.ndarray], shield: bool = False,
            cpu: bool = False) -> float:
    """Mean wall seconds of one episode played alone (``cpu=True``: this process's CPU
    seconds instead, what one idle core would take; on a shared machine the wall time also
    holds the waits for a core)."""
    clock = time.process_time if cpu else time.perf_counter
    t0 = clock()
    for m in matrices:
        play(policy, [m], shield=shield)
    return (clock() - t0) / max(len(matrices), 1)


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


#: the issue's floors for ``dqn`` on every held-out family (unshielded)
FAMILY_FLOORS = {"success_rate": 0.99, "mean_gap": 0.01}
#: issue #14's floors for ``dqn-local`` on held-out true geometry matrices of 1000-5000 steps
LOCAL_FLOORS = {"success_rate": 0.95, "mean_gap": 0.05}


class RandomPolicy:
    """A deliberately bad 40 x 40 policy: uniform random Q-values (random actions).

    It plays through the same harness as a trained policy, so a harness that scores it well is
    broken.
    """

    is_local = False

    def __init__(self, seed: int = 0, n_max: int = 40) -> None:
        from .config import DDQNConfig

        self.config = DDQNConfig(network="qmap", n_max=n_max)
        self.path = "<random actions>"
        self._rng = np.random.default_rng(seed)

    def q_maps(self, grids: np.ndarray) -> None:
        return None

    def q_batch(self, obs: np.ndarray) -> np.ndarray:
        return self._rng.random((len(obs), 3)).astype(np.float32)


def dp_seconds(matrices: list[np.ndarray]) -> float:
    """Mean wall seconds of ``scheduler.solve(m, "dp")`` (the exact optimum) per matrix."""
    from scheduler import solve

    solve(matrices[0], "dp")  # compiled kernels loaded
    t0 = time.perf_counter()
    for m in matrices:
        solve(m, "dp")
    return (time.perf_counter() - t0) / len(matrices)


def score_matrices(policy, mats: list[np.ndarray], *, shield: bool = False,
                   latency_episodes: int = 20) -> dict[str, Any]:
    """Success, mean/max step gap, outcomes and ms per episode of a policy on fixed matrices."""
    from scheduler import cost_to_go_2d

    optimal = np.array([cost_to_go_2d(m)[0, 0] for m in mats], dtype=np.float64)
    eps = play(policy, mats, shield=shield)
    m = episode_metrics(eps, optimal)
    return {
        "episodes": len(mats), "shield": shield,
        "success_rate": m["accuracy"], "mean_gap": m["mean_gap"], "max_gap": m["max_gap"],
        "collisions": int(sum(e.outcome == "collision" for e in eps)),
        "time_limits": int(sum(e.outcome == "time limit" for e in eps)),
        "shield_interventions": int(sum(e.interventions for e in eps)),
        "ms_per_episode": 1e3 * latency(policy, mats[:latency_episodes], shield),
        "cpu_ms_per_episode": 1e3 * latency(policy, mats[:latency_episodes], shield, cpu=True),
    }


def evaluate_families(policy, *, episodes: int = 200, seed: int | None = None,
                      shield: bool = False, families: tuple[str, ...] | None = None,
                      latency_episodes: int = 20) -> dict[str, Any]:
    """Score a 40 x 40 policy on every held-out family (fixed seeds), beside the dp time.

    Returns ``{family: {success_rate, mean_gap, max_gap, collisions, time_limits,
    shield_interventions, ms_per_episode, dp_ms, meets_floors}}``.
    """
    from .families import HELDOUT_FAMILIES, HELDOUT_SEED, heldout_family

    if not isinstance(policy, (Policy, RandomPolicy)):
        policy = load_policy(policy)
    fams = [heldout_family(n) for n in families] if families else list(HELDOUT_FAMILIES)
    out: dict[str, Any] = {}
    for fam in fams:
        mats = fam.matrices(episodes, HELDOUT_SEED if seed is None else seed)
        row = score_matrices(policy, mats, shield=shield, latency_episodes=latency_episodes)
        row["dp_ms"] = 1e3 * dp_seconds(mats[:latency_episodes])
        row["meets_floors"] = bool(row["success_rate"] >= FAMILY_FLOORS["success_rate"] and
                                   row["mean_gap"] <= FAMILY_FLOORS["mean_gap"])
        out[fam.name] = row
    return out


def format_family_report(result: dict[str, Any], label: str = "") -> str:
    """One line per held-out family (the ``sim evaluate --families`` output)."""
    lines = [f"{label}held-out family       episodes  success    mean gap   max gap   "
             "ms/episode (CPU)  dp ms   floors"]
    for name, r in result.items():
        lines.append(
            f"  {name:20s} {r['episodes']:8d}  {100 * r['success_rate']:6.2f} %  "
            f"{100 * r['mean_gap']:7.3f} %  {100 * r['max_gap']:6.2f} %  "
            f"{r['ms_per_episode']:9.2f} ({r.get('cpu_ms_per_episode', float('nan')):5.2f})  "
            f"{r['dp_ms']:6.3f}  {'met' if r['meets_floors'] else 'NOT met'}")
    return "\n".join(lines)
