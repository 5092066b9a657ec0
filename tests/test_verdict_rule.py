"""The diagnosis verdict rule on hand-made fits: dBIC, the ranking (Occam's margin) and the verdict.

Fast (no fitting): the fits are plain records with the numbers the rule reads
(``sse``, ``k``, ``n_eff``, ``rmse``), so each edge of the rule is pinned exactly:
dBIC = N_eff ln(SSE_c / SSE_0) + dk ln(N_eff) (diagnose's docstring), a verdict needs
dBIC < -10 *and* at least 5 % lower RMSE, a simpler candidate within 10 of the best ranks first.
(`make mutate` runs this file against the rule.)
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from labkit.identification.diagnose import (
    BIC_THRESHOLD, MIN_IMPROVEMENT, OCCAM_MARGIN, Candidate, _delta_bic, _rank, _verdict,
)


def fit(sse=1.0, k=5, n_eff=100.0, rmse=1.0):
    return SimpleNamespace(sse=sse, k=k, n_eff=n_eff, rmse=rmse)


def cand(effect, dbic, *, k=6, rmse=1.0, improvement=0.5):
    return Candidate(effect, fit(k=k, rmse=rmse), dbic, improvement)


def test_the_rule_constants():
    assert (BIC_THRESHOLD, OCCAM_MARGIN, MIN_IMPROVEMENT) == (-10.0, 10.0, 0.05)


# --------------------------------------------------------------------------- dBIC
def test_delta_bic_is_n_ln_sse_ratio_plus_dk_ln_n():
    base, c = fit(sse=4.0, k=5), fit(sse=1.0, k=7, n_eff=100.0)
    assert _delta_bic(base, c) == pytest.approx(100.0 * math.log(0.25) + 2 * math.log(100.0), rel=1e-15)
    # n_eff given: it replaces the candidate's own
    assert _delta_bic(base, c, 50.0) == pytest.approx(50.0 * math.log(0.25) + 2 * math.log(50.0), rel=1e-15)


def test_delta_bic_charges_parameters_and_credits_fewer():
    same = fit(sse=2.0, k=5)
    assert _delta_bic(same, fit(sse=2.0, k=6, n_eff=20.0)) == pytest.approx(math.log(20.0), rel=1e-15)
    assert _delta_bic(same, fit(sse=2.0, k=4, n_eff=20.0)) == pytest.approx(-math.log(20.0), rel=1e-15)
    assert _delta_bic(same, fit(sse=2.0, k=5, n_eff=20.0)) == 0.0


def test_delta_bic_of_a_perfect_fit_is_finite():
    """SSE = 0 (noise-free data) is clamped at 1e-300, not log(0)."""
    d = _delta_bic(fit(sse=1.0, k=5), fit(sse=0.0, k=6, n_eff=10.0))
    assert d == pytest.approx(10.0 * math.log(1e-300) + math.log(10.0), rel=1e-15)
    assert _delta_bic(fit(sse=0.0, k=5), fit(sse=0.0, k=5, n_eff=10.0)) == 0.0
    assert isinstance(d, float)


# --------------------------------------------------------------------------- ranking
def test_rank_sorts_by_dbic_then_rmse():
    a, b, c = cand("a", -30.0, k=6, rmse=2.0), cand("b", -50.0, k=6, rmse=3.0), cand("c", -30.0, k=6, rmse=1.0)
    assert [x.effect for x in _rank([a, b, c])] == ["b", "c", "a"]
    assert _rank([]) == [] and [x.effect for x in _rank([a])] == ["a"]


def test_a_simpler_candidate_within_the_margin_ranks_first():
    lead = cand("two_params", -50.0, k=7)
    near = cand("one_param", -40.5, k=6)           # within 10 of the lead
    assert [x.effect for x in _rank([lead, near])] == ["one_param", "two_params"]
    at_margin = cand("one_param", -40.0, k=6)      # exactly 10 worse: not within
    assert [x.effect for x in _rank([lead, at_margin])] == ["two_params", "one_param"]
    same_k = cand("other", -45.0, k=7)             # not simpler
    assert [x.effect for x in _rank([lead, same_k])] == ["two_params", "other"]


def test_of_several_simpler_candidates_the_fewest_parameters_then_the_best_dbic_wins():
    lead = cand("lead", -60.0, k=8)
    s1 = cand("k7", -58.0, k=7)
    s2 = cand("k6_worse", -51.0, k=6)
    s3 = cand("k6_better", -55.0, k=6)
    ranked = [x.effect for x in _rank([s1, lead, s2, s3])]
    assert ranked == ["k6_better", "lead", "k7", "k6_worse"]


# --------------------------------------------------------------------------- verdict
def test_no_candidates_no_verdict():
    assert _verdict(fit(), []) == ("none", "No candidate effects left to try.")


def test_a_clear_winner_is_the_verdict_with_its_numbers():
    base = fit(rmse=2.0)
    best = cand("deadzone", -30.0, rmse=1.0, improvement=0.5)
    verdict, why = _verdict(base, [best])
    assert verdict == "deadzone"
    assert why == ("Adding deadzone (driver deadband: small commands give no output voltage) lowers the RMSE "
                   "from 2 to 1 rad/s (50 % less) and its information criterion by 30, well past the 10 its "
                   "extra parameters must pay.")
    runner = cand("delay", -12.0, rmse=1.5)
    assert _verdict(base, [best, runner])[1].endswith("; the runner-up, delay, reaches only 1.5 rad/s.")


@pytest.mark.parametrize("dbic, improvement, verdict", [
    (-10.0, 0.5, "none"),          # dBIC must be below -10, not equal
    (-10.01, 0.5, "deadzone"),
    (-30.0, 0.05, "deadzone"),     # 5 % RMSE reduction is enough
    (-30.0, 0.0499, "none"),
    (-9.0, 0.01, "none"),
    (5.0, 0.5, "none"),            # a worse information criterion, however much lower the RMSE
])
def test_both_conditions_at_their_edges(dbic, improvement, verdict):
    assert _verdict(fit(rmse=2.0), [cand("deadzone", dbic, improvement=improvement)])[0] == verdict


def test_no_verdict_says_why_with_the_numbers():
    verdict, why = _verdict(fit(rmse=0.25), [cand("delay", -4.0, improvement=0.02), cand("deadzone", 3.0)])
    assert verdict == "none"
    assert why == ("No candidate pays for its extra parameters: the best, delay, changes the RMSE by -2.0 % "
                   "(dBIC -4.0, needs < -10 and >= 5 %), so the residuals (0.25 rad/s) are best read as noise.")


def test_a_candidate_with_more_parameters_is_never_moved_ahead():
    lead = cand("lead", -50.0, k=6)
    bigger = cand("bigger", -45.0, k=8)            # within the margin, but not simpler
    assert [x.effect for x in _rank([bigger, lead])] == ["lead", "bigger"]


def test_no_verdict_when_a_large_rmse_gain_does_not_pay_for_its_parameters():
    verdict, why = _verdict(fit(rmse=0.25), [cand("delay", -4.0, improvement=0.3)])
    assert verdict == "none" and "changes the RMSE by -30.0 % (dBIC -4.0," in why


def test_the_verdict_message_rounds_the_rmse_reduction_to_whole_percent():
    why = _verdict(fit(rmse=2.0), [cand("delay", -40.0, rmse=0.6, improvement=0.7)])[1]
    assert "(70 % less)" in why and "by 40," in why


def test_a_simpler_candidate_far_behind_the_lead_stays_behind():
    lead = cand("lead", -50.0, k=7)
    far = cand("far_simpler", -20.0, k=6)          # 30 worse: not within the margin of 10
    assert [x.effect for x in _rank([far, lead])] == ["lead", "far_simpler"]
