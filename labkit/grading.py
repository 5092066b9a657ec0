"""Grading exported results: every number recomputed from the student's own data.

A class's submissions are one folder per student, each holding the student's
``results.json`` (schema ``labkit-results/1``, :mod:`labkit.results`) and the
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

The tolerances, and why, are documented in ``docs/results-schema.md``.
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

from labkit import results
from labkit.errors import DataFileError, LabkitError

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

    def __init__(self, keys=None) -> None:
        self.keys = keys
        self._cache: dict = {}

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
        items = all_items()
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
        for les in sorted(LESSONS.values(), key=lambda x: x.name):
            outcomes.update(self._grade_lesson(les, doc, folder, problems))
        extra = sorted(set(doc["lessons"]) - set(LESSONS))
        if extra:
            problems.append(f"unknown lesson(s) {extra!r} ignored")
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

    def grade_class(self, submissions_dir: str | os.PathLike) -> ClassGrades:
        """Grade every submission folder in ``submissions_dir`` (sorted by name)."""
        t0 = time.perf_counter()
        root = Path(submissions_dir)
        folders = submission_folders(root)
        students = [self.grade_folder(f) for f in folders]
        ids = Counter(s.student_id for s in students if s.student_id)
        for s in students:
            if s.student_id and ids[s.student_id] > 1:
                others = [o.folder for o in students if o.student_id == s.student_id and o is not s]
                s.problems.append(f"student_id {s.student_id!r} also in {others!r}")
        return ClassGrades(students, all_items(), time.perf_counter() - t0)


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


def grade(submissions_dir: str | os.PathLike, keys_dir: str | os.PathLike | None = None) -> ClassGrades:
    """Grade a class: ``labkit grade`` without the files. See :class:`Grader`."""
    keys = AnswerKeys.load(keys_dir) if keys_dir is not None else None
    return Grader(keys).grade_class(submissions_dir)


# --- reading data files -------------------------------------------------------------
def read_table(path: Path, required=("t", "u", "omega")):
    """A measurement file (:func:`labkit.measurement.load_measurement`, the loader the lessons
    use), with the ``required`` columns checked."""
    from labkit.measurement import load_measurement

    df = load_measurement(path)
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise DataFileError(f"{path.name!r} has no column(s) {missing!r} (it has {list(df.columns)!r}).")
    return df


# --- lesson 03: step test ---------------------------------------------------------------
TOLERANCES.update({
    "03-step-test.K": Tolerance(0.05, why="the three identification methods agree on K to ~1 %; 5 % "
                                          "leaves room for reading the settled levels off a noisy plot"),
    "03-step-test.tau": Tolerance(0.10, why="tau is read off a quantised 50 ms staircase (1/3 of tau per "
                                            "sample); 10 % of the closest of the lesson's three methods"),
})


def _step_identification(ctx: LessonContext):
    from labkit.identify import identify_step

    path, rel = ctx.data_file()
    ident = ctx.grader.cached("identify_step", path, lambda p: identify_step(read_table(p)))
    return ident, rel


def _closest(ctx: LessonContext, item: str, candidates: dict[str, float], unit: str, rel: str,
             mistakes: dict[str, dict[str, float]] | None = None) -> Outcome:
    """Grade ``item`` against the closest of several methods' values.

    ``mistakes[method]`` are typical wrong values for that method (see :meth:`LessonContext.compare`).
    """
    try:
        a = ctx.number(item)
    except ItemError as exc:
        return Outcome(FAIL, str(exc))
    method, ref = min(candidates.items(), key=lambda kv: abs(a - kv[1]))
    return ctx.compare(item, ref, unit=unit, source=f"{rel} ({method})",
                       mistakes=(mistakes or {}).get(method))


@lesson("03-step-test", ("K", "tau"))
def grade_step_test(ctx: LessonContext) -> dict[str, Outcome]:
    """K and tau against labkit's identification of the student's step file (closest of the
    63.2 %, two-point and least-squares methods the lesson teaches)."""
    ident, rel = _step_identification(ctx)
    return {
        "K": _closest(ctx, "K", {m.method: m.K for m in ident.methods}, "(rad/s)/V", rel,
                      {m.method: {"the percent gain %/% (export K in (rad/s)/V)": m.K_percent}
                       for m in ident.methods}),
        "tau": _closest(ctx, "tau", {m.method: m.tau for m in ident.methods}, "s", rel),
    }


# --- lesson 04: IMC tuning ---------------------------------------------------------------
TOLERANCES.update({
    "04-imc-tuning.Kc": Tolerance(0.10, why="Eq. (7) with the student's tau_cl and K, tau of the closest "
                                            "identification method (dead time 0 as the paper, or the "
                                            "least-squares td): K's 5 % and tau's 10 % combined"),
    "04-imc-tuning.Ti": Tolerance(0.10, why="Ti = tau, so tau's tolerance"),
})


@lesson("04-imc-tuning", ("Kc", "Ti"))
def grade_imc_tuning(ctx: LessonContext) -> dict[str, Outcome]:
    """Kc by Eq. (7) and Ti = tau, recomputed from the student's step file and tau_cl."""
    from labkit.tuning import imc_tuning

    ident, rel = _step_identification(ctx)
    out: dict[str, Outcome] = {}
    try:
        tau_cl = ctx.number("tau_cl", positive=True)
        note = ""
    except ItemError as exc:
        tau_cl, note = None, f" [{exc}; used the paper's tau_cl = tau]"
    cands, cand_models = {}, []
    for m in ident.methods:
        cands[f"{m.method}, td=0"] = imc_tuning(m.K, m.tau, 0.0, tau_cl=tau_cl)
        cand_models.append(m)
        if m.td > 0:
            cands[f"{m.method}, td={m.td:.3g} s"] = imc_tuning(m.K, m.tau, m.td, tau_cl=tau_cl)
            cand_models.append(m)
    pct = {k: {"Eq. (7) with the percent gain K%/% instead of K in (rad/s)/V": g.Kc * m.K / m.K_percent}
           for (k, g), m in zip(cands.items(), cand_models)}
    kc = _closest(ctx, "Kc", {k: g.Kc for k, g in cands.items()}, "V/(rad/s)", rel, pct)
    out["Kc"] = Outcome(kc.status, kc.reason + note)
    out["Ti"] = _closest(ctx, "Ti", {m.method: m.tau for m in ident.methods}, "s", rel)
    return out


# --- lesson 02: inertia --------------------------------------------------------------------
TOLERANCES.update({
    "02-inertia.J_load": Tolerance(0.01, why="pure arithmetic on the parts in the student's load file "
                                             "(Sect. 2 formulas); 1 % allows rounding"),
    "02-inertia.J_estimated": Tolerance(0.02, why="J = tau (Ks^2 + B Ra) / Ra with tau read at 63.2 % of the "
                                                  "student's step file, as the notebook's check (2 %)"),
    "02-inertia.J_motor": Tolerance(0.05, why="J_m = J - J_L is a small difference of two larger numbers; "
                                              "5 % of J_m, as the notebook's check"),
})


@lesson("02-inertia", ("J_load", "J_estimated", "J_motor"))
def grade_inertia(ctx: LessonContext) -> dict[str, Outcome]:
    """J_load from the student's load file (parts as measured), J_estimated from the time
    constant of the student's step file, J_motor = J_estimated - J_load (paper, Sect. 2)."""
    import json

    from labkit.errors import ParameterError
    from labkit.experiments import tau_63
    from labkit.inertia import Load, estimate_inertia
    from labkit.params import EMG30

    load_path, load_rel = ctx.data_file((".json",))
    try:
        load = Load.from_dict(json.loads(load_path.read_text(encoding="utf-8")))
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{load_rel!r} is not valid JSON ({exc.msg})") from None
    except ParameterError as exc:
        raise DataFileError(f"{load_rel!r}: {exc}") from None
    out = {"J_load": ctx.compare("J_load", load.J, unit="kg m^2", source=load_rel)}
    step_path, step_rel = ctx.data_file((".csv",))

    def j_total(p):
        df = read_table(p, ("t", "omega"))
        tau = tau_63(df["t"].to_numpy(float), df["omega"].to_numpy(float))
        return estimate_inertia(tau, EMG30.Ra, EMG30.Ks, EMG30.B)

    J_est = ctx.grader.cached("J_from_tau63", step_path, j_total)
    out["J_estimated"] = ctx.compare("J_estimated", J_est, unit="kg m^2", source=step_rel)
    out["J_motor"] = ctx.compare("J_motor", J_est - load.J, unit="kg m^2",
                                 source=f"{step_rel} and {load_rel}")
    return out


# --- lesson 05: windup -----------------------------------------------------------------------
TOLERANCES.update({
    "05-windup.overshoot_none": Tolerance(0.05, atol=1.0, why="overshoot [%] of the shaft speed in the "
                                          "student's scenario file; the file holds controller-rate samples "
                                          "(50 ms), the lesson the 1 ms plant rate: the peak differs by "
                                          "well under 1 point"),
    "05-windup.overshoot_conditional": Tolerance(0.05, atol=1.0, why="as overshoot_none"),
    "05-windup.settling_none": Tolerance(0.05, why="2 % settling time [s]; plus one sample time of the "
                                                   "file (the settling instant is only known to a sample)"),
    "05-windup.settling_conditional": Tolerance(0.05, why="as settling_none"),
})


def read_runs(path: Path):
    """A scenario file of :func:`labkit.closedloop.save_runs`: (DataFrame, metadata dict)."""
    import io

    import pandas as pd

    text = path.read_text(encoding="utf-8")
    meta = {}
    body = []
    for line in text.splitlines(keepends=True):
        if line.lstrip().startswith("#"):
            k, sep, v = line.lstrip()[1:].partition(":")
            if sep:
                meta[k.strip()] = v.strip()
        else:
            body.append(line)
    try:
        df = pd.read_csv(io.StringIO("".join(body)))
    except (ValueError, pd.errors.ParserError) as exc:
        raise DataFileError(f"{path.name!r} is not a readable CSV ({exc}).") from None
    bad = [c for c in df.columns if df[c].dtype.kind not in "iuf"]
    if bad or df.empty or "t" not in df.columns or "setpoint" not in df.columns:
        raise DataFileError(f"{path.name!r} is not a scenario file of labkit.closedloop.save_runs "
                            f"(columns t, setpoint, omega_<mode>, ... of numbers; got {list(df.columns)!r}).")
    if df.isna().any().any():
        raise DataFileError(f"{path.name!r} has empty cells; save the runs again.")
    return df, meta


def run_metrics(df, mode: str, sample_time: float) -> dict:
    """Step metrics (:func:`labkit.closedloop.step_metrics`) of one run in a scenario file."""
    import numpy as np

    from labkit.closedloop import ClosedLoopResult, step_metrics

    key = mode.replace("-", "_")
    cols = [f"y_{key}", f"omega_{key}", f"u_{key}"]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise DataFileError(f"the scenario file has no run {mode!r} (columns {missing!r} missing).")
    t = df["t"].to_numpy(float)
    sp = df["setpoint"].to_numpy(float)
    y, om, u = (df[c].to_numpy(float) for c in cols)
    z = np.zeros_like(t)
    # the file's controller-rate shaft speed stands in for the plant-rate one
    res = ClosedLoopResult(t=t, setpoint=sp, y=y, omega=om, u=u, u_unsat=u, P=z, I=z, D=z, t_fine=t,
                           omega_fine=om, v_fine=u, i_fine=z, setpoint_fine=sp, sample_time=sample_time,
                           output_limits=(float(u.min()), float(u.max())), anti_windup=mode)
    return step_metrics(res)


@lesson("05-windup", ("overshoot_none", "settling_none", "overshoot_conditional", "settling_conditional"))
def grade_windup(ctx: LessonContext) -> dict[str, Outcome]:
    """Overshoot [%] and 2 % settling time [s] without and with conditional integration,
    recomputed from the runs in the student's scenario file."""
    path, rel = ctx.data_file()
    df, meta = read_runs(path)
    try:
        Ts = float(meta.get("sample_time", "nan"))
    except ValueError:
        Ts = math.nan
    if not (math.isfinite(Ts) and Ts > 0):
        Ts = float(df["t"].diff().median())
    out = {}
    for mode in ("none", "conditional"):
        m = ctx.grader.cached(f"run_metrics:{mode}", path, lambda p, mode=mode: run_metrics(df, mode, Ts))
        out[f"overshoot_{mode}"] = ctx.compare(f"overshoot_{mode}", m["overshoot"], unit="%",
                                               source=f"{rel} ({mode})")
        base = TOLERANCES[f"05-windup.settling_{mode}"]
        if math.isfinite(m["settling_time"]):
            out[f"settling_{mode}"] = ctx.compare(f"settling_{mode}", m["settling_time"], unit="s",
                                                  source=f"{rel} ({mode})", tol=Tolerance(base.rtol, atol=1.01 * Ts))
        else:
            out[f"settling_{mode}"] = Outcome(FAIL, f"the {mode} run in {rel} never settles within 2 %; "
                                                    "no settling time to compare")
    return out


# --- lesson 07: model vs measurement -----------------------------------------------------------
#: Accepted error of each fitted effect parameter against the answer key: ``(rtol, atol)``
#: (``atol`` in the parameter's unit; ``None``: relative to the effect's magnitude, see below).
#: Set from labkit's own diagnosis of 5 mystery files per effect (seeds 100-104, 3000 samples,
#: ``labkit.diagnose``), about 1.5x the largest error seen, because a fit from speed alone
#: cannot separate some parameters (labkit.fit, "identifiability"): voltage- and time-like
#: parameters come out within 1 %, torque-like ones up to ~25 % low (they trade off with Tc
#: and B), the current limit ~40 % low, the thermal gain up to 2x high.
EFFECT_PARAM_TOLERANCES: dict[str, tuple[float, float]] = {
    "u_dead": (0.05, 0.0), "v_max": (0.05, 0.0), "t_delay": (0.05, 0.002),
    "dT_break": (0.35, 0.0), "T_load": (0.35, 0.0), "dTc": (0.35, 0.0), "dB": (0.35, 0.0),
    "T_sin": (0.35, None), "T_cos": (0.35, None), "ripple_n": (0.0, 0.5),
    "i_max": (0.55, 0.0), "thermal_tau": (0.35, 0.0), "thermal_gain": (1.5, 0.0),
    "counts_per_rev": (0.0, 0.5), "count_phase": (0.0, 0.1),
}
#: Parameters whose size is the vector magnitude of a group (ripple: sqrt(T_sin^2 + T_cos^2)):
#: their ``atol`` is ``rtol`` times that magnitude, so a near-zero component is not judged alone.
_VECTOR_GROUPS = {"T_sin": ("T_sin", "T_cos"), "T_cos": ("T_sin", "T_cos")}
#: Parameters that wrap around (period): the encoder's count phase [counts].
_CYCLIC = {"count_phase": 1.0}

TOLERANCES.update({
    "07-model-vs-measurement.rmse_before": Tolerance(0.02, why="RMSE [rad/s] of the student's fitted base "
                                                               "model simulated on their mystery file"),
    "07-model-vs-measurement.rmse_after": Tolerance(0.02, why="RMSE [rad/s] of the student's fitted model "
                                                              "with the effect, simulated on their file"),
})


def _key_for(ctx: LessonContext):
    """(key or None, the mystery file's path, its recorded name); ItemError without keys."""
    path, rel = ctx.data_file()
    keys = ctx.grader.keys
    if keys is None:
        return None, path, rel
    return keys.for_file(path), path, rel


def _model_from(params: dict, effect: str | None):
    """The motor model a fit's flat ``params`` describe (base: Ks, J, B, Tc [, Ra]; plus the effect's).

    Base parameters not in ``params`` keep the EMG30 datasheet values, as in
    :func:`labkit.fit.fit_inverse_dynamics` (Ra, La fixed from the datasheet).
    """
    from labkit.effects import REGISTRY, create
    from labkit.model import MotorModel
    from labkit.params import EMG30, UNITS

    if not isinstance(params, dict):
        raise ItemError(f"the fitted parameters must be a dict of name -> number, got {params!r:.80}")
    vals = {}
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ItemError(f"fitted parameter {k!r} = {v!r} is not a finite number")
        vals[k] = float(v)
    base = {k: v for k, v in vals.items() if k in UNITS and k not in ("gear_ratio", "counts_per_rev", "v_supply")}
    effects = ()
    if effect and effect != "none":
        if effect not in REGISTRY:
            raise ItemError(f"unknown effect {effect!r}")
        names = {p.name for p in REGISTRY[effect].parameters}
        effects = (create(effect, **{k: v for k, v in vals.items() if k in names}),)
    try:
        return MotorModel(EMG30.replace(**base), effects)
    except LabkitError as exc:
        raise ItemError(f"the fitted parameters do not make a valid model: {exc}") from None


def _effect_param_outcome(ctx: LessonContext, key: dict, claimed: str) -> Outcome:
    truth = key.get("params", {})
    if claimed != key["effect"]:
        return Outcome(FAIL, f"parameters of the wrong effect ({claimed!r}; the key says {key['effect']!r})")
    if not truth:
        return Outcome(PASS, "no hidden effect, no parameters to check")
    got = ctx.values.get("effect_params")
    if not isinstance(got, dict):
        return Outcome(FAIL, f"missing: effect_params must be a dict of name -> number, got {got!r:.60}")
    from labkit.effects import REGISTRY

    specs = {p.name: p for p in REGISTRY[claimed].parameters} if claimed in REGISTRY else {}
    bad, ok = [], []
    for name, true in truth.items():
        v = got.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            bad.append(f"{name} missing or not a number ({v!r})")
            continue
        spec = specs.get(name)
        if spec is not None and not spec.bounds[0] <= v <= spec.bounds[1]:
            bad.append(f"{name} {_fmt(v)} is outside its possible range {spec.bounds!r} {spec.unit}")
            continue
        rtol, atol = EFFECT_PARAM_TOLERANCES.get(name, (0.35, 0.0))
        if atol is None:
            group = _VECTOR_GROUPS[name]
            atol = rtol * math.hypot(*(truth.get(g, 0.0) for g in group))
        lim = max(rtol * abs(true), atol)
        diff = abs(v - true)
        if name in _CYCLIC:  # a phase in counts: 0.98 and 0.02 are 0.04 apart
            diff = min(diff % _CYCLIC[name], -diff % _CYCLIC[name])
        if diff <= lim:
            ok.append(f"{name} {_fmt(v)}")
        else:
            bad.append(f"{name} {_fmt(v)} vs key {_fmt(true)} (allowed +/-{lim:.3g})")
    if bad:
        return Outcome(FAIL, "; ".join(bad))
    return Outcome(PASS, f"{', '.join(ok)} within tolerance of the key {key.get('key_file', '')}".rstrip())


@lesson("07-model-vs-measurement", ("effect", "effect_params", "rmse_before", "rmse_after"))
def grade_model_vs_measurement(ctx: LessonContext) -> dict[str, Outcome]:
    """The hidden effect and its parameters against the instructor's answer key (matched to the
    student's mystery file by SHA-256, not refitted); the RMSE before and after recomputed by
    simulating the student's fitted models on their file."""
    from labkit.fit import evaluate

    key, path, rel = _key_for(ctx)
    out: dict[str, Outcome] = {}
    claimed = ctx.values.get("effect")
    if key is None:
        if ctx.grader.keys is None:
            why = Outcome(SKIP, "no answer keys given (grade with --key KEYS_DIR)")
        else:
            why = Outcome(FAIL, f"{rel} matches none of the {len(ctx.grader.keys)} answer keys: not a mystery "
                                "file handed out (or it was edited)")
        out["effect"] = out["effect_params"] = why
    elif not isinstance(claimed, str) or not claimed:
        out["effect"] = out["effect_params"] = Outcome(FAIL, f"missing: effect must be a name, got {claimed!r}")
    elif claimed == key["effect"]:
        out["effect"] = Outcome(PASS, f"{claimed} is the hidden effect ({key.get('key_file', 'key')})")
        out["effect_params"] = _effect_param_outcome(ctx, key, claimed)
    else:
        out["effect"] = Outcome(FAIL, f"{claimed!r}, but the hidden effect is {key['effect']!r} "
                                      f"({key.get('key_file', 'key')})")
        out["effect_params"] = _effect_param_outcome(ctx, key, claimed)
    # RMSE before / after: the student's own fitted models simulated on their own file
    data = None
    for item, pkey, eff in (("rmse_before", "params_before", None), ("rmse_after", "params_after", claimed)):
        if pkey not in ctx.values:
            out[item] = Outcome(FAIL, f"missing: {ctx.lesson} exported no {pkey!r} (the fitted parameters "
                                      f"{item} is recomputed from)")
            continue
        try:
            model = _model_from(ctx.values[pkey], eff if isinstance(eff, str) else None)
            if data is None:
                data = read_table(path, ("t", "u", "omega"))
            ref = evaluate(data, model)["rmse"]
        except ItemError as exc:
            out[item] = Outcome(FAIL, str(exc))
            continue
        out[item] = ctx.compare(item, ref, unit="rad/s", source=f"{rel} with the exported {pkey}")
    if claimed != "none" and out["rmse_after"].passed \
            and out["rmse_before"].passed and ctx.values["rmse_after"] >= ctx.values["rmse_before"]:
        out["rmse_after"] = Outcome(FAIL, f"rmse_after {_fmt(ctx.values['rmse_after'])} is not below rmse_before "
                                          f"{_fmt(ctx.values['rmse_before'])}: the effect did not improve the model")
    return out
