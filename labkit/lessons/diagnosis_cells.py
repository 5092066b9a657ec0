"""Lesson 07's diagnosis cells: :func:`reveal` (the tool's answer, only after the student's),
:func:`plot_chain` (the RMSE staircase of the best chain) and :func:`unexplained_regions` (where a fitted
model's residual is not the noise, for the residual plots)."""

from __future__ import annotations

import numpy as np

from labkit.discovery.diagnosis import Diagnosis
from labkit.discovery.search import diagnose
from labkit.discovery.unexplained import UNEXPLAINED, check_residual
from labkit.measurement.data import as_data
from labkit.lessons.printing import say
from labkit.motor.effects import CATALOGUE


def reveal(answer, data, diagnosis: Diagnosis | None = None) -> Diagnosis | None:
    """Show the tool's diagnosis, but only once the student has committed to an answer.

    ``answer`` is the student's effect name (or ``"none"``, or ``"unexplained"``: something outside the
    catalogue). With the ``...``
    placeholder nothing is revealed (a cross is printed) and ``None`` returned.
    Otherwise the ranked table and verdict are printed, with whether the
    student's answer agrees with the tool (the tool can be wrong too: the
    instructor's key decides).
    """
    if answer is Ellipsis or answer is None:
        say("✗ No answer yet: set MY_ANSWER to the effect you think is hidden (or 'none'), then run this "
            "cell again to see what labkit diagnose says.", hang=2)
        return None
    if not isinstance(answer, str) or (answer not in CATALOGUE and answer not in ("none", UNEXPLAINED)):
        say(f"✗ {answer!r} is not an effect name; use one of {list(CATALOGUE)!r}, 'none' or "
            f"{UNEXPLAINED!r} (something outside the catalogue).", hang=2)
        return None
    d = diagnosis or diagnose(data)
    say(d.report())
    if answer == d.verdict:
        print(f"\n✓ You and labkit diagnose agree: {answer}.")
    else:
        say(f"\n✗ Your answer is {answer!r}, labkit diagnose says {d.verdict!r}. Look again at the residual "
            "plots of both models; your instructor's key decides.", hang=2)
    return d


def plot_chain(ax, diagnosis: Diagnosis) -> None:
    """The RMSE staircase of the best chain on ``ax``: one bar per model version, each step labelled with
    its RMSE change and dBIC (notebook 07)."""
    steps = diagnosis.staircase()
    x = np.arange(len(steps))
    ax.bar(x, [r for _, r in steps], color=["0.6"] + ["C0"] * (len(steps) - 1))
    ax.step(x, [r for _, r in steps], where="mid", color="C3", lw=1.2)
    ax.set_xticks(x, [label.replace(" + ", "\n+ ") for label, _ in steps], fontsize=9)
    for j, c in enumerate(diagnosis.chain, start=1):
        ax.annotate(f"{-100 * c.improvement:+.0f} %\ndBIC {c.delta_bic:+.0f}", (j, c.rmse), ha="center",
                    va="bottom", fontsize=9)
    ax.set(ylabel="RMSE [rad/s]", title="error along the chain (verdict: " + diagnosis.verdict + ")")


def unexplained_regions(data, fit) -> list[dict]:
    """Where ``fit``'s residual on ``data`` is not the noise: the ``where`` entries of
    :func:`labkit.discovery.unexplained.check_residual` (empty when the residual is the noise), for
    ``plot_residuals(axes, c, where=...)``. It names patterns and ranges, never an effect."""
    return check_residual(as_data(data), fit).where
