"""`sim train`: train a Double DQN scheduling policy (resumable run directory)."""

from __future__ import annotations

import argparse
import shlex
import sys

HELP = "Train a Double DQN scheduling policy (the source's setup, or with expert pre-training)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--algo", choices=("dqn", "dqn-local"), default="dqn",
                        help="dqn: the source's 40 x 40 environment; dqn-local: the egocentric "
                        "agent for any matrix size (default: dqn)")
    parser.add_argument("--network", choices=("source", "lean", "qmap", "scan", "local"),
                        default=None, help="Q-network (default: source for dqn, local for "
                        "dqn-local; scan: a learned recurrent scan from the goal corner, "
                        "the shipped dqn's)")
    parser.add_argument("--iterations", type=int, default=None,
                        help="Double DQN iterations (default: the source's 1 000 000)")
    parser.add_argument("--pretrain-steps", type=int, default=0,
                        help="supervised steps on the dp solver's optimal actions first")
    parser.add_argument("--margin-weight", type=float, default=0.0,
                        help="weight of DQfD's margin loss on expert labels during Double DQN")
    parser.add_argument("--seed", type=int, default=0, help="the run's one seed (default 0)")
    parser.add_argument("--out", default=None,
                        help="run directory (default runs/train-ALGO-NETWORK-sSEED); an "
                        "existing run there is resumed")
    parser.add_argument("--eval-interval", type=int, default=1000,
                        help="training steps between evaluations (default 1000)")
    parser.add_argument("--eval-episodes", type=int, default=100,
                        help="held-out matrices per evaluation (default 100)")
    parser.add_argument("--initial-collect-steps", type=int, default=5000,
                        help="random-policy steps before learning starts (default 5000)")
    parser.add_argument("--replay-capacity", type=int, default=100_000,
                        help="transitions kept in the replay buffer (default 100000)")
    parser.add_argument("--batch-size", type=int, default=128,
                        help="transitions per gradient step (default 128)")
    parser.add_argument("--epsilon-start", type=float, default=1.0,
                        help="exploration rate at the start (default 1.0)")
    parser.add_argument("--epsilon-decay-steps", type=int, default=250_000,
                        help="steps over which exploration decays to its end value "
                        "(default 250000)")
    parser.add_argument("--pretrain-batch", type=int, default=32,
                        help="matrices per pre-training step (default 32)")
    parser.add_argument("--pretrain-lr", type=float, default=1e-3,
                        help="Adam learning rate of pre-training (default 1e-3)")
    parser.add_argument("--aux-weight", type=float, default=0.0,
                        help="scan network: weight of its auxiliary per-cell targets in "
                        "pre-training (schedule exists, remaining makespan; default 0)")
    parser.add_argument("--dagger-weight", type=float, default=0.0,
                        help="scan network pre-training: the cells of the learner's own greedy "
                        "path weigh 1 + W times in the loss (DAgger; default 0)")
    parser.add_argument("--dagger-interval", type=int, default=0,
                        help="dqn-local pre-training: every N steps the learner plays 4 pool "
                        "matrices and its states join the labelled mix (DAgger; 0 = off)")
    parser.add_argument("--exact-reach", type=float, default=1 / 8,
                        help="dqn-local: side of the exact reach region, as a fraction of the "
                        "matrix's longer side (default 1/8, at least 64 cells)")
    parser.add_argument("--local-n-max", type=int, default=768,
                        help="dqn-local: longest training matrix side (default 768)")
    parser.add_argument("--matrix-family", choices=("source", "families"), default="source",
                        help="dqn training matrices: the source's generator, or the training "
                        "families (cluster shapes, densities up to 50 %%, blocked or free "
                        "diagonal; scheduler.rl.families)")
    parser.add_argument("--pretrain-pool", type=int, default=0,
                        help="pre-training keeps this many labelled matrices and refreshes "
                        "1/8 of a batch per step (0: fresh matrices every step)")
    parser.add_argument("--transitions-per-grid", type=int, default=32,
                        help="qmap: replay transitions read per grid in a batch (one network "
                        "pass per grid; 1 = the source's uniform sampling; default 32)")
    parser.add_argument("--init-policy", default="",
                        help="warm start from this policy file (same network)")
    parser.add_argument("--checkpoint-interval", type=int, default=5000,
                        help="training steps between checkpoints (default 5000)")
    parser.add_argument("--pretrain-lr-end", type=float, default=-1.0,
                        help="pre-training's rate falls linearly from --pretrain-lr to this "
                        "(default -1: constant)")
    parser.add_argument("--scan-hidden", type=int, default=32,
                        help="scan network: hidden width (default 32); a warm start from a "
                        "narrower scan policy is widened with the same outputs")
    parser.add_argument("--sparse-share", type=float, default=0.25,
                        help="families: share of open training matrices (density between the "
                        "source's level and twice it; default 0.25)")
    parser.add_argument("--eval-set", choices=("train", "validation"), default="train",
                        help="model-selection matrices: drawn like the training ones, or "
                        "half open training-family matrices and half the source's generator")
    parser.add_argument("--select-by", choices=("return", "gap"), default="return",
                        help="policy_best.pt: best accuracy, then average return or the "
                        "smallest mean step gap (default return)")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")


def run(args: argparse.Namespace) -> int:
    import json

    from scheduler.rl.config import DDQNConfig
    from scheduler.rl.errors import RLConfigError
    from scheduler.rl.training import train

    local = args.algo == "dqn-local"
    network = args.network or ("local" if local else "source")
    if local != (network == "local"):
        raise RLConfigError(f"--network {network} does not fit --algo {args.algo} "
                            "(dqn-local uses the local network only)")
    fields = dict(
        env="local" if local else "source", network=network, seed=args.seed,
        pretrain_steps=args.pretrain_steps, margin_weight=args.margin_weight,
        eval_interval=args.eval_interval, eval_episodes=args.eval_episodes,
        initial_collect_steps=args.initial_collect_steps, replay_capacity=args.replay_capacity,
        batch_size=args.batch_size, epsilon_decay_steps=args.epsilon_decay_steps,
        epsilon_start=args.epsilon_start,
        pretrain_batch=args.pretrain_batch, checkpoint_interval=args.checkpoint_interval,
        dagger_interval=args.dagger_interval, exact_reach=args.exact_reach,
        local_n_max=args.local_n_max, init_policy=args.init_policy,
        matrix_family=args.matrix_family, pretrain_pool=args.pretrain_pool,
        transitions_per_grid=args.transitions_per_grid,
        pretrain_lr=args.pretrain_lr, pretrain_lr_end=args.pretrain_lr_end,
        aux_weight=args.aux_weight,
        dagger_weight=args.dagger_weight, sparse_share=args.sparse_share,
        eval_set=args.eval_set, select_by=args.select_by, scan_hidden=args.scan_hidden,
        torch_threads=args.threads,
    )
    if args.iterations is not None:
        fields["iterations"] = args.iterations
    config = DDQNConfig(**fields)
    out = args.out or f"runs/train-{args.algo}-{network}-s{args.seed}"
    command = "sim " + " ".join(shlex.quote(a) for a in sys.argv[1:]) \
        if sys.argv and sys.argv[0].endswith(("sim", "__main__.py")) else None
    summary = train(config, out, progress=not args.quiet, command=command)
    print(json.dumps({"out": out, **summary}, indent=2, sort_keys=True))
    return 0
