"""The `sim` command line: one subcommand per module in `sim.commands`, imported only when run.

`sim --help` must answer instantly, so this module imports nothing heavy. Each command module
exposes ``HELP`` (one line), ``add_arguments(parser)`` (argparse only, no heavy imports) and
``run(args) -> int`` (the exit status). Errors derived from ``FibreSimError`` are printed as one
clear message with the error's exit code, never as a traceback; so are operating-system
errors (a permission denied, a full disk: status 2).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from robots.errors import FibreSimError

# name -> module; the order is the order in `sim --help`.
COMMANDS: dict[str, str] = {
    "generate": "sim.commands.generate",
    "schedule": "sim.commands.schedule",
    "audit": "sim.commands.audit",
    "record": "sim.commands.record",
    "review": "sim.commands.review",
    "train": "sim.commands.train",
    "evaluate": "sim.commands.evaluate",
    "export": "sim.commands.export",
    "plan": "sim.commands.plan",
}


class CommandImportError(FibreSimError):
    """A command module of `sim` failed to import (a broken install or a missing dependency)."""

    exit_code = 1


def _available_commands() -> dict[str, object]:
    """Import every (light) command module; one that fails is an error, never silently dropped."""
    modules = {}
    for name, module_name in COMMANDS.items():
        try:
            modules[name] = importlib.import_module(module_name)
        except Exception as exc:  # any failure: say which command and why
            raise CommandImportError(
                f"command {name!r}: module {module_name} failed to import "
                f"({type(exc).__name__}: {exc}); reinstall fibresim with `pip install -e .` "
                "or install the missing dependency") from exc
    return modules


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (light: command modules only add arguments)."""
    parser = argparse.ArgumentParser(
        prog="sim",
        description="Multi-robot fibre-placement cell: collision matrices from geometry, "
        "collision-free schedules, recordings and RL datasets.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module in _available_commands().items():
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        # one switch for every command, so that scripts can silence any of them the same way
        p.add_argument("--quiet", action="store_true",
                       help="no progress bars or stage lines (results and errors still print)")
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `sim`; returns the exit status (also used by tests through `main(argv)`)."""
    try:
        parser = build_parser()
    except CommandImportError as exc:
        print(f"sim: error: {exc}", file=sys.stderr)
        return exc.exit_code
    args = parser.parse_args(list(argv) if argv is not None else None)
    if getattr(args, "_run", None) is None:
        parser.print_help()
        return 0
    try:
        return int(args._run(args) or 0)
    except FibreSimError as exc:
        print(f"sim {args.command}: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except PermissionError as exc:
        # An unreadable input or a read-only output folder: bad input, status 2.
        print(f"sim {args.command}: error: permission denied: {exc.filename or exc}; check "
              "the file's permissions or choose another --out", file=sys.stderr)
        return 2
    except OSError as exc:
        what = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        print(f"sim {args.command}: error: {what}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"sim {args.command}: interrupted; finished work is kept, run the same command "
            "again to resume",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
