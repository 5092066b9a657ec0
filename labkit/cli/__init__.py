"""Layer 9, the ``labkit`` command line: one module per subcommand, each a thin shell around the layers below.
Expected mistakes print one line and exit 2; no traceback.
May import: every layer below and the ground floor."""

from labkit.cli.app import build_parser, command, main

__all__ = ["build_parser", "command", "main"]
