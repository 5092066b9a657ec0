"""Which physical effects are missing from the model? Search sets of effects, refit, judge fairly.

:func:`diagnose` fits the current model (by default the paper's base model) to a
measurement, then searches **sets** of effects from the catalogue: each effect is
added to a model, *all* parameters are refitted (the base ones and the effects'),
and the addition is kept only if it passes the rule of
:mod:`labkit.identification.rule`.

The rule (printed by ``labkit diagnose``; pure functions in :mod:`labkit.identification.rule`)
-------------------------------------------------------------------------------------------
For models with ``k`` fitted parameters and residual sums of squares ``SSE``::

    dBIC = N_eff ln(SSE_new / SSE_old) + (k_new - k_old) ln(N_eff),   N_eff = N (1 - rho1) / (1 + rho1)

(the BIC with the effective sample size of correlated output-error residuals;
``rho1`` the lag-1 autocorrelation of the residuals of the round's best fit, the
closest to white, one ``N_eff`` for all models of a round so that they are
comparable). An addition is **accepted** only if ``dBIC < -10`` against the model it
extends ("very strong" evidence, Kass & Raftery 1995) **and** it lowers that model's
RMSE by at least 5 % (an improvement too small to see on a plot is not a diagnosis:
a datasheet ``L_a / R_a`` a little off lets a sub-millisecond ``delay`` gain 1-3 % on
data with no hidden effect). Models are ranked by dBIC against the baseline, except
that a model with fewer parameters within 10 of the best ranks first (simpler
first: a constant ``load_torque`` is exactly an asymmetric Coulomb friction while the
shaft turns). On residuals that are only noise, an extra parameter lowers ``SSE`` by
about one sample's worth, far from paying ``ln(N_eff)`` ~ 8 plus the margin of 10.

The search (beam search over effect sets)
-----------------------------------------
Round 1 adds each candidate to the baseline (these are ``Diagnosis.candidates``,
ranked by the rule). The accepted ones, ranked, form the beam (the best
``beam_width`` = 3). Each later round adds every remaining candidate to every model
of the beam, warm-started from that model's fit; a set reached from two models of
the beam is fitted once (from the better-ranked one) and accepted if the addition
passes against either. Before its extensions are judged, each model of the beam is
refitted once from its best extension's parameters (and kept if better), so that an
extension is not credited with a better point of the parameters they share. Rounds
stop at ``max_effects`` = 4 effects or when no
addition passes. The **best chain** is the best-ranked of all accepted models (and
the baseline itself, which wins when no addition passes) that also passes the rule
against every smaller model of its own effects the search fitted: an effect that
helps only by the 2 % another path's fit left over is not kept (so a chain is never
"base + A + B + C" when "base + B" alone fits within 5 %). ``verdict`` is its first
effect, or ``"none"``. One-at-a-time greedy search (:func:`diagnose_all`) can take a
first effect after which nothing passes, while another first step leads to a
chain of several accepted effects; the beam keeps such first steps alive.

When the run cannot decide
--------------------------
An effect of the best chain and another effect that can replace it (the rest of the
chain kept, a model the search fitted) are **equivalent** when their predictions differ
by less than the noise and ``N_eff |ln(SSE_a / SSE_b)| < 10``
(:func:`labkit.identification.rule.equivalent`); ``Diagnosis.equivalents`` lists them,
the text says so and what would separate them, and :func:`separating_input` designs
an input that tells them apart.

Torque-input runs (current-controlled drives) are searched over the mechanical
effects only (:data:`MECHANICAL`).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from labkit.errors import DataFileError, ParameterError
from labkit.identification import canonical, rule
from labkit.identification.fit import Data, FitResult, Simulator, as_data, fit_model, fit_with_effect
from labkit.identification.rule import BIC_THRESHOLD, MIN_IMPROVEMENT, OCCAM_MARGIN, RULE  # noqa: F401
from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.motor.model import MotorModel

#: The effects a torque-input run (no driver, no electrical part) is searched over.
MECHANICAL = ("asymmetric_friction", "load_torque", "stiction", "position_ripple", "delay")
#: Default beam width and largest number of effects in a chain.
BEAM_WIDTH = 3
MAX_EFFECTS = 4

#: What would tell two often-confused effects apart (in words; ``separating_input`` designs the run).
SEPARATE_HINTS = {
    frozenset(("load_torque", "asymmetric_friction")):
        "a load acts at standstill too (with u = 0 a load larger than the friction turns the shaft "
        "backwards) and changes when the load is changed, a friction does not; a run with the load removed "
        "or changed, or slow reversals through zero speed, separates them",
    frozenset(("stiction", "deadzone")):
        "stiction holds only a shaft at rest (a moving shaft slowed by a small voltage keeps turning), a "
        "deadband cuts small voltages at any speed; lower the voltage slowly while the shaft turns",
    frozenset(("delay", "current_limit")):
        "a delay shifts every change by the same time, a current limit only slows large steps; use small "
        "and large steps",
    frozenset(("voltage_saturation", "current_limit")):
        "saturation caps the speed at high voltage for good, a current limit only during accelerations; "
        "hold a high voltage long enough to reach steady speed",
}


# ----------------------------------------------------------------------------- pluggable fitter

@dataclass(frozen=True)
class Fitter:
    """How the search fits models; pass another one (e.g. a torque-input fitter) to :func:`diagnose`.

    ``prepare(data)`` turns a DataFrame (or path) into what the other functions take;
    ``fit(data, model=None, *, starts=None, sim=None) -> FitResult`` fits a model (default: the base
    model); ``add(data, base, name, *, sim=None) -> FitResult`` adds effect ``name`` to ``base.model`` and
    refits everything; ``simulator(data)`` makes the ``sim`` object both accept (reused between fits).
    A fit result needs ``effects``, ``sse``, ``k``, ``n_eff``, ``rmse``, ``fit_percent``, ``params``,
    ``stderr`` and ``prediction[output]``, the predicted output (``unit``) compared with the data.
    """

    fit: Callable = fit_model
    add: Callable = fit_with_effect
    simulator: Callable = Simulator
    prepare: Callable = as_data
    output: str = "omega"
    unit: str = "rad/s"


DEFAULT_FITTER = Fitter()


def torque_fitter() -> Fitter:
    """The fitter of torque- or force-input runs: inverse dynamics (IDIM-LS) of
    ``labkit.identification.idim``, the mechanical model only."""
    try:
        from labkit.identification import idim
    except ImportError:
        raise DataFileError("this run's input is a torque (current-controlled drive), and this labkit has no "
                            "torque-input fitter (labkit.identification.idim); update labkit, or record the run "
                            "with a voltage command 'u' [V].") from None

    return Fitter(fit=lambda data, model=None, **kw: idim.fit_torque_model(data),
                  add=lambda data, base, name, **kw: idim.fit_torque_with_effect(data, base, name),
                  simulator=lambda data: None, prepare=idim.as_torque_data, output="tau_hat", unit="N m")


def fitter_for(data) -> Fitter:
    """:func:`torque_fitter` for a torque-input run, else the default (voltage-input, output-error) fitter."""
    return torque_fitter() if is_torque_input(data) else DEFAULT_FITTER


def is_torque_input(data) -> bool:
    """True for a torque- or force-input run (a ``torque`` column, ``input = 'torque'``; see measurement.py)."""
    attrs = getattr(data, "attrs", None)
    if isinstance(attrs, dict) and attrs.get("input") == "torque":
        return True
    columns = getattr(data, "columns", ())
    if "torque" in columns or "force" in columns:
        return True
    if getattr(data, "input", None) == "torque":
        return True
    if hasattr(data, "tau") and not hasattr(data, "u"):
        return True
    return getattr(data, "torque", None) is not None


def candidate_effects(data, candidates=None, present=()) -> list[str]:
    """The effects to try: ``candidates`` (default: the catalogue; for torque-input runs
    :data:`MECHANICAL`, without ``position_ripple`` on a linear axis), minus those already in the model
    (``present``)."""
    torque = is_torque_input(data)
    attrs = getattr(data, "attrs", None)
    linear = getattr(data, "axis", None) == "linear" or (isinstance(attrs, dict) and attrs.get("axis") == "linear")
    allowed = tuple(n for n in MECHANICAL if not (linear and n == "position_ripple"))
    names = list((allowed if torque else CATALOGUE) if candidates is None else candidates)
    for n in names:
        if n not in REGISTRY:
            raise ParameterError(f"unknown effect {n!r}; known effects: {list(CATALOGUE)!r}.")
        if torque and n not in allowed:
            why = ("needs a rotary axis (periods per turn)" if n == "position_ripple" else
                   "acts on the driver or the voltage, but this run's input is a torque")
            raise ParameterError(f"effect {n!r} {why}; use mechanical effects only: {list(allowed)!r}.")
    return [n for n in dict.fromkeys(names) if n not in set(present)]


def check_excitation(data: Data) -> None:
    """Refuse a run that cannot be diagnosed: constant input (no excitation) or constant speed.

    Raises :class:`~labkit.errors.DataFileError` with one line saying what to record instead.
    """
    src = getattr(data, "source", "data")
    torque = is_torque_input(data)
    u = np.asarray(data.tau if torque and not hasattr(data, "u") else data.u, dtype=float)
    w = np.asarray(data.omega if hasattr(data, "omega") else np.gradient(data.theta, data.t), dtype=float)
    what = "torque" if torque else "voltage u"
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(w))):
        raise DataFileError(f"{src}: the input or the speed has missing (NaN) or infinite values; "
                            "remove those rows or record the run again.")
    peak_w = float(np.max(np.abs(w))) if w.size else 0.0
    span_u = float(np.ptp(u)) if u.size else 0.0
    peak_u = float(np.max(np.abs(u))) if u.size else 0.0
    tiny = 0.0 if what == "torque" else 0.01 * float(getattr(data, "v_supply", 12.0))
    if span_u <= 1e-9 * max(1.0, peak_u) or peak_u <= tiny:
        level = float(u[0]) if u.size else 0.0
        unit = "N m" if what == "torque" else "V"
        moving = (f" while the shaft moves (|omega| up to {peak_w:.3g} rad/s: something else drove it)"
                  if peak_w > 0 else "")
        raise DataFileError(f"{src}: no excitation: the {what} stays at {level!r} {unit}{moving}, so the run cannot "
                            "show how the motor responds to its input; record a run whose input changes "
                            "(steps, reversals, several levels).")
    if w.size < 20 or np.unique(w).size < 3:
        raise DataFileError(f"{src}: the speed is constant or takes fewer than 3 values "
                            f"({np.unique(w)[:3].tolist()!r}) in {w.size} samples, so no model can be compared "
                            "with it; check the speed/angle column and record a run in which the shaft "
                            "speeds up and slows down.")


# ----------------------------------------------------------------------------- results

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
        First effect of the best chain, or ``"none"``.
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
                         "params": _clean(self.baseline.params)},
            "candidates": [{"effect": c.effect, "rmse": _num(c.rmse), "fit_percent": _num(c.fit_percent),
                            "delta_bic": _num(c.delta_bic), "params": _clean(c.params)} for c in self.candidates],
            "verdict": self.verdict,
            "chain": [{"effect": c.effect, "rmse": _num(c.rmse), "fit_percent": _num(c.fit_percent),
                       "delta_bic": _num(c.delta_bic), "params": _clean(c.params)} for c in self.chain],
            "equivalents": {k: list(v) for k, v in self.equivalents.items()},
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
        lines = [f"{'effect':22s} {'RMSE [' + self.unit + ']':>12s} {'fit %':>7s} {'dBIC':>10s} {'RMSE change':>12s}",
                 f"{'(baseline)':22s} {self.baseline.rmse:12.4g} {self.baseline.fit_percent:7.2f} {0.0:10.1f} "
                 f"{'':>12s}"]
        for c in self.candidates:
            lines.append(f"{c.effect:22s} {c.rmse:12.4g} {c.fit_percent:7.2f} {c.delta_bic:10.1f} "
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


# ----------------------------------------------------------------------------- the search

@dataclass
class _Node:
    """A model of the search: the baseline plus ``effects`` (in the order added), fitted."""

    effects: tuple[str, ...]
    fit: FitResult
    parent: "_Node | None" = None
    step: Candidate | None = None      # the addition that made this node from ``parent``
    delta_bic: float = 0.0             # against the baseline (ranking)
    children: list[Candidate] = field(default_factory=list)

    @property
    def k(self) -> int:
        return self.fit.k

    @property
    def rmse(self) -> float:
        return self.fit.rmse

    def path(self) -> list["_Node"]:
        nodes, n = [], self
        while n.parent is not None:
            nodes.append(n)
            n = n.parent
        return nodes[::-1]


class _Progress:
    def __init__(self, callback, total: int) -> None:
        self.callback, self.done, self.total = callback, 0, total

    def tick(self, label: str) -> None:
        self.done += 1
        self.total = max(self.total, self.done)
        if self.callback is not None:
            self.callback(self.done, self.total, label)


def _planned(n_names: int, width: int, depth: int) -> int:
    """Upper bound on the number of fits of a search (for the progress counter)."""
    return n_names + sum(width * max(0, n_names - d) for d in range(1, depth))


def diagnose(data, model: MotorModel | None = None, *, candidates=None, baseline: FitResult | None = None,
             sim=None, max_effects: int = MAX_EFFECTS, beam_width: int = BEAM_WIDTH,
             fitter: Fitter | None = None, progress: Callable[[int, int, str], None] | None = None) -> Diagnosis:
    """Find the effects missing from ``model`` (default: the paper's base model) by a beam search.

    Parameters
    ----------
    data : path, DataFrame or :class:`labkit.identification.fit.Data`
        The measurement (voltage or torque input, speed/angle output).
    model : MotorModel, optional
        The model to extend; its parameters are refitted first.
    candidates : iterable of str, optional
        Effect names to try (default: the catalogue, or :data:`MECHANICAL` for a torque-input run),
        minus effects already in the model.
    baseline : FitResult, optional
        An already fitted baseline (skips the baseline fit).
    sim : optional
        A simulator of ``data`` made by ``fitter.simulator`` (reused between calls).
    max_effects : int
        Largest number of effects added in a chain (1 = one round, the old single verdict).
    beam_width : int
        Number of models kept and extended in each round.
    fitter : Fitter, optional
        The fitting functions (default: :func:`~labkit.identification.fit.fit_model` and
        :func:`~labkit.identification.fit.fit_with_effect`).
    progress : callable ``(done, total, label)``, optional
        Called after every fit with the number of fits done, an upper bound on the total (the search
        may stop earlier) and a label of the model just fitted.

    Returns
    -------
    Diagnosis
        Baseline, round-1 candidates ranked by the rule, the best chain, verdict (its first effect or
        ``"none"``), equivalents and an explanation.

    Raises
    ------
    DataFileError
        No excitation (constant input) or constant speed.
    """
    if max_effects < 1 or beam_width < 1:
        raise ParameterError(f"max_effects ({max_effects!r}) and beam_width ({beam_width!r}) must be >= 1.")
    t0 = time.perf_counter()
    if isinstance(data, (str, os.PathLike)):
        from labkit.identification.measurement import load_measurement

        data = load_measurement(data)
    fitter = fitter or fitter_for(data)
    data = fitter.prepare(data)
    check_excitation(data)
    sim = sim or fitter.simulator(data)
    if baseline is not None:
        present = tuple(baseline.effects)
    else:
        present = tuple(e.name for e in model.effects) if model is not None else ()
    names = candidate_effects(data, candidates, present)
    floor = data.sensor_floor() if hasattr(data, "sensor_floor") else 0.0
    # a coarser encoder than declared is read from the data's lattice, not from a residual
    lattice = _lattice_evidence(data) if LATTICE_EFFECT in names else None
    if lattice is not None:
        names = [n for n in names if n != LATTICE_EFFECT]
    bar = _Progress(progress, 1 + _planned(len(names), beam_width, max_effects))
    if baseline is None:
        baseline = fitter.fit(data, sim=sim) if model is None else fitter.fit(data, model, starts=[model], sim=sim)
        bar.tick("baseline")
    root = _Node(tuple(baseline.effects), baseline)
    # round 1: every candidate added to the baseline
    first = [(name, fitter.add(data, baseline, name, sim=sim)) for name in _ticking(names, bar)]
    polished = _polish(data, baseline, [f for _, f in first], sim, fitter)
    if polished is not baseline:
        baseline = polished
        root = _Node(tuple(baseline.effects), baseline)
    n_eff = _round_n_eff([f for _, f in first], baseline)
    all_fits = {frozenset(root.effects + (name,)): f for name, f in first}
    all_fits[frozenset(root.effects)] = baseline
    for name, f in first:
        c = _step(name, f, baseline, n_eff, floor)
        root.children.append(c)
    cands = rule.rank(root.children)
    accepted: list[_Node] = []
    beam = _admit([(root, c) for c in root.children], baseline, n_eff, beam_width, accepted)
    seen = {frozenset(n.effects) for n in beam}
    for _depth in range(2, max_effects + 1):
        if not beam:
            break
        fits: dict[frozenset, tuple[FitResult, list[_Node]]] = {}
        for parent in beam:
            for name in names:
                if name in parent.effects:
                    continue
                key = frozenset(parent.effects + (name,))
                if key in seen:
                    continue
                if key in fits:
                    fits[key][1].append(parent)       # fitted once, judged against every parent
                    continue
                fits[key] = (fitter.add(data, parent.fit, name, sim=sim), [parent])
                bar.tick(" + ".join(parent.effects + (name,)))
        if not fits:
            break
        # each parent gets the chance its children had: refit from its best child's parameters, so that
        # a child is not credited with a better point of the parameters it shares with its parent
        for parent in beam:
            kids = [f for f, parents in fits.values() if parent in parents]
            better = _polish(data, parent.fit, kids, sim, fitter)
            if better is not parent.fit:
                parent.fit = all_fits[frozenset(parent.effects)] = better
                bar.tick(" + ".join(parent.effects) + " (refit)")
                old, up = parent.step, parent.parent
                parent.step = _step(old.effect, better, up.fit, better.n_eff, floor)
                up.children[next(j for j, c in enumerate(up.children) if c is old)] = parent.step
        n_eff = _round_n_eff([v[0] for v in fits.values()], baseline)
        pairs = []
        for key, (f, parents) in fits.items():
            seen.add(key)
            all_fits[key] = f
            for parent in parents:
                added = next(iter(key - set(parent.effects)))
                c = _step(added, f, parent.fit, n_eff, floor)
                parent.children.append(c)
                pairs.append((parent, c))
        beam = _admit(pairs, baseline, n_eff, beam_width, accepted)
    best, n_eff = _best_chain(root, accepted, baseline, all_fits, floor)
    chain_nodes = best.path()
    chain = [n.step for n in chain_nodes]
    tried = [n.parent.children for n in chain_nodes] or [root.children]
    noise = float(data.noise_std()) if hasattr(data, "noise_std") else float(best.fit.rmse)
    alternatives = _alternatives(best, all_fits)
    chain, cands, tried, alternatives = _one_name(chain, cands, tried, alternatives)
    final = chain[-1].fit if chain else baseline
    equivalents = _equivalents(final, alternatives, n_eff, noise, fitter.output)
    if lattice is not None:
        step = _lattice_step(data, baseline, lattice)
        chain, cands = [step] + chain, [step] + cands
        tried = [[step]] + tried
    verdict = chain[0].effect if chain else "none"
    # the unit of the compared output: the fit's own when it says (N on a linear axis), else the fitter's
    fitter = replace(fitter, unit=getattr(baseline, "units", {}).get("rmse", fitter.unit))
    explanation = _explain(baseline, cands, chain, equivalents, alternatives, noise, fitter)
    if floor > 0:
        explanation += (f" (RMSE changes are counted above the speed sensor's own rounding, {floor:.3g} {fitter.unit} "
                        "RMS, which no model can explain: the speed is whole counts per sample.)")
    return Diagnosis(baseline, cands, verdict, explanation, time.perf_counter() - t0, data=data, chain=chain,
                     equivalents=equivalents, tried=tried, alternatives=alternatives, noise=noise, fits=bar.done,
                     unit=fitter.unit)


#: the effect the data's lattice can show by itself (a counter coarser than the declared encoder)
LATTICE_EFFECT = "encoder_quantization"


def _lattice_evidence(data) -> tuple[float, int, float] | None:
    """``(factor, moving samples, dBIC)`` when the data's counts move in steps of ``factor`` >= 2 declared
    counts (``Data.effective_counts_per_rev``, found by :mod:`labkit.identification.measurement`) and the
    evidence passes :data:`~labkit.identification.rule.BIC_THRESHOLD`; else None."""
    eff = getattr(data, "effective_counts_per_rev", None)
    if not eff or eff >= data.counts_per_rev:
        return None
    factor = data.counts_per_rev / eff
    moving = int(np.count_nonzero(np.diff(data.encoder_counts())))
    dbic = rule.lattice_delta_bic(moving, factor, data.n)
    return (factor, moving, dbic) if dbic < BIC_THRESHOLD else None


def _lattice_step(data, model_fit, lattice: tuple[float, int, float]) -> Candidate:
    """The chain's step for an encoder coarser than declared: the dynamic model is unchanged (its RMSE
    too); ``counts_per_rev`` is the resolution the data show, the evidence is that of the lattice."""
    factor, moving, dbic = lattice
    eff = float(data.effective_counts_per_rev)
    fit = replace(model_fit, params={**model_fit.params, "counts_per_rev": eff},
                  stderr={**model_fit.stderr, "counts_per_rev": 0.0},
                  units={**model_fit.units, "counts_per_rev": "counts/rev"},
                  notes=list(model_fit.notes) + [
                      f"{data.coarser_encoder}: all {moving} count changes are multiples of {factor:g} "
                      f"(dBIC {dbic:+.0f} against the declared encoder)"])
    return Candidate(LATTICE_EFFECT, fit, dbic, 0.0, from_lattice=True)


def _ticking(names, bar: _Progress):
    for name in names:
        yield name
        bar.tick(name)


def _round_n_eff(fits: list[FitResult], baseline: FitResult) -> float:
    """One effective sample size per round: that of the best fit's residuals (the closest to white)."""
    return min(fits, key=lambda r: r.sse).n_eff if fits else baseline.n_eff


def _step(name: str, f: FitResult, parent: FitResult, n_eff: float, floor: float = 0.0) -> Candidate:
    return Candidate(name, f, rule.delta_bic(f.sse, parent.sse, f.k, parent.k, n_eff),
                     rule.improvement(f.rmse, parent.rmse, floor))


def _admit(pairs, baseline: FitResult, n_eff: float, width: int, accepted: list[_Node]) -> list[_Node]:
    """Nodes of the accepted additions (one per effect set: the first parent, in beam order, whose
    addition passes), ranked by the rule against the baseline; the best ``width`` form the next beam."""
    nodes: dict[frozenset, _Node] = {}
    for parent, c in pairs:
        key = frozenset(parent.effects + (c.effect,))
        if key in nodes or not c.accepted:
            continue
        nodes[key] = _Node(parent.effects + (c.effect,), c.fit, parent, c,
                           rule.delta_bic(c.fit.sse, baseline.sse, c.fit.k, baseline.k, n_eff))
    ranked = rule.rank(list(nodes.values()))
    accepted.extend(ranked)
    return ranked[:width]


def _best_chain(root: _Node, accepted: list[_Node], baseline: FitResult, all_fits: dict,
                floor: float = 0.0) -> tuple[_Node, float]:
    """The best-ranked accepted model that also passes the rule against every smaller model of its own
    effects the search fitted (so no effect of the chain is superfluous given the others), all judged with
    one ``N_eff`` (the best fit's); the baseline (dBIC 0) wins when no model qualifies."""
    if not accepted:
        return root, baseline.n_eff
    n_eff = min(accepted, key=lambda n: n.fit.sse).fit.n_eff
    for n in accepted:
        n.delta_bic = rule.delta_bic(n.fit.sse, baseline.sse, n.fit.k, baseline.k, n_eff)
    root.delta_bic = 0.0
    for n in rule.rank([root] + accepted):
        mine = frozenset(n.effects)
        if all(rule.passes(rule.delta_bic(n.fit.sse, f.sse, n.fit.k, f.k, n_eff),
                           rule.improvement(n.fit.rmse, f.rmse, floor))
               for key, f in all_fits.items() if key < mine):
            return n, n_eff
    return root, n_eff


def _alternatives(best: _Node, all_fits: dict) -> dict[str, dict[str, FitResult]]:
    """For each effect ``e`` of the best chain, the fitted models in which another effect replaces ``e``
    (the rest of the chain kept), among those the search fitted."""
    have = frozenset(best.effects)
    out: dict[str, dict[str, FitResult]] = {}
    for c in (n.step for n in best.path()):
        rest = have - {c.effect}
        swaps = {next(iter(key - rest)): f for key, f in all_fits.items() if len(key) == len(have)
                 and rest < key and c.effect not in key}
        out[c.effect] = swaps
    return out


def _equivalents(best: FitResult, alternatives: dict, n_eff: float, noise: float,
                 output: str = "omega") -> dict[str, list[str]]:
    """For each chain effect, the effects that can replace it with predictions within the noise and a fit
    as good within the margin (:func:`labkit.identification.rule.equivalent`); ``best`` is the chain's fit."""
    out: dict[str, list[str]] = {}
    for effect, swaps in alternatives.items():
        same = []
        for name, f in sorted(swaps.items(), key=lambda kv: kv[1].sse):
            if rule.equivalent(_rms_difference(best, f, output), noise, best.sse, f.sse, n_eff):
                same.append(name)
        if same:
            out[effect] = same
    return out


def _one_name(chain: list[Candidate], cands: list[Candidate], tried: list[list[Candidate]], alternatives: dict):
    """Every model with a load below the friction under its one name, ``asymmetric_friction``
    (:mod:`labkit.identification.canonical`): in the chain (when its final model has such a load), the
    round-1 candidates and the lists tried (where the relabelled candidate and the two-parameter friction
    fit share the name, the better-ranked one is kept); the load becomes an alternative of the friction."""
    def relabel(c: Candidate) -> Candidate:
        if not canonical.load_below_friction(c.fit):
            return c
        name = canonical.FRICTION if c.effect == canonical.LOAD else c.effect
        return Candidate(name, canonical.as_friction(c.fit), c.delta_bic, c.improvement)

    def listed(cs: list[Candidate]) -> list[Candidate]:
        out, names = [], set()
        for c in map(relabel, cs):
            if c.effect not in names:
                names.add(c.effect)
                out.append(c)
        return out

    if chain and canonical.load_below_friction(chain[-1].fit):
        load_fit = chain[-1].fit
        chain = [relabel(c) for c in chain]
        swaps = {k: v for k, v in alternatives.pop(canonical.LOAD, {}).items() if k != canonical.FRICTION}
        alternatives[canonical.FRICTION] = {canonical.LOAD: load_fit, **swaps}
    return chain, listed(cands), [listed(t) for t in tried], alternatives


def _rms_difference(a: FitResult, b: FitResult, output: str = "omega") -> float:
    d = np.asarray(a.prediction[output]) - np.asarray(b.prediction[output])
    return float(np.sqrt(np.mean(d * d)))


def _polish(data: Data, baseline: FitResult, fits: list[FitResult], sim, fitter: Fitter) -> FitResult:
    """Refit a model (the baseline, or a model of the beam) from the parameters of its best extension.

    A candidate's refit can find a better point of the *base* parameters than the
    baseline's own search did; comparing against a baseline stuck in a worse
    point would credit the candidate with the difference. So the baseline gets
    the same chance, and the better of the two baseline fits is kept.
    """
    if not fits or fitter.fit is not fit_model:
        return baseline
    best = min(fits, key=lambda r: r.sse)
    if best.sse >= baseline.sse:
        return baseline
    present = set(baseline.effects)
    start = MotorModel(best.model.params, tuple(e for e in best.model.effects if e.name in present))
    free = tuple(k for k in ("Ks", "J", "B", "Tc", "Ra") if k in baseline.params)
    again = fit_model(data, start, base_free=free, starts=[start], sim=sim)
    return again if again.sse < baseline.sse else baseline


def _explain(base: FitResult, cands: list[Candidate], chain: list[Candidate], equivalents: dict,
             alternatives: dict, noise: float, fitter: Fitter = DEFAULT_FITTER) -> str:
    u = fitter.unit
    if not cands:
        return "No candidate effects left to try."
    if not chain:
        best = cands[0]
        return (f"No candidate pays for its extra parameters: the best, {best.effect}, changes the RMSE by "
                f"{-100 * best.improvement:+.1f} % (dBIC {best.delta_bic:+.1f}, needs < -10 and >= 5 %), so the "
                f"residuals ({base.rmse:.3g} {u}) are best read as noise.")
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
    return text


def _tie_words(effect: str, final: FitResult, others: list[str], swaps: dict, noise: float,
               fitter: Fitter = DEFAULT_FITTER) -> str:
    parts = []
    for name in others:
        f = swaps[name]
        if (effect, name) == (canonical.FRICTION, canonical.LOAD) and "T_load" in f.params and "dTc" in final.params:
            parts.append(f"A constant load of {f.params['T_load']:.3g} {f.units.get('T_load', 'N m')} "
                         "smaller than the Coulomb friction gives exactly this model (forward friction "
                         "Tc - T_load, reverse Tc + T_load): such a load never turns the shaft by itself, so "
                         "the run shows it only as friction that differs with the direction, and labkit calls it "
                         "asymmetric_friction. A load larger than the friction would turn the shaft at u = 0; "
                         f"to tell them apart: {SEPARATE_HINTS[frozenset((effect, name))]}.")
            continue
        hint = SEPARATE_HINTS.get(frozenset((effect, name)), "a run with other levels, steps and reversals")
        parts.append(f"{effect} and {name} explain this run equally well (the two models' predictions differ "
                     f"by {_rms_difference(final, f, fitter.output):.2g} {fitter.unit} RMS, below the noise of "
                     f"{noise:.2g} {fitter.unit}; RMSE {final.rmse:.3g} and {f.rmse:.3g} {fitter.unit}): the data "
                     "cannot decide between them, and "
                     f"{effect} is named because the rule ranks it first. What would separate them: {hint} "
                     f"(`labkit diagnose FILE --separate {effect},{name} --out plan.csv` designs that run).")
    return " ".join(parts)


def diagnose_all(data, model: MotorModel | None = None, *, max_effects: int = 3, candidates=None) -> list[Diagnosis]:
    """One-at-a-time greedy search: :func:`diagnose` with one round, repeated from each extended model
    until the verdict is ``none`` (the alternative the beam search of :func:`diagnose` improves on).

    Returns the list of diagnoses, one per round; the last has verdict ``none``
    unless ``max_effects`` rounds all found something.
    """
    data = as_data(data)
    sim = Simulator(data)
    rounds = []
    baseline = None
    for _ in range(max_effects):
        d = diagnose(data, model, candidates=candidates, baseline=baseline, sim=sim, max_effects=1)
        rounds.append(d)
        if d.verdict == "none":
            break
        model = d.extended
        baseline = d.chain[0].fit
    return rounds


def residual_whiteness(fit: FitResult) -> dict:
    """Summary of how white a fit's residuals are: lag-1 autocorrelation, lags outside the 99 % band."""
    from labkit.identification.residuals import autocorrelation

    _, r, b = autocorrelation(fit.residuals, 25)
    return {"lag1": float(r[1]), "outside_99": int(np.sum(np.abs(r[1:]) > b)), "bound": float(b)}


def plot_chain(ax, diagnosis: Diagnosis) -> None:
    """The RMSE staircase of the best chain on ``ax``: one bar per model version, each step labelled with
    its RMSE change and dBIC (notebook 07)."""
    steps = diagnosis.staircase()
    x = np.arange(len(steps))
    ax.bar(x, [r for _, r in steps], color=["0.6"] + ["C0"] * (len(steps) - 1))
    ax.step(x, [r for _, r in steps], where="mid", color="C3", lw=1.2)
    ax.set_xticks(x, [label.replace(" + ", "\n+ ") for label, _ in steps], fontsize="small")
    for j, c in enumerate(diagnosis.chain, start=1):
        ax.annotate(f"{-100 * c.improvement:+.0f} %\ndBIC {c.delta_bic:+.0f}", (j, c.rmse), ha="center",
                    va="bottom", fontsize="x-small")
    ax.set(ylabel="RMSE [rad/s]", title="error along the chain (verdict: " + diagnosis.verdict + ")")


# ----------------------------------------------------------------------------- separating two explanations

def separating_input(source, a: str, b: str, *, duration_s: float | None = None, limit: float | None = None,
                     sim=None):
    """Design an input ``(t, u)`` under which the fitted models "with ``a``" and "with ``b``" differ most.

    Parameters
    ----------
    source : Diagnosis, or data (path, DataFrame, Data)
        A diagnosis (the two models are taken from the step of its search where both were tried), or a
        measurement (the base model is fitted and each effect added to it).
    a, b : str
        The two effect names.
    duration_s : float, optional
        Length of the designed run [s] (default: that of the measurement, within 2-10 s).
    limit : float, optional
        Largest input magnitude [V] (torque input: [N m]); default the supply voltage (torque input:
        the largest torque of the run).

    Returns
    -------
    labkit.identification.separate.Plan
        ``t`` [s], ``u``, the predicted speeds of both models, their RMS difference [rad/s], the
        noise [rad/s], the ratio of the two, and which input of the family won.
    """
    from labkit.identification.separate import design

    for name in (a, b):
        if name not in REGISTRY:
            raise ParameterError(f"--separate: unknown effect {name!r}; use names from {list(CATALOGUE)!r}.")
    if a == b:
        raise ParameterError(f"--separate needs two different effects, got {a!r} twice.")
    if isinstance(source, Diagnosis):
        data = source.data
        if is_torque_input(data):
            raise ParameterError("--separate designs a voltage input by simulating the two models; this run is "
                                 "torque-input (fitted by inverse dynamics, no simulation): not supported.")
        fa, fb = _pair_fits(source, a, b)
    else:
        data = as_data(source)
        check_excitation(data)
        sim = sim or Simulator(data)
        base = fit_model(data, sim=sim)
        fa, fb = (fit_with_effect(data, base, n, sim=sim) for n in (a, b))
    return design(data, fa, fb, a, b, duration_s=duration_s, limit=limit,
                  torque=is_torque_input(data))


def _pair_fits(d: Diagnosis, a: str, b: str) -> tuple[FitResult, FitResult]:
    """The fits of the models "with ``a``" and "with ``b``": the best chain and its swap when one of them
    is in the chain, else the two round-1 candidates."""
    for x, y, flip in ((a, b, False), (b, a, True)):
        swaps = d.alternatives.get(x, {})
        if y in swaps:
            pair = (d.chain[-1].fit, swaps[y])
            return pair[::-1] if flip else pair
    fits = {c.effect: c.fit for c in d.candidates}
    if a in fits and b in fits:
        return fits[a], fits[b]
    raise ParameterError(f"{a!r} and {b!r} were not both tried in this diagnosis; tried: {list(fits)!r}.")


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
