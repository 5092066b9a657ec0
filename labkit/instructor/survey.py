"""The course survey: the paper's questionnaire, its statistics (Table 3) and chart (Fig. 8).

The paper (Sect. 4) asked 67 students 7 questions on a 5-point Likert scale,
1 = Nothing important ... 5 = Very important, and reported per question the
median, mean, mode, minimum and maximum (Table 3) and the distribution of the
answers (Fig. 8). This module does the same for any such survey file.

Input file
----------
CSV with a header row whose cells are the question texts, then one row per
respondent, one column per question, each cell an answer 1-5 or blank.

* Lines before the header that start with ``#`` are comments (e.g. where the
  file came from) and are skipped.
* A blank cell (or only spaces) is a **missing answer**: not counted in ``n``
  and left out of the statistics. A row that is blank in every column is not a
  respondent (e.g. a trailing empty line) and is skipped.
* A cell that is not a whole number 1-5 (``6``, ``0``, ``3.5``, ``x``, ``n/a``)
  is **reported** as a :class:`Problem` with its row and question and left out.
  ``4.0`` counts as 4. Cells beyond the header's last column are reported too.
* ``row`` numbers are line numbers of the file, counting from 1 (the header is
  row 1 when there are no comment lines), as a spreadsheet numbers its rows.
* The delimiter is ``,``; if the header has no comma but has ``;`` (a common
  spreadsheet export), ``;`` is used.

Statistics (per question, over its valid answers)
-------------------------------------------------
``n`` (number of valid answers), ``median`` (for an even ``n`` the mean of the
two middle answers, so it can be x.5), ``mean``, ``mode``, ``min``, ``max``.

**Mode tie rule**: when several answers are equally most frequent, ``mode`` is
the *lowest* of them (the same rule as ``scipy.stats.mode`` and pandas'
``Series.mode().iloc[0]``); all tied values are kept in
:attr:`QuestionStats.modes` and the printed table marks the tie. With no
valid answers every statistic is ``None`` (``null`` in JSON) and ``n`` is 0.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labkit.errors import DataFileError

#: The scale (paper, Sect. 4): only 1, 5 and the words for 3 and 4 appear in
#: the paper's text ("Indifferent", "Important"); "Of little importance" for 2
#: is this course's wording.
LIKERT = {
    1: "Nothing important",
    2: "Of little importance",
    3: "Indifferent",
    4: "Important",
    5: "Very important",
}
SCALE = tuple(LIKERT)

#: The paper's seven questions (Sect. 4), "the importance given to: ...".
PAPER_QUESTIONS = (
    "Axis control in the course",
    "Laboratory work for learning the axis control concepts",
    "Representativity of the laboratory work in the course content about axes motion control",
    "Representativity of the laboratory work regarding to potential skills acquired by students",
    "Testing hardware algorithms developed for the study of axes motion control",
    "Realistic simulation before testing the hardware",
    "The choice of the case study about movement control and if the DC motor study was suitable",
)


@dataclass(frozen=True)
class Problem:
    """An answer that was left out: where it is and why."""

    row: int
    question: str
    value: str
    reason: str

    def __str__(self) -> str:
        return f"row {self.row}, {self.question!r}: {self.value!r} {self.reason}; left out"


@dataclass
class SurveyData:
    """Answers read from a survey file.

    Attributes
    ----------
    questions : list of str
        Question texts (the header).
    answers : ndarray, shape (respondents, questions)
        Valid answers 1-5 as floats; NaN where missing or left out.
    rows : list of int
        File row of each respondent.
    problems : list of Problem
        Cells left out, with the reason.
    """

    questions: list[str]
    answers: np.ndarray
    rows: list[int] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)
    source: str = ""

    def counts(self) -> np.ndarray:
        """Number of answers of each value 1..5 per question, shape (questions, 5)."""
        a = self.answers
        return np.array([[int(np.sum(a[:, q] == v)) for v in SCALE] for q in range(a.shape[1])], dtype=int)


@dataclass(frozen=True)
class QuestionStats:
    """One row of the paper's Table 3 (plus ``n`` and every tied mode)."""

    question: str
    n: int
    median: float | None
    mean: float | None
    mode: int | None
    min: int | None
    max: int | None
    modes: tuple[int, ...] = ()

    def as_json(self) -> dict:
        """The object of the ``--json`` output (exactly these keys)."""
        return {"question": self.question, "n": self.n, "median": self.median, "mean": self.mean,
                "mode": self.mode, "min": self.min, "max": self.max}


def _parse_answer(cell: str):
    """``(value, None)`` for a valid answer, ``(None, None)`` for blank, ``(None, reason)`` otherwise."""
    s = cell.strip()
    if not s:
        return None, None
    try:
        x = float(s)
    except ValueError:
        return None, "is not a number (answers are 1-5; leave the cell blank for no answer)"
    if not math.isfinite(x) or x != int(x):
        return None, "is not a whole number on the 1-5 scale"
    v = int(x)
    if v not in LIKERT:
        return None, "is out of range (the scale is 1-5)"
    return v, None


def parse_survey(text: str, source: str = "<text>") -> SurveyData:
    """Parse survey CSV text; see the module docstring for the format.

    Raises
    ------
    DataFileError
        For an empty file, a missing header, blank or duplicated question texts.
    """
    lines = text.splitlines(keepends=True)
    skip = 0
    while skip < len(lines) and (lines[skip].lstrip().startswith("#") or not lines[skip].strip()):
        skip += 1
    if skip == len(lines):
        raise DataFileError(
            f"survey {source!r} has no header row; the first line must hold the question texts, "
            "one per column, then one row per respondent."
        )
    from labkit.safefiles import csv_rows

    header_line = lines[skip]
    delim = ";" if ("," not in header_line and ";" in header_line) else ","
    reader = csv_rows("".join(lines[skip:]), source, what="survey", delimiter=delim, first_line=skip + 1,
                      max_rows=MAX_RESPONDENTS + 1)
    _, header = next(reader)
    questions = [h.strip() for h in header]
    if len(questions) > MAX_QUESTIONS:
        raise DataFileError(f"survey {source!r} has {len(questions):,} questions, over the limit of {MAX_QUESTIONS}; "
                            "is this the right file (one column per question, one row per respondent)?")
    for k, q in enumerate(questions):
        if not q:
            raise DataFileError(
                f"survey {source!r}: column {k + 1} of the header (row {skip + 1}) is blank; "
                "every column needs its question text."
            )
    seen: dict[str, int] = {}
    for k, q in enumerate(questions):
        if q in seen:
            raise DataFileError(
                f"survey {source!r}: question {q!r} appears twice in the header (columns {seen[q] + 1} "
                f"and {k + 1}); give each column its own question text."
            )
        seen[q] = k
    nq = len(questions)
    answers: list[list[float]] = []
    rows: list[int] = []
    problems: list[Problem] = []
    for row, cells in reader:
        if len(cells) > nq + 50:
            raise DataFileError(f"survey {source!r} row {row} has {len(cells):,} cells for {nq} question(s); is this "
                                "the right file (one column per question)?")
        if not any(c.strip() for c in cells):
            continue
        vals = [math.nan] * nq
        for k, cell in enumerate(cells):
            if k >= nq:
                if cell.strip():
                    problems.append(Problem(row, f"column {k + 1}", cell, "is beyond the last question"))
                continue
            v, why = _parse_answer(cell)
            if why:
                problems.append(Problem(row, questions[k], cell, why))
            elif v is not None:
                vals[k] = float(v)
        answers.append(vals)
        rows.append(row)
    if not answers:
        raise DataFileError(f"survey {source!r} has a header ({nq} question(s), the first {questions[0]!r:.60}) but "
                            "no respondent rows; is this the right file (one row per respondent below the header)?")
    arr = np.array(answers, dtype=float).reshape(len(answers), nq)
    return SurveyData(questions=questions, answers=arr, rows=rows, problems=problems, source=source)


#: Up-front limits on a survey file (a course survey: tens to hundreds of respondents, a few questions;
#: the paper's has 67 and 7): its size [bytes], its questions and its respondents. A wrong file (a
#: 45 MB export, 20,000 columns) is refused at once, naming the limit, instead of running for minutes.
MAX_SURVEY_BYTES = 10 * 1024 * 1024
MAX_QUESTIONS = 200
MAX_RESPONDENTS = 100_000


def read_survey(path: str | os.PathLike) -> SurveyData:
    """Read a survey CSV file (see the module docstring for the format); at most :data:`MAX_SURVEY_BYTES`,
    :data:`MAX_QUESTIONS` questions and :data:`MAX_RESPONDENTS` respondents, every cell at most
    :data:`labkit.safefiles.CSV_FIELD_MAX` characters."""
    from labkit.safefiles import read_regular

    p = Path(path)
    if not os.path.lexists(p):
        raise DataFileError(f"no survey file at {str(p)!r}; check the path.")
    if p.is_dir():
        raise DataFileError(f"{str(p)!r} is a folder; give the survey's CSV file.")
    data = read_regular(p, max_bytes=MAX_SURVEY_BYTES, what="survey")  # regular files only, size-limited
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFileError(
            f"survey {str(p)!r} is not UTF-8 text (byte {exc.start}); save it from the spreadsheet as "
            "'CSV UTF-8'."
        ) from None
    return parse_survey(text, source=str(p))


def question_stats(question: str, values) -> QuestionStats:
    """Table 3 statistics of one question's answers (NaN = missing); mode ties -> lowest value."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return QuestionStats(question, 0, None, None, None, None, None, ())
    counts = np.array([np.sum(v == s) for s in SCALE])
    top = counts.max()
    modes = tuple(int(s) for s, c in zip(SCALE, counts) if c == top)
    return QuestionStats(
        question=question,
        n=int(v.size),
        median=float(np.median(v)),
        mean=float(np.mean(v)),
        mode=modes[0],
        min=int(v.min()),
        max=int(v.max()),
        modes=modes,
    )


def summarize(data: SurveyData) -> list[QuestionStats]:
    """Per-question statistics (the paper's Table 3), in the file's column order."""
    return [question_stats(q, data.answers[:, k]) for k, q in enumerate(data.questions)]


def to_json(stats: list[QuestionStats]) -> dict:
    """``{"questions": [{"question", "n", "median", "mean", "mode", "min", "max"}, ...]}``."""
    return {"questions": [s.as_json() for s in stats]}


def format_table(stats: list[QuestionStats]) -> str:
    """A plain-text Table 3: one line per question."""

    def f(x, nd=2):
        if x is None:
            return "-"
        return f"{x:.{nd}f}" if isinstance(x, float) else str(x)

    lines = [f"{'#':>2}  {'n':>4} {'median':>6} {'mean':>5} {'mode':>6} {'min':>3} {'max':>3}  question"]
    for k, s in enumerate(stats, 1):
        mode = f(s.mode) + ("*" if len(s.modes) > 1 else "")
        q = s.question if len(s.question) <= 60 else s.question[:57] + "..."
        lines.append(f"{k:>2}  {s.n:>4} {f(s.median, 1):>6} {f(s.mean):>5} {mode:>6} {f(s.min):>3} {f(s.max):>3}  {q}")
    if any(len(s.modes) > 1 for s in stats):
        ties = "; ".join(f"question {k}: {', '.join(map(str, s.modes))}" for k, s in enumerate(stats, 1)
                         if len(s.modes) > 1)
        lines.append(f"* tie for the most frequent answer ({ties}); the lowest is shown.")
    return "\n".join(lines)


#: Colours of the five answers, red (1) through grey (3) to blue (5).
COLOURS = ("#b2182b", "#ef8a62", "#bababa", "#67a9cf", "#2166ac")


def plot_diverging(data: SurveyData, ax=None, title: str = "Response distribution (cf. the paper's Fig. 8)"):
    """Diverging stacked bar chart of the answers, one bar per question (the paper's Fig. 8).

    Each bar shows the share [%] of that question's valid answers at each scale
    point; the neutral answer (3) is split around 0 %, answers 1-2 extend left
    and 4-5 right, so a bar's balance shows at a glance.

    Returns
    -------
    matplotlib Figure (pyplot-free; save it with ``fig.savefig``).
    """
    from labkit.live import new_figure

    counts = data.counts()
    nq = len(data.questions)
    if ax is None:
        fig, ax = new_figure(1, 1, figsize=(10, 1.0 + 0.62 * nq))
    else:
        fig = ax.figure
    n = counts.sum(axis=1)
    share = np.divide(100.0 * counts, n[:, None], out=np.zeros(counts.shape), where=n[:, None] > 0)
    y = np.arange(nq)[::-1]
    left = -(share[:, 0] + share[:, 1] + share[:, 2] / 2)
    for j, value in enumerate(SCALE):
        w = share[:, j]
        ax.barh(y, w, left=left, color=COLOURS[j], edgecolor="white", height=0.7,
                label=f"{value} {LIKERT[value]}")
        for yy, ww, ll in zip(y, w, left):
            if ww >= 6:
                ax.text(ll + ww / 2, yy, f"{ww:.0f}", ha="center", va="center", fontsize=9,
                        color="white" if j in (0, 4) else "black")
        left = left + w
    labels = [f"{k}. " + textwrap.shorten(q, 70, placeholder="...") for k, q in enumerate(data.questions, 1)]
    ax.set_yticks(y, ["\n".join(textwrap.wrap(lbl, 38)) for lbl in labels], fontsize=9)
    for yy, nn in zip(y, n):
        ax.annotate(f"n={nn}", (1.0, yy), xycoords=("axes fraction", "data"), xytext=(4, 0),
                    textcoords="offset points", va="center", fontsize=9)
    lim = max(50.0, float(np.max(np.abs(np.r_[left, -(share[:, 0] + share[:, 1] + share[:, 2] / 2)]))) + 5)
    ax.set_xlim(-lim, lim)
    ax.axvline(0, color="black", lw=0.8)
    ticks = np.arange(-100, 101, 25)
    ticks = ticks[np.abs(ticks) <= lim]
    ax.set_xticks(ticks, [f"{abs(t):.0f}" for t in ticks])
    ax.set_xlabel("share of answers [%]  (left: 1-2 and half of 3, right: half of 3 and 4-5)")
    ax.set_title(title)
    handles, texts = ax.get_legend_handles_labels()
    fig.legend(handles, texts, ncol=5, loc="outside lower center", fontsize=9, frameon=False)
    return fig


@dataclass
class SurveyReport:
    """Everything ``labkit survey`` produces."""

    data: SurveyData
    stats: list[QuestionStats]
    figure_path: Path | None = None

    def to_json(self) -> dict:
        return to_json(self.stats)


def analyse(path: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
            force: bool = True) -> SurveyReport:
    """Read a survey, compute Table 3 and, if ``out_dir`` is given, save the Fig. 8 chart there.

    The chart is saved as ``<file stem>-distribution.png`` in ``out_dir`` (created if
    missing), written to a temporary file and renamed into place; ``force=False`` refuses
    to replace an existing chart (``labkit survey`` without ``--force``).
    """
    from labkit.safefiles import atomic_path, check_output

    chart = Path(out_dir) / f"{Path(path).stem}-distribution.png" if out_dir is not None else None
    if chart is not None and chart.parent.is_dir():
        check_output(chart, force=force, what="survey chart", named=False)
    data = read_survey(path)
    report = SurveyReport(data, summarize(data))
    if chart is not None:
        chart.parent.mkdir(parents=True, exist_ok=True)
        fig = plot_diverging(data)
        with atomic_path(chart, force=force, what="survey chart", named=False) as tmp:
            fig.savefig(tmp, dpi=120, format="png")
        report.figure_path = chart
    return report


# --- example data (generated, for the instructor notebook and tests) ---------

#: Answer probabilities (for 1..5) per paper question used to *generate* the
#: example survey. Invented so that the medians look like the paper's text says
#: (at least "Important" except question 4, "Indifferent"); not the paper's data.
_EXAMPLE_PROBS = (
    (0.00, 0.03, 0.12, 0.45, 0.40),
    (0.00, 0.03, 0.10, 0.42, 0.45),
    (0.02, 0.06, 0.25, 0.45, 0.22),
    (0.05, 0.20, 0.40, 0.25, 0.10),
    (0.00, 0.02, 0.10, 0.38, 0.50),
    (0.00, 0.01, 0.06, 0.30, 0.63),
    (0.01, 0.05, 0.18, 0.46, 0.30),
)
EXAMPLE_SEED = 2016
EXAMPLE_N = 67


def example_survey_text(n: int = EXAMPLE_N, seed: int = EXAMPLE_SEED) -> str:
    """A **generated** example survey as CSV text (the paper's questions, invented answers).

    ``n`` respondents (default 67, the paper's sample size), drawn with a seeded
    RNG from :data:`_EXAMPLE_PROBS`; about 2 % of the answers are left blank and
    two cells hold typing mistakes (``6`` and ``x``), so the file also shows how
    missing and invalid answers are handled. Comment lines at the top say it is
    generated and how.
    """
    rng = np.random.default_rng(seed)
    buf = io.StringIO()
    buf.write(f"# EXAMPLE DATA, GENERATED (not the paper's answers): labkit.instructor.survey.write_example_survey("
              f"n={n}, seed={seed})\n")
    buf.write("# Likert scale 1 = Nothing important ... 5 = Very important; blank = no answer\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PAPER_QUESTIONS)
    cells = np.empty((n, len(PAPER_QUESTIONS)), dtype=object)
    for q, probs in enumerate(_EXAMPLE_PROBS):
        cells[:, q] = rng.choice(SCALE, size=n, p=probs).astype(str)
    blank = rng.random(cells.shape) < 0.02
    cells[blank] = ""
    if n >= 10:
        cells[n // 3, 3] = "6"
        cells[(2 * n) // 3, 5] = "x"
    for r in range(n):
        w.writerow(cells[r])
    return buf.getvalue()


def write_example_survey(path: str | os.PathLike, n: int = EXAMPLE_N, seed: int = EXAMPLE_SEED) -> Path:
    """Write :func:`example_survey_text` to ``path``; returns the path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(example_survey_text(n, seed), encoding="utf-8")
    return p


def dumps(stats: list[QuestionStats]) -> str:
    """The ``--json`` output as one line of text."""
    return json.dumps(to_json(stats), allow_nan=False)
