"""The ``labkit`` command line.

Each subcommand lives in its own module, which provides ``register(subparsers)``
adding an ``argparse`` parser whose ``func(args) -> int`` does the work.
Expected mistakes (a :class:`~labkit.errors.LabkitError`) print one line to
stderr and exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from labkit.errors import LabkitError

# (module that registers the subcommand(s)). Add one line per command module.
COMMAND_MODULES = [
    "labkit.cli.simulate",
    "labkit.cli.hil",
    "labkit.cli.survey",
    "labkit.cli.grade",
    "labkit.cli.tune",
    "labkit.cli.ports",
    "labkit.cli.step",
    "labkit.cli.run",
    "labkit.cli.diagnose",
    "labkit.cli.mystery",
    "labkit.cli.lessons",
    "labkit.cli.handout",
]


def build_parser() -> argparse.ArgumentParser:
    from labkit import __version__

    parser = argparse.ArgumentParser(
        prog="labkit",
        description="EMG30 DC-motor control lab: simulate, identify, tune, diagnose, run on hardware, grade.",
    )
    parser.add_argument("--version", action="version", version=f"labkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except LabkitError as exc:
        print(f"labkit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"labkit {args.command}: interrupted (motor commanded to 0 V)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
