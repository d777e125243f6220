"""The wipcas command line: :mod:`wipcas.cli.app` (the dispatcher and the one error
boundary), :mod:`wipcas.cli.exitcodes`, and one module per subcommand in
:mod:`wipcas.cli.commands`.  ``wipcas.cli.main`` is the console script's entry point."""
from wipcas.cli.app import DESCRIPTION, build_parser, main

__all__ = ["DESCRIPTION", "build_parser", "main"]
