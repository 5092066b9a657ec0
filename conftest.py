"""pytest hooks for every run in this folder (tests/ and the nbval run of notebooks/).

A notebook cell that shows error text without raising (``labkit CMD: error: ...`` on stderr, a
printed traceback) fails its nbval test: the rule and the hook are in ``tests/lesson_outputs.py``.
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "tests"))

from lesson_outputs import pytest_runtest_call  # noqa: E402,F401  (the hook, registered by this conftest)
