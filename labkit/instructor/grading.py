"""Grading exported results: every number recomputed from the student's own data.

A class's submissions are one folder per student, each holding the student's
``results.json`` (schema ``labkit-results/1``, :mod:`labkit.instructor.results`) and the
data files it names. For each lesson the grader

1. checks the lesson was exported, its data files are present, inside the
   folder and unchanged since the export (SHA-256);
2. recomputes the lesson's numbers from those files with the same labkit
   functions the lesson uses (never a fixed answer);
3. compares each exported number with its recomputed value within the
   tolerance in :data:`TOLERANCES`.

Each item (``lesson.value``) gets ``pass``, ``fail`` or ``skip`` (only the
mystery-effect items, when no answer keys are given) and a short reason. A
problem with the whole submission (no results file, malformed JSON, unknown
schema version) is reported in the row and fails every item; nothing raises.

The per-lesson checkers are in :mod:`labkit.instructor.grading_lessons`; the tolerances, and
why, are documented in ``docs/results-schema.md``.
"""

from __future__ import annotations

import csv
import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from labkit.instructor import results
from labkit.errors import DataFileError, LabkitError, ParameterError

PASS, FAIL, SKIP = "pass", "fail", "skip"


@dataclass(frozen=True)
class Tolerance:
    """Accepted difference between an exported number and the recomputed one.

    A value passes when ``|answer - reference| <= max(atol, rtol |reference|)``.
    """

    rtol: float
    atol: float = 0.0
    why: str = ""

    def accepts(self, answer: float, reference: float) -> bool:
        return abs(answer - reference) <= max(self.atol, self.rtol * abs(reference))

    def describe(self, unit: str = "") -> str:
        parts = []
        if self.rtol:
            parts.append(f"{self.rtol:.0%}")
        if self.atol:
            parts.append(f"{self.atol:g}{' ' + unit if unit else ''}")
        return " or ".join(parts)


#: Tolerance per item. See docs/results-schema.md for the reasoning behind each.
TOLERANCES: dict[str, Tolerance] = {}


@dataclass(frozen=True)
class Outcome:
    """The grade of one item: ``status`` is ``pass``, ``fail`` or ``skip``; ``reason`` says why."""

    status: str
    reason: str

    @property
    def passed(self) -> bool:
        return self.status == PASS

    def cell(self) -> str:
        """The grades.csv cell: ``pass: reason`` / ``fail: reason`` / ``skip: reason``."""
        return f"{self.status}: {self.reason}"


class ItemError(LabkitError):
    """An item cannot be graded (missing or non-numeric value); the message is the reason."""


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _mistakes(reference: float, specific: dict[str, float] | None) -> dict[str, float]:
    """Typical slips: the lesson's own (first), then unit factors."""
    out = dict(specific or {})
    for f, label in ((1e4, "cm^2 instead of m^2 (x 10^4)"), (1e-4, "m^2 vs cm^2 the other way (x 10^-4)"),
                     (1e3, "a factor 1000 (g vs kg, ms vs s?)"), (1e-3, "a factor 1/1000 (kg vs g, s vs ms?)"),
                     (2.0, "a factor 2 (diameter for radius? the 1/2 of the disc?)"), (0.5, "a factor 1/2"),
                     (4.0, "a factor 4 (diameter for radius, squared?)"), (0.25, "a factor 1/4")):
        out.setdefault(label, f * reference)
    return out


# --- per-lesson context ------------------------------------------------------------
@dataclass
class LessonContext:
    """One exported lesson of one submission, its data files verified.

    Attributes
    ----------
    lesson : str
    values : dict
        The exported numbers.
    files : list of Path
        Its data files (present, unchanged since the export).
    rel : list of str
        The same paths as recorded (relative to the submission folder).
    grader : Grader
        For the shared cache and the answer keys.
    """

    lesson: str
    values: dict
    files: list[Path]
    rel: list[str]
    grader: "Grader"
    folder: Path

    def number(self, name: str, *, positive: bool = False) -> float:
        """The exported number ``name``; raises :class:`ItemError` if missing or not a number."""
        if name not in self.values:
            raise ItemError(f"missing: {self.lesson} exported no {name!r}")
        v = self.values[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ItemError(f"{name} = {v!r} is not a finite number")
        if positive and v <= 0:
            raise ItemError(f"{name} = {v!r} must be > 0")
        return float(v)

    def data_file(self, suffixes=(".csv",), index: int = 0) -> tuple[Path, str]:
        """The ``index``-th data file with one of ``suffixes``: (path, recorded relative path)."""
        found = [(p, r) for p, r in zip(self.files, self.rel) if p.suffix.lower() in suffixes]
        if len(found) <= index:
            raise DataFileError(
                f"{self.lesson} lists no {'/'.join(suffixes)} data file"
                + (f" (it lists {self.rel!r})" if self.rel else "")
                + "; the numbers cannot be recomputed"
            )
        return found[index]

    def compare(self, item: str, reference: float, *, unit: str = "", source: str = "",
                mistakes: dict[str, float] | None = None, tol: Tolerance | None = None) -> Outcome:
        """Grade the exported ``item`` against ``reference`` with ``TOLERANCES[lesson.item]``.

        ``mistakes`` maps a description of a typical mistake to the value it
        gives; a failing answer close to one (same tolerance) is named in the reason.
        """
        tol = tol or TOLERANCES[f"{self.lesson}.{item}"]
        try:
            a = self.number(item)
        except ItemError as exc:
            return Outcome(FAIL, str(exc))
        u = f" {unit}" if unit else ""
        src = f" from {source}" if source else ""
        if tol.accepts(a, reference):
            return Outcome(PASS, f"{item} {_fmt(a)}{u} matches {_fmt(reference)}{u} recomputed{src}")
        off = f"{abs(a - reference) / abs(reference):.0%} off" if reference else f"{abs(a - reference):.3g}{u} off"
        why = ""
        for label, value in _mistakes(reference, mistakes).items():
            if tol.accepts(a, value):
                why = f"; looks like {label}"
                break
        return Outcome(FAIL, f"{item} {_fmt(a)}{u} but {_fmt(reference)}{u} recomputed{src} "
                             f"({off}, {tol.describe(unit)} allowed{why})")


@dataclass(frozen=True)
class Lesson:
    """How one lesson is graded: its items and the function that grades them."""

    name: str
    items: tuple[str, ...]
    grade: Callable[[LessonContext], dict[str, Outcome]]
    doc: str = ""


LESSONS: dict[str, Lesson] = {}
#: Course notebooks that may export practice values but are not graded (not reported as unknown).
UNGRADED_LESSONS = {"00-getting-started": "practice export", "01-modelling": "no export",
                    "08-instructor": "the instructor's notebook"}


def lesson(name: str, items: tuple[str, ...], doc: str = ""):
    """Decorator registering a lesson's grading function."""

    def deco(fn):
        LESSONS[name] = Lesson(name, tuple(items), fn, doc or (fn.__doc__ or "").strip())
        return fn

    return deco


def all_items() -> list[str]:
    """Every item column, ``lesson.value``, in course order."""
    return [f"{les.name}.{it}" for les in sorted(LESSONS.values(), key=lambda x: x.name) for it in les.items]


# --- results of grading ------------------------------------------------------------
@dataclass
class StudentGrade:
    """One row of grades.csv."""

    folder: str
    student_id: str
    outcomes: dict[str, Outcome]
    problems: list[str] = field(default_factory=list)

    @property
    def passed(self) -> int:
        return sum(o.status == PASS for o in self.outcomes.values())

    @property
    def graded(self) -> int:
        return sum(o.status != SKIP for o in self.outcomes.values())

    def row(self, items: list[str]) -> dict:
        r = {"folder": self.folder, "student_id": self.student_id, "score": f"{self.passed}/{self.graded}",
             "problems": "; ".join(self.problems)}
        for it in items:
            o = self.outcomes.get(it)
            r[it] = o.cell() if o else f"{FAIL}: not graded"
        return r


@dataclass
class ClassGrades:
    """All students' grades, with the class summary."""

    students: list[StudentGrade]
    items: list[str]
    seconds: float = 0.0

    def pass_rates(self) -> dict[str, tuple[int, int]]:
        """Per item: (students passing, students graded on it)."""
        out = {}
        for it in self.items:
            st = [s.outcomes[it].status for s in self.students if it in s.outcomes]
            out[it] = (st.count(PASS), sum(x != SKIP for x in st))
        return out

    def score_histogram(self) -> Counter:
        """Number of students per number of items passed."""
        return Counter(s.passed for s in self.students)

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write grades.csv: folder, student_id, score, problems, then one column per item."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        cols = ["folder", "student_id", "score", "problems", *self.items]
        with open(p, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for s in self.students:
                w.writerow(s.row(self.items))
        return p

    def summary(self) -> str:
        """Plain-text class summary: pass rate per item and a histogram of scores."""
        n = len(self.students)
        with_problems = sum(bool(s.problems) for s in self.students)
        lines = [f"graded {n} submission(s) in {self.seconds:.1f} s; {with_problems} with a problem in the submission"]
        width = max([len(i) for i in self.items] + [4])
        lines.append(f"{'item':<{width}}  pass  rate")
        for it, (k, g) in self.pass_rates().items():
            rate = f"{k / g:5.0%}" if g else "    -"
            lines.append(f"{it:<{width}}  {k:>2}/{g:<2} {rate}")
        hist = self.score_histogram()
        total = len(self.items)
        lines.append(f"items passed (of {total}) -> students")
        top = max(hist.values(), default=1)
        for k in range(total, -1, -1):
            c = hist.get(k, 0)
            if c or k in (0, total):
                lines.append(f"{k:>3} | {'#' * max(0, round(30 * c / top)) if c else '':<30} {c}")
        return "\n".join(lines)

    def plot_summary(self):
        """Figure: pass rate per item (bars) and the histogram of students' scores."""
        from labkit.live import new_figure

        fig, (ax1, ax2) = new_figure(1, 2, figsize=(12, 0.9 + 0.32 * max(len(self.items), 4)),
                                     width_ratios=(1.6, 1))
        rates = self.pass_rates()
        names = list(rates)[::-1]
        vals = [100.0 * rates[n][0] / rates[n][1] if rates[n][1] else 0.0 for n in names]
        ax1.barh(names, vals, color=["#2166ac" if v >= 50 else "#b2182b" for v in vals])
        for y, (n, v) in enumerate(zip(names, vals)):
            k, g = rates[n]
            ax1.text(min(v, 100) + 1, y, f"{k}/{g}", va="center", fontsize=8)
        ax1.set_xlim(0, 112)
        ax1.set_xlabel("students passing [%]")
        ax1.tick_params(axis="y", labelsize=8)
        ax1.set_title("pass rate per item")
        hist = self.score_histogram()
        total = len(self.items)
        ks = list(range(total + 1))
        ax2.bar(ks, [hist.get(k, 0) for k in ks], color="#67a9cf", edgecolor="black", lw=0.5)
        from matplotlib.ticker import MaxNLocator

        ax2.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax2.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax2.set_xlabel(f"items passed (of {total})")
        ax2.set_ylabel("students")
        ax2.set_title(f"scores of {len(self.students)} students")
        return fig


# --- answer keys ------------------------------------------------------------------------
class AnswerKeys:
    """The instructor's mystery answer keys (``labkit mystery`` writes ``FILE.key.json``).

    Each key records the SHA-256 of the measurement it belongs to, so a student's
    mystery file is matched to its key by content, whatever it is called: a file
    the instructor did not hand out (or edited) matches no key.

    Parameters
    ----------
    keys : dict
        SHA-256 of the measurement -> key document.
    """

    KEY_PREFIX = "labkit-mystery-key/"

    def __init__(self, keys: dict[str, dict], source: str = "") -> None:
        self.by_sha256 = keys
        self.source = source

    def __len__(self) -> int:
        return len(self.by_sha256)

    @classmethod
    def load(cls, keys_dir: str | os.PathLike) -> "AnswerKeys":
        """Read every ``*.json`` key under ``keys_dir`` (recursively).

        Raises
        ------
        DataFileError
            The folder does not exist or holds no answer key, or a key is unreadable.
        """
        import json

        root = Path(keys_dir)
        if not root.is_dir():
            raise DataFileError(f"answer-key folder {str(root)!r} does not exist; pass the folder "
                                "`labkit mystery` wrote the *.key.json files to.")
        keys: dict[str, dict] = {}
        for p in sorted(root.rglob("*.json")):
            try:
                doc = json.loads(p.read_text(encoding="utf-8"))
            except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                raise DataFileError(f"answer key {str(p)!r} is not valid JSON ({exc}); regenerate it with "
                                    "`labkit mystery`.") from None
            if not isinstance(doc, dict) or not str(doc.get("schema", "")).startswith(cls.KEY_PREFIX):
                continue  # some other JSON file in the folder
            sha = doc.get("sha256")
            if not isinstance(sha, str) or not isinstance(doc.get("effect"), str):
                raise DataFileError(f"answer key {str(p)!r} has no 'sha256' or 'effect'; regenerate it "
                                    "with `labkit mystery`.")
            keys[sha.lower()] = dict(doc, key_file=p.name)
        if not keys:
            raise DataFileError(f"no answer keys ({cls.KEY_PREFIX}* JSON) in {str(root)!r}; pass the folder "
                                "`labkit mystery` wrote the *.key.json files to.")
        return cls(keys, str(root))

    def for_file(self, path: Path) -> dict | None:
        """The key of the measurement ``path`` (by content), or ``None``."""
        return self.by_sha256.get(results.sha256_file(path))


# --- the grader ----------------------------------------------------------------------
class Grader:
    """Grades submission folders; holds the answer keys and a cache of recomputations.

    The cache is keyed by the SHA-256 of the data file (plus what is computed),
    so a file shared by two lessons (03 and 04 use the same step test) is
    identified once; different bytes are always recomputed.

    Parameters
    ----------
    keys : AnswerKeys, optional
        The instructor's mystery answer keys (``labkit mystery``); without them
        the mystery-effect items are skipped.
    """

    def __init__(self, keys=None, lessons=None) -> None:
        self.keys = keys
        self._cache: dict = {}
        if lessons is None:
            self.lessons = sorted(LESSONS)
        else:
            unknown = [x for x in lessons if x not in LESSONS]
            if unknown:
                raise ParameterError(f"unknown lesson(s) {unknown!r}; graded lessons are {sorted(LESSONS)!r}.")
            self.lessons = sorted(set(lessons))

    @property
    def items(self) -> list[str]:
        """The item columns of the graded lessons, ``lesson.value``, in course order."""
        return [f"{name}.{it}" for name in self.lessons for it in LESSONS[name].items]

    def cached(self, kind: str, path: Path, compute: Callable):
        key = (kind, results.sha256_file(path))
        if key not in self._cache:
            try:
                self._cache[key] = (True, compute(path))
            except LabkitError as exc:
                self._cache[key] = (False, exc)
        ok, val = self._cache[key]
        if not ok:
            raise val
        return val

    def grade_folder(self, folder: str | os.PathLike) -> StudentGrade:
        """Grade one submission folder; never raises for a broken submission."""
        folder = Path(folder)
        items = self.items
        res = folder / results.DEFAULT_PATH
        try:
            doc = results.load(res)
        except DataFileError as exc:
            why = str(exc).replace(str(res), f"{folder.name}/{results.DEFAULT_PATH}")
            return StudentGrade(folder.name, "", {it: Outcome(FAIL, "no usable results file (see problems)")
                                                  for it in items}, [why])
        sid = doc.get("student_id") or ""
        outcomes: dict[str, Outcome] = {}
        problems: list[str] = []
        for name in self.lessons:
            outcomes.update(self._grade_lesson(LESSONS[name], doc, folder, problems))
        extra = sorted(set(doc["lessons"]) - set(LESSONS) - set(UNGRADED_LESSONS))
        if extra:
            problems.append(f"unknown lesson(s) {extra!r} ignored (misspelt lesson name?)")
        return StudentGrade(folder.name, sid, outcomes, problems)

    def _grade_lesson(self, les: Lesson, doc: dict, folder: Path, problems: list[str]) -> dict[str, Outcome]:
        names = [f"{les.name}.{it}" for it in les.items]

        def all_fail(reason: str) -> dict[str, Outcome]:
            return {n: Outcome(FAIL, reason) for n in names}

        if les.name not in doc["lessons"]:
            return all_fail(f"missing: lesson {les.name} not exported (run its export cell)")
        try:
            entry = results.lesson_entry(doc, les.name)
            files = results.verify_data_files(entry, folder)
        except DataFileError as exc:
            return all_fail(str(exc))
        ctx = LessonContext(les.name, entry["values"], files, [f["path"] for f in entry.get("data_files", [])],
                            self, folder)
        try:
            got = les.grade(ctx)
        except LabkitError as exc:
            return all_fail(f"cannot recompute: {exc}")
        except Exception as exc:  # a grader bug must not stop the class's grading; it is reported
            problems.append(f"internal grader error in {les.name}: {type(exc).__name__}: {exc}")
            return all_fail(f"internal grader error ({type(exc).__name__}); see problems")
        return {f"{les.name}.{it}": got.get(it, Outcome(FAIL, "not graded")) for it in les.items}

    def grade_class(self, submissions_dir: str | os.PathLike, jobs: int = 1) -> ClassGrades:
        """Grade every submission folder in ``submissions_dir`` (sorted by name).

        ``jobs`` > 1 grades in that many worker processes (each with its own cache); the
        result is the same, in the same order.
        """
        t0 = time.perf_counter()
        root = Path(submissions_dir)
        folders = submission_folders(root)
        if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
            raise ParameterError(f"jobs must be a whole number >= 1 (worker processes), got {jobs!r}.")
        if jobs > 1 and len(folders) > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(jobs, initializer=_init_worker, initargs=(self.keys, self.lessons)) as ex:
                students = list(ex.map(_grade_in_worker, folders, chunksize=max(1, len(folders) // (4 * jobs))))
        else:
            students = [self.grade_folder(f) for f in folders]
        ids = Counter(s.student_id for s in students if s.student_id)
        for s in students:
            if s.student_id and ids[s.student_id] > 1:
                others = [o.folder for o in students if o.student_id == s.student_id and o is not s]
                s.problems.append(f"student_id {s.student_id!r} also in {others!r}")
        return ClassGrades(students, self.items, time.perf_counter() - t0)


_WORKER: Grader | None = None


def _init_worker(keys, lessons) -> None:
    global _WORKER
    _WORKER = Grader(keys, lessons)


def _grade_in_worker(folder: Path) -> StudentGrade:
    return _WORKER.grade_folder(folder)


def submission_folders(root: Path) -> list[Path]:
    """The submission folders under ``root`` (one per student; hidden and ``__MACOSX`` skipped)."""
    if not root.is_dir():
        raise DataFileError(f"submissions folder {str(root)!r} does not exist or is not a folder.")
    if (root / results.DEFAULT_PATH).is_file():
        raise DataFileError(
            f"{str(root)!r} holds a results.json itself: give the folder that holds one folder per "
            "student (e.g. put this submission in a subfolder)."
        )
    folders = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith((".", "__")))
    if not folders:
        raise DataFileError(
            f"{str(root)!r} has no submission folders; expected one folder per student, each with "
            "its results.json and data files."
        )
    return folders


def grade(submissions_dir: str | os.PathLike, keys_dir: str | os.PathLike | None = None,
          lessons=None, jobs: int = 1) -> ClassGrades:
    """Grade a class: ``labkit grade`` without the files. See :class:`Grader`.

    Parameters
    ----------
    submissions_dir : path
        One folder per student (results.json + data files).
    keys_dir : path, optional
        The mystery answer keys (``labkit mystery``); without, the effect items are skipped.
    lessons : list of str, optional
        Grade only these lessons (default: every lesson in :data:`LESSONS`).
    jobs : int
        Worker processes (default 1).
    """
    keys = AnswerKeys.load(keys_dir) if keys_dir is not None else None
    return Grader(keys, lessons).grade_class(submissions_dir, jobs=jobs)


# the lessons' checkers register themselves on import (they need the classes above)
from labkit.instructor import grading_lessons as _lessons  # noqa: E402

_FROM_LESSONS = ("EFFECT_PARAM_TOLERANCES", "NUISANCE_PARAMS", "model_from_params", "read_table")


def __getattr__(name: str):
    """``grading.EFFECT_PARAM_TOLERANCES`` etc. live in :mod:`labkit.instructor.grading_lessons`."""
    if name in _FROM_LESSONS:
        return getattr(_lessons, name)
    raise AttributeError(f"module 'labkit.instructor.grading' has no attribute {name!r}")
