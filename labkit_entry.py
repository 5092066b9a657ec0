"""The ``labkit`` console script: Ctrl-C safe from the first instant.

Importing labkit (numpy, numba, ...) takes about half a second; a Ctrl-C in that time
would print a ``KeyboardInterrupt`` traceback. This module, outside the ``labkit``
package so that it imports nothing heavy, first turns Ctrl-C into one line and exit 130,
then hands over to :func:`labkit.cli.app.main` (which restores the normal Ctrl-C handling).
"""

import signal
import sys


def _interrupted_while_starting(signum, frame):
    sys.stderr.write("labkit: interrupted while starting; nothing was done.\n")
    sys.stderr.flush()
    raise SystemExit(130)


def main() -> int:
    signal.signal(signal.SIGINT, _interrupted_while_starting)
    from labkit.cli.app import main as run

    return run()


if __name__ == "__main__":
    sys.exit(main())
