"""``python -m labkit.cli``: the same as the ``labkit`` console script."""

import sys

from labkit.cli.app import main

sys.exit(main())
