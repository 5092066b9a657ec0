"""The verdict rule of ``labkit diagnose`` (labkit.discovery.rule), pinned number by number.

Each part of the rule has a test that fails when that part is changed: the sign of
the parameter penalty, the 5 % RMSE gate, the -10 threshold, the simpler-first rule
and the equivalence test. The search's use of the rule (the best chain is chosen by
``rank``; every addition must ``pass``) is tested on stand-in fits at the end.
"""

import math
from dataclasses import dataclass

import numpy as np
import pytest

from labkit.discovery import rule
from labkit.discovery.fitters import Fitter
from labkit.discovery.search import diagnose
from labkit.measurement.data import Data


@dataclass
class Item:
    name: str
    k: int
    delta_bic: float
    rmse: float = 1.0


def test_delta_bic_is_the_fit_term_plus_the_parameter_penalty():
    # halving the SSE with one extra parameter on 100 effective samples
    assert rule.delta_bic(50.0, 100.0, 5, 4, 100.0) == pytest.approx(100 * math.log(0.5) + math.log(100))
    # the penalty alone: same SSE, two extra parameters cost 2 ln(N_eff) (positive: worse)
    assert rule.delta_bic(7.0, 7.0, 6, 4, 500.0) == pytest.approx(2 * math.log(500.0))
    # fewer parameters is rewarded by the same amount
    assert rule.delta_bic(7.0, 7.0, 4, 6, 500.0) == pytest.approx(-2 * math.log(500.0))


def test_an_extra_parameter_that_buys_only_noise_is_not_accepted():
    # on white noise an extra parameter lowers SSE by about one sample's worth: 3000 samples, SSE 3000 -> 2999
    d = rule.delta_bic(2999.0, 3000.0, 5, 4, 3000.0)
    assert 7.0 < d < 8.1          # ln(3000) = 8.0 minus ~1
    assert not rule.passes(d, rule.improvement(math.sqrt(2999 / 3000), 1.0))


def test_threshold_and_gate_both_decide():
    assert rule.passes(-10.5, 0.05)
    assert not rule.passes(-10.0, 0.5)          # strictly below -10
    assert not rule.passes(-9.9, 0.5)
    assert not rule.passes(-500.0, 0.049)       # the 5 % RMSE gate
    assert not rule.passes(-500.0, 0.0)
    assert rule.passes(-500.0, 0.2)


def test_improvement_is_the_relative_rmse_reduction():
    assert rule.improvement(0.8, 1.0) == pytest.approx(0.2)
    assert rule.improvement(1.1, 1.0) == pytest.approx(-0.1)
    assert rule.improvement(0.5, 0.0) == 0.0


def test_rank_sorts_by_delta_bic_then_rmse():
    items = [Item("a", 5, -20.0), Item("b", 5, -50.0), Item("c", 5, -50.0, rmse=0.5)]
    assert [i.name for i in rule.rank(items)] == ["c", "b", "a"]


def test_a_simpler_model_within_the_margin_ranks_first():
    lead, simple = Item("two-param", 6, -105.0), Item("one-param", 5, -96.0)
    assert [i.name for i in rule.rank([lead, simple])] == ["one-param", "two-param"]
    # beyond the margin the better one stays first
    far = Item("one-param", 5, -94.0)
    assert [i.name for i in rule.rank([lead, far])] == ["two-param", "one-param"]
    # the simplest of several within the margin, then the rest by dBIC
    items = [Item("k7", 7, -100.0), Item("k6", 6, -95.0), Item("k5", 5, -91.0), Item("k7b", 7, -99.0)]
    assert [i.name for i in rule.rank(items)] == ["k5", "k7", "k7b", "k6"]
    # equal k: no reordering
    assert [i.name for i in rule.rank([Item("x", 5, -100.0), Item("y", 5, -99.0)])] == ["x", "y"]


def test_equivalent_needs_predictions_within_the_noise_and_the_same_fit():
    assert rule.equivalent(0.01, 0.05, 100.0, 100.1, 3000.0)         # 3000 ln(1.001) = 3.0
    assert not rule.equivalent(0.06, 0.05, 100.0, 100.0, 3000.0)     # predictions further apart than the noise
    assert not rule.equivalent(0.01, 0.05, 100.0, 101.0, 3000.0)     # 3000 ln(1.01) = 29.9 > 10
    assert rule.equivalent(0.01, 0.05, 101.0, 100.0, 900.0)          # 900 ln(1.01) = 8.96 < 10, symmetric


# ----------------------------------------------------------------------------- the search uses the rule

NAMES = {"a": "stiction", "b": "load_torque", "c": "delay"}


def S(letters: str) -> frozenset:
    """The effect set named by letters: a = stiction, b = load_torque, c = delay."""
    return frozenset(NAMES[x] for x in letters)


#: one white-noise realisation, the stand-in fits' residual shape (scaled to their RMSE)
WHITE = np.random.default_rng(7).standard_normal(3000)


class StandInFit:
    """Just what the search reads from a FitResult. Its model's speed is ``sin(t)``, its residual of RMS
    ``rmse`` white noise or (``follows``) a square wave in step with the input."""

    def __init__(self, effects, sse, k, n, follows=False):
        self.effects = tuple(effects)
        self.sse, self.k, self.n, self.n_eff = float(sse), k, n, float(n)
        self.rmse = math.sqrt(self.sse / n)
        self.fit_percent = 50.0
        self.params, self.stderr = {}, {}
        self.model = None
        shape = np.sign(_input(n)) if follows else WHITE[:n] / np.sqrt(np.mean(WHITE[:n] ** 2))
        self.prediction = {"omega": np.sin(np.arange(n) * 0.01)}     # the model's speed
        self.residuals = self.rmse * shape                            # data minus model


def _input(n):
    period = min(600, n // 2)
    return np.where(np.arange(n) % period < period // 2, 6.0, -6.0)


def search(table, n=3000, follows=()):
    """labkit's beam search with a fitter whose fits are looked up in ``table`` (effect set -> (sse, k));
    a set not in the table fits no better than the model it extends (one parameter more). The fits of the
    effect sets in ``follows`` leave a residual that follows the input; the others, white noise."""

    def add(data, base, name, sim=None):
        effects = base.effects + (name,)
        sse, k = table.get(frozenset(effects), (base.sse, base.k + 1))
        return StandInFit(effects, sse, k, n, frozenset(effects) in follows)

    def fit(data, model=None, **kw):
        return StandInFit((), *table[frozenset()], n, frozenset() in follows)

    t = np.arange(n) * 0.01
    data = Data(t=t, u=_input(n), omega=np.sin(t), source="stand-in")
    return diagnose(data, candidates=list(NAMES.values()), fitter=Fitter(fit=fit, add=add, simulator=lambda d: None))


def names(chain):
    return "".join(k for c in chain for k, v in NAMES.items() if v == c.effect)


def test_sums_of_squares_below_one_and_zero_are_used_as_they_are():
    # SSE in (rad/s)^2 is often below 1: the floor against log(0) must not lift it
    assert rule.delta_bic(0.25, 0.5, 5, 5, 100.0) == pytest.approx(100 * math.log(0.5), rel=1e-12)
    # a perfect fit (SSE 0) is a very large, finite improvement; a perfect old fit a very large loss
    assert rule.delta_bic(0.0, 1.0, 5, 5, 100.0) == pytest.approx(100 * math.log(1e-300))
    assert rule.delta_bic(1.0, 0.0, 5, 5, 100.0) == pytest.approx(-100 * math.log(1e-300))
    # equivalence on small SSEs: 0.40 vs 0.41 on 100 samples is 2.5 of evidence, inside the margin
    assert rule.equivalent(0.0, 1.0, 0.40, 0.41, 100.0)
    assert rule.equivalent(0.0, 1.0, 0.0, 0.0, 100.0)      # two perfect fits: the same


def test_improvement_of_a_meaningless_old_rmse_is_zero():
    assert rule.improvement(0.5, -1.0) == 0.0
    assert rule.improvement(0.5, float("nan")) == 0.0


def test_the_margins_are_strict_and_exactly_ten():
    lead = Item("lead", 7, -100.0)
    # two items: the simpler one within the margin (9.5 < 10) takes first place
    assert [c.name for c in rule.rank([lead, Item("simple", 6, -90.5)])] == ["simple", "lead"]
    # at the margin exactly (-100 + 10) or beyond it (10.5, 50) it does not
    for d in (-90.0, -89.5, -50.0):
        assert [c.name for c in rule.rank([lead, Item("simple", 6, d)])] == ["lead", "simple"], d
    # only a simpler model moves up: a more complex one within the margin stays behind the lead
    assert [c.name for c in rule.rank([lead, Item("complex", 8, -95.0)])] == ["lead", "complex"]
    # the prediction test is strict: a difference equal to the noise can be told apart
    assert not rule.equivalent(1.0, 1.0, 1.0, 1.0, 100.0)
    # the evidence test is strict: N_eff |ln(SSE_a / SSE_b)| = 10 exactly is not a tie
    assert 10 * abs(math.log(math.e)) == rule.OCCAM_MARGIN
    assert not rule.equivalent(0.0, 1.0, math.e, 1.0, 10.0)


def test_greedy_dead_end_is_avoided_by_the_beam():
    # 'a' is the best single effect, but nothing passes after it; 'b' then 'c' goes much further
    table = {S(""): (3000.0, 4), S("a"): (1500.0, 5), S("b"): (1520.0, 6), S("c"): (2900.0, 5),
             S("ab"): (1499.0, 7), S("ac"): (1499.0, 6), S("bc"): (300.0, 7), S("abc"): (299.0, 8)}
    d = search(table)
    assert d.candidates[0].effect == NAMES["a"]
    assert names(d.chain) == "bc" and d.verdict == NAMES["b"]
    assert d.chain[1].delta_bic == pytest.approx(3000 * math.log(300 / 1520) + math.log(3000))
    j = d.to_json()
    assert [c["effect"] for c in j["chain"]] == ["load_torque", "delay"]
    assert j["chain"][1]["rmse"] == pytest.approx(math.sqrt(300 / 3000))


def test_every_addition_of_the_chain_passes_the_5_percent_gate():
    # 'c' after 'a' lowers the BIC by 240 but the RMSE by only 4.1 %: the chain stops at 'a'
    table = {S(""): (3000.0, 4), S("a"): (1000.0, 5), S("b"): (2990.0, 5), S("c"): (2995.0, 5),
             S("ac"): (920.0, 6), S("ab"): (1000.0, 6), S("bc"): (2990.0, 6)}
    assert 1 - math.sqrt(920 / 1000) < 0.05 and 3000 * math.log(0.92) + math.log(3000) < -10
    assert names(search(table).chain) == "a"


def test_a_chain_whose_extra_parameters_cost_more_than_they_buy_stops():
    # 100 samples: 'b' after 'a' lowers the RMSE by 10 % (fit term -21) with 3 more parameters (+13.8)
    table = {S(""): (300.0, 4), S("a"): (100.0, 5), S("b"): (300.0, 5), S("c"): (300.0, 5),
             S("ab"): (81.0, 8)}
    assert 100 * math.log(0.81) + 3 * math.log(100) > -10
    d = search(table, n=100)
    assert names(d.chain) == "a" and d.verdict == NAMES["a"]


def test_simpler_model_within_the_margin_is_named():
    # 'b' scores 1 better than 'a' but has one parameter more: 'a' is named, and the run cannot tell them apart
    table = {S(""): (3000.0, 4), S("a"): (1000.0, 5), S("b"): (997.0, 6), S("c"): (3000.0, 5)}
    d = search(table)
    assert d.verdict == NAMES["a"] and d.candidates[0].effect == NAMES["a"]
    assert d.equivalents == {NAMES["a"]: [NAMES["b"]]}
    assert "explain this run equally well" in d.explanation and "reaches only" not in d.explanation
    # with as many parameters the better fit wins
    table[S("b")] = (997.0, 5)
    assert search(table).verdict == NAMES["b"]


def test_nothing_passes_gives_none_and_an_empty_chain():
    # 'b': RMSE -3.4 %, dBIC -199: fails the 5 % gate; the others do not lower the SSE
    table = {S(""): (3000.0, 4), S("a"): (2990.0, 5), S("b"): (2800.0, 5), S("c"): (3000.0, 5)}
    d = search(table)
    assert d.verdict == "none" and d.chain == [] and d.equivalents == {}
    assert "No candidate pays" in d.explanation
    assert d.to_json()["chain"] == [] and d.to_json()["verdict"] == "none"


def test_a_chain_must_pass_the_rule_against_every_smaller_model_it_contains():
    # 'b' then 'a' is accepted step by step ('a' after 'b': -37 % RMSE), but 'a' alone already fits within
    # 2.5 % of 'a' + 'b': 'b' is superfluous and the verdict is 'a' alone
    table = {S(""): (3000.0, 4), S("a"): (1000.0, 5), S("b"): (2500.0, 5), S("c"): (3000.0, 5),
             S("ab"): (950.0, 6)}
    assert rule.passes(rule.delta_bic(950, 2500, 6, 5, 3000), rule.improvement(math.sqrt(0.95 / 3), math.sqrt(2.5 / 3)))
    assert not rule.passes(rule.delta_bic(950, 1000, 6, 5, 3000), rule.improvement(math.sqrt(0.95), 1.0))
    d = search(table)
    assert names(d.chain) == "a" and d.verdict == NAMES["a"]


def test_lattice_evidence_is_minus_two_n_ln_factor_plus_the_parameter_penalty():
    # 100 moving samples all multiples of 4 declared counts, 3000 samples
    assert rule.lattice_delta_bic(100, 4.0, 3000) == pytest.approx(-200 * math.log(4.0) + math.log(3000), rel=1e-12)
    # more moving samples or a larger factor: stronger evidence; more samples: a larger penalty
    assert rule.lattice_delta_bic(101, 4.0, 3000) < rule.lattice_delta_bic(100, 4.0, 3000)
    assert rule.lattice_delta_bic(100, 2.0, 3000) > rule.lattice_delta_bic(100, 4.0, 3000)
    assert rule.lattice_delta_bic(3, 2.0, 3000) > rule.BIC_THRESHOLD > rule.lattice_delta_bic(20, 2.0, 3000)
    # no moving sample: only the penalty (an unseen lattice is no evidence); n = 0 is treated as 1
    assert rule.lattice_delta_bic(0, 4.0, 3000) == pytest.approx(math.log(3000))
    assert rule.lattice_delta_bic(0, 4.0, 0) == 0.0


def test_improvement_above_the_sensor_floor():
    # RMSE 2.5 -> 2.3 over a rounding floor of 2.1: the explainable part falls from sqrt(1.84) to sqrt(0.88)
    assert rule.improvement(2.3, 2.5, 2.1) == pytest.approx(1 - math.sqrt(0.88 / 1.84), rel=1e-12)
    assert rule.improvement(2.3, 2.5) == pytest.approx(0.08, rel=1e-12)          # no floor: the plain ratio
    assert rule.improvement(2.3, 2.5, 2.1) > 0.3 > rule.improvement(2.3, 2.5)
    # a model reaching the floor (or below it, fitting the rounding itself) explains all of the rest
    assert rule.improvement(2.0, 2.5, 2.1) == 1.0
    # nothing above the floor to explain: no improvement
    assert rule.improvement(2.0, 2.1, 2.1) == 0.0 and rule.improvement(1.0, 2.0, 2.1) == 0.0
