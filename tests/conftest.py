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
# order), so no long one is left running alone at the end; the order inside a file is kept. The
# browser groups go first: they mostly wait on the page, so the other workers fill the cores.
LONGEST_FIRST = ("browser", "notebooks", "test_grading.py", "test_hub_e2e.py", "test_diagnose.py")

# The browser tests (tests/browser) run in BROWSER_GROUPS groups at once, a Chromium page each and
# one JupyterLab for all (tests/browser/conftest.py). The lessons are dealt out heaviest first to
# the lightest group, by their measured share of the browser part's time (one run, a busy machine);
# a lesson not listed (a new one) counts as heavy as the heaviest, the other browser tests as 10.
BROWSER_GROUPS = int(os.environ.get("LABKIT_BROWSER_GROUPS", "2"))
BROWSER_WEIGHTS = {"01-modelling": 74, "07-model-vs-measurement": 54, "04-imc-tuning": 54, "05-windup": 51,
                   "03-step-test": 46, "06-hardware-run": 30, "00-getting-started": 27, "08-instructor": 27,
                   "02-inertia": 25}


# `make check` (the edit loop, lint and fast unit tests in a minute) leaves out the tests marked slow
# here: whole files that search, simulate the Arduino, run a hub or a subprocess pytest, the tests on
# the simulated Arduino ([hil] and the hil marker), and these single tests (each several seconds).
SLOW_FILES = {"test_diagnose.py", "test_cli_diagnose.py", "test_hub_e2e.py", "test_hil_harness.py", "test_refsim.py",
              "test_discovery_corpus.py", "test_sensors.py", "test_canonical.py", "test_lesson_outputs.py",
              "test_serial_driver.py", "test_cli_hardware.py"}
SLOW_TESTS = ("test_grading.py::test_submission_from_executed_lesson_notebooks_grades_all_pass",
              "test_workcopy.py::test_fresh_clone_work_in_a_lesson_pull_a_new_version",
              "test_attacks.py::test_attack_diagnose_edge", "test_device_interface.py::test_a_slow_live_plot",
              "test_device_interface.py::test_open_kit_uses_the_simulated_arduino",
              "test_cli_instructor.py::test_console_script_runs", "test_cli_tune.py::test_console_script",
              "test_device_interface.py::test_sim_and_board_agree",
              "test_handout.py::test_a_student_running_the_instructor_commands_gets_nothing")


def _slow(item) -> bool:
    name = item.nodeid.split("/")[-1]
    return (item.path.name in SLOW_FILES or "[hil" in item.nodeid or item.get_closest_marker("hil") is not None
            or name.startswith(SLOW_TESTS))


def _browser_groups(items) -> dict:
    """Item -> browser group name, the lessons balanced by weight over BROWSER_GROUPS groups."""
    browser = [it for it in items if "browser" in it.path.parts]
    heaviest = max(BROWSER_WEIGHTS.values())

    def weight(it) -> float:
        lesson = it.callspec.params.get("name", "") if hasattr(it, "callspec") else ""
        return BROWSER_WEIGHTS.get(lesson.removesuffix(".ipynb"), heaviest) if lesson else 10

    load = [0.0] * max(1, BROWSER_GROUPS)
    groups = {}
    for it in sorted(browser, key=weight, reverse=True):
        k = load.index(min(load))
        load[k] += weight(it)
        groups[it.nodeid] = f"browser-{k}"
    return groups


def _group(item, browser: dict) -> str | None:
    if item.nodeid in browser:
        return browser[item.nodeid]
    if item.path.suffix == ".ipynb":
        return "notebooks"
    return None if item.path.name in SPREAD_ONE_BY_ONE else str(item.path)


def _rank(item) -> int:
    name = "notebooks" if item.path.suffix == ".ipynb" else "browser" if "browser" in item.path.parts \
        else item.path.name
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def pytest_collection_modifyitems(config, items):
    items.sort(key=_rank)   # stable: the order inside each file is kept
    browser = _browser_groups(items)
    for item in items:
        group = _group(item, browser)
        if group is not None:
            item.add_marker(pytest.mark.xdist_group(group))
        if _slow(item):
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def clean_registry():
    """User effects (``@torque_effect``, ``@voltage_effect``) registered by a test are removed after it."""
    from labkit.motor.effects import REGISTRY

    before = set(REGISTRY)
    yield
    for name in set(REGISTRY) - before:
        del REGISTRY[name]
