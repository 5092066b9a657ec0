"""``labkit survey`` and ``labkit grade`` as an instructor runs them (exit codes, files, JSON)."""

import csv
import json
import shutil
import subprocess
import sys

import pytest

from labkit.instructor import classroom
from labkit.cli import main

SMALL = "A,B\n5,1\n4,\n4,x\n5,2\n"


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_survey_prints_table_3_and_saves_the_chart(tmp_path, capsys):
    f = tmp_path / "class.csv"
    f.write_text(SMALL)
    code, out, err = run_cli(capsys, "survey", str(f), "--out", str(tmp_path / "figs"))
    assert code == 0
    assert "4 respondents, 2 questions, 1 answer(s) left out" in out
    assert "tie for the most frequent answer (question 1: 4, 5; question 2: 1, 2)" in out
    assert "row 4, 'B': 'x' is not a number" in err
    assert (tmp_path / "figs" / "class-distribution.png").stat().st_size > 1000


def test_survey_json_is_one_object_on_stdout(tmp_path, capsys):
    f = tmp_path / "class.csv"
    f.write_text(SMALL)
    code, out, err = run_cli(capsys, "survey", str(f), "--out", str(tmp_path), "--json")
    assert code == 0
    doc = json.loads(out)  # stdout holds exactly one JSON document
    assert doc == {"questions": [
        {"question": "A", "n": 4, "median": 4.5, "mean": 4.5, "mode": 4, "min": 4, "max": 5},
        {"question": "B", "n": 2, "median": 1.5, "mean": 1.5, "mode": 1, "min": 1, "max": 2}]}
    assert "'x' is not a number" in err


@pytest.mark.parametrize("content, words", [(None, "no survey file"), ("", "no header row"),
                                            ("A,A\n1,2\n", "appears twice")])
def test_survey_bad_files_exit_2_with_one_line(tmp_path, capsys, content, words):
    f = tmp_path / "s.csv"
    if content is not None:
        f.write_text(content)
    code, out, err = run_cli(capsys, "survey", str(f), "--out", str(tmp_path))
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labkit survey: error: ") and words in lines[0]


@pytest.fixture(scope="module")
def small_class(tmp_path_factory):
    """A class of three made-up students: one correct, one wrong K, one malformed results file."""
    root = tmp_path_factory.mktemp("class")
    subs, keys = root / "submissions", root / "keys"
    ok = classroom.do_lessons(subs / "s01", "s01", seed=3, keys_dir=keys, diagnose=False).folder
    shutil.copytree(ok, subs / "s02")
    classroom.set_value(subs / "s02", "03-step-test", "K", 99.0)
    shutil.copytree(ok, subs / "s03")
    classroom.malform(subs / "s03")
    return subs, keys


def test_grade_writes_the_table_and_the_summary_chart(small_class, tmp_path, capsys):
    subs, keys = small_class
    out = tmp_path / "out" / "grades.csv"
    code, text, err = run_cli(capsys, "grade", str(subs), "--out", str(out), "--key", str(keys))
    assert code == 0, err
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert [r["folder"] for r in rows] == ["s01", "s02", "s03"]
    # the item columns, less the optional exercise the simulated class leaves out (skipped, not graded)
    n = len(rows[0]) - 4 - sum(v.startswith("skip: not attempted") for v in rows[0].values())
    assert rows[0]["score"] == f"{n}/{n}"
    assert rows[1]["03-step-test.K"].startswith("fail: K 99 (rad/s)/V but")
    assert "not valid JSON" in rows[2]["problems"]
    assert "03-step-test.K" in text and "graded 3 submission(s)" in text
    assert (tmp_path / "out" / "grades-summary.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("args, words", [(["/nonexistent/x"], "does not exist"),
                                         (["{subs}", "--key", "/nonexistent/k"], "answer-key folder"),
                                         (["{subs}", "--lessons", "03-step_test"], "unknown lesson"),
                                         (["{subs}", "--jobs", "0"], "jobs must be")])
def test_grade_bad_folders_exit_2(small_class, tmp_path, capsys, args, words):
    subs, _ = small_class
    argv = ["grade", *[a.format(subs=subs) for a in args], "--out", str(tmp_path / "g.csv")]
    code, out, err = run_cli(capsys, *argv)
    assert code == 2 and words in err and err.count("\n") == 1


def test_console_script_runs(tmp_path):
    f = tmp_path / "s.csv"
    f.write_text(SMALL)
    r = subprocess.run([sys.executable, "-m", "labkit.cli", "survey", str(f), "--json", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and json.loads(r.stdout)["questions"][0]["n"] == 4


def test_grade_selected_lessons_in_two_processes(small_class, tmp_path, capsys):
    subs, keys = small_class
    out = tmp_path / "g.csv"
    code, text, err = run_cli(capsys, "grade", str(subs), "--out", str(out), "--lessons", "03-step-test,02-inertia",
                              "--jobs", "2", "--summary", str(tmp_path / "s.png"))
    assert code == 0, err
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert list(rows[0])[4:] == ["02-inertia.J_load", "02-inertia.J_estimated", "02-inertia.J_motor",
                                 "03-step-test.K", "03-step-test.tau"]
    assert [r["score"] for r in rows] == ["5/5", "4/5", "0/5"]
    assert (tmp_path / "s.png").exists()
