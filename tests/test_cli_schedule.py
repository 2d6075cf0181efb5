"""`sim schedule` through `main(argv)`: JSON round trip, exit statuses, every solver."""

from __future__ import annotations

import json

import numpy as np

from robots.files import atomic_save_npy
from scheduler import CoordinationSpace, check_path, source_random_matrix
from scheduler.io import save_space
from sim.cli import main


def _run_json(capsys, argv):
    status = main(argv)
    out = capsys.readouterr().out
    return status, json.loads(out)


def test_json_round_trip(tmp_path, capsys):
    """--json prints one object whose path is a valid optimal schedule of the file."""
    c = source_random_matrix(np.random.default_rng(0), 37, 40)
    atomic_save_npy(tmp_path / "m.npy", c)
    status, res = _run_json(capsys, ["schedule", str(tmp_path / "m.npy"), "--json"])
    assert status == 0
    for key in ("algo", "makespan_steps", "weighted_cost", "path", "visited", "solve_seconds",
                "sequential_steps", "feasible"):
        assert key in res
    assert res["feasible"] and res["algo"] == "dp" and res["sequential_steps"] == 75
    path = np.array(res["path"])
    check_path(CoordinationSpace.from_matrix(c), path)
    assert res["makespan_steps"] == len(path) - 1
    for algo in ("astar", "dijkstra", "bidijkstra", "biastar"):
        status, other = _run_json(capsys, ["schedule", str(tmp_path / "m.npy"), "--json",
                                           "--algo", algo, "--band", "10",
                                           "--drop-collision-vertices"])
        assert status == 0 and other["makespan_steps"] == res["makespan_steps"]
        assert other["representation"] == "band-free"


def test_npz_space_and_out_file(tmp_path, capsys):
    """A 3-robot .npz solves with astar; --out writes the same JSON atomically."""
    rng = np.random.default_rng(1)
    c01, c12 = rng.random((8, 9)) < 0.15, rng.random((9, 7)) < 0.15
    for m in (c01, c12):
        m[0, 0] = m[-1, -1] = False
    space = CoordinationSpace((8, 9, 7), {(0, 1): c01, (1, 2): c12})
    save_space(space, tmp_path / "s.npz")
    status, res = _run_json(capsys, ["schedule", str(tmp_path / "s.npz"), "--algo", "astar",
                                     "--json", "--out", str(tmp_path / "o.json")])
    assert status == 0
    assert json.loads((tmp_path / "o.json").read_text()) == res
    assert len(res["path"][0]) == 3


def test_infeasible_exits_3(tmp_path, capsys):
    """No schedule: exit status 3, `feasible: false` with the farthest state under --json."""
    c = np.zeros((6, 6), dtype=bool)
    c[:, 3] = True
    atomic_save_npy(tmp_path / "wall.npy", c)
    status, res = _run_json(capsys, ["schedule", str(tmp_path / "wall.npy"), "--json"])
    assert status == 3
    assert res["feasible"] is False and res["farthest_state"] == [5, 2]
    assert main(["schedule", str(tmp_path / "wall.npy")]) == 3
    err = capsys.readouterr().err
    assert "no collision-free schedule" in err and "[5, 2]" in err


def test_bad_input_exits_2(tmp_path, capsys):
    """A float matrix or a missing file: one clear message, exit status 2, no traceback."""
    np.save(tmp_path / "f.npy", np.zeros((3, 3)))
    assert main(["schedule", str(tmp_path / "f.npy")]) == 2
    assert "dtype" in capsys.readouterr().err
    assert main(["schedule", str(tmp_path / "nothing.npy")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_human_summary(tmp_path, capsys):
    """Without --json a short summary names the solver, makespan and baselines."""
    atomic_save_npy(tmp_path / "z.npy", np.zeros((4, 6), dtype=bool))
    assert main(["schedule", str(tmp_path / "z.npy"), "--algo", "biastar"]) == 0
    out = capsys.readouterr().out
    assert "makespan 5 steps" in out and "sequential 8 steps" in out


def test_learned_algo_with_missing_policy_is_a_clear_error(tmp_path, capsys):
    """--algo dqn-local with a policy file that does not exist: exit status 2, one message."""
    atomic_save_npy(tmp_path / "z.npy", np.zeros((5, 5), dtype=bool))
    status = main(["schedule", str(tmp_path / "z.npy"), "--algo", "dqn-local", "--policy",
                   str(tmp_path / "missing.pt")])
    assert status == 2
    assert "missing.pt" in capsys.readouterr().err


def test_import_scheduler_stays_light():
    """`import scheduler` and `sim schedule --help` import neither torch nor networkx."""
    import subprocess
    import sys

    code = ("import sys, scheduler, sim.commands.schedule; "
            "print(sorted(m for m in ('torch', 'networkx') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"
