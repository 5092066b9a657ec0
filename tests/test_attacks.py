"""The attack suite (issue 10): hostile inputs a careless or malicious student, or a hurried
instructor, can give every ``labkit`` command.

Each case runs the command in-process (``labkit.cli.main``) in a fresh workspace and asserts

* the exit status (2 for a mistake; 0 where the documented answer is to go on, e.g. the grader
  reporting a hostile submission in its own row);
* for exit 2, exactly one stderr line ``labkit <command>: error: ...`` holding the expected words;
  never a traceback;
* that no file changed except the named outputs (every file of the workspace, links and FIFOs
  included, hashed before and after);
* that nothing under the ``outside/`` folder, ``/etc/passwd`` or ``/dev/zero`` was opened
  (an audit hook records every ``open``);
* no hang (a 60 s alarm per case);
* for ``grade``: ``grades.csv`` is written, no cell is a live spreadsheet formula, the honest
  student ``a`` keeps a full score and the hostile student's row holds the expected reason.

The workspace (``ws``): ``subs/a`` (honest), ``subs/b`` (the one a case breaks), ``keys/``,
``outside/`` (a secret, and a complete valid submission ``outside/stolen`` that would pass),
``step.csv`` (a valid step test), ``old.csv`` / ``old.key.json`` / ``grades.csv`` (existing
outputs that must survive a refusal).
"""

from __future__ import annotations

import csv
import fnmatch
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest

from labkit.cli import main
from labkit.instructor import classroom, results

#: Lessons 02, 03 and 07 read every kind of data file (load JSON, step CSV, mystery file + key);
#: the others are left out to keep the suite quick (they use the same checked reader).
GRADE = ["grade", "subs", "--key", "keys", "--out", "out/grades.csv", "--quiet",
         "--lessons", "02-inertia,03-step-test,07-model-vs-measurement"]
GRADE_OUT = ("out/grades.csv", "out/grades-summary.png")
FORMULA = ("=", "+", "-", "@", "\t", "\r")
MB = 1024 * 1024


# ------------------------------------------------------------------ workspace
@pytest.fixture(scope="module")
def template(tmp_path_factory):
    root = tmp_path_factory.mktemp("attack-template")
    classroom.do_lessons(root / "subs" / "a", "ana", seed=11, keys_dir=root / "keys", diagnose=False)
    classroom.do_lessons(root / "subs" / "b", "bob", seed=12, keys_dir=root / "keys", diagnose=False)
    (root / "outside").mkdir()
    (root / "outside" / "secret.txt").write_text("not for students\n")
    shutil.copytree(root / "subs" / "b", root / "outside" / "stolen")
    shutil.copy(root / "subs" / "a" / "runs" / "step-03.csv", root / "step.csv")
    (root / "old.csv").write_text("old measurement\n")
    (root / "old.key.json").write_text('{"old": "key"}\n')
    (root / "grades.csv").write_text("old grades\n")
    # issue 20: the students' spaces (class handout/collect), a class list, a course and its working copy
    for sid, src in (("s01", "a"), ("s02", "b")):
        shutil.copytree(root / "subs" / src, root / "home" / sid / "work")
    (root / "class.csv").write_text("student_id\ns01\ns02\n")
    (root / "one.csv").write_text("student_id\ns02\n")
    (root / "course" / "sub").mkdir(parents=True)
    for name in ("01-a.ipynb", "sub/02-b.ipynb"):
        (root / "course" / name).write_text(f"{name} v1")
    from labkit.lessons.workcopy import sync

    sync(root / "course", root / "work")
    for name in ("01-a.ipynb", "sub/02-b.ipynb"):     # new versions, and the student's own changes
        (root / "course" / name).write_text(f"{name} v2")
        (root / "work" / name).write_text(f"{name} v1 + my answers")
    return root


@pytest.fixture
def ws(template, tmp_path, monkeypatch):
    w = tmp_path / "ws"
    shutil.copytree(template, w, symlinks=True)
    monkeypatch.chdir(w)
    return w


def tree(root: Path) -> dict[str, str]:
    """Every entry under root (not following links): file -> sha256, link -> target, fifo -> 'fifo'."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in filenames + [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]:
            p = os.path.join(dirpath, name)
            rel = os.path.relpath(p, root)
            st = os.lstat(p)
            if stat.S_ISLNK(st.st_mode):
                out[rel] = "link:" + os.readlink(p)
            elif stat.S_ISREG(st.st_mode):
                h = hashlib.sha256()
                with open(p, "rb") as f:
                    for chunk in iter(lambda: f.read(1 << 20), b""):
                        h.update(chunk)
                out[rel] = h.hexdigest()
            else:
                out[rel] = f"special:{stat.S_IFMT(st.st_mode)}"
    return out


# ------------------------------------------------------------------ watching opens
_WATCH: dict = {"on": False, "bad": [], "roots": ()}


def _audit(event, args):
    if not _WATCH["on"] or event != "open" or not args or not isinstance(args[0], (str, bytes, os.PathLike)):
        return
    try:
        real = os.path.realpath(os.fsdecode(args[0]))
    except (TypeError, ValueError):
        return
    if real in ("/etc/passwd", "/dev/zero") or any(real.startswith(r) for r in _WATCH["roots"]):
        _WATCH["bad"].append(real)


sys.addaudithook(_audit)


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang("the command did not finish within 60 s")


# ------------------------------------------------------------------ helpers for the cases
def edit_results(folder: Path, fn) -> None:
    p = folder / "results.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))


def replace_results(folder: Path, text: str | bytes) -> None:
    p = folder / "results.json"
    p.unlink()
    p.write_bytes(text if isinstance(text, bytes) else text.encode())


def set_data_path(folder: Path, lesson: str, index: int, rel: str, sha: str | None = None) -> None:
    def fn(doc):
        doc["lessons"][lesson]["data_files"][index]["path"] = rel
        if sha is not None:
            doc["lessons"][lesson]["data_files"][index]["sha256"] = sha
    edit_results(folder, fn)


def swap_data(folder: Path, rel: str, make: Callable[[Path], None], rehash: bool = True) -> None:
    """Replace the data file ``rel`` by what ``make(path)`` creates (a link, FIFO, ...)."""
    p = folder / rel
    p.unlink()
    make(p)
    if rehash and p.is_file() and os.path.realpath(p) != "/dev/zero":
        digest = results.sha256_file(p)

        def fn(doc):
            for les in doc["lessons"].values():
                for f in les.get("data_files", []):
                    if f["path"] == rel:
                        f["sha256"] = digest
        edit_results(folder, fn)


def sid(value) -> Callable:
    return lambda w: edit_results(w / "subs" / "b", lambda d: d.__setitem__("student_id", value))


def sparse(path: Path, size: int) -> None:
    with open(path, "wb") as f:
        f.truncate(size)


@dataclass
class Case:
    id: str
    argv: list[str]
    setup: Callable[[Path], None] | None = None
    code: int = 2
    words: str = ""
    outputs: tuple[str, ...] = ()
    row_b: str = ""          # grade: words in the hostile student's row
    b_graded: bool = False   # grade: the hostile student is still graded normally
    extra: Callable | None = None
    marks: tuple = field(default_factory=tuple)


def G(id, setup, row_b, *, b_graded=False, argv=None, code=0, words="", extra=None):
    """A hostile submission: grading goes on, b's row says why, a keeps a full score."""
    return Case(id, argv or GRADE, setup, code, words, GRADE_OUT, row_b, b_graded, extra)


B = Path("subs") / "b"


def _b(w):
    return w / B


# ------------------------------------------------------------------ 1. the grader: hostile submissions
SUBMISSION_CASES = [
    G("results-is-a-folder", lambda w: ((_b(w) / "results.json").unlink(), (_b(w) / "results.json").mkdir()),
      "is a folder"),
    G("results-nested-200000-brackets", lambda w: replace_results(_b(w), "[" * 200_000), "nests 200000 levels"),
    G("results-nested-200000-braces", lambda w: replace_results(_b(w), '{"a":' * 200_000), "levels deep"),
    G("results-5000-digit-number", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]["values"]
      .__setitem__("K", "NUM")) or replace_results(_b(w), (_b(w) / "results.json").read_text()
                                                   .replace('"NUM"', "9" * 5000)), "5000-character number"),
    G("results-5000-digit-float", lambda w: replace_results(_b(w), '{"schema": "labkit-results/1", "lessons": '
                                                                   '{"x": 0.' + "1" * 5000 + "}}"),
      "5002-character number"),
    G("results-huge-exponent-is-inf", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]["values"]
      .__setitem__("K", "INF")) or replace_results(_b(w), (_b(w) / "results.json").read_text()
                                                   .replace('"INF"', "1e99999")), "is not a finite number",
      b_graded=True),
    G("results-link-to-dev-zero", lambda w: ((_b(w) / "results.json").unlink(),
                                             (_b(w) / "results.json").symlink_to("/dev/zero")), "leads outside"),
    G("results-fifo", lambda w: ((_b(w) / "results.json").unlink(), os.mkfifo(_b(w) / "results.json")),
      "FIFO"),
    G("results-link-outside-valid", lambda w: ((_b(w) / "results.json").unlink(),
      (_b(w) / "results.json").symlink_to(w / "outside" / "stolen" / "results.json")), "leads outside"),
    G("results-link-to-etc-passwd", lambda w: ((_b(w) / "results.json").unlink(),
                                               (_b(w) / "results.json").symlink_to("/etc/passwd")), "leads outside"),
    G("results-link-to-other-student", lambda w: ((_b(w) / "results.json").unlink(),
      (_b(w) / "results.json").symlink_to(w / "subs" / "a" / "results.json")), "leads outside"),
    G("results-dangling-link", lambda w: ((_b(w) / "results.json").unlink(),
                                          (_b(w) / "results.json").symlink_to(w / "nowhere.json")), "leads outside"),
    G("student-folder-link-outside", lambda w: (shutil.rmtree(_b(w)), _b(w).symlink_to(w / "outside" / "stolen")),
      "leads outside"),
    G("student-folder-link-to-root", lambda w: (shutil.rmtree(_b(w)), _b(w).symlink_to("/")), "leads outside"),
    G("results-over-5-MB", lambda w: replace_results(_b(w), (_b(w) / "results.json").read_text()
                                                     + " " * (5 * MB + 10)), "over the 5 MB limit"),
    G("results-sparse-100-MB", lambda w: ((_b(w) / "results.json").unlink(), sparse(_b(w) / "results.json", 100 * MB)),
      "over the 5 MB limit"),
    G("results-binary", lambda w: replace_results(_b(w), bytes(range(256)) * 10), "not UTF-8"),
    G("results-empty", lambda w: replace_results(_b(w), ""), "not valid JSON"),
    G("results-null", lambda w: replace_results(_b(w), "null"), "holds a JSON NoneType"),
    G("results-a-list", lambda w: replace_results(_b(w), "[1, 2]"), "holds a JSON list"),
    G("results-cut-short", lambda w: classroom.malform(_b(w)), "not valid JSON"),
    G("results-missing", lambda w: (_b(w) / "results.json").unlink(), "no results file"),
    G("schema-5000-digit-version", lambda w: edit_results(_b(w), lambda d: d.__setitem__(
        "schema", "labkit-results/" + "9" * 5000)), "not a labkit results file"),
    G("schema-future", lambda w: classroom.future_schema(_b(w)), "unknown schema version"),
    G("lessons-a-list", lambda w: edit_results(_b(w), lambda d: d.__setitem__("lessons", [])), "no 'lessons'"),
    G("values-not-a-dict", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"].__setitem__(
        "values", [1])), "has no 'values' object", b_graded=True),
    G("data-files-not-a-list", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"].__setitem__(
        "data_files", "runs/step-03.csv")), "malformed 'data_files'", b_graded=True),
    G("data-file-path-a-number", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]
      ["data_files"][0].__setitem__("path", 7)), "malformed 'data_files'", b_graded=True),
    G("values-nan-literal", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]["values"]
      .__setitem__("K", float("nan"))), "K = nan is not a finite number", b_graded=True),
    G("values-infinity-literal", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]["values"]
      .__setitem__("tau", float("inf"))), "tau = inf is not a finite number", b_graded=True),
    G("values-text", lambda w: edit_results(_b(w), lambda d: d["lessons"]["03-step-test"]["values"]
      .__setitem__("K", "=1+1")), "K = '=1+1' is not a finite number", b_graded=True),
    G("effect-params-deep-but-legal", lambda w: edit_results(_b(w), lambda d: d["lessons"]
      ["07-model-vs-measurement"]["values"].__setitem__("effect_params", {"u_dead": [[[[1]]]]})),
      "missing or not a number", b_graded=True),
    G("params-before-10000-entries", lambda w: edit_results(_b(w), lambda d: d["lessons"]
      ["07-model-vs-measurement"]["values"].__setitem__("params_before", {f"p{k}": k for k in range(10_000)})),
      "fail:", b_graded=True),
    G("unknown-lessons-10000", lambda w: edit_results(_b(w), lambda d: d["lessons"].update(
        {f"zz-{k}": {"values": {}} for k in range(10_000)})), "unknown lesson(s)", b_graded=True),
    G("data-file-link-outside-rehashed", lambda w: swap_data(_b(w), "runs/step-03.csv",
      lambda p: p.symlink_to(w / "outside" / "stolen" / "runs" / "step-03.csv")), "outside the submission",
      b_graded=True),
    G("data-file-link-to-key", lambda w: swap_data(_b(w), "runs/mystery-07.csv",
      lambda p: p.symlink_to(w / "keys" / "bob.key.json")), "outside the submission", b_graded=True),
    G("data-file-link-to-dev-zero", lambda w: swap_data(_b(w), "runs/step-03.csv",
      lambda p: p.symlink_to("/dev/zero")), "outside the submission", b_graded=True),
    G("data-file-fifo", lambda w: swap_data(_b(w), "runs/step-03.csv", os.mkfifo), "FIFO", b_graded=True),
    G("data-file-folder", lambda w: swap_data(_b(w), "runs/step-03.csv", os.mkdir), "is a folder",
      b_graded=True),
    G("data-file-sparse-60-MB", lambda w: swap_data(_b(w), "runs/step-03.csv",
      lambda p: sparse(p, 60 * MB), rehash=False), "over the 50 MB limit", b_graded=True),
    G("data-file-dotdot", lambda w: set_data_path(_b(w), "03-step-test", 0, "../../outside/stolen/runs/step-03.csv"),
      "outside the submission folder", b_graded=True),
    G("data-file-absolute-etc-passwd", lambda w: set_data_path(_b(w), "03-step-test", 0, "/etc/passwd"),
      "outside the submission folder", b_graded=True),
    G("data-file-nul-in-path", lambda w: set_data_path(_b(w), "03-step-test", 0, "runs/step\x00.csv"),
      "not a valid path", b_graded=True),
    G("data-file-binary-rehashed", lambda w: swap_data(_b(w), "runs/step-03.csv",
      lambda p: p.write_bytes(bytes(range(256)) * 40)), "cannot recompute", b_graded=True),
    G("data-file-formula-cells", lambda w: swap_data(_b(w), "runs/step-03.csv",
      lambda p: p.write_text("t,u,omega\n" + "=1+1,@A1,-2+3\n" * 20)), "cannot recompute", b_graded=True),
    G("load-json-deep", lambda w: swap_data(_b(w), "runs/load.json", lambda p: p.write_text("[" * 100_000)),
      "levels deep", b_graded=True),
    G("load-json-5000-digits", lambda w: swap_data(_b(w), "runs/load.json",
      lambda p: p.write_text('{"parts": ' + "1" * 5000 + "}")), "5000-character number", b_graded=True),
    G("mystery-file-not-handed-out", lambda w: swap_data(_b(w), "runs/mystery-07.csv",
      lambda p: shutil.copy(w / "subs" / "a" / "runs" / "step-03.csv", p)), "matches none of", b_graded=True),
    G("sid-hyperlink-formula", sid('=HYPERLINK("http://x/?"&A1,"click")'), "", b_graded=True),
    G("sid-plus-cmd", sid("+cmd|' /C calc'!A0"), "", b_graded=True),
    G("sid-at-sum", sid("@SUM(1+1)*cmd|' /C calc'!A0"), "", b_graded=True),
    G("sid-minus-formula", sid("-2+3+cmd|' /C calc'!A0"), "", b_graded=True),
    G("sid-tab", sid("\t=1+1"), "", b_graded=True),
    G("sid-carriage-return", sid("\r=1+1"), "", b_graded=True),
    G("sid-a-number", sid(12345), "student_id 12345"),
    G("sid-10000-chars", sid("x" * 10_000), "student_id of 10000 characters"),
    G("sid-duplicate", sid("ana"), "also in", b_graded=True),
    G("folder-name-formula", lambda w: _b(w).rename(w / "subs" / "=1+2"), "", b_graded=False,
      extra=lambda w, rows: rows[0]["folder"] == "'=1+2"),
    G("empty-student-folder", lambda w: (shutil.rmtree(_b(w)), _b(w).mkdir()), "no results file"),
    G("fifo-beside-the-folders", lambda w: os.mkfifo(w / "subs" / "pipe"), "", b_graded=True),
    G("file-beside-the-folders", lambda w: (w / "subs" / "notes.txt").write_text("x"), "", b_graded=True),
    G("time-limit-exceeded", None, "took longer than the 0.001 s limit",
      argv=[*GRADE, "--time-limit", "0.001"],
      extra=lambda w, rows: all("could not grade" in r["problems"] for r in rows)),
]

# ------------------------------------------------------------------ 2. the grader: the answer-key folder
KEY_CASES = [
    Case("key-fifo", GRADE, lambda w: os.mkfifo(w / "keys" / "pipe.key.json"), words="FIFO"),
    Case("key-link-dev-zero", GRADE, lambda w: (w / "keys" / "z.key.json").symlink_to("/dev/zero"),
         words="leads outside"),
    Case("key-link-outside", GRADE, lambda w: (w / "keys" / "s.json").symlink_to(w / "outside" / "secret.txt"),
         words="leads outside"),
    Case("key-deep", GRADE, lambda w: (w / "keys" / "d.key.json").write_text("[" * 100_000), words="levels deep"),
    Case("key-5000-digits", GRADE, lambda w: (w / "keys" / "n.key.json").write_text("[" + "7" * 5000 + "]"),
         words="5000-character number"),
    Case("key-over-5-MB", GRADE, lambda w: sparse(w / "keys" / "big.key.json", 6 * MB), words="over the 5 MB"),
    Case("key-binary", GRADE, lambda w: (w / "keys" / "b.key.json").write_bytes(b"\xff\xfe\x00"), words="not UTF-8"),
    Case("key-invalid-json", GRADE, lambda w: (w / "keys" / "i.key.json").write_text("{"), words="not valid JSON"),
    Case("key-no-sha", GRADE, lambda w: (w / "keys" / "x.key.json").write_text(
        '{"schema": "labkit-mystery-key/1", "effect": "none"}'), words="has no 'sha256'"),
    Case("key-folder-missing", [*GRADE[:2], "--key", "nokeys", *GRADE[4:]], words="does not exist"),
    Case("key-folder-is-a-file", [*GRADE[:2], "--key", "old.csv", *GRADE[4:]], words="does not exist"),
    Case("key-folder-empty", [*GRADE[:2], "--key", "emptykeys", *GRADE[4:]], lambda w: (w / "emptykeys").mkdir(),
         words="no answer keys"),
    Case("key-folder-only-a-link-outside", [*GRADE[:2], "--key", "lk", *GRADE[4:]],
         lambda w: ((w / "lk").mkdir(), (w / "lk" / "in").symlink_to(w / "keys", target_is_directory=True)),
         words="no answer keys"),
]

# ------------------------------------------------------------------ 3. the grader: options and outputs
GRADE_ARG_CASES = [
    Case("out-over-a-results-json", [*GRADE[:4], "--out", "subs/a/results.json", "--force"], words="inside the "
         "submissions folder"),
    Case("out-new-file-in-submissions", [*GRADE[:4], "--out", "subs/a/grades.csv"], words="inside the submissions"),
    Case("out-in-submissions-root", [*GRADE[:4], "--out", "subs/grades.csv"], words="inside the submissions"),
    Case("out-link-into-submissions", [*GRADE[:4], "--out", "g.csv", "--force"],
         lambda w: Path("g.csv").symlink_to(w / "subs" / "a" / "results.json"), words="inside the submissions"),
    Case("out-in-keys", [*GRADE[:4], "--out", "keys/grades.csv"], words="inside the answer-key folder"),
    Case("summary-in-submissions", [*GRADE, "--summary", "subs/a/x.png"], words="inside the submissions"),
    Case("summary-same-as-out", [*GRADE, "--summary", "out/grades.csv"], words="same file as --out"),
    Case("out-exists", [*GRADE[:4], "--out", "grades.csv"], words="'grades.csv' already exists; pass --force"),
    Case("out-is-a-folder", [*GRADE[:4], "--out", "subs/../keys"], words="inside the answer-key"),
    Case("out-is-a-folder-elsewhere", [*GRADE[:4], "--out", "outside"], words="is a folder"),
    Case("out-exists-force", [*GRADE[:4], "--out", "grades.csv", "--force", *GRADE[6:]], code=0,
         outputs=("grades.csv", "grades-summary.png"), b_graded=True),
    Case("out-new-folder-created", [*GRADE[:4], "--out", "new/deeper/g.csv", *GRADE[6:]], code=0,
         outputs=("new/deeper/g.csv", "new/deeper/g-summary.png"), b_graded=True),
    *[Case(f"jobs-{v}", [*GRADE, "--jobs", v], words="--jobs") for v in ("0", "-1", "1000", "abc", "1.5")],
    *[Case(f"time-limit-{v}", [*GRADE, "--time-limit", v], words="--time-limit") for v in ("nan", "0", "-1", "inf")],
    Case("lessons-unknown", [*GRADE, "--lessons", "03-step_test"], words="unknown lesson"),
    Case("submissions-missing", ["grade", "nosuch", "--out", "x.csv"], words="does not exist"),
    Case("submissions-a-file", ["grade", "old.csv", "--out", "x.csv"], words="not a folder"),
    Case("submissions-a-fifo", ["grade", "pipe", "--out", "x.csv"], lambda w: os.mkfifo(w / "pipe"),
         words="not a folder"),
    Case("submissions-empty", ["grade", "e", "--out", "x.csv"], lambda w: (w / "e").mkdir(),
         words="no submission folders"),
    Case("submissions-is-one-submission", ["grade", "subs/a", "--out", "x.csv"], words="holds a results.json"),
]

# ------------------------------------------------------------------ 4. simulate
SIM = ["simulate", "--out", "new.csv"]
SIMULATE_CASES = [
    *[Case(f"simulate-duration-{v}", [*SIM, "--duration", v], words="--duration")
      for v in ("nan", "inf", "-inf", "-1", "0", "1e9", "601", "abc", "")],
    *[Case(f"simulate-sample-time-{v}", [*SIM, "--sample-time", v], words="--sample-time")
      for v in ("0", "-0.01", "1e-9", "nan", "inf", "2", "x")],
    Case("simulate-too-many-samples", [*SIM, "--duration", "600", "--sample-time", "0.0001"], words="samples"),
    *[Case(f"simulate-from-{v}", [*SIM, "--from", v], words="--from") for v in ("1000", "-13", "nan", "inf")],
    *[Case(f"simulate-to-{v}", [*SIM, "--to", v], words="--to") for v in ("1e9", "12.5", "-inf")],
    *[Case(f"simulate-at-{v}", [*SIM, "--at", v], words="--at") for v in ("100", "3", "-1", "nan", "inf")],
    Case("simulate-out-exists", ["simulate", "--out", "old.csv"], words="'old.csv' already exists; pass --force"),
    Case("simulate-out-exists-force", ["simulate", "--out", "old.csv", "--force"], code=0, outputs=("old.csv",)),
    Case("simulate-out-is-a-folder", ["simulate", "--out", "subs"], words="is a folder"),
    Case("simulate-out-missing-folder", ["simulate", "--out", "nodir/x.csv"], words="'nodir' for the --out file"),
    Case("simulate-out-link", ["simulate", "--out", "l.csv"], lambda w: Path("l.csv").symlink_to(w / "old.csv"),
         words="already exists"),
    Case("simulate-out-dangling-link", ["simulate", "--out", "l.csv"],
         lambda w: Path("l.csv").symlink_to(w / "outside" / "new.csv"), words="already exists"),
    Case("simulate-out-fifo", ["simulate", "--out", "p.csv"], lambda w: os.mkfifo("p.csv"), words="already exists"),
    Case("simulate-unknown-option", [*SIM, "--bogus"], words="unrecognized arguments"),
]

# ------------------------------------------------------------------ 5. step and run (simulated motor)
STEP = ["step", "--port", "sim", "--out", "runs/new.csv"]
STEP_CASES = [
    *[Case(f"step-duration-{v}", [*STEP, "--duration", v], words="--duration") for v in ("nan", "0", "-3", "1e9")],
    *[Case(f"step-at-{v}", [*STEP, "--at", v], words="--at") for v in ("5", "3", "-1", "nan")],
    *[Case(f"step-from-{v}", [*STEP, "--from", v], words="--from") for v in ("13", "1000", "nan")],
    *[Case(f"step-to-{v}", [*STEP, "--to", v], words="--to") for v in ("-100", "inf")],
    *[Case(f"step-sample-time-{v}", [*STEP, "--sample-time", v], words="sample") for v in ("0.0015", "0", "2", "nan")],
    *[Case(f"step-watchdog-{v}", [*STEP, "--watchdog", v], words="--watchdog") for v in ("0", "100", "nan")],
    Case("step-out-exists", ["step", "--port", "sim", "--out", "old.csv"], words="already exists; pass --force"),
    Case("step-out-folder", ["step", "--port", "sim", "--out", "subs"], words="is a folder"),
    Case("step-out-missing-folder", ["step", "--port", "sim", "--out", "nodir/x.csv"], words="does not exist"),
    Case("step-port-missing", ["step", "--port", "/dev/nonexistent-labkit", "--out", "x.csv"], words="/dev/"),
    Case("step-out-exists-force", ["step", "--port", "sim", "--out", "old.csv", "--force", "--duration", "1.5"],
         code=0, outputs=("old.csv",)),
]
RUN = ["run", "--port", "sim", "--out", "runs/new.csv", "--kc", "0.5", "--ti", "0.15", "--setpoint", "10"]
RUN_CASES = [
    *[Case(f"run-kc-{v}", [*RUN, "--kc", v], words="kc") for v in ("0", "-1", "nan", "1e9")],
    *[Case(f"run-ti-{v}", [*RUN, "--ti", v], words="ti") for v in ("-1", "nan", "1e9")],
    *[Case(f"run-setpoint-{v}", [*RUN, "--setpoint", v], words="setpoint") for v in ("1e6", "nan", "-100")],
    Case("run-duration-0", [*RUN, "--duration", "0"], words="--duration"),
    Case("run-duration-1e9", [*RUN, "--duration", "1e9"], words="--duration"),
    Case("run-anti-windup-bogus", [*RUN, "--anti-windup", "bogus"], words="anti_windup"),
    Case("run-tt-0", [*RUN, "--tt", "0"], words="tt"),
    Case("run-out-exists", [*RUN, "--out", "old.csv"], words="already exists"),
]

# ------------------------------------------------------------------ 6. mystery
MY = ["mystery", "--out", "m.csv", "--samples", "400"]
MYSTERY_CASES = [
    Case("mystery-csv-exists", ["mystery", "--out", "old.csv"], words="'old.csv' already exists"),
    Case("mystery-key-exists", ["mystery", "--out", "n.csv", "--key-out", "old.key.json"],
         words="'old.key.json' already exists"),
    Case("mystery-default-key-exists", ["mystery", "--out", "old2.csv"],
         lambda w: Path("old2.key.json").write_text("{}"), words="answer key 'old2.key.json' already exists"),
    Case("mystery-key-over-csv", [*MY, "--key-out", "m.csv"], words="cannot be written over"),
    Case("mystery-force-replaces-both", ["mystery", "--out", "old.csv", "--key-out", "old.key.json", "--samples",
                                         "400", "--force"], code=0, outputs=("old.csv", "old.key.json")),
    *[Case(f"mystery-samples-{v}", [*MY[:3], "--samples", v], words="--samples")
      for v in ("10", "1000000000", "-5", "abc")],
    *[Case(f"mystery-seed-{v}", [*MY, "--seed", v], words="--seed") for v in ("-1", "99999999999999")],
    *[Case(f"mystery-sample-time-{v}", [*MY, "--sample-time", v], words="--sample-time")
      for v in ("0", "1", "nan", "inf")],
    Case("mystery-effect-bogus", [*MY, "--effect", "bogus"], words="--effect 'bogus'"),
    Case("mystery-out-folder", ["mystery", "--out", "subs"], words="is a folder"),
    Case("mystery-out-missing-folder", ["mystery", "--out", "nodir/m.csv"], words="does not exist"),
]

# ------------------------------------------------------------------ 7. survey and tune (files people give)
BAD_FILES = {
    "missing": None,
    "folder": lambda w, p: p.mkdir(),
    "fifo": lambda w, p: os.mkfifo(p),
    "link-dev-zero": lambda w, p: p.symlink_to("/dev/zero"),
    "sparse-60-MB": lambda w, p: sparse(p, 60 * MB),
    "binary": lambda w, p: p.write_bytes(bytes(range(256)) * 8),
    "empty": lambda w, p: p.write_text(""),
}
SURVEY_CASES = [
    *[Case(f"survey-file-{k}", ["survey", "in.csv", "--out", "figs"],
           (lambda w, f=f: f(w, w / "in.csv")) if f else None, words="") for k, f in BAD_FILES.items()],
    Case("survey-chart-exists", ["survey", "s.csv", "--out", "."],
         lambda w: (Path("s.csv").write_text("A\n5\n4\n"), Path("s-distribution.png").write_bytes(b"old")),
         words="'s-distribution.png' already exists; pass --force"),
    Case("survey-chart-exists-force", ["survey", "s.csv", "--out", ".", "--force"],
         lambda w: (Path("s.csv").write_text("A\n5\n4\n"), Path("s-distribution.png").write_bytes(b"old")),
         code=0, outputs=("s-distribution.png",)),
    Case("survey-out-is-a-file", ["survey", "s.csv", "--out", "old.csv"],
         lambda w: Path("s.csv").write_text("A\n5\n4\n"), words="old.csv"),
    Case("survey-formula-questions", ["survey", "s.csv", "--out", "figs", "--json"],
         lambda w: Path("s.csv").write_text("=1+1,@SUM(A1)\n5,4\n4,3\n"), code=0,
         outputs=("figs/s-distribution.png",)),
]
TUNE_CASES = [
    *[Case(f"tune-file-{k}", ["tune", "in.csv"], (lambda w, f=f: f(w, w / "in.csv")) if f else None, words="in.csv")
      for k, f in BAD_FILES.items()],
    Case("tune-bad-columns", ["tune", "in.csv"], lambda w: Path("in.csv").write_text("a,b\n" + "1,2\n" * 20),
         words="in.csv"),
    Case("tune-semicolons", ["tune", "in.csv"], lambda w: Path("in.csv").write_text("t;u;omega\n" + "1;2;3\n" * 20),
         words="semicolons"),
    *[Case(f"tune-tau-cl-{v}", ["tune", "step.csv", "--tau-cl", v], words="--tau-cl")
      for v in ("nan", "0", "-1", "1e9", "inf")],
    Case("tune-method-bogus", ["tune", "step.csv", "--method", "x"], words="invalid choice"),
]

# ------------------------------------------------------------------ 8. hil, ports, the top level
OTHER_CASES = [
    Case("hil-truth-log-exists", ["hil", "--truth-log", "old.csv"], words="already exists; pass --force"),
    Case("hil-truth-log-missing-folder", ["hil", "--truth-log", "nodir/t.csv"], words="does not exist"),
    Case("hil-fault-at-nan", ["hil", "--fault-at", "nan"], words="--fault-at"),
    Case("hil-link-over-a-file", ["hil", "--link", "old.csv"], words="exists and is not a link"),
    Case("hil-bad-driver", ["hil", "--driver", "x"], words="invalid choice"),
    Case("ports-extra-argument", ["ports", "x"], words="unrecognized arguments"),
    Case("unknown-command", ["explode"], words="invalid choice"),
]

# ------------------------------------------------------------------ 9. diagnose (files and arguments)
DIAGNOSE_FILE_CASES = [
    *[Case(f"diagnose-file-{k}", ["diagnose", "in.csv"], (lambda w, f=f: f(w, w / "in.csv")) if f else None,
           words="in.csv") for k, f in BAD_FILES.items() if k not in ("fifo", "link-dev-zero", "sparse-60-MB")],
    Case("diagnose-bad-columns", ["diagnose", "in.csv"], lambda w: Path("in.csv").write_text("a,b\n" + "1,2\n" * 20),
         words="in.csv"),
    Case("diagnose-with-bogus", ["diagnose", "step.csv", "--with", "bogus"], words="--with 'bogus'"),
    Case("diagnose-candidates-bogus", ["diagnose", "step.csv", "--candidates", "x,y"], words="unknown effect"),
]
#: diagnose on runs it cannot use (issue 10 part 5): a FIFO, /dev/zero and a file over the size
#: limit are refused without reading; no excitation; constant speed.


def _constant_speed(w):
    Path("in.csv").write_text("# sample_time: 0.01\nt,u,omega\n" + "".join(f"{k / 100:.2f},6,5\n" for k in range(300)))


def _no_excitation(w):
    Path("in.csv").write_text("# sample_time: 0.01\nt,u,omega\n"
                              + "".join(f"{k / 100:.2f},0,{(k % 7) / 3:.3f}\n" for k in range(300)))


DIAGNOSE_EDGE_CASES = [
    Case("diagnose-file-fifo", ["diagnose", "in.csv"], lambda w: os.mkfifo(w / "in.csv"), words="FIFO"),
    Case("diagnose-file-link-dev-zero", ["diagnose", "in.csv"], lambda w: (w / "in.csv").symlink_to("/dev/zero"),
         words="not a regular file"),
    Case("diagnose-file-sparse-60-MB", ["diagnose", "in.csv"], lambda w: sparse(w / "in.csv", 60 * MB),
         words="limit"),
    Case("diagnose-constant-speed", ["diagnose", "in.csv"], _constant_speed, words="in.csv"),
    Case("diagnose-no-excitation", ["diagnose", "in.csv"], _no_excitation, words="excitation"),
]

# ------------------------------------------------------------------ 10. issue 20, one case per class
# (the full attack, ~1,000 cases generated from these classes, is scripts/attack.py, outside make test)
def chardev(p: Path) -> None:
    os.mknod(p, 0o666 | stat.S_IFCHR, os.makedev(1, 3))    # a /dev/null of the workspace's own (root)


def _header(line: str, src: str = "step.csv", dst: str = "in.csv"):
    """``src`` with the metadata ``line`` added (or its data rows passed through ``rows``)."""
    def make(w):
        lines = Path(src).read_text().splitlines()
        k = next(j for j, ln in enumerate(lines) if not ln.startswith("#"))
        Path(dst).write_text("\n".join(lines[:k] + [line] + lines[k:]) + "\n")
    return make


def _rows(fn, src: str = "step.csv", dst: str = "in.csv"):
    """``src`` with its data rows passed through ``fn`` (its last '# status: complete' line kept)."""
    def make(w):
        lines = Path(src).read_text().splitlines()
        k = next(j for j, ln in enumerate(lines) if not ln.startswith("#"))
        body = [ln for ln in lines[k + 1:] if ln and not ln.startswith("#")]
        Path(dst).write_text("\n".join(lines[:k + 1] + fn(body) + ["# status: complete"]) + "\n")
    return make


def _long_extra_cell(w):
    """3,000 rows at 1 ms (the one-pass reader's size), each with one cell more than the header: pandas
    would take the first cell as an index and shift every column."""
    Path("in.csv").write_text("t,u,omega\n" + "".join(f"0,{k / 1000:.3f},2.0,{k % 7 / 10}\n" for k in range(3000)))


def _jump(body):
    return body[:20] + [f"{float(ln.split(',')[0]) + 1e9!r}," + ln.split(",", 1)[1] for ln in body[20:]]


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root (CI runs as root)")
H = ["class", "handout", "class.csv", "--out", "home", "--keys", "ik"]
C = ["class", "collect", "--from", "home", "--out", "coll", "--class", "class.csv"]
L = ["lessons", "update", "--course", "course", "--work", "work"]
ROSTER = Path("ik") / "handout.json"


def _roster(text: str):
    return lambda w: (Path("ik").mkdir(), ROSTER.write_text(text))


ISSUE20_CASES = [
    # B. outputs: a FIFO or device is never replaced, even with --force; a dangling link neither
    Case("simulate-out-fifo-force", ["simulate", "--out", "p.csv", "--force"], lambda w: os.mkfifo("p.csv"),
         words="is a FIFO (named pipe), not a regular file; labkit never replaces one, even with --force"),
    Case("simulate-out-chardev-force", ["simulate", "--out", "d.csv", "--force"], lambda w: chardev(w / "d.csv"),
         words="is a device", marks=(needs_root,)),
    Case("step-out-chardev-force", [*STEP[:3], "--out", "d.csv", "--force"], lambda w: chardev(w / "d.csv"),
         words="is a device", marks=(needs_root,)),
    Case("grade-out-fifo-force", [*GRADE[:4], "--out", "p.csv", "--force"], lambda w: os.mkfifo("p.csv"),
         words="FIFO"),
    Case("mystery-out-fifo-force", ["mystery", "--out", "p.csv", "--force"], lambda w: os.mkfifo("p.csv"),
         words="FIFO"),
    Case("simulate-out-dangling-link-force", ["simulate", "--out", "l.csv", "--force"],
         lambda w: Path("l.csv").symlink_to(w / "outside" / "new.csv"), words="a symbolic link to nothing"),
    Case("diagnose-out-dangling-link", ["diagnose", "step.csv", "--separate", "deadzone,stiction", "--out", "l.csv"],
         lambda w: Path("l.csv").symlink_to(w / "outside" / "new.csv"), words="already exists"),
    Case("simulate-out-named-link-force", ["simulate", "--out", "l.csv", "--force", "--duration", "2"],
         lambda w: Path("l.csv").symlink_to(w / "old.csv"), code=0, outputs=("old.csv",)),
    Case("mystery-default-key-a-planted-link", ["mystery", "--out", "n.csv", "--force", "--samples", "400"],
         lambda w: Path("n.key.json").symlink_to(w / "outside" / "secret.txt"),
         words="labkit does not write through a link it did not get from you"),
    Case("mystery-outside-default-key-a-planted-link", ["mystery", "--outside", "--out", "n.csv", "--force",
                                                         "--samples", "400"],
         lambda w: Path("n.key.json").symlink_to(w / "outside" / "secret.txt"),
         words="labkit does not write through a link it did not get from you"),
    Case("mystery-position-default-key-a-planted-link", ["mystery", "--experiment", "position", "--out", "n.csv",
                                                          "--force"],
         lambda w: Path("n.key.json").symlink_to(w / "outside" / "secret.txt"),
         words="labkit does not write through a link it did not get from you"),
    Case("hil-link-over-a-link", ["hil", "--link", "l"], lambda w: Path("l").symlink_to("/dev/null"),
         words="already exists (a link to '/dev/null'); pass --force"),
    Case("hil-link-folder-missing", ["hil", "--link", "nodir/uno"], words="the folder 'nodir' does not exist"),
    # A. files given to read: limits up front, with the limit in the message
    Case("class-list-a-fifo", H[:2] + ["pipe"] + H[3:], lambda w: os.mkfifo("pipe"), words="FIFO"),
    Case("class-list-6000-students", H, lambda w: Path("class.csv").write_text(
        "student_id\n" + "".join(f"s{k}\n" for k in range(6000))), words="more than 5,000 students (the limit)"),
    Case("class-list-a-200-kB-cell", H, lambda w: Path("class.csv").write_text("student_id\n" + "x" * 200_000 + "\n"),
         words="longer than 131,072 characters (the limit)"),
    Case("survey-20000-questions", ["survey", "s.csv", "--out", "figs"], lambda w: Path("s.csv").write_text(
        ",".join(f"q{k}" for k in range(20_000)) + "\n"), words="over the limit of 200"),
    Case("survey-12-MB", ["survey", "s.csv", "--out", "figs"], lambda w: sparse(w / "s.csv", 12 * MB),
         words="over the 10 MB limit"),
    Case("survey-a-200-kB-question", ["survey", "s.csv", "--out", "figs"],
         lambda w: Path("s.csv").write_text("q" * 200_000 + "\n1\n"), words="(the limit)"),
    Case("survey-no-respondents", ["survey", "s.csv", "--out", "figs"], lambda w: Path("s.csv").write_text("[[[[\n"),
         words="no respondent rows"),
    Case("tune-a-45-MB-line", ["tune", "in.csv"], lambda w: Path("in.csv").write_bytes(b"x" * (3 * MB)),
         words="characters long"),
    Case("tune-motor-json-deep", ["tune", "step.csv", "--motor", "m.json"],
         lambda w: Path("m.json").write_text("[" * 100_000), words="levels deep"),
    Case("simulate-motor-json-ra-1e300", ["simulate", "--motor", "m.json", "--out", "n.csv"],
         lambda w: Path("m.json").write_text('{"Ra": 1e300}'), words="accepted: 0.001 to 1000 ohm"),
    Case("mystery-motor-json-text", ["mystery", "--motor", "m.json", "--out", "n.csv"],
         lambda w: Path("m.json").write_text('{"Ra": "7"}'), words="must be a number, got str"),
    # D. values checked against physics; labkit's own header keys never trusted
    Case("tune-counts-per-rev-1e12", ["tune", "in.csv"], _header("# counts_per_rev: 1e12"),
         words="accepted: 1 to 1e+07 counts/rev"),
    Case("tune-ra-1e300", ["tune", "in.csv"], _header("# Ra: 1e300"), words="accepted: 0.001 to 1000 ohm"),
    Case("tune-v-supply-1e300", ["tune", "in.csv"], _header("# v_supply: 1e300"), words="accepted: 0.1 to 100 V"),
    Case("tune-time-jumps-1e9-s", ["tune", "in.csv"], _rows(_jump), words="t jumps by 1e+09 s"),
    Case("tune-axis-linear-without-force", ["tune", "in.csv"], _header("# axis: linear"),
         words="'# axis: linear' says this is a linear axis"),
    Case("tune-extra-leading-cell-every-row", ["tune", "in.csv"], _long_extra_cell,
         words="line 2 has 4 cells but the header names 3"),
    Case("tune-own-key-effective-counts-negative", ["tune", "in.csv"], _header("# effective_counts_per_rev: -3"),
         code=0),
    Case("tune-own-key-omega-source-foo", ["tune", "in.csv"], _header("# omega_source: foo"), code=0),
    # L. lists
    Case("diagnose-with-twice", ["diagnose", "step.csv", "--with", "stiction", "--with", "stiction"],
         words="--with names 'stiction' twice"),
    Case("diagnose-candidates-empty", ["diagnose", "step.csv", "--candidates", ","], words="unknown effect"),
    Case("grade-lessons-empty", [*GRADE[:-2], "--lessons", ","], words="--lessons ',' names no lesson"),
    # F. instructor folders stay apart; labkit's own state files checked like any input
    Case("handout-keys-inside-out", [*H[:-1], "home/ik"], words="is inside --out 'home'"),
    Case("handout-keys-equal-out", [*H[:-1], "home"], words="is --out 'home'"),
    Case("handout-roster-malformed", H, _roster("{"), words="handout.json' is not valid JSON"),
    Case("handout-roster-a-list", H, _roster("[]"), words="the top level must be an object, got list"),
    Case("handout-roster-deep", H, _roster("[" * 100_000), words="levels deep"),
    Case("handout-roster-wrong-type", H, _roster('{"class_seed": "x", "students": {}}'),
         words="'class_seed' must be a whole number, got str"),
    Case("handout-key-without-file", [*H[:2], "one.csv", *H[3:]],
         lambda w: (Path("ik").mkdir(), (Path("ik") / "s02.key.json").write_text("{}")),
         words="1 student(s) not handed out (the others were), first 's02': their answer key",
         outputs=("ik/handout.json",)),
    Case("collect-out-in-a-students-space", [*C[:5], "home/s01/grab", *C[6:]],
         words="is inside the space of student 's01'"),
    Case("lessons-manifest-deep", L, lambda w: Path("work/.labkit-lessons.json").write_text("[" * 100_000),
         words="levels deep"),
    Case("lessons-manifest-wrong-types", L, lambda w: Path("work/.labkit-lessons.json").write_text(
        '{"schema": "labkit-workcopy/1", "files": {"01-a.ipynb": "x"}}'), words="must be an object, got str"),
    Case("lessons-manifest-offered-path-outside", L, lambda w: Path("work/.labkit-lessons.json").write_text(json.dumps(
        {"schema": "labkit-workcopy/1", "files": {"01-a.ipynb": {"sha256": "0", "offered": {
            "sha256": "0", "path": "../outside/secret.txt"}}}})), words="leaves the working copy"),
    Case("lessons-notes-a-planted-link", L, lambda w: Path("work/LESSON-UPDATES.txt").symlink_to(
        w / "outside" / "secret.txt"), code=0, outputs=("work/*", "work/sub/*")),
    Case("lessons-notes-a-fifo", L, lambda w: os.mkfifo("work/LESSON-UPDATES.txt"), code=0,
         outputs=("work/*", "work/sub/*")),
    Case("lessons-subfolder-a-planted-link", L, lambda w: (shutil.rmtree("work/sub"), Path("work/sub").symlink_to(
        w / "outside", target_is_directory=True)), code=0, outputs=("work/*",)),
]
#: E. grading: each a hostile submission, reported in b's row (a keeps a full score)
ISSUE20_GRADE_CASES = [
    G("student-folder-link-to-sibling", lambda w: (shutil.rmtree(_b(w)), _b(w).symlink_to(w / "subs" / "a")),
      "is a link to student 'a''s folder"),
    G("data-file-hard-link-outside", lambda w: swap_data(_b(w), "runs/step-03.csv", lambda p: os.link(
        w / "outside" / "stolen" / "runs" / "step-03.csv", p)), "is a hard link", b_graded=True),
    G("results-hard-link-outside", lambda w: ((_b(w) / "results.json").unlink(), os.link(
        w / "outside" / "stolen" / "results.json", _b(w) / "results.json")), "is a hard link"),
]

CASES = (SUBMISSION_CASES + KEY_CASES + GRADE_ARG_CASES + SIMULATE_CASES + STEP_CASES + RUN_CASES
         + MYSTERY_CASES + SURVEY_CASES + TUNE_CASES + OTHER_CASES + DIAGNOSE_FILE_CASES + ISSUE20_CASES
         + ISSUE20_GRADE_CASES)


def _param(c: Case):
    return pytest.param(c, id=c.id, marks=c.marks)


def test_there_are_at_least_150_cases_with_unique_names():
    names = [c.id for c in CASES + DIAGNOSE_EDGE_CASES]
    assert len(names) == len(set(names))
    assert len(CASES) >= 150


def run_case(case: Case, w: Path, capsys) -> None:
    if case.setup is not None:
        case.setup(w)
    before = tree(w)
    capsys.readouterr()
    _WATCH.update(on=True, bad=[], roots=(os.path.realpath(w / "outside") + os.sep,))
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(60)
    try:
        code = main(list(case.argv))
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        _WATCH["on"] = False
    out, err = capsys.readouterr()
    assert "Traceback" not in err + out
    assert code == case.code, err
    if case.code == 2:
        lines = err.strip("\n").split("\n")
        assert len(lines) == 1, err
        assert lines[0].startswith(f"labkit {case.argv[0]}: error: ") or lines[0].startswith("labkit: error: "), err
        assert case.words in lines[0], err
    after = tree(w)
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    others = {k for k in changed if not any(fnmatch.fnmatch(k, o) for o in case.outputs)}  # (an output may be a pattern)
    assert not others, f"files changed that were not the output: {sorted(others)}"
    assert not _WATCH["bad"], f"read outside where it was pointed: {_WATCH['bad']}"
    if case.code == 0:
        for o in case.outputs:
            if "*" not in o:
                assert o in after and after[o] != before.get(o), f"{o} was not written"
    if case.argv[0] == "grade" and case.code == 0:
        check_grades(w, case)


def check_grades(w: Path, case: Case) -> None:
    out = next(o for o in case.outputs if o.endswith(".csv"))
    with open(w / out, newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            assert not str(k).startswith(FORMULA) and not str(v).startswith(FORMULA), (k, v)
    if case.extra is not None:
        assert case.extra(w, rows)
        return
    by = {r["folder"]: r for r in rows}
    n = len(rows[0]) - 4
    assert by["a"]["score"] == f"{n}/{n}", by["a"]
    if case.b_graded:
        b = by["b"]
        assert b["score"].endswith(f"/{n}")
        assert case.row_b in " ".join(b.values()), b
    else:
        b = by["b"]
        assert b["score"].startswith("0/"), b
        assert case.row_b in b["problems"], b


@pytest.mark.parametrize("case", [_param(c) for c in CASES])
def test_attack(case, ws, capsys):
    run_case(case, ws, capsys)


def _limit_memory():  # pragma: no cover - runs in the child
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


@pytest.mark.parametrize("case", [_param(c) for c in DIAGNOSE_EDGE_CASES])
def test_attack_diagnose_edge(case, ws):
    """In a child process with 3 GB of address space and 20 s: without a bounded reader, /dev/zero
    would fill the machine's memory and a FIFO would block forever."""
    case.setup(ws)
    before = tree(ws)
    try:
        r = subprocess.run([sys.executable, "-m", "labkit.cli", *case.argv], cwd=ws, capture_output=True, text=True,
                           timeout=20, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case.id}: no answer within 20 s (a hang)")
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip("\n").split("\n")
    assert r.returncode == case.code and len(lines) == 1 and case.words in lines[0], r.stderr
    assert tree(ws) == before


# ------------------------------------------------------------------ Ctrl-C
def _interrupt(*a, **k):
    raise KeyboardInterrupt


@pytest.mark.parametrize("argv, patch, words, motor", [
    (["simulate", "--out", "old.csv", "--force"], "labkit.motor.sim.simulate", "nothing was written", False),
    (GRADE, "labkit.instructor.grading.Grader.grade_folder", "grades.csv was not written", False),
    (["diagnose", "step.csv"], "labkit.discovery.search.diagnose", "nothing was written", False),
    (["mystery", "--out", "old.csv", "--force"], "labkit.discovery.mystery.make_mystery", "nothing was written",
     False),
    (["step", "--port", "sim", "--out", "old.csv", "--force"], "labkit.hardware.runs._check_fault",
     "motor commanded to 0 V", True),
])
def test_ctrl_c_is_one_line_naming_what_was_kept(argv, patch, words, motor, ws, capsys, monkeypatch):
    monkeypatch.setattr(patch, _interrupt)
    before = tree(ws)
    code = main(list(argv))
    err = capsys.readouterr().err
    assert code == 130
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"labkit {argv[0]}: interrupted; ") and words in lines[0], err
    assert ("motor" in lines[0]) == motor
    after = tree(ws)
    if not motor:
        assert after == before  # the old file is untouched (the output was never renamed into place)
    else:  # the recording replaced the old file, and says it was cut short
        text = (ws / "old.csv").read_text()
        assert "# status: running" in text and "# status: complete" not in text


def _wait_for_mapping(pid: int, name: str, timeout: float = 20.0) -> bool:
    """Poll /proc/PID/maps until a shared library whose path holds ``name`` is loaded."""
    import time

    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            with open(f"/proc/{pid}/maps") as f:
                if name in f.read():
                    return True
        except OSError:
            return False
        time.sleep(0.002)
    return False


@pytest.mark.parametrize("trigger", ["numpy", 0.3])
def test_ctrl_c_while_python_imports_labkit_is_one_line(trigger, tmp_path):
    """The console script: a Ctrl-C while labkit's imports run (numpy being loaded, or 0.3 s after
    the start) is one line and exit 130, never a KeyboardInterrupt traceback.

    (A signal in the interpreter's own first milliseconds, before any Python code of the
    script runs, is CPython's to handle; the trigger waits until numpy is being loaded.)"""
    exe = Path(sys.executable).with_name("labkit")
    assert exe.exists(), "the labkit console script is not installed (make dev)"
    p = subprocess.Popen([str(exe), "simulate", "--out", str(tmp_path / "x.csv")], stderr=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    if trigger == "numpy":
        assert _wait_for_mapping(p.pid, "numpy"), "numpy was never loaded"
        p.send_signal(signal.SIGINT)
    else:
        try:
            p.wait(trigger)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=60)
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    if trigger == "numpy" or p.returncode != 0:
        assert p.returncode == 130 and len(err.strip().splitlines()) == 1 and "interrupted" in err, err
    assert not (tmp_path / "x.csv").exists() or p.returncode == 0
