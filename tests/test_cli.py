"""The `sim` command line is consistent: help on every option, one --quiet on every command,
an error (exit 1) when a command module fails to import, exit 130 on Ctrl-C."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from sim import cli

ROOT = Path(__file__).resolve().parents[1]


def _subparsers():
    parser = cli.build_parser()
    return parser._subparsers._group_actions[0].choices  # argparse keeps them only here


def test_every_option_has_help():
    """No option of any command is left without a help text."""
    missing = [f"{name} {action.option_strings or action.dest}"
               for name, sub in _subparsers().items() for action in sub._actions
               if not action.help]
    assert missing == []


def test_every_command_takes_quiet():
    """`--quiet` parses for every command (and `--no-progress` is gone)."""
    subs = _subparsers()
    assert set(subs) == set(cli.COMMANDS)
    for name, sub in subs.items():
        flags = {flag for action in sub._actions for flag in action.option_strings}
        assert "--quiet" in flags, name
        assert "--no-progress" not in flags, name


def test_a_command_that_fails_to_import_is_an_error(monkeypatch, capsys):
    """A broken command module gives exit 1 and names the command, instead of vanishing."""
    monkeypatch.setitem(cli.COMMANDS, "broken", "sim.commands.no_such_module")
    assert cli.main(["--help"]) == 1
    err = capsys.readouterr().err
    assert "command 'broken'" in err and "sim.commands.no_such_module" in err


def test_exit_status_1_through_the_real_entry_point(tmp_path):
    """The `sim` process itself exits 1 with a one-line message, no traceback."""
    code = ("import sys, sim.cli as c; c.COMMANDS['broken'] = 'sim.commands.no_such_module'; "
            "sys.exit(c.main(['schedule', 'x.npy']))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False,
                          env=env, cwd=tmp_path, timeout=120)
    assert proc.returncode == 1
    assert "failed to import" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.skipif(os.name != "posix", reason="SIGINT delivery needs POSIX")
def test_ctrl_c_exits_130_and_keeps_work(tmp_path):
    """SIGINT during `sim generate` exits 130 with the resume hint; programs are kept."""
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
    # A test run started in the background (`cmd &` in a script) inherits SIGINT ignored,
    # and an ignored signal stays ignored in the child, whose Python then installs no
    # KeyboardInterrupt handler: give the child a handled (so, after exec, default) SIGINT.
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim.cli", "generate", "--robots", "2", "--no-record",
             "--courses", "2", "--executor", "serial", "--out", str(out),
             "--job", "speed_mps=1.5"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    finally:
        signal.signal(signal.SIGINT, before)
    try:
        for line in proc.stdout:
            if line.startswith("[sim generate] collision matrices"):
                break
        else:
            pytest.fail(f"no collision stage: {proc.stderr.read()}")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    assert (out / "programs" / "robot0.npz").is_file()
