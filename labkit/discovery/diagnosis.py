"""The result of a diagnosis: :class:`Candidate` (one effect added and refitted), :class:`Diagnosis`
(baseline, candidates, chain, verdict, equivalents) and its words (the report and the explanation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from labkit.errors import ParameterError
from labkit.measurement.data import Data
from labkit.motor.effects import REGISTRY
from labkit.motor.model import MotorModel
from labkit.fitting.output_error import FitResult
from labkit.discovery import names, rule
from labkit.discovery.rule import BIC_THRESHOLD, RULE
from labkit.discovery.fitters import DEFAULT_FITTER, Fitter
from labkit.discovery.unexplained import UNEXPLAINED, ResidualCheck

@dataclass
class Candidate:
    """One effect added to a model and refitted; ``delta_bic`` and ``improvement`` against that model."""

    effect: str
    fit: FitResult
    delta_bic: float
    improvement: float          # relative RMSE reduction against the model it extends
    #: read from the data's lattice (an encoder coarser than declared), not fitted: no dynamics changed
    from_lattice: bool = False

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

    @property
    def k(self) -> int:
        return self.fit.k

    @property
    def accepted(self) -> bool:
        """Passes the rule: a fitted addition by dBIC and RMSE gain, a lattice finding by its dBIC alone."""
        if self.from_lattice:
            return self.delta_bic < BIC_THRESHOLD
        return rule.passes(self.delta_bic, self.improvement)


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _clean(d: dict) -> dict:
    return {k: _num(v) for k, v in d.items()}


def _current(fit) -> dict:
    """``{"rmse_current": A}`` for a fit that compared a logged current too, else ``{}``."""
    v = getattr(fit, "current_rmse", None)
    return {} if v is None else {"rmse_current": _num(v)}


def _clean_entry(d: dict) -> dict:
    return {k: (_num(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v) for k, v in d.items()}


@dataclass
class Diagnosis:
    """The result of :func:`diagnose`.

    Attributes
    ----------
    baseline : FitResult
        The model the search starts from, fitted.
    candidates : list of Candidate
        Round 1: each effect added to the baseline, ranked by the rule (best first).
    verdict : str
        First effect of the best chain; else ``"unexplained"`` when the residual is not the noise (no
        effect of the candidates explains what is left), or ``"none"`` when it is.
    explanation : str
        Why, in words (and which explanations the run cannot tell apart).
    chain : list of Candidate
        The best chain, in order; ``delta_bic``/``improvement`` of each step against the previous model.
    equivalents : dict of str -> list of str
        For an effect of the chain, the effects that can replace it with predictions within the noise and
        a dBIC within 10 (the run cannot tell them apart).
    tried : list of list of Candidate
        For each step of the chain, every effect tried from the chain's previous model.
    alternatives : dict of str -> dict of str -> FitResult
        For an effect ``e`` of the chain, the fitted models with another effect in place of ``e``.
    noise : float
        Speed noise estimate [rad/s].
    residual : ResidualCheck
        The final model's residual against the noise floor of each channel: ``unexplained`` is it
        when it is not the noise (then the verdict is ``"unexplained"`` if no effect passed).
    contradicts : dict
        Declared motor values (``# J:``) the final fit moves beyond their uncertainty:
        ``{key: {"declared", "fitted", "stderr", "unit"}}`` (empty when none).
    fits : int
        Number of model fits the search made.
    unit : str
        Unit of the RMSE: ``rad/s`` (speed), ``N m`` or ``N`` (torque-input runs: the torque residual).
    """

    baseline: FitResult
    candidates: list[Candidate]
    verdict: str
    explanation: str
    seconds: float = 0.0
    rule: str = RULE
    data: Data | None = field(default=None, repr=False)
    chain: list[Candidate] = field(default_factory=list)
    equivalents: dict[str, list[str]] = field(default_factory=dict)
    tried: list[list[Candidate]] = field(default_factory=list, repr=False)
    alternatives: dict[str, dict[str, FitResult]] = field(default_factory=dict, repr=False)
    noise: float = float("nan")
    fits: int = 0
    unit: str = "rad/s"
    #: the final model's residual against the data's noise (labkit.discovery.unexplained)
    residual: ResidualCheck | None = field(default=None, repr=False)
    #: declared motor values the final fit moves beyond their uncertainty (labkit.discovery.declared)
    contradicts: dict[str, dict] = field(default_factory=dict)
    #: effects not tried because a run like this cannot tell them from the base model -> why
    not_tried: dict[str, str] = field(default_factory=dict)

    @property
    def unexplained(self) -> ResidualCheck | None:
        """The final residual when it is not the noise (the model still fails), else None."""
        return self.residual if self.residual is not None and not self.residual.consistent else None

    @property
    def best(self) -> Candidate | None:
        return self.candidates[0] if self.candidates else None

    @property
    def extended(self) -> MotorModel:
        """The model of the best chain (fitted), or the baseline's when the verdict is ``none``."""
        return self.chain[-1].fit.model if self.chain else self.baseline.model

    def candidate(self, name: str) -> Candidate:
        """The round-1 candidate ``name``."""
        for c in self.candidates:
            if c.effect == name:
                return c
        raise ParameterError(f"{name!r} was not a candidate; candidates: {[c.effect for c in self.candidates]!r}.")

    def to_json(self) -> dict:
        """The ``labkit diagnose --json`` object (no NaN: non-finite numbers are ``None``)."""
        return {
            "baseline": {"rmse": _num(self.baseline.rmse), "fit_percent": _num(self.baseline.fit_percent),
                         **_current(self.baseline), "params": _clean(self.baseline.params)},
            "candidates": [{"effect": c.effect, "rmse": _num(c.rmse), "fit_percent": _num(c.fit_percent),
                            **_current(c.fit), "delta_bic": _num(c.delta_bic), "params": _clean(c.params)}
                           for c in self.candidates],
            "verdict": self.verdict,
            "chain": [{"effect": c.effect, "rmse": _num(c.rmse), "fit_percent": _num(c.fit_percent),
                       **_current(c.fit), "delta_bic": _num(c.delta_bic), "params": _clean(c.params)}
                      for c in self.chain],
            "equivalents": {k: list(v) for k, v in self.equivalents.items()},
            "unexplained": self.unexplained.to_json() if self.unexplained is not None else None,
            "residual": self.residual.summary() if self.residual is not None else None,
            "contradicts": {k: _clean_entry(v) for k, v in self.contradicts.items()},
            "not_tried": dict(self.not_tried),
        }

    def table(self):
        """Ranked round-1 candidates as a DataFrame (effect, RMSE, fit %, dBIC, RMSE change)."""
        import pandas as pd

        rows = [{"effect": "(baseline: " + (", ".join(self.baseline.effects) or "base model") + ")",
                 "rmse": self.baseline.rmse, "fit_percent": self.baseline.fit_percent, "dBIC": 0.0,
                 "rmse_change_%": 0.0}]
        for c in self.candidates:
            rows.append({"effect": c.effect, "rmse": c.rmse, "fit_percent": c.fit_percent, "dBIC": c.delta_bic,
                         "rmse_change_%": -100 * c.improvement})
        return pd.DataFrame(rows)

    def staircase(self) -> list[tuple[str, float]]:
        """``(model label, RMSE [rad/s])`` along the chain, the baseline first (for the staircase plot)."""
        steps = [("base" + "".join(f" + {e}" for e in self.baseline.effects), self.baseline.rmse)]
        for c in self.chain:
            steps.append((f"+ {c.effect}", c.rmse))
        return steps

    def report(self) -> str:
        """Human-readable ranked table, the chain as a staircase of RMSE, verdict and explanation."""
        cur = getattr(self.baseline, "current_rmse", None) is not None

        def amps(fit) -> str:
            v = getattr(fit, "current_rmse", None)
            return "" if not cur else (f" {v:12.4g}" if v is not None else f" {'':12s}")

        lines = [f"{'effect':22s} {'RMSE [' + self.unit + ']':>12s}" + (f" {'RMSE i [A]':>12s}" if cur else "")
                 + f" {'fit %':>7s} {'dBIC':>10s} {'RMSE change':>12s}",
                 f"{'(baseline)':22s} {self.baseline.rmse:12.4g}{amps(self.baseline)} {self.baseline.fit_percent:7.2f} "
                 f"{0.0:10.1f} {'':>12s}"]
        for c in self.candidates:
            lines.append(f"{c.effect:22s} {c.rmse:12.4g}{amps(c.fit)} {c.fit_percent:7.2f} {c.delta_bic:10.1f} "
                         f"{-100 * c.improvement:+11.1f}%")
        lines.append("")
        lines.append("chain (RMSE staircase):" if self.chain else "chain: none (no addition passes the rule)")
        if self.chain:
            top = max(self.baseline.rmse, 1e-300)
            for j, (label, r) in enumerate(self.staircase()):
                bar = "#" * max(1, int(round(30 * r / top)))
                step = "" if j == 0 else (f"  {-100 * self.chain[j - 1].improvement:+.1f} %, "
                                          f"dBIC {self.chain[j - 1].delta_bic:+.0f}")
                lines.append(f"  {label:26s} {r:10.4g} {self.unit}  {bar}{step}")
        lines.append("")
        lines.append(f"verdict: {self.verdict}")
        lines.append(self.explanation)
        if self.residual is not None:
            lines.append(("unexplained: " if self.unexplained is not None else "residual: ") + self.residual.words())
        for c in self.chain:
            lines.append(f"fitted {c.effect}: " + _fitted_params(c))
        lines.append(f"rule: {self.rule}")
        return "\n".join(lines)


def _fitted_params(c: Candidate) -> str:
    cls = REGISTRY[c.effect]
    fixed = set(getattr(cls, "fixed", ())) | set(getattr(cls, "choices", {}))
    ps = []
    for p in cls.parameters:
        if p.name not in c.params:      # a fitter with its own parameterisation (torque input)
            continue
        v, s = c.params[p.name], c.stderr.get(p.name, 0.0)
        unit = getattr(c.fit, "units", {}).get(p.name, p.unit)
        if p.name in getattr(c.fit, "held", ()):
            tag = " (held: not fitted)"
        else:
            tag = f" +/- {s:.2g}" if s > 0 else (" (set from the data)" if p.name in fixed else " (at a bound)")
        ps.append(f"{p.name} = {v:.4g}{tag} {unit}")
    return "; ".join(ps)




def explain(base: FitResult, cands: list[Candidate], chain: list[Candidate], equivalents: dict,
             alternatives: dict, noise: float, fitter: Fitter = DEFAULT_FITTER,
             residual: ResidualCheck | None = None) -> str:
    u = fitter.unit
    left = residual is not None and not residual.consistent
    if not cands:
        if left:
            return f"No candidate effects left to try, and {residual.words()}: some physics is missing from the model."
        return "No candidate effects left to try."
    if not chain:
        best = cands[0]
        text = (f"No candidate pays for its extra parameters: the best, {best.effect}, changes the RMSE by "
                f"{-100 * best.improvement:+.1f} % (dBIC {best.delta_bic:+.1f}, needs < -10 and >= 5 %)")
        if left:
            return (text + f". Yet the residual is not the noise: {residual.words()}. Some physics is missing "
                           f"that none of the candidates describes (verdict {UNEXPLAINED}, not none).")
        return text + f", so the residuals ({base.rmse:.3g} {u}) are best read as noise."
    first = chain[0]
    if first.from_lattice:
        words = [f"The encoder is coarser than declared: {first.fit.notes[-1]}. This is read from the data's "
                 "lattice, not from a residual (the counter's phase cannot be followed when the shaft's angle "
                 "wanders by more than a count, so no fit of the counts can show it); it changes no dynamics"]
        rest = chain[1:]
        if rest:
            words.append(f"then {rest[0].effect} lowers the RMSE from {base.rmse:.3g} to {rest[0].rmse:.3g} {u} "
                         f"({100 * rest[0].improvement:.0f} % less, dBIC {rest[0].delta_bic:+.0f})")
            rest = rest[1:]
    else:
        words = [f"Adding {first.effect} ({REGISTRY[first.effect].summary}) lowers the RMSE from {base.rmse:.3g} "
                 f"to {first.rmse:.3g} {u} ({100 * first.improvement:.0f} % less) and its information criterion "
                 f"by {-first.delta_bic:.0f}, well past the 10 its extra parameters must pay"]
        rest = chain[1:]
    for c in rest:
        words.append(f"then {c.effect} lowers it to {c.rmse:.3g} {u} ({100 * c.improvement:.0f} % less, "
                     f"dBIC {c.delta_bic:+.0f})")
    text = "; ".join(words) + "."
    final = chain[-1].fit
    for c in chain:
        if c.effect in equivalents:
            text += " " + _tie_words(c.effect, final, equivalents[c.effect], alternatives[c.effect], noise,
                                     fitter)
    if first.effect not in equivalents and not first.from_lattice:
        runner = next((o for o in cands if o.effect != first.effect), None)
        if runner is not None and runner.rmse > first.rmse:
            text += f" The runner-up, {runner.effect}, reaches only {runner.rmse:.3g} {u}."
    if left:
        text += (f" After the chain {residual.words()}: the chain helps, but some physics is still missing "
                 "that none of the candidates describes.")
    return text


def _tie_words(effect: str, final: FitResult, others: list[str], swaps: dict, noise: float,
               fitter: Fitter = DEFAULT_FITTER) -> str:
    parts = []
    for name in others:
        f = swaps[name]
        if (effect, name) == (names.FRICTION, names.LOAD) and "T_load" in f.params and "dTc" in final.params:
            parts.append(f"A constant load of {f.params['T_load']:.3g} {f.units.get('T_load', 'N m')} "
                         "smaller than the Coulomb friction gives exactly this model (forward friction "
                         "Tc - T_load, reverse Tc + T_load): such a load never turns the shaft by itself, so "
                         "the run shows it only as friction that differs with the direction, and labkit calls it "
                         "asymmetric_friction. A load larger than the friction would turn the shaft at u = 0; "
                         f"to tell them apart: {names.SEPARATE_HINTS[frozenset((effect, name))]}.")
            continue
        hint = names.SEPARATE_HINTS.get(frozenset((effect, name)), "a run with other levels, steps and reversals")
        parts.append(f"{effect} and {name} explain this run equally well (the two models' predictions differ "
                     f"by {names.rms_difference(final, f, fitter.output):.2g} {fitter.unit} RMS, below the noise of "
                     f"{noise:.2g} {fitter.unit}; RMSE {final.rmse:.3g} and {f.rmse:.3g} {fitter.unit}): the data "
                     "cannot decide between them, and "
                     f"{effect} is named because the rule ranks it first. What would separate them: {hint} "
                     f"(`labkit diagnose FILE --separate {effect},{name} --out plan.csv` designs that run).")
    return " ".join(parts)


