"""Check cells: tell a student whether an answer is right, and why.

Each check prints one line starting with a tick or a cross, then the reason,
and returns a :class:`CheckResult` (truthy when right) so tests and graders can use it too.
"""

from __future__ import annotations

import math

from labkit.lessons.printing import say


class CheckResult:
    """The outcome of a check: truthy when right; ``message`` holds the printed line.

    In a notebook it shows nothing more (the line is already printed), so a
    check cell does not end with a stray ``True``/``False``.
    """

    def __init__(self, ok: bool, message: str) -> None:
        self.ok = bool(ok)
        self.message = message

    def __bool__(self) -> bool:
        return self.ok

    def __eq__(self, other) -> bool:
        if isinstance(other, CheckResult):
            return self.ok == other.ok
        return self.ok == other

    def __hash__(self) -> int:
        return hash(self.ok)

    def __repr__(self) -> str:
        return f"CheckResult(ok={self.ok}, message={self.message!r})"

    def _ipython_display_(self) -> None:
        pass


def _say(ok: bool, message: str) -> CheckResult:
    say(message, hang=2)          # wrapped at spaces: a long reason does not break inside a word
    return CheckResult(ok, message)


def _fmt(x) -> str:
    return f"{x:.4g}" if isinstance(x, (int, float)) else repr(x)


def check_close(name: str, answer, expected: float, rtol: float = 0.05, *, unit: str = "",
                why: str = "", hint: str = "", atol: float = 0.0) -> CheckResult:
    """Compare a student's number with the value labkit computes from the same data.

    Parameters
    ----------
    name : what the number is, e.g. ``"J_load"``
    answer : the student's value
    expected : the reference value (computed, never typed in)
    rtol : accepted relative error (default 5 %)
    unit : unit to print
    why : one sentence on where the reference comes from
    hint : what to look at when the answer is off
    atol : also accepted: an absolute error up to this (in ``unit``; default 0), for references
        that can be 0 or are known to a step only (a count, a sample)
    """
    u = f" {unit}" if unit else ""
    in_unit = f" (in {unit})" if unit else ""
    if answer is None or answer is Ellipsis:
        return _say(False, f"✗ {name}: no answer yet. Replace the ... with your value{in_unit}.")
    try:
        a = float(answer)
    except (TypeError, ValueError):
        return _say(False, f"✗ {name}: {answer!r} is not a number. Enter a number{in_unit}, without quotes.")
    if not math.isfinite(a):
        return _say(False, f"✗ {name}: {a!r} is not finite.")
    err = abs(a - expected) / max(abs(expected), 1e-300)
    if err <= rtol or abs(a - expected) <= atol:
        within = f"within {rtol:.0%}" + (f" or {_fmt(atol)}{u}" if atol else "")
        return _say(True, f"✓ {name} = {_fmt(a)}{u} is right (reference {_fmt(expected)}{u}, {within}). {why}".rstrip())
    direction = "high" if a > expected else "low"
    ratio = a / expected if expected else math.inf
    extra = ""
    for factor, label in ((2.0, "a factor 2"), (4.0, "a factor 4"), (1e3, "a factor 1000 (units?)"),
                          (1e4, "a factor 10^4 (cm^2 vs m^2?)"), (1e6, "a factor 10^6 (units?)")):
        if abs(ratio / factor - 1) < rtol or abs(ratio * factor - 1) < rtol:
            extra = f" You are off by {label}."
            break
    allowed = f"{rtol:.0%}" + (f" or {_fmt(atol)}{u}" if atol else "")
    off = f"{err:.0%} off" if expected else f"{_fmt(abs(a - expected))}{u} off"
    return _say(False, f"✗ {name} = {_fmt(a)}{u} is too {direction}: the reference is {_fmt(expected)}{u} "
                       f"({off}, {allowed} allowed).{extra} {hint}".rstrip())


#: How a cell that waits for an answer starts its message (the browser tests look for it).
WAITING = "⏳"


def _unanswered(value) -> bool:
    return value is None or value is Ellipsis


def answered(exercise: str, shows: str = "", **answers) -> bool:
    """Whether the answers a cell's result would give away are set; if not, say what to do first.

    A cell that prints or plots a result the student is asked for runs its display only once
    the answer is in::

        if answered("Exercise 2", "the simulation's 63.2 % time", tau_from_plot=tau_from_plot):
            print(f"63.2 % time from the simulation: {measured:.4f} s")

    Parameters
    ----------
    exercise : what to answer first, as the lesson names it ("Exercise 2", "Exercises 1-3")
    shows : what the cell shows once answered (said in the message)
    **answers : the answer variables by name; ``...`` or None means not answered yet

    Returns
    -------
    bool
        True when every answer is set. Otherwise False, after printing one line that starts
        with :data:`WAITING` and names the answers still missing.
    """
    missing = [name for name, value in answers.items() if _unanswered(value)]
    if not missing:
        return True
    what = f" to see {shows}" if shows else ""
    say(f"{WAITING} Answer {exercise} first (set {', '.join(missing)}), then run this cell again{what}.", hang=2)
    return False
