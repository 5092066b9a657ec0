"""Which physical effect is missing from the model? Try each, refit, and judge fairly.

:func:`diagnose` fits the current model (by default the paper's base model) to
a measurement, then for every candidate effect of the catalogue adds it,
refits *all* parameters (the base ones and the effect's), and ranks the
candidates by an information criterion that charges for the extra parameters.

The rule (documented here and printed by ``labkit diagnose``)
-------------------------------------------------------------
For a model with ``k`` fitted parameters and residual sum of squares ``SSE``
over ``N`` samples, the Bayesian information criterion with Gaussian errors is
``BIC = N ln(SSE / N) + k ln(N)``. Output-error residuals are often
correlated, which makes ``N`` overstate the evidence, so ``N`` is replaced by
the effective sample size ``N_eff = N (1 - rho1) / (1 + rho1)`` (``rho1`` the
lag-1 autocorrelation of the candidate's residuals, taken >= 0)::

    dBIC = N_eff ln(SSE_candidate / SSE_baseline) + (k_candidate - k_baseline) ln(N_eff)

``N_eff`` is the same for all candidates of one diagnosis: that of the best
fit's residuals (the closest to white). Candidates are ranked by ``dBIC`` (most
negative first), except that a candidate with fewer parameters within 10 of the
best takes first place: the evidence cannot separate them, so the simpler
explanation wins (a constant ``load_torque``, for instance, is exactly an
asymmetric Coulomb friction while the shaft turns). The verdict is the
best candidate only if ``dBIC < -10`` ("very strong" evidence on the scale of
Kass & Raftery, 1995) **and** it lowers the RMSE by at least
:data:`MIN_IMPROVEMENT` (5 %: an improvement too small to see on a plot is not a
diagnosis; the fixed ``L_a / R_a`` of the datasheet, for instance, can differ enough
from the real one that a sub-millisecond ``delay`` lowers the RMSE by 1-3 % on data
with no hidden effect); otherwise the verdict is ``none``. On data whose residuals are only
noise, an extra parameter lowers ``SSE`` by a chi-square amount of about 1
sample's worth, far from paying ``ln(N_eff)`` ~ 8 plus the margin of 10.

After a verdict, :func:`diagnose` can be run again from ``result.extended``
(the model with the found effect), so a second hidden effect is found in turn;
:func:`diagnose_all` does that until the verdict is ``none``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.errors import ParameterError
from labkit.identification.fit import Data, FitResult, Simulator, as_data, fit_model, fit_with_effect
from labkit.motor.model import MotorModel

#: dBIC below which a candidate is a verdict.
BIC_THRESHOLD = -10.0
#: a candidate with fewer parameters whose dBIC is within this of the best one is ranked first.
OCCAM_MARGIN = 10.0
#: smallest relative RMSE reduction that counts as a diagnosis.
MIN_IMPROVEMENT = 0.05

RULE = ("verdict = best candidate if dBIC = N_eff ln(SSE_c/SSE_0) + dk ln(N_eff) < -10 and its RMSE is "
        ">= 5 % lower; else none (N_eff = N (1 - rho1)/(1 + rho1) of the best fit; a simpler candidate "
        "within 10 of the best ranks first)")


@dataclass
class Candidate:
    """One candidate effect, added to the baseline and refitted."""

    effect: str
    fit: FitResult
    delta_bic: float
    improvement: float          # relative RMSE reduction against the baseline

    @property
    def rmse(self) -> float:
        return self.fit.rmse

    @property
    def fit_percent(self) -> float:
        return self.fit.fit_percent

    @property
    def params(self) -> dict:
        return self.fit.params

    @property
    def stderr(self) -> dict:
        return self.fit.stderr


@dataclass
class Diagnosis:
    """The result of :func:`diagnose`."""

    baseline: FitResult
    candidates: list[Candidate]
    verdict: str
    explanation: str
    seconds: float = 0.0
    rule: str = RULE
    data: Data | None = field(default=None, repr=False)

    @property
    def best(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None

    @property
    def extended(self) -> MotorModel:
        """The model to start the next diagnosis from: baseline + verdict (fitted), or the baseline."""
        if self.verdict == "none":
            return self.baseline.model
        return self.candidate(self.verdict).fit.model

    def candidate(self, name: str) -> Candidate:
        for c in self.candidates:
            if c.effect == name:
                return c
        raise ParameterError(f"{name!r} was not a candidate; candidates: {[c.effect for c in self.candidates]!r}.")

    def to_json(self) -> dict:
        """The ``labkit diagnose --json`` object."""
        def clean(d):
            return {k: (float(v) if math.isfinite(v) else None) for k, v in d.items()}

        return {
            "baseline": {"rmse": float(self.baseline.rmse), "fit_percent": float(self.baseline.fit_percent),
                         "params": clean(self.baseline.params)},
            "candidates": [{"effect": c.effect, "rmse": float(c.rmse), "fit_percent": float(c.fit_percent),
                            "params": clean(c.params)} for c in self.candidates],
            "verdict": self.verdict,
        }

    def table(self):
        """Ranked candidates as a DataFrame (effect, RMSE, fit %, dBIC, RMSE change)."""
        import pandas as pd

        rows = [{"effect": "(baseline: " + (", ".join(self.baseline.effects) or "base model") + ")",
                 "rmse": self.baseline.rmse, "fit_percent": self.baseline.fit_percent, "dBIC": 0.0,
                 "rmse_change_%": 0.0}]
        for c in self.candidates:
            rows.append({"effect": c.effect, "rmse": c.rmse, "fit_percent": c.fit_percent, "dBIC": c.delta_bic,
                         "rmse_change_%": -100 * c.improvement})
        return pd.DataFrame(rows)

    def report(self) -> str:
        """Human-readable ranked table, verdict and explanation."""
        lines = [f"{'effect':22s} {'RMSE [rad/s]':>12s} {'fit %':>7s} {'dBIC':>10s} {'RMSE change':>12s}",
                 f"{'(baseline)':22s} {self.baseline.rmse:12.4g} {self.baseline.fit_percent:7.2f} {0.0:10.1f} "
                 f"{'':>12s}"]
        for c in self.candidates:
            lines.append(f"{c.effect:22s} {c.rmse:12.4g} {c.fit_percent:7.2f} {c.delta_bic:10.1f} "
                         f"{-100 * c.improvement:+11.1f}%")
        lines.append("")
        lines.append(f"verdict: {self.verdict}")
        lines.append(self.explanation)
        if self.verdict != "none":
            c = self.candidate(self.verdict)
            cls = REGISTRY[self.verdict]
            ps = []
            fixed = set(getattr(cls, "fixed", ())) | set(getattr(cls, "choices", {}))
            for p in cls.parameters:
                v, s = c.params[p.name], c.stderr.get(p.name, 0.0)
                tag = f" +/- {s:.2g}" if s > 0 else (" (set from the data)" if p.name in fixed else " (at a bound)")
                ps.append(f"{p.name} = {v:.4g}{tag} {p.unit}")
            lines.append("fitted: " + "; ".join(ps))
        lines.append(f"rule: {self.rule}")
        return "\n".join(lines)


def _rank(cands: list[Candidate]) -> list[Candidate]:
    """Sort by dBIC; a simpler candidate within :data:`OCCAM_MARGIN` of the best takes first place."""
    cands = sorted(cands, key=lambda c: (c.delta_bic, c.rmse))
    if len(cands) > 1:
        lead = cands[0]
        simpler = [c for c in cands[1:] if c.fit.k < lead.fit.k and c.delta_bic < lead.delta_bic + OCCAM_MARGIN]
        if simpler:
            first = min(simpler, key=lambda c: (c.fit.k, c.delta_bic))
            cands.remove(first)
            cands.insert(0, first)
    return cands


def _delta_bic(base: FitResult, cand: FitResult, n_eff: float | None = None) -> float:
    n_eff = cand.n_eff if n_eff is None else n_eff
    ratio = max(cand.sse, 1e-300) / max(base.sse, 1e-300)
    return float(n_eff * math.log(ratio) + (cand.k - base.k) * math.log(n_eff))


def diagnose(data, model: MotorModel | None = None, *, candidates=None, baseline: FitResult | None = None,
             sim: Simulator | None = None) -> Diagnosis:
    """Find the effect missing from ``model`` (default: the paper's base model).

    Parameters
    ----------
    data : path, DataFrame or :class:`labkit.identification.fit.Data`
        The measurement (voltage input, speed output).
    model : MotorModel, optional
        The model to extend; its parameters are refitted first. After a verdict
        pass ``result.extended`` to look for a second effect.
    candidates : iterable of str, optional
        Effect names to try (default: the whole catalogue, minus effects already
        in ``model``).
    baseline : FitResult, optional
        An already fitted baseline (skips the baseline fit).

    Returns
    -------
    Diagnosis
        Baseline fit, candidates ranked by dBIC (best first), verdict and a
        one-sentence explanation.
    """
    t0 = time.perf_counter()
    data = as_data(data)
    sim = sim or Simulator(data)
    if baseline is None:
        if model is None:
            baseline = fit_model(data, sim=sim)
        else:
            baseline = fit_model(data, model, starts=[model], sim=sim)
    present = set(baseline.effects)
    names = list(CATALOGUE if candidates is None else candidates)
    for n in names:
        if n not in REGISTRY:
            raise ParameterError(f"unknown effect {n!r}; known effects: {list(CATALOGUE)!r}.")
    names = [n for n in names if n not in present]
    fits = [(name, fit_with_effect(data, baseline, name, sim=sim)) for name in names]
    baseline = _polish(data, baseline, fits, sim)
    # one effective sample size for every candidate, from the residuals closest to white (the best
    # fit's), so that the candidates' dBIC are comparable with each other
    n_eff = min((r for _, r in fits), key=lambda r: r.sse).n_eff if fits else baseline.n_eff
    cands = [Candidate(name, r, _delta_bic(baseline, r, n_eff), 1.0 - r.rmse / baseline.rmse) for name, r in fits]
    cands = _rank(cands)
    verdict, explanation = _verdict(baseline, cands)
    return Diagnosis(baseline, cands, verdict, explanation, time.perf_counter() - t0, data=data)


def _polish(data: Data, baseline: FitResult, fits: list, sim: Simulator) -> FitResult:
    """Refit the baseline from the base parameters of the best candidate fit.

    A candidate's refit can find a better point of the *base* parameters than the
    baseline's own search did; comparing against a baseline stuck in a worse
    point would credit the candidate with the difference. So the baseline gets
    the same chance, and the better of the two baseline fits is kept.
    """
    if not fits:
        return baseline
    best = min((r for _, r in fits), key=lambda r: r.sse)
    if best.sse >= baseline.sse:
        return baseline
    present = set(baseline.effects)
    start = MotorModel(best.model.params, tuple(e for e in best.model.effects if e.name in present))
    free = tuple(k for k in ("Ks", "J", "B", "Tc", "Ra") if k in baseline.params)
    again = fit_model(data, start, base_free=free, starts=[start], sim=sim)
    return again if again.sse < baseline.sse else baseline


def _verdict(base: FitResult, cands: list[Candidate]) -> tuple[str, str]:
    if not cands:
        return "none", "No candidate effects left to try."
    best = cands[0]
    ok = best.delta_bic < BIC_THRESHOLD and best.improvement >= MIN_IMPROVEMENT
    if ok:
        runner = cands[1] if len(cands) > 1 else None
        tail = (f"; the runner-up, {runner.effect}, reaches only {runner.rmse:.3g} rad/s" if runner else "")
        return best.effect, (
            f"Adding {best.effect} ({REGISTRY[best.effect].summary}) lowers the RMSE from {base.rmse:.3g} to "
            f"{best.rmse:.3g} rad/s ({100 * best.improvement:.0f} % less) and its information criterion by "
            f"{-best.delta_bic:.0f}, well past the 10 its extra parameters must pay{tail}.")
    return "none", (
        f"No candidate pays for its extra parameters: the best, {best.effect}, changes the RMSE by "
        f"{-100 * best.improvement:+.1f} % (dBIC {best.delta_bic:+.1f}, needs < -10 and >= 5 %), so the "
        f"residuals ({base.rmse:.3g} rad/s) are best read as noise.")


def diagnose_all(data, model: MotorModel | None = None, *, max_effects: int = 3, candidates=None) -> list[Diagnosis]:
    """Repeat :func:`diagnose` from each extended model until the verdict is ``none``.

    Returns the list of diagnoses, one per round; the last has verdict ``none``
    unless ``max_effects`` rounds all found something.
    """
    data = as_data(data)
    sim = Simulator(data)
    rounds = []
    baseline = None
    for _ in range(max_effects):
        d = diagnose(data, model, candidates=candidates, baseline=baseline, sim=sim)
        rounds.append(d)
        if d.verdict == "none":
            break
        model = d.extended
        baseline = d.candidate(d.verdict).fit
    return rounds


def residual_whiteness(fit: FitResult) -> dict:
    """Summary of how white a fit's residuals are: lag-1 autocorrelation, lags outside the 99 % band."""
    from labkit.identification.residuals import autocorrelation

    _, r, b = autocorrelation(fit.residuals, 25)
    return {"lag1": float(r[1]), "outside_99": int(np.sum(np.abs(r[1:]) > b)), "bound": float(b)}


# ----------------------------------------------------------------------------- notebook helpers

def reveal(answer, data, diagnosis: Diagnosis | None = None) -> Diagnosis | None:
    """Show the tool's diagnosis, but only once the student has committed to an answer.

    ``answer`` is the student's effect name (or ``"none"``). With the ``...``
    placeholder nothing is revealed (a cross is printed) and ``None`` returned.
    Otherwise the ranked table and verdict are printed, with whether the
    student's answer agrees with the tool (the tool can be wrong too: the
    instructor's key decides).
    """
    if answer is Ellipsis or answer is None:
        print("✗ No answer yet: set MY_ANSWER to the effect you think is hidden (or 'none'), then run this "
              "cell again to see what labkit diagnose says.")
        return None
    if not isinstance(answer, str) or (answer not in CATALOGUE and answer != "none"):
        print(f"✗ {answer!r} is not an effect name; use one of {list(CATALOGUE)!r} or 'none'.")
        return None
    d = diagnosis or diagnose(data)
    print(d.report())
    if answer == d.verdict:
        print(f"\n✓ You and labkit diagnose agree: {answer}.")
    else:
        print(f"\n✗ Your answer is {answer!r}, labkit diagnose says {d.verdict!r}. Look again at the residual "
              "plots of both models; your instructor's key decides.")
    return d
