"""The grader isolates students: one hostile or broken submission is one row, never the class's end.

Also the explicit lesson registry (no import cycle between grading and grading_lessons), the
per-student time limit, the progress callback and the spreadsheet-safe grades.csv.
"""

import ast
import csv
import os
import shutil
from pathlib import Path

import pytest

from labkit.instructor import classroom, grading, grading_lessons

HERE = Path(__file__).resolve().parent.parent / "labkit" / "instructor"
#: items graded without answer keys: all but lesson 07's two effect items (skipped)
#: graded without keys: every item but the two effect items of 07 (skipped without keys) and those of the
#: optional exercises the simulated class does not do (skipped as not attempted)
N_NO_KEYS = len(grading.all_items()) - 2 - sum(len(les.items) for les in grading.LESSONS.values() if les.optional)


@pytest.fixture(scope="module")
def klass(tmp_path_factory):
    root = tmp_path_factory.mktemp("iso")
    classroom.do_lessons(root / "subs" / "a", "ana", seed=21, keys_dir=root / "keys", diagnose=False)
    return root


@pytest.fixture
def subs(klass, tmp_path):
    shutil.copytree(klass / "subs", tmp_path / "subs", symlinks=True)
    shutil.copytree(tmp_path / "subs" / "a", tmp_path / "subs" / "b")
    return tmp_path / "subs"


def test_grading_lessons_never_imports_the_grader():
    """The registry is explicit: grading_lessons imports grading_core only; grading imports both."""
    def imported(path):
        tree = ast.parse(path.read_text())
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                names.add(node.module)
                names.update(f"{node.module}.{a.name}" for a in node.names)
            elif isinstance(node, ast.Import):
                names.update(a.name for a in node.names)
        return names

    lessons = imported(HERE / "grading_lessons.py")
    core = imported(HERE / "grading_core.py")
    assert not any(n.startswith("labkit.instructor.grading") and not n.startswith("labkit.instructor.grading_core")
                   for n in lessons)
    assert not any(n.startswith("labkit.instructor") for n in core)
    assert "def __getattr__" not in (HERE / "grading.py").read_text()
    assert grading.LESSONS is grading_lessons.LESSONS and grading.TOLERANCES is grading_lessons.TOLERANCES
    assert list(grading.LESSONS) == sorted(grading.LESSONS)
    assert set(grading.TOLERANCES) >= {f"{n}.{i}" for n, les in grading.LESSONS.items() for i in les.items
                                       if not n.startswith("07") or i.startswith("rmse")}


def test_any_exception_in_one_submission_is_its_row(subs, monkeypatch):
    real = grading.Grader._grade_folder

    def explode(self, folder, root):
        if folder.name == "b":
            raise RecursionError("maximum recursion depth exceeded")
        return real(self, folder, root)

    monkeypatch.setattr(grading.Grader, "_grade_folder", explode)
    g = grading.Grader().grade_class(subs)
    a, b = g.students
    assert a.passed == a.graded == N_NO_KEYS  # no keys: the two effect items are skipped
    assert b.problems == ["could not grade: RecursionError: maximum recursion depth exceeded"]
    assert b.passed == 0 and all(o.reason == "could not grade (see problems)" for o in b.outcomes.values())


def test_time_limit_per_student(subs):
    g = grading.Grader(time_limit=0.001).grade_class(subs)
    assert [s.problems for s in g.students] == [["could not grade: took longer than the 0.001 s limit per "
                                                 "submission (a huge or hostile file?)"]] * 2
    ok = grading.Grader(time_limit=60).grade_class(subs)
    assert all(s.passed == N_NO_KEYS for s in ok.students)
    with pytest.raises(grading.ParameterError, match="time_limit"):
        grading.Grader(time_limit=-1)


def test_progress_is_called_once_per_submission_in_order(subs):
    calls = []
    grading.Grader().grade_class(subs, progress=lambda done, total, label: calls.append((done, total, label)))
    assert calls == [(1, 2, "a"), (2, 2, "b")]


def test_progress_with_workers(subs):
    calls = []
    grading.Grader().grade_class(subs, jobs=2, progress=lambda *a: calls.append(a))
    assert [c[:2] for c in calls] == [(1, 2), (2, 2)] and sorted(c[2] for c in calls) == ["a", "b"]


def test_linked_student_folder_outside_the_class_is_refused(subs, tmp_path):
    outside = tmp_path / "elsewhere"
    shutil.move(subs / "b", outside)
    (subs / "b").symlink_to(outside, target_is_directory=True)
    g = grading.Grader().grade_class(subs)
    b = g.students[1]
    assert b.passed == 0 and "leads outside the submissions folder" in b.problems[0]
    # linked to another student's folder inside the class: that work would be graded twice, once under
    # the wrong name; the link is its own row, not graded, and the real folder is graded (issue 20)
    (subs / "b").unlink()
    shutil.move(outside, subs / "real-b")
    (subs / "b").symlink_to(subs / "real-b", target_is_directory=True)
    rows = {s.folder: s for s in grading.Grader().grade_class(subs).students}
    assert sorted(rows) == ["a", "b", "real-b"]
    assert rows["a"].passed == N_NO_KEYS and rows["real-b"].passed == N_NO_KEYS and rows["b"].passed == 0
    assert "is a link to student 'real-b''s folder" in rows["b"].problems[0]


def test_a_data_file_hard_linked_to_a_file_outside_is_not_graded(subs, tmp_path):
    """Its bytes are someone else's (another student's run, a key): the lesson fails in b's row, saying so."""
    import json

    doc = json.loads((subs / "b" / "results.json").read_text())
    rel = doc["lessons"]["03-step-test"]["data_files"][0]["path"]
    theirs = tmp_path / "theirs.csv"
    os.link(subs / "b" / rel, theirs)            # the same inode now has a name outside b's folder
    rows = {s.folder: s for s in grading.Grader().grade_class(subs).students}
    cells = [o.reason for k, o in rows["b"].outcomes.items() if k.startswith("03-step-test")]
    assert cells and all("is a hard link" in c for c in cells), cells
    assert rows["a"].passed == N_NO_KEYS
    theirs.unlink()                               # the only name left is b's own: graded again
    assert grading.Grader().grade_class(subs).students[1].passed == N_NO_KEYS


def test_fifo_results_does_not_hang(subs):
    (subs / "b" / "results.json").unlink()
    os.mkfifo(subs / "b" / "results.json")
    g = grading.Grader().grade_class(subs)
    assert "is a FIFO (named pipe), not a regular file" in g.students[1].problems[0]


def test_grades_csv_is_spreadsheet_safe_and_atomic(subs, tmp_path):
    classroom.set_value(subs / "b", "03-step-test", "K", 1.0)
    g = grading.Grader().grade_class(subs)
    g.students[1].student_id = '=HYPERLINK("http://x/?"&A1,"click")'
    out = tmp_path / "g.csv"
    out.write_text("old")
    with pytest.raises(grading.ParameterError, match="already exists; pass --force"):
        g.to_csv(out, force=False)
    assert out.read_text() == "old"
    g.to_csv(out)
    rows = list(csv.DictReader(out.open(newline="")))
    assert rows[1]["student_id"] == "'=HYPERLINK(\"http://x/?\"&A1,\"click\")"
    assert rows[0]["student_id"] == "ana"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []
