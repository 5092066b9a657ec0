import os
import sys

import pytest

# tests import helpers (e.g. reference.py) from this folder
sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("MPLBACKEND", "Agg")
# One OpenBLAS thread per process (set here, before numpy is imported; inherited by the xdist workers,
# the notebook kernels and every subprocess). The fits' Jacobians are thin (thousands x a few): their
# SVDs gain nothing from threads, and on a busy 2-core machine the threads' waiting made one
# `diagnose` call 1.7x slower (4.7 s -> 2.7 s wall, 1.25 s -> 0.72 s CPU, the same RMSE to the last digit).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


# `make test` runs this suite (but for the Makefile's ALONE) on pytest-xdist workers, --dist loadgroup (Makefile,
# pyproject.toml for why). A group runs whole, in order, on one worker, so: each test file is one
# group (a module-scoped fixture is computed once; a notebook's cells share one kernel); every
# notebook is in the same group (they all write notebooks/results.json and notebooks/runs/); the
# diagnosis tests, independent searches that take most of the time, are spread one by one.
SPREAD_ONE_BY_ONE = {"test_diagnose.py"}
# The longest groups start first (with --no-loadscope-reorder the workers take the groups in this
# order), so no long one is left running alone at the end; the order inside a file is kept.
LONGEST_FIRST = ("notebooks", "test_grading.py", "test_hub_e2e.py", "test_diagnose.py")


def _group(item) -> str | None:
    if item.path.suffix == ".ipynb":
        return "notebooks"
    return None if item.path.name in SPREAD_ONE_BY_ONE else str(item.path)


def _rank(item) -> int:
    name = "notebooks" if item.path.suffix == ".ipynb" else item.path.name
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def pytest_collection_modifyitems(config, items):
    items.sort(key=_rank)   # stable: the order inside each file is kept
    for item in items:
        group = _group(item)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
