"""Declared values are evidence: which values the file declares does the final fit contradict?

A measurement file may declare its motor (``# J: 8.1e-4``, :mod:`labkit.measurement.motorfile`).
Values it holds with ``# fixed: J`` stay as declared in every fit. The others start the fit
(and centre the ``Ks`` prior), and the fit may move them. A move beyond the fit's uncertainty and
beyond the accuracy of a declared value (:func:`labkit.discovery.rule.contradicts`) is reported:
the model fits this run only with a value the bench says is wrong, which points at physics the
model lacks (a gearbox that passes only part of the torque moves ``J`` to ``J / eta``) or at a
wrong declaration.
"""

from __future__ import annotations

import math

from labkit.discovery import rule

__all__ = ["contradictions", "contradiction_words"]


def contradictions(data, fit) -> dict[str, dict]:
    """``{key: {"declared", "fitted", "stderr", "unit"}}`` for each declared, fitted motor value the fit
    contradicts (empty when none does, or when the run declares nothing, as a torque-input run).

    Parameters
    ----------
    data : Data
        The measurement: ``motor`` (the declared values), ``motor_keys`` (which keys are declared),
        ``fixed`` (which are held).
    fit : FitResult
        The final fit (``params``, ``stderr``, ``units``, ``held``).
    """
    keys = getattr(data, "motor_keys", ()) or ()
    held = set(getattr(data, "fixed", ())) | set(getattr(fit, "held", ()))
    out: dict[str, dict] = {}
    for key in keys:
        if key in held or key not in fit.params:
            continue
        declared = float(getattr(data.motor, key))
        fitted = float(fit.params[key])
        se = float(fit.stderr.get(key, math.nan))
        if rule.contradicts(declared, fitted, se):
            out[key] = {"declared": declared, "fitted": fitted, "stderr": se if math.isfinite(se) else None,
                        "unit": fit.units.get(key, "")}
    return out


def contradiction_words(found: dict[str, dict]) -> str:
    """A sentence per contradicted value ("" when none), for the diagnosis text."""
    parts = []
    for key, c in found.items():
        rel = c["fitted"] / c["declared"] - 1 if c["declared"] else math.inf
        se = f" +/- {c['stderr']:.2g}" if c["stderr"] else ""
        parts.append(f" The fit contradicts the declared {key}: it needs {c['fitted']:.4g}{se} {c['unit']}, "
                     f"{100 * abs(rel):.0f} % {'above' if rel > 0 else 'below'} the declared {c['declared']:.4g} "
                     f"{c['unit']}. Either the value is wrong, or the model lacks physics that the fit hides in "
                     f"{key}; hold it with '# fixed: {key}' to see where the model then fails.")
    return "".join(parts)
