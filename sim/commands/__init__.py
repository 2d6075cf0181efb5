"""One module per `sim` subcommand.

Each has `HELP`, `add_arguments(parser)` and `run(args) -> int`; heavy imports inside `run`.
"""
