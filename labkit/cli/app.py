"""The ``labkit`` command line.

Each subcommand lives in its own module, which provides ``register(subparsers)``
adding an ``argparse`` parser whose ``func(args) -> int`` does the work.
Expected mistakes (a :class:`~labkit.errors.LabkitError`) print one line to
stderr and exit with code 2; no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import warnings

from labkit.errors import CommandFailed, LabkitError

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
    "labkit.cli.axis",
    "labkit.cli.diagnose",
    "labkit.cli.mystery",
    "labkit.cli.lessons",
    "labkit.cli.handout",
]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (and exit 2), like labkit's own."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    from labkit import __version__

    parser = _Parser(
        prog="labkit",
        description="EMG30 DC-motor control lab: simulate, identify, tune, diagnose, run on hardware, grade.",
    )
    parser.add_argument("--version", action="version", version=f"labkit {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _one_line_warnings(command: str):
    """Print warnings as one ``labkit COMMAND: warning: ...`` line each; returns the previous
    ``warnings.showwarning`` (restored when the command ends: a notebook's own warnings stay its own)."""
    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        print(f"labkit {command}: warning: {text}", file=sys.stderr)

    previous, warnings.showwarning = warnings.showwarning, show
    return previous


def main(argv: list[str] | None = None) -> int:
    """Run one ``labkit`` command; returns the exit code (0 done, 2 a mistake, 130 interrupted).

    A command module may set ``args.on_interrupt`` (what an interrupt leaves behind: the file
    kept, the motor at 0 V) as it goes; Ctrl-C prints it on one line.
    """
    import signal

    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        try:  # the console script ignored Ctrl-C while Python started; from here it is ours
            signal.signal(signal.SIGINT, signal.default_int_handler)
        except ValueError:  # not the main thread
            pass
    args = None
    showwarning = warnings.showwarning
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # a usage error (one line, see _Parser), --help or --version
            return exc.code if isinstance(exc.code, int) else 2
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        showwarning = _one_line_warnings(args.command)
        return int(args.func(args) or 0)
    except LabkitError as exc:
        print(f"labkit {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        cmd = f"labkit {args.command}" if args is not None and getattr(args, "command", None) else "labkit"
        kept = getattr(args, "on_interrupt", None) or "nothing was written; existing files are unchanged"
        print(f"{cmd}: interrupted; {kept}.", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (`labkit grade ... | head`): the files are written
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")   # no second error when Python flushes stdout at exit
        print(f"labkit {getattr(args, 'command', '')}: error: stdout was closed before everything was printed "
              "(a pipe into head?); any file written is complete.", file=sys.stderr)
        return 2
    except OSError as exc:  # a file system problem the checks could not foresee (permissions, disk full)
        where = f" ({exc.filename!r})" if getattr(exc, "filename", None) else ""
        print(f"labkit {getattr(args, 'command', '')}: error: {exc.strerror or exc}{where}; the file being "
              "written was not replaced (every output is written to a temporary file first).", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"labkit {getattr(args, 'command', '')}: error: out of memory; use a smaller input or "
              "shorter run.", file=sys.stderr)
        return 2
    finally:
        warnings.showwarning = showwarning


def command(argv) -> None:
    """Run one ``labkit`` command from Python (a notebook cell) as from a terminal.

    ``command(["survey", "answers.csv", "--out", "figs"])`` is ``labkit survey answers.csv --out figs``:
    the same output and files. Unlike :func:`main`, which returns the exit code, a command that
    fails (any exit code but 0) raises :class:`~labkit.errors.CommandFailed` after its one-line
    message, so the cell stops with an error instead of carrying on as if it had worked.
    """
    argv = [str(a) for a in argv]
    code = main(argv)
    if code != 0:
        raise CommandFailed(argv, code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
