"""A lesson cell that shows an error without raising fails the tests (tests/lesson_outputs.py).

The rule on (kind, text) outputs, and the nbval hook on a planted notebook: lesson 08's old
survey cell (the chart already written, so `labkit survey` printed "error: ... pass --force" on
stderr and returned 2 while the cell "passed").
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from labkit.cli import command, main
from labkit.errors import CommandFailed
from lesson_outputs import problems

ROOT = Path(__file__).resolve().parents[1]
SURVEY = ROOT / "data" / "survey" / "example-survey.csv"


def test_error_text_is_found_wherever_it_is_shown():
    assert problems("x.ipynb", [("stdout", "all fine\n✓ J = 1 is right")]) == []
    assert problems("x.ipynb", [("stderr", "labkit survey: error: chart exists; pass --force\n")]) == \
        ["stderr: labkit survey: error: chart exists; pass --force"]
    assert problems("x.ipynb", [("stdout", "Traceback (most recent call last):\n  x")])[0].startswith("error text")
    assert problems("x.ipynb", [("html", "<td>could not grade: error: bad</td>")])[0].startswith("error text")
    assert problems("x.ipynb", [("text", "Error displaying widget: model not found")])
    assert problems("x.ipynb", [("error", "CommandFailed: `labkit survey a.csv` exited with code 2")])
    # any stderr line is an error to the student (a pink block): a warning too, unless expected
    assert problems("x.ipynb", [("stderr", "/x.py:3: UserWarning: careful\n")]) == \
        ["stderr: /x.py:3: UserWarning: careful"]
    # "output error" is a method, not an error; "error:" is one
    assert problems("x.ipynb", [("stdout", "output-error fit: J = 1")]) == []


def test_a_lesson_expects_its_own_stderr_lines_explicitly():
    saved = "labkit survey: chart saved to 'runs/instructor/x/example-survey-distribution.png'"
    assert problems("08-instructor.ipynb", [("stderr", saved + "\n")]) == []
    assert problems("07-model-vs-measurement.ipynb", [("stderr", saved + "\n")]) == [f"stderr: {saved}"]
    # an expected line does not excuse another one in the same output
    got = problems("08-instructor.ipynb", [("stderr", f"{saved}\nlabkit survey: error: boom\n")])
    assert got == ["stderr: labkit survey: error: boom"]


def test_a_printed_line_longer_than_the_page_is_reported():
    from labkit.lessons.printing import WIDTH

    assert problems("x.ipynb", [("stdout", "word " * (WIDTH // 5))]) == []
    long = "word " * (WIDTH // 5 + 2)
    assert problems("x.ipynb", [("stdout", long)])[0].startswith(f"a printed line of {len(long.rstrip())}")


def test_command_raises_when_labkit_exits_with_another_code(tmp_path, capsys):
    out = tmp_path / "figs"
    out.mkdir()
    assert command(["survey", str(SURVEY), "--out", str(out)]) is None
    with pytest.raises(CommandFailed) as err:
        command(["survey", str(SURVEY), "--out", str(out)])         # the chart is there now
    assert err.value.code == 2 and "exited with code 2" in str(err.value)
    assert err.value._render_traceback_() == [f"CommandFailed: {err.value}"]   # IPython: no traceback
    err_text = capsys.readouterr().err
    assert "labkit survey: error: survey chart" in err_text and "already exists" in err_text
    assert main(["survey", str(SURVEY), "--out", str(out)]) == 2     # main() itself still returns the code


def _planted(tmp_path: Path, *sources: str) -> Path:
    nb = tmp_path / "planted.ipynb"
    cells = [{"cell_type": "code", "execution_count": None, "id": f"c{k}", "metadata": {}, "outputs": [],
              "source": src} for k, src in enumerate(sources)]
    nb.write_text(json.dumps({"cells": cells, "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))
    return nb


def test_nbval_fails_a_planted_cell_that_shows_an_error_without_raising(tmp_path):
    """The bug of issue 18: lesson 08's survey cell printed an error, returned 2, and nbval passed it."""
    old_cell_08 = (f"from labkit.cli import main as labkit\n"
                   f"labkit(['survey', {str(SURVEY)!r}, '--out', 'figs'])\n"
                   f"exit_code = labkit(['survey', {str(SURVEY)!r}, '--out', 'figs', '--json'])")
    nb = _planted(tmp_path, "print('a clean cell')", old_cell_08)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "tests"), MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "lesson_outputs",
                          "--nbval-lax", str(nb)], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 1, run.stdout[-3000:]
    assert "1 failed, 1 passed" in run.stdout, run.stdout[-3000:]
    assert "the cell shows error text" in run.stdout
    assert "stderr: labkit survey: error: survey chart" in run.stdout and "pass --force" in run.stdout
