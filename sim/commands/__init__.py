"""One module per `sim` subcommand: `add_arguments(parser)` and `run(args) -> int`; heavy imports inside `run`."""
