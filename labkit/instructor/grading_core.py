"""The vocabulary of grading, shared by the grader and the lesson checkers (no import of either).

:class:`Outcome` (pass / fail / skip and why), :class:`Tolerance`, :class:`LessonContext` (one
exported lesson of one submission, its data files verified) and :class:`Lesson` (a lesson's items
and the function grading them). :mod:`labkit.instructor.grading_lessons` builds the explicit
registry ``LESSONS`` from these; :mod:`labkit.instructor.grading` runs it over a class.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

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


def fmt(x: float) -> str:
    return f"{x:.4g}"


def typical_mistakes(reference: float, specific: dict[str, float] | None) -> dict[str, float]:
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
    grader : labkit.instructor.grading.Grader
        For the shared cache and the answer keys.
    folder : Path
        The submission folder.
    tolerances : dict
        ``lesson.item`` -> :class:`Tolerance` (the registry's ``TOLERANCES``).
    """

    lesson: str
    values: dict
    files: list[Path]
    rel: list[str]
    grader: object
    folder: Path
    tolerances: dict = field(default_factory=dict)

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
        """Grade the exported ``item`` against ``reference`` with ``tolerances[lesson.item]``.

        ``mistakes`` maps a description of a typical mistake to the value it
        gives; a failing answer close to one (same tolerance) is named in the reason.
        """
        tol = tol or self.tolerances[f"{self.lesson}.{item}"]
        try:
            a = self.number(item)
        except ItemError as exc:
            return Outcome(FAIL, str(exc))
        u = f" {unit}" if unit else ""
        src = f" from {source}" if source else ""
        if tol.accepts(a, reference):
            return Outcome(PASS, f"{item} {fmt(a)}{u} matches {fmt(reference)}{u} recomputed{src}")
        off = f"{abs(a - reference) / abs(reference):.0%} off" if reference else f"{abs(a - reference):.3g}{u} off"
        why = ""
        for label, value in typical_mistakes(reference, mistakes).items():
            if tol.accepts(a, value):
                why = f"; looks like {label}"
                break
        return Outcome(FAIL, f"{item} {fmt(a)}{u} but {fmt(reference)}{u} recomputed{src} "
                             f"({off}, {tol.describe(unit)} allowed{why})")


@dataclass(frozen=True)
class Lesson:
    """How one lesson is graded: its items and the function that grades them."""

    name: str
    items: tuple[str, ...]
    grade: Callable[[LessonContext], dict[str, Outcome]]
    doc: str = ""
    #: an exercise a class may leave out: not exported is skipped, not failed (exported, it is graded)
    optional: bool = False


