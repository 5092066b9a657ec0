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

The per-lesson checkers are in :mod:`labkit.instructor.grading_lessons`, an explicit registry
(``LESSONS``, ``TOLERANCES``) built on :mod:`labkit.instructor.grading_core`; this module imports
both and neither imports it (no cycle). The tolerances, and why, are documented in
``docs/results-schema.md``.

A submission is hostile until proven otherwise: each is graded in isolation (any exception, or
more than ``time_limit`` seconds, is that student's row, ``could not grade: ...``); only regular
files inside the student's folder are read, within the size and JSON limits of
:mod:`labkit.safefiles`; a folder or file that leads outside the submissions folder is refused.
"""

from __future__ import annotations

import contextlib
import csv
import itertools
import os
import re
import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from labkit import safefiles
from labkit.errors import DataFileError, LabkitError, ParameterError
from labkit.instructor import results
from labkit.instructor.grading_core import (FAIL, PASS, SKIP, ItemError, Lesson, LessonContext, Outcome,
                                            Tolerance)
from labkit.instructor.grading_lessons import (EFFECT_PARAM_TOLERANCES, LESSONS, NUISANCE_PARAMS, TOLERANCES,
                                               UNGRADED_LESSONS, model_from_params, read_table)

__all__ = [
    "PASS", "FAIL", "SKIP", "Tolerance", "Outcome", "ItemError", "LessonContext", "Lesson",
    "LESSONS", "TOLERANCES", "UNGRADED_LESSONS", "EFFECT_PARAM_TOLERANCES", "NUISANCE_PARAMS",
    "model_from_params", "read_table", "all_items", "StudentGrade", "ClassGrades", "AnswerKeys", "Grader",
    "submission_folders", "grade", "DEFAULT_TIME_LIMIT", "DataFileError", "ParameterError",
]

#: Seconds one submission may take to grade (a correct one takes ~0.1 s); past it the student's
#: row says so and grading goes on. ``None`` or 0: no limit.
DEFAULT_TIME_LIMIT = 30.0
#: Most submission folders and answer keys one grading reads (a class is tens to hundreds; the
#: limit keeps a wrong folder, such as a whole file system, from running for hours).
MAX_SUBMISSIONS = 5000
MAX_KEYS = 20000
#: What an answer key must hold (``labkit mystery`` writes it; read back like any input).
KEY_TYPES = {"schema": str, "sha256": str, "effect": str, "params?": {...: (int, float)},
             "effects?": [str]}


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

    def to_csv(self, path: str | os.PathLike, *, force: bool = True) -> Path:
        """Write grades.csv: folder, student_id, score, problems, then one column per item.

        Missing folders are created. Written to a temporary file beside ``path`` and renamed into place (an interrupted
        write leaves the old table or none); every text cell is spreadsheet-safe
        (:func:`labkit.safefiles.sheet_cell`). ``force=False`` refuses an existing file.
        """
        cols = ["folder", "student_id", "score", "problems", *self.items]
        Path(os.fspath(path)).parent.mkdir(parents=True, exist_ok=True)
        with safefiles.atomic_write(path, force=force, what="grades table") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            for s in self.students:
                w.writerow(safefiles.sheet_row(s.row(self.items)))
        return Path(os.fspath(path))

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
            ax1.text(min(v, 100) + 1, y, f"{k}/{g}", va="center", fontsize=9)
        ax1.set_xlim(0, 112)
        ax1.set_xlabel("students passing [%]")
        ax1.tick_params(axis="y", labelsize=9)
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
        """Read every ``*.json`` key under ``keys_dir`` (recursively, links not followed).

        Only regular files inside the folder are read (a link leading outside it, a FIFO or
        a device is refused), each at most :data:`labkit.safefiles.KEY_MAX_BYTES`, with the
        JSON depth and number limits of :func:`labkit.safefiles.parse_json`.

        Raises
        ------
        DataFileError
            The folder does not exist or holds no answer key, or a key is unreadable.
        """
        root = Path(keys_dir)
        if not root.is_dir():
            raise DataFileError(f"answer-key folder {str(root)!r} does not exist; pass the folder "
                                "`labkit mystery` wrote the *.key.json files to.")
        real_root = os.path.realpath(root)
        keys: dict[str, dict] = {}
        found = []
        for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
            dirnames.sort()
            found += [Path(dirpath) / n for n in sorted(filenames) if n.lower().endswith(".json")]
        if len(found) > MAX_KEYS:
            raise DataFileError(f"answer-key folder {str(root)!r} holds {len(found):,} JSON files, over the limit of "
                                f"{MAX_KEYS:,}; is this the right folder?")
        for p in found:
            doc = safefiles.load_json(p, max_bytes=safefiles.KEY_MAX_BYTES, what="answer key", root=real_root,
                                      shown=str(p))
            if not isinstance(doc, dict) or not str(doc.get("schema", "")).startswith(cls.KEY_PREFIX):
                continue  # some other JSON file in the folder
            sha = doc.get("sha256")
            if not isinstance(sha, str) or not isinstance(doc.get("effect"), str):
                raise DataFileError(f"answer key {str(p)!r} has no 'sha256' or 'effect'; regenerate it "
                                    "with `labkit mystery`.")
            safefiles.check_schema(doc, KEY_TYPES, str(p), hint="regenerate it with `labkit mystery`")
            if not re.fullmatch(r"[0-9a-fA-F]{64}", sha):
                raise DataFileError(f"answer key {str(p)!r} has sha256 {sha!r:.80}, not 64 hex digits; regenerate "
                                    "it with `labkit mystery`.")
            keys[sha.lower()] = dict(doc, key_file=p.name)
        if not keys:
            raise DataFileError(f"no answer keys ({cls.KEY_PREFIX}* JSON) in {str(root)!r}; pass the folder "
                                "`labkit mystery` wrote the *.key.json files to.")
        return cls(keys, str(root))

    def for_file(self, path: Path, digest: str | None = None) -> dict | None:
        """The key of the measurement ``path`` (by content; ``digest``: its SHA-256 if known), or ``None``."""
        return self.by_sha256.get(digest or results.sha256_file(path))


# --- the grader ----------------------------------------------------------------------
class StudentTimeLimit(BaseException):
    """One submission took longer than the grader's time limit (a BaseException, so that no
    ``except Exception`` inside a lesson's checker swallows it)."""


@contextlib.contextmanager
def _time_limit(seconds: float | None):
    """Raise :class:`StudentTimeLimit` in this thread after ``seconds`` [s] (SIGALRM; main thread
    of a POSIX process only; elsewhere no limit)."""
    usable = (seconds and hasattr(signal, "setitimer")
              and threading.current_thread() is threading.main_thread())
    if not usable:
        yield
        return

    def expire(signum, frame):
        raise StudentTimeLimit()

    old = signal.signal(signal.SIGALRM, expire)
    t0 = time.monotonic()
    outer, _ = signal.setitimer(signal.ITIMER_REAL, float(seconds))
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        if outer:  # someone else's alarm was running: give it back what is left of it
            signal.setitimer(signal.ITIMER_REAL, max(1e-3, outer - (time.monotonic() - t0)))


class Grader:
    """Grades submission folders; holds the answer keys and a cache of recomputations.

    The cache is keyed by the SHA-256 of the data file (plus what is computed),
    so a file shared by two lessons (03 and 04 use the same step test) is
    identified once; different bytes are always recomputed.

    Each submission is isolated: whatever goes wrong with it (a hostile file, a grader
    bug, more than ``time_limit`` seconds) becomes that student's row ("could not grade:
    ...") and grading goes on. Only regular files inside the submission folder are read,
    within the size limits of :mod:`labkit.safefiles`.

    Parameters
    ----------
    keys : AnswerKeys, optional
        The instructor's mystery answer keys (``labkit mystery``); without them
        the mystery-effect items are skipped.
    lessons : list of str, optional
        Grade only these lessons (default: all of :data:`LESSONS`).
    time_limit : float or None
        Seconds one submission may take (default :data:`DEFAULT_TIME_LIMIT`); ``None``: no limit.
    """

    def __init__(self, keys=None, lessons=None, *, time_limit: float | None = DEFAULT_TIME_LIMIT) -> None:
        self.keys = keys
        self._cache: dict = {}
        self._digests: dict = {}
        if time_limit is not None and not (isinstance(time_limit, (int, float)) and 0 < time_limit < 1e6):
            raise ParameterError(f"time_limit must be a number of seconds > 0 (or None), got {time_limit!r}.")
        self.time_limit = time_limit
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

    def digest(self, path: Path) -> str:
        """SHA-256 of a data file (the one verified against results.json, else computed)."""
        d = self._digests.get(str(path))
        return d if d is not None else results.sha256_file(path)

    def cached(self, kind: str, path: Path, compute: Callable):
        key = (kind, self.digest(path))
        if key not in self._cache:
            try:
                self._cache[key] = (True, compute(path))
            except LabkitError as exc:
                self._cache[key] = (False, exc)
        ok, val = self._cache[key]
        if not ok:
            raise val
        return val

    def _broken(self, name: str, why: str, sid: str = "") -> StudentGrade:
        return StudentGrade(name, sid, {it: Outcome(FAIL, "could not grade (see problems)") for it in self.items},
                            [f"could not grade: {why}"])

    def grade_folder(self, folder: str | os.PathLike, root: str | os.PathLike | None = None) -> StudentGrade:
        """Grade one submission folder; never raises for a broken submission.

        ``root``: the submissions folder; a ``folder`` that leads outside it (a link) is
        refused. Default: the folder's parent.
        """
        folder = Path(folder)
        root = os.path.realpath(folder.parent if root is None else root)
        try:
            with _time_limit(self.time_limit):
                return self._grade_folder(folder, root)
        except StudentTimeLimit:
            return self._broken(folder.name, f"took longer than the {self.time_limit:g} s limit per "
                                             "submission (a huge or hostile file?)")
        except DataFileError as exc:
            return self._broken(folder.name, str(exc).replace(str(folder), folder.name))
        except Exception as exc:  # isolation: any other problem is this student's row, not the class's
            return self._broken(folder.name, f"{type(exc).__name__}: {str(exc)[:200]}")
        finally:
            self._digests.clear()

    def _grade_folder(self, folder: Path, root: str) -> StudentGrade:
        items = self.items
        if not safefiles.inside(folder, root):
            raise DataFileError(f"the folder {folder.name!r} leads outside the submissions folder "
                                f"(a link to {os.path.realpath(folder)!r}); it is not read")
        base = os.path.realpath(folder)
        res = folder / results.DEFAULT_PATH
        try:
            doc = results.load(res, root=base)
            _refuse_hard_link(res, folder, results.DEFAULT_PATH)
        except DataFileError as exc:
            why = str(exc).replace(str(res), f"{folder.name}/{results.DEFAULT_PATH}").replace(base, folder.name)
            return StudentGrade(folder.name, "", {it: Outcome(FAIL, "no usable results file (see problems)")
                                                  for it in items}, [why])
        sid = doc.get("student_id") or ""
        outcomes: dict[str, Outcome] = {}
        problems: list[str] = []
        for name in self.lessons:
            outcomes.update(self._grade_lesson(LESSONS[name], doc, folder, problems))
        extra = sorted(set(doc["lessons"]) - set(LESSONS) - set(UNGRADED_LESSONS))
        if extra:
            problems.append(f"unknown lesson(s) {extra!r:.200} ignored (misspelt lesson name?)")
        return StudentGrade(folder.name, sid, outcomes, problems)

    def _grade_lesson(self, les: Lesson, doc: dict, folder: Path, problems: list[str]) -> dict[str, Outcome]:
        names = [f"{les.name}.{it}" for it in les.items]

        def all_fail(reason: str) -> dict[str, Outcome]:
            return {n: Outcome(FAIL, reason) for n in names}

        if les.name not in doc["lessons"]:
            if les.optional:     # an exercise a class may leave out: not attempted is not a failure
                return {n: Outcome(SKIP, f"not attempted: {les.name} is an optional exercise, not exported")
                        for n in names}
            return all_fail(f"missing: lesson {les.name} not exported (run its export cell)")
        try:
            entry = results.lesson_entry(doc, les.name)
            files = results.verify_data_files(entry, folder, digests=self._digests)
            for fp, f in zip(files, entry.get("data_files", [])):
                _refuse_hard_link(fp, folder, f"data file {f['path']!r:.80}")
        except DataFileError as exc:
            return all_fail(str(exc))
        ctx = LessonContext(les.name, entry["values"], files, [f["path"] for f in entry.get("data_files", [])],
                            self, folder, TOLERANCES)
        try:
            got = les.grade(ctx)
        except LabkitError as exc:
            return all_fail(f"cannot recompute: {exc}")
        except Exception as exc:  # a grader bug must not stop the class's grading; it is reported
            problems.append(f"internal grader error in {les.name}: {type(exc).__name__}: {str(exc)[:200]}")
            return all_fail(f"internal grader error ({type(exc).__name__}); see problems")
        return {f"{les.name}.{it}": got.get(it, Outcome(FAIL, "not graded")) for it in les.items}

    def grade_class(self, submissions_dir: str | os.PathLike, jobs: int = 1,
                    progress: Callable[[int, int, str], None] | None = None) -> ClassGrades:
        """Grade every submission folder in ``submissions_dir`` (sorted by name).

        ``jobs`` > 1 grades in that many worker processes (each with its own cache); the
        result is the same, in the same order. The folder is resolved once; a submission
        that leads outside it (a linked folder or file) is refused in its row.
        ``progress(done, total, label)`` is called after each submission (``label``: its folder name).
        """
        t0 = time.perf_counter()
        root = Path(submissions_dir)
        folders = submission_folders(root)
        if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
            raise ParameterError(f"jobs must be a whole number >= 1 (worker processes), got {jobs!r}.")
        real_root = os.path.realpath(root)
        students: list[StudentGrade] = []
        linked = _linked_folders(folders, real_root)
        folders = [f for f in folders if f.name not in linked]
        if jobs > 1 and len(folders) > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(jobs, initializer=_init_worker,
                                     initargs=(self.keys, self.lessons, self.time_limit)) as ex:
                it = ex.map(_grade_in_worker, folders, [real_root] * len(folders),
                            chunksize=max(1, len(folders) // (8 * jobs)))
                for s in it:
                    students.append(s)
                    if progress is not None:
                        progress(len(students), len(folders), s.folder)
        else:
            for f in folders:
                students.append(self.grade_folder(f, real_root))
                if progress is not None:
                    progress(len(students), len(folders), f.name)
        if linked:
            for name, why in linked.items():
                students.append(self._broken(name, why))
            students.sort(key=lambda s: s.folder)
        ids = Counter(s.student_id for s in students if s.student_id)
        for s in students:
            if s.student_id and ids[s.student_id] > 1:
                others = [o.folder for o in students if o.student_id == s.student_id and o is not s]
                s.problems.append(f"student_id {s.student_id!r:.80} also in {others!r:.200}")
        return ClassGrades(students, self.items, time.perf_counter() - t0)


def _refuse_hard_link(path: Path, folder: Path, shown: str) -> None:
    """A file whose inode has a name outside the student's folder (a hard link to another student's file,
    or to the answer key) is not graded: its bytes are not the student's."""
    try:
        outside = safefiles.hard_linked_outside(path, folder)
    except OSError:
        return
    if outside:
        raise DataFileError(f"{shown} is a hard link: the same file also has a name outside this submission "
                            "(another student's file?); it is not graded")


def _linked_folders(folders: list[Path], real_root: str) -> dict[str, str]:
    """Student folders that are links (inside the submissions folder: one leading outside is refused when
    graded), with the reason: a link to another student's folder would grade that student's work twice,
    once under the wrong name."""
    real = {f.name: os.path.realpath(f) for f in folders}
    out = {}
    for f in folders:
        if not f.is_symlink() or not Path(real[f.name]).is_relative_to(real_root):
            continue
        target = real[f.name]
        others = [o for o, r in real.items() if o != f.name and not os.path.islink(os.path.join(real_root, o))
                  and (Path(target).is_relative_to(r) or Path(r).is_relative_to(target))]
        whose = f"student {others[0]!r}'s folder" if others else repr(os.path.relpath(target, real_root))
        out[f.name] = (f"the folder {f.name!r} is a link to {whose}; a linked folder is not graded (each student "
                       "is graded on their own folder only)")
    return out


_WORKER: Grader | None = None


def _init_worker(keys, lessons, time_limit=DEFAULT_TIME_LIMIT) -> None:
    global _WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to report
    _WORKER = Grader(keys, lessons, time_limit=time_limit)


def _grade_in_worker(folder: Path, root: str | None = None) -> StudentGrade:
    return _WORKER.grade_folder(folder, root)


def submission_folders(root: Path) -> list[Path]:
    """The submission folders under ``root`` (one per student; hidden and ``__MACOSX`` skipped).

    Linked folders are listed too (:meth:`Grader.grade_folder` refuses one that leads outside).
    """
    root = Path(root)
    if not root.is_dir():
        raise DataFileError(f"submissions folder {str(root)!r} does not exist or is not a folder.")
    if (root / results.DEFAULT_PATH).exists():
        raise DataFileError(
            f"{str(root)!r} holds a results.json itself: give the folder that holds one folder per "
            "student (e.g. put this submission in a subfolder)."
        )
    try:
        with os.scandir(root) as it:
            entries = sorted(itertools.islice(it, MAX_SUBMISSIONS + 101), key=lambda e: e.name)
    except OSError as exc:
        raise DataFileError(f"submissions folder {str(root)!r} cannot be listed ({exc.strerror or exc}).") from None
    if len(entries) > MAX_SUBMISSIONS + 100:
        raise DataFileError(f"submissions folder {str(root)!r} holds more than {MAX_SUBMISSIONS + 100:,} entries, "
                            f"over the limit of {MAX_SUBMISSIONS:,} submissions; is this the right folder?")
    folders = []
    for e in entries:
        if e.name.startswith((".", "__")):
            continue
        try:
            if e.is_dir():  # follows a link: where it leads is checked when graded
                folders.append(Path(e.path))
        except OSError:
            continue
    if not folders:
        raise DataFileError(
            f"{str(root)!r} has no submission folders; expected one folder per student, each with "
            "its results.json and data files."
        )
    return folders


def grade(submissions_dir: str | os.PathLike, keys_dir: str | os.PathLike | None = None,
          lessons=None, jobs: int = 1, *, progress: Callable[[int, int, str], None] | None = None,
          time_limit: float | None = DEFAULT_TIME_LIMIT) -> ClassGrades:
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
    progress : callable, optional
        ``progress(done, total, label)`` after each submission.
    time_limit : float or None
        Seconds per submission (default :data:`DEFAULT_TIME_LIMIT`).
    """
    keys = AnswerKeys.load(keys_dir) if keys_dir is not None else None
    return Grader(keys, lessons, time_limit=time_limit).grade_class(submissions_dir, jobs=jobs, progress=progress)
