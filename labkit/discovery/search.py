"""Which physical effects are missing from the model? Search sets of effects, refit, judge fairly.

:func:`diagnose` fits the current model (by default the paper's base model) to a
measurement, then searches **sets** of effects from the catalogue: each effect is
added to a model, *all* parameters are refitted (the base ones and the effects'),
and the addition is kept only if it passes the rule of
:mod:`labkit.discovery.rule`.

The rule (printed by ``labkit diagnose``; pure functions in :mod:`labkit.discovery.rule`)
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
effect, else ``"unexplained"`` or ``"none"`` (below). One-at-a-time greedy search (:func:`diagnose_all`) can take a
first effect after which nothing passes, while another first step leads to a
chain of several accepted effects; the beam keeps such first steps alive.

What is left
------------
After the search, the final model's residual is judged against the data's own noise
(:mod:`labkit.discovery.unexplained`, the decision in :func:`labkit.discovery.rule.residual_is_noise`):
when it is not the noise, ``Diagnosis.unexplained`` says how far above the floor and where, and the
verdict is ``"unexplained"`` if no effect passed (``"none"`` only when nothing remains). Declared motor
values the final fit contradicts are in ``Diagnosis.contradicts`` (:mod:`labkit.discovery.declared`).

When the run cannot decide
--------------------------
An effect of the best chain and another effect that can replace it (the rest of the
chain kept, a model the search fitted) are **equivalent** when their predictions differ
by less than the noise and ``N_eff |ln(SSE_a / SSE_b)| < 10``
(:func:`labkit.discovery.rule.equivalent`); ``Diagnosis.equivalents`` lists them,
the text says so and what would separate them, and :func:`separating_input` designs
an input that tells them apart.

Torque-input runs (current-controlled drives) are searched over the mechanical
effects only (:data:`MECHANICAL`).
"""


from __future__ import annotations

import os
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from labkit.errors import ParameterError
from labkit.measurement.data import Data, as_data
from labkit.motor.effects import REGISTRY
from labkit.motor.model import MotorModel
from labkit.fitting.output_error import FitResult, fit_model
from labkit.fitting.simulator import Simulator
from labkit.discovery import rule
from labkit.discovery.names import equivalent_effects, one_name
from labkit.discovery.diagnosis import Candidate, Diagnosis, explain
from labkit.discovery.fitters import Fitter, candidate_effects, check_excitation, fitter_for
from labkit.discovery.rule import BIC_THRESHOLD
from labkit.discovery.unexplained import UNEXPLAINED, check_residual
from labkit.discovery.declared import contradiction_words, contradictions

#: Default beam width and largest number of effects in a chain.
BEAM_WIDTH = 3
MAX_EFFECTS = 4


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
             fitter: Fitter | None = None, progress: Callable[[int, int, str], None] | None = None,
             jobs: int | None = None) -> Diagnosis:
    """Find the effects missing from ``model`` (default: the paper's base model) by a beam search.

    Parameters
    ----------
    data : path, DataFrame or :class:`labkit.measurement.data.Data`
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
        The fitting functions (default: :func:`~labkit.fitting.output_error.fit_model` and
        :func:`~labkit.fitting.add_effect.fit_with_effect`).
    progress : callable ``(done, total, label)``, optional
        Called after every fit with the number of fits done, an upper bound on the total (the search
        may stop earlier) and a label of the model just fitted.
    jobs : int, optional
        Fits of a round run in this many processes (default ``$LABKIT_JOBS``, else 1; see
        :func:`search_jobs`). The result is the same for any number: each fit depends only on its
        parent's fit and the effect added, and they are collected in order.

    Returns
    -------
    Diagnosis
        Baseline, round-1 candidates ranked by the rule, the best chain, verdict (its first effect, else
        ``"unexplained"`` when the residual is not the noise, or ``"none"``), equivalents, what is left
        unexplained, contradicted declared values and an explanation.

    Raises
    ------
    DataFileError
        No excitation (constant input) or constant speed.
    """
    if max_effects < 1 or beam_width < 1:
        raise ParameterError(f"max_effects ({max_effects!r}) and beam_width ({beam_width!r}) must be >= 1.")
    t0 = time.perf_counter()
    if isinstance(data, (str, os.PathLike)):
        from labkit.measurement.files import load_measurement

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
    # an effect the run cannot tell from the base model (gear_efficiency without the current and a held J)
    # is not tried, and the text says why
    not_tried = {n: why for n in names if (why := REGISTRY[n].identifiable(data))}
    names = [n for n in names if n not in not_tried]
    floor = data.sensor_floor() if hasattr(data, "sensor_floor") else 0.0
    # a coarser encoder than declared is read from the data's lattice, not from a residual
    coarse = _lattice_evidence(data)
    lattice = coarse if LATTICE_EFFECT in names else None
    if lattice is not None:
        names = [n for n in names if n != LATTICE_EFFECT]
    bar = _Progress(progress, 1 + _planned(len(names), beam_width, max_effects))
    if baseline is None:
        baseline = fitter.fit(data, sim=sim) if model is None else fitter.fit(data, model, starts=[model], sim=sim)
        bar.tick("baseline")
    root = _Node(tuple(baseline.effects), baseline)
    # round 1: every candidate added to the baseline
    jobs = search_jobs(jobs, names)
    first = list(zip(names, _fit_many(fitter, data, sim, [(baseline, name, name) for name in names], bar, jobs)))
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
        wanted: dict[frozenset, tuple[_Node, str, list[_Node]]] = {}
        for parent in beam:
            for name in names:
                if name in parent.effects:
                    continue
                key = frozenset(parent.effects + (name,))
                if key in seen:
                    continue
                if key in wanted:
                    wanted[key][2].append(parent)     # fitted once, judged against every parent
                    continue
                wanted[key] = (parent, name, [parent])
        tasks = [(parent.fit, name, " + ".join(parent.effects + (name,))) for parent, name, _ in wanted.values()]
        fitted = _fit_many(fitter, data, sim, tasks, bar, jobs)
        fits: dict[frozenset, tuple[FitResult, list[_Node]]] = {
            key: (f, parents) for (key, (_, _, parents)), f in zip(wanted.items(), fitted)}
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
    chain, cands, tried, alternatives = one_name(chain, cands, tried, alternatives)
    final = chain[-1].fit if chain else baseline
    equivalents = equivalent_effects(final, alternatives, n_eff, noise, fitter.output)
    if lattice is not None:
        step = _lattice_step(data, baseline, lattice)
        chain, cands = [step] + chain, [step] + cands
        tried = [[step]] + tried
    # is anything left? the final model's residual against the data's own noise (labkit.discovery.unexplained)
    # an encoder coarser than declared that no step of the model accounts for is left unexplained too
    unresolved = coarse if lattice is None and LATTICE_EFFECT not in tuple(final.effects) else None
    residual = check_residual(data, final, getattr(data, "effective_counts_per_rev", None) if lattice else None,
                              coarser=None if unresolved is None else (data.effective_counts_per_rev, unresolved[2]))
    verdict = chain[0].effect if chain else ("none" if residual.consistent else UNEXPLAINED)
    contradicted = contradictions(data, final)
    # the unit of the compared output: the fit's own when it says (N on a linear axis), else the fitter's
    fitter = replace(fitter, unit=getattr(baseline, "units", {}).get("rmse", fitter.unit))
    explanation = explain(baseline, cands, chain, equivalents, alternatives, noise, fitter, residual)
    if floor > 0:
        explanation += (f" (RMSE changes are counted above the speed sensor's own rounding, {floor:.3g} {fitter.unit} "
                        "RMS, which no model can explain: the speed is whole counts per sample.)")
    explanation += contradiction_words(contradicted)
    explanation += "".join(f" Not tried: {why}." for why in not_tried.values())
    return Diagnosis(baseline, cands, verdict, explanation, time.perf_counter() - t0, data=data, chain=chain,
                     equivalents=equivalents, tried=tried, alternatives=alternatives, noise=noise, fits=bar.done,
                     unit=fitter.unit, residual=residual, contradicts=contradicted, not_tried=not_tried)


#: the effect the data's lattice can show by itself (a counter coarser than the declared encoder)
LATTICE_EFFECT = "encoder_quantization"


def _lattice_evidence(data) -> tuple[float, int, float] | None:
    """``(factor, moving samples, dBIC)`` when the data's counts move in steps of ``factor`` >= 2 declared
    counts (``Data.effective_counts_per_rev``, found by :mod:`labkit.measurement.files`) and the
    evidence passes :data:`~labkit.discovery.rule.BIC_THRESHOLD`; else None."""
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


#: What the worker processes of :func:`_fit_many` fit: (fitter, data, sim, tasks), set before they fork.
_WORK: tuple | None = None


def search_jobs(jobs: int | None, names=()) -> int:
    """The number of processes the fits of a round run in: ``jobs``, else ``$LABKIT_JOBS``, else 1.

    More than one needs ``fork`` (Linux, macOS) and effects of the catalogue only: a user's effect
    (``--effects``) is compiled in this process and its fits stay here. At most the CPUs this process
    may use."""
    if jobs is None:
        text = os.environ.get("LABKIT_JOBS", "1").strip()
        try:
            jobs = len(os.sched_getaffinity(0)) if text == "auto" else int(text)
        except ValueError:
            raise ParameterError(f"LABKIT_JOBS={text!r}: give a whole number of processes, or 'auto'.") from None
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ParameterError(f"jobs {jobs!r}: give a whole number of processes, 1 or more.")
    import multiprocessing

    from labkit.motor.effects import CATALOGUE

    if "fork" not in multiprocessing.get_all_start_methods() or any(n not in CATALOGUE for n in names):
        return 1
    return max(1, min(jobs, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else jobs))


def _fit_task(j: int) -> FitResult:
    fitter, data, sim, tasks = _WORK
    parent, name, _ = tasks[j]
    return fitter.add(data, parent, name, sim=sim)


def _fit_many(fitter: Fitter, data, sim, tasks: list, bar: _Progress, jobs: int) -> list[FitResult]:
    """``fitter.add(data, parent, name)`` for each task ``(parent fit, effect name, label)``, in order.

    With ``jobs > 1`` the fits run in forked worker processes (each with its copy of the data and the
    simulator; a fit depends on nothing else), and the results come back in the tasks' order, so the
    search decides exactly as it does in one process. The progress bar ticks here, as results arrive."""
    global _WORK
    if jobs <= 1 or len(tasks) < 2:
        out = []
        for parent, name, label in tasks:
            out.append(fitter.add(data, parent, name, sim=sim))
            bar.tick(label)
        return out
    import multiprocessing

    _WORK = (fitter, data, sim, tasks)
    try:
        with multiprocessing.get_context("fork").Pool(min(jobs, len(tasks))) as pool:
            out = []
            for (_, _, label), f in zip(tasks, pool.imap(_fit_task, range(len(tasks)))):
                out.append(f)
                bar.tick(label)
            return out
    finally:
        _WORK = None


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
    from labkit.fitting.residuals import autocorrelation

    _, r, b = autocorrelation(fit.residuals, 25)
    return {"lag1": float(r[1]), "outside_99": int(np.sum(np.abs(r[1:]) > b)), "bound": float(b)}


