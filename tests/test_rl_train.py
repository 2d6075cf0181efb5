"""`sim train` / `sim evaluate` end to end: a tiny run, its files, resume, corrupt files."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from scheduler import source_random_matrix
from scheduler.rl.errors import PolicyFileError
from scheduler.rl.policy import load_policy, policy_solve
from sim.cli import main

TINY = ["--iterations", "200", "--initial-collect-steps", "50", "--eval-interval", "100",
        "--eval-episodes", "5", "--batch-size", "16", "--replay-capacity", "500",
        "--pretrain-steps", "20", "--pretrain-batch", "4", "--margin-weight", "1",
        "--checkpoint-interval", "100", "--quiet"]


def test_tiny_training_run_end_to_end(tmp_path, capsys):
    """A few hundred iterations write a loadable policy, a CSV, config; a rerun resumes."""
    out = tmp_path / "run"
    assert main(["train", "--network", "lean", "--seed", "3", "--out", str(out), *TINY]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["iterations"] == 200 and summary["pretrain_steps"] == 20
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [(r["phase"], int(r["step"])) for r in rows] == [
        ("pretrain", 20), ("ddqn", 100), ("ddqn", 200)]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["seed"] == 3 and cfg["config"]["network"] == "lean"
    policy = load_policy(out)  # the run directory -> policy_best.pt
    assert policy.config.seed == 3
    path, info = policy_solve(source_random_matrix(np.random.default_rng(0)),
                              policy_path=out / "policy_last.pt", shield=True)
    assert info["success"] and path[0].tolist() == [0, 0]
    before = (out / "metrics.csv").read_bytes()
    assert main(["train", "--network", "lean", "--seed", "3", "--out", str(out), *TINY]) == 0
    assert (out / "metrics.csv").read_bytes() == before  # resumed: nothing left to do
    # the same seed gives the same run, bit for bit
    twin = tmp_path / "twin"
    assert main(["train", "--network", "lean", "--seed", "3", "--out", str(twin), *TINY]) == 0
    def no_wall(path):
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(path.open())]

    assert no_wall(twin / "metrics.csv") == no_wall(out / "metrics.csv")
    assert (twin / "policy_best.pt").read_bytes() == (out / "policy_best.pt").read_bytes()
    # resuming with other options is refused clearly
    assert main(["train", "--network", "lean", "--seed", "4", "--out", str(out), *TINY]) == 2
    assert "other options" in capsys.readouterr().err


def test_local_agent_tiny_run_and_evaluate(tmp_path, capsys):
    """dqn-local trains a few steps and `sim evaluate --json` scores it on larger matrices."""
    out = tmp_path / "local"
    args = ["train", "--algo", "dqn-local", "--out", str(out), *TINY]
    args[args.index("--pretrain-steps") + 1] = "10"
    args[args.index("--iterations") + 1] = "60"
    args[args.index("--eval-interval") + 1] = "60"
    assert main(args) == 0
    capsys.readouterr()
    assert main(["evaluate", str(out), "--episodes", "3", "--sizes", "100", "150",
                 "--latency-episodes", "1", "--no-table", "--json", "--shield"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["episodes"] == 3 and res["success_rate"] == 1.0  # the shield guarantees it
    assert 100 <= res["sizes"][0] <= res["sizes"][1] <= 150


def test_corrupt_checkpoint_and_policy_give_clear_errors(tmp_path, capsys):
    """A damaged ckpt_last.pt stops `sim train` with a message; a damaged policy too."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "ckpt_last.pt").write_bytes(b"\x00garbage, not a torch file")
    assert main(["train", "--network", "lean", "--out", str(out), *TINY]) == 2
    err = capsys.readouterr().err
    assert "ckpt_last.pt" in err and "corrupt" in err and "Traceback" not in err
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(PolicyFileError, match="not a readable policy"):
        load_policy(bad)
    assert main(["evaluate", str(bad), "--episodes", "2"]) == 2
    assert "policy.pt" in capsys.readouterr().err
