"""The shipped `dqn` read in one pass against its transpose-averaged Q-maps (the default).

Run: ``python benchmarks/bench_rl_symmetry.py [--episodes 1000] [--latency 200]``. Both
readings of the same weights score the same fixed matrices in this process: the validation
set the weights were chosen on (open training-family matrices, stream ``[5, 1]``, and the
source's generator), the three held-out families (fixed seeds) and the source's held-out
matrices (seed 12345, as `sim evaluate dqn`). CPU ms per episode are this process's, one
thread, one episode at a time.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from scheduler import source_random_matrix
from scheduler.rl.evaluation import heldout_matrices, score_matrices
from scheduler.rl.families import HELDOUT_FAMILIES, HELDOUT_SEED, TrainingFamilies
from scheduler.rl.policy import load_shipped_policy


def matrix_sets(policy, episodes: int) -> dict[str, list[np.ndarray]]:
    """Name -> fixed matrices: validation first (what a reading may be chosen on), then held-out."""
    rng = np.random.default_rng([5, 1])
    open_family = TrainingFamilies(30, 40, sparse_share=1.0)
    sets = {"validation: open training families": [np.asarray(open_family.draw(rng))
                                                   for _ in range(episodes)],
            "validation: source generator": [source_random_matrix(rng) for _ in range(episodes)]}
    for fam in HELDOUT_FAMILIES:
        sets[f"held-out: {fam.name}"] = fam.matrices(episodes, HELDOUT_SEED)
    sets["held-out: source, seed 12345"] = heldout_matrices(policy, episodes, 12345)
    return sets


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000, help="matrices per set")
    ap.add_argument("--latency", type=int, default=200, help="episodes timed one at a time")
    args = ap.parse_args()
    torch.set_num_threads(1)
    policy = load_shipped_policy("dqn")
    print(f"{'set':40s} {'reading':10s} {'success':>8s} {'mean gap':>9s} {'max gap':>8s} "
          f"{'CPU ms/ep':>9s}  gap ratio")
    for name, mats in matrix_sets(policy, args.episodes).items():
        rows = {}
        for reading, symmetric in (("one pass", False), ("symmetric", True)):
            policy.symmetric = symmetric
            rows[reading] = score_matrices(policy, mats, latency_episodes=args.latency)
        base = rows["one pass"]["mean_gap"]
        for reading, r in rows.items():
            ratio = r["mean_gap"] / base if base > 0 else float("nan")
            print(f"{name:40s} {reading:10s} {100 * r['success_rate']:7.2f}% "
                  f"{100 * r['mean_gap']:8.3f}% {100 * r['max_gap']:7.1f}% "
                  f"{r['cpu_ms_per_episode']:9.2f}  {ratio:.3f}x")
    policy.symmetric = True


if __name__ == "__main__":
    main()
