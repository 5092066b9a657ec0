"""The student's working copy: created once, updated without overwriting the student's work."""

import datetime as dt
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from labkit.cli import main
from labkit.errors import DataFileError, ParameterError
from labkit.lessons import workcopy
from labkit.lessons.workcopy import MANIFEST, NOTES, sync

ROOT = Path(__file__).resolve().parents[1]
DAY = dt.date(2026, 12, 16)


def tree(d: Path) -> dict:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.fixture
def course(tmp_path):
    c = tmp_path / "notebooks"
    c.mkdir()
    for name, text in {"01-a.ipynb": "lesson a v1", "02-b.ipynb": "lesson b v1", "03-c.ipynb": "lesson c v1"}.items():
        (c / name).write_text(text)
    # outputs of running the lessons in the course folder itself are never handed out
    (c / "results.json").write_text("{}")
    (c / "runs").mkdir()
    (c / "runs" / "x.csv").write_text("t\n")
    (c / ".ipynb_checkpoints").mkdir()
    (c / ".ipynb_checkpoints" / "01-a-checkpoint.ipynb").write_text("old")
    return c


def test_first_run_creates_the_copy_and_leaves_the_course_alone(course, tmp_path):
    before = tree(course)
    r = sync(course, tmp_path / "work", today=DAY)
    work = tmp_path / "work"
    assert r.created and sorted(r.added) == ["01-a.ipynb", "02-b.ipynb", "03-c.ipynb"]
    assert {n: (work / n).read_text() for n in r.added} == {n: (course / n).read_text() for n in r.added}
    assert not (work / "results.json").exists() and not (work / "runs").exists()
    assert not (work / ".ipynb_checkpoints").exists()
    assert tree(course) == before
    doc = json.loads((work / MANIFEST).read_text())
    assert doc["files"]["02-b.ipynb"]["sha256"] == hashlib.sha256(b"lesson b v1").hexdigest()
    assert "working copy created" in r.message()
    again = sync(course, work, today=DAY)
    assert not again.changed and "up to date" in again.message()


def test_update_never_overwrites_the_students_work(course, tmp_path):
    work = tmp_path / "work"
    sync(course, work, today=DAY)
    (work / "01-a.ipynb").write_text("lesson a v1 + MY ANSWERS")        # the student's work
    (work / "results.json").write_text('{"mine": 1}')
    (work / "runs").mkdir()
    (work / "runs" / "step.csv").write_text("my data")
    (course / "01-a.ipynb").write_text("lesson a v2")                  # new course versions
    (course / "02-b.ipynb").write_text("lesson b v2")
    (course / "04-d.ipynb").write_text("lesson d v1")
    r = sync(course, work, today=DAY)
    assert (work / "01-a.ipynb").read_text() == "lesson a v1 + MY ANSWERS"
    new = work / "01-a (updated 2026-12-16).ipynb"
    assert new.read_text() == "lesson a v2"
    assert r.arrived == [("01-a.ipynb", new.name, "edited or ran")]   # not a notebook's JSON: bytes only
    assert r.updated == ["02-b.ipynb"] and (work / "02-b.ipynb").read_text() == "lesson b v2"
    assert r.added == ["04-d.ipynb"] and (work / "04-d.ipynb").read_text() == "lesson d v1"
    assert (work / "results.json").read_text() == '{"mine": 1}'
    assert (work / "runs" / "step.csv").read_text() == "my data"
    msg = r.message()
    assert new.name in msg and "stays as you left it" in msg and "unchanged" not in msg
    assert new.name in (work / NOTES).read_text()
    # running again offers nothing new, only a reminder; the student's file is still theirs
    r2 = sync(course, work, today=DAY)
    assert not r2.changed and r2.pending == [("01-a.ipynb", new.name)]
    assert sorted(p.name for p in work.glob("01-a*")) == ["01-a (updated 2026-12-16).ipynb", "01-a.ipynb"]
    # a third version the same day gets its own name; the earlier copy is kept
    (course / "01-a.ipynb").write_text("lesson a v3")
    r3 = sync(course, work, today=DAY)
    assert r3.arrived == [("01-a.ipynb", "01-a (updated 2026-12-16 2).ipynb", "edited or ran")]
    assert new.read_text() == "lesson a v2"
    assert (work / "01-a (updated 2026-12-16 2).ipynb").read_text() == "lesson a v3"
    assert (work / "01-a.ipynb").read_text() == "lesson a v1 + MY ANSWERS"


def test_a_student_who_edits_an_unchanged_lesson_keeps_it(course, tmp_path):
    work = tmp_path / "work"
    sync(course, work, today=DAY)
    (work / "03-c.ipynb").write_text("my version")
    r = sync(course, work, today=DAY)             # course unchanged
    assert not r.changed and (work / "03-c.ipynb").read_text() == "my version"


def notebook(*sources: str) -> str:
    """A lesson notebook's JSON, committed without outputs, with these code cells."""
    cells = [{"cell_type": "code", "execution_count": None, "id": f"c{k}", "metadata": {}, "outputs": [],
              "source": src.splitlines(keepends=True)} for k, src in enumerate(sources)]
    return json.dumps({"cells": cells, "metadata": {}, "nbformat": 4, "nbformat_minor": 5}, indent=1) + "\n"


def run_and_save(path: Path) -> None:
    """What running a lesson and saving it in JupyterLab does: outputs, execution counts, cell
    metadata and the widget state change; no cell's source does."""
    doc = json.loads(path.read_text())
    for k, c in enumerate(doc["cells"]):
        c["execution_count"] = k + 1
        c["outputs"] = [{"output_type": "stream", "name": "stdout", "text": ["ran\n"]}]
        c["metadata"]["execution"] = {"iopub.status.idle": "2026-12-16T10:00:00Z"}
    doc["metadata"]["widgets"] = {"application/vnd.jupyter.widget-state+json": {"state": {}}}
    path.write_text(json.dumps(doc))


def test_a_lesson_the_student_only_ran_is_updated_in_place_and_said_so(tmp_path):
    course, work = tmp_path / "notebooks", tmp_path / "work"
    course.mkdir()
    (course / "02-b.ipynb").write_text(notebook("x = ...   # your answer", "print(x)"))
    (course / "03-c.ipynb").write_text(notebook("y = ...", "print(y)"))
    sync(course, work, today=DAY)
    assert json.loads((work / MANIFEST).read_text())["files"]["02-b.ipynb"]["source_sha256"] == \
        workcopy.source_sha256(course / "02-b.ipynb")
    run_and_save(work / "02-b.ipynb")                                   # ran, saved, not edited
    run_and_save(work / "03-c.ipynb")
    mine = notebook("y = 42   # my answer", "print(y)")
    (work / "03-c.ipynb").write_text(mine)                              # edited
    for name in ("02-b.ipynb", "03-c.ipynb"):                           # new course versions
        (course / name).write_text(notebook("# a clearer hint", *[
            "".join(c["source"]) for c in json.loads((course / name).read_text())["cells"]]))
    r = sync(course, work, today=DAY)
    assert r.updated_run == ["02-b.ipynb"] and r.updated == []
    assert (work / "02-b.ipynb").read_text() == (course / "02-b.ipynb").read_text()   # in place
    assert not list(work.glob("02-b (updated*"))
    assert r.arrived == [("03-c.ipynb", "03-c (updated 2026-12-16).ipynb", "edited")]
    assert (work / "03-c.ipynb").read_text() == mine
    msg = r.message()
    assert "you had run them, not edited them" in msg and "02-b.ipynb" in msg
    assert "you edited '03-c.ipynb'" in msg and "edited or ran" not in msg
    # once updated, the lesson is handed out again: run it again, the next version comes in place too
    run_and_save(work / "02-b.ipynb")
    (course / "02-b.ipynb").write_text(notebook("# v3", "x = ...", "print(x)"))
    assert sync(course, work, today=DAY).updated_run == ["02-b.ipynb"]


def test_a_manifest_without_source_hashes_says_edited_or_ran(tmp_path):
    """A working copy made by an older labkit knows only the bytes handed out: it cannot tell."""
    course, work = tmp_path / "notebooks", tmp_path / "work"
    course.mkdir()
    (course / "02-b.ipynb").write_text(notebook("x = ..."))
    sync(course, work, today=DAY)
    doc = json.loads((work / MANIFEST).read_text())
    del doc["files"]["02-b.ipynb"]["source_sha256"]
    (work / MANIFEST).write_text(json.dumps(doc))
    run_and_save(work / "02-b.ipynb")
    (course / "02-b.ipynb").write_text(notebook("# v2", "x = ..."))
    r = sync(course, work, today=DAY)
    assert r.arrived == [("02-b.ipynb", "02-b (updated 2026-12-16).ipynb", "edited or ran")]
    assert "you edited or ran '02-b.ipynb'" in r.message()


def test_source_hash_ignores_outputs_and_metadata_only(tmp_path):
    p = tmp_path / "a.ipynb"
    p.write_text(notebook("x = 1", "print(x)"))
    before = workcopy.source_sha256(p)
    run_and_save(p)
    assert workcopy.source_sha256(p) == before
    doc = json.loads(p.read_text())
    doc["cells"][1]["source"] = ["print(x + 1)"]
    p.write_text(json.dumps(doc))
    assert workcopy.source_sha256(p) != before
    doc["cells"][1]["source"] = "print(x)"                     # a string source is the same cell
    p.write_text(json.dumps(doc))
    assert workcopy.source_sha256(p) == before
    doc["cells"][1]["cell_type"] = "markdown"
    p.write_text(json.dumps(doc))
    assert workcopy.source_sha256(p) != before
    p.write_text("{not json")
    assert workcopy.source_sha256(p) is None
    assert workcopy.source_sha256(tmp_path / "notes.txt") is None


def test_deleted_lessons_come_back_and_links_are_not_written_through(course, tmp_path):
    work = tmp_path / "work"
    sync(course, work, today=DAY)
    (work / "02-b.ipynb").unlink()
    target = tmp_path / "elsewhere.txt"
    target.write_text("not a lesson")
    (work / "03-c.ipynb").unlink()
    (work / "03-c.ipynb").symlink_to(target)
    (course / "03-c.ipynb").write_text("lesson c v2")
    r = sync(course, work, today=DAY)
    assert r.restored == ["02-b.ipynb"] and (work / "02-b.ipynb").read_text() == "lesson b v1"
    assert target.read_text() == "not a lesson" and (work / "03-c.ipynb").is_symlink()


def test_existing_folder_without_manifest_is_treated_as_the_students(course, tmp_path):
    work = tmp_path / "work"
    work.mkdir()
    (work / "01-a.ipynb").write_text("written before labkit managed this folder")
    (work / "02-b.ipynb").write_text("lesson b v1")
    r = sync(course, work, today=DAY)
    assert not r.created and r.added == ["03-c.ipynb"]
    assert (work / "01-a.ipynb").read_text() == "written before labkit managed this folder"
    assert (work / "01-a (updated 2026-12-16).ipynb").read_text() == "lesson a v1"


def test_mistakes_are_named(course, tmp_path):
    with pytest.raises(ParameterError, match="inside it"):
        sync(course, course / "work")
    with pytest.raises(ParameterError, match="does not exist"):
        sync(tmp_path / "nope", tmp_path / "work")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ParameterError, match="holds no lesson"):
        sync(tmp_path / "empty", tmp_path / "work")
    work = tmp_path / "work"
    sync(course, work)
    (work / MANIFEST).write_text("{not json")
    with pytest.raises(DataFileError, match="damaged"):
        sync(course, work)


def test_cli_update(course, tmp_path, capsys):
    work = tmp_path / "work"
    assert main(["lessons", "update", "--course", str(course), "--work", str(work)]) == 0
    assert "working copy created" in capsys.readouterr().out
    assert main(["lessons", "update", "--course", str(tmp_path / "missing"), "--work", str(work)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0]


def git(cwd, *args):
    return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@x", *args], cwd=cwd, check=True,
                          capture_output=True, text=True).stdout


def test_fresh_clone_work_in_a_lesson_pull_a_new_version(tmp_path):
    """Fresh clone -> working copy -> run and edit a lesson -> new version upstream -> pull + update."""
    upstream, clone = tmp_path / "upstream", tmp_path / "student"
    git(tmp_path, "clone", "-q", str(ROOT), str(upstream))
    git(tmp_path, "clone", "-q", str(upstream), str(clone))
    labkit = [sys.executable, "-m", "labkit.cli"]
    out = subprocess.run([*labkit, "lessons", "update"], cwd=clone, check=True, capture_output=True, text=True).stdout
    assert "working copy created" in out
    work = clone / "work"
    assert (work / "../data/mystery/mystery-1.csv").is_file()       # lesson 07's ../data still resolves
    # the student runs lesson 03 in the working copy: its run and results land there
    env = dict(os.environ, MPLBACKEND="Agg")
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--nbval-lax",
                          "work/03-step-test.ipynb"], cwd=clone, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stdout[-2000:]
    assert (work / "runs" / "step-03.csv").is_file() and (work / "results.json").is_file()
    # ... and does the exercise in their copy of lesson 03
    nb = json.loads((work / "03-step-test.ipynb").read_text())
    cell = next(c for c in nb["cells"] if "".join(c["source"]).startswith("K = ..."))
    cell["source"] = "".join(cell["source"]).replace("K = ...", "K = 1.234   # my answer", 1)
    (work / "03-step-test.ipynb").write_text(json.dumps(nb, indent=1))
    mine = (work / "03-step-test.ipynb").read_text()
    run_and_save(work / "04-imc-tuning.ipynb")           # lesson 04 run and saved, not edited
    assert git(clone, "status", "--porcelain") == ""
    # the course publishes a new version of 03 and 04, and a new lesson
    for name, extra in (("03-step-test.ipynb", "a clearer hint"), ("04-imc-tuning.ipynb", "a fixed typo")):
        doc = json.loads((upstream / "notebooks" / name).read_text())
        doc["cells"].append({"cell_type": "markdown", "metadata": {}, "source": extra})
        (upstream / "notebooks" / name).write_text(json.dumps(doc, indent=1) + "\n")
    (upstream / "notebooks" / "09-extra.ipynb").write_text((upstream / "notebooks" / "01-modelling.ipynb").read_text())
    git(upstream, "add", "-A")
    git(upstream, "commit", "-qm", "new lesson versions")
    git(clone, "pull", "-q", "--ff-only")
    out = subprocess.run([*labkit, "lessons", "update"], cwd=clone, check=True, capture_output=True, text=True).stdout
    assert git(clone, "status", "--porcelain") == ""
    assert (work / "03-step-test.ipynb").read_text() == mine                  # the student's work is intact
    new = [p.name for p in work.glob("03-step-test (updated *).ipynb")]
    assert len(new) == 1 and (work / new[0]).read_text() == (clone / "notebooks" / "03-step-test.ipynb").read_text()
    assert new[0] in out
    assert (work / "04-imc-tuning.ipynb").read_text() == (clone / "notebooks" / "04-imc-tuning.ipynb").read_text()
    assert not list(work.glob("04-imc-tuning (updated *).ipynb")) and "you had run them" in out
    assert (work / "09-extra.ipynb").is_file()
    assert (work / "runs" / "step-03.csv").is_file() and (work / "results.json").is_file()


def test_module_is_documented():
    assert "next to" in workcopy.__doc__
