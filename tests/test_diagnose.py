"""Diagnosis on data whose hidden effect the tool is not told: found, ranked first, error halved.

Two seeds per effect here (each seed: another motor, load, noise, sample time and
excitation); ``benchmarks/bench_diagnose.py`` runs the larger sweep and reports
the success rates.
"""

import io
import json
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from labkit.discovery.diagnosis import Diagnosis
from labkit.discovery.search import diagnose, diagnose_all
from labkit.lessons.diagnosis_cells import reveal
from labkit.motor.effects import CATALOGUE
from labkit.measurement.data import Data
from labkit.discovery.mystery import make_mystery

SEEDS = (31, 32)


@pytest.mark.parametrize("effect, seed", [
    (e, s) for e in CATALOGUE[:10] for s in SEEDS])
def test_hidden_effect_is_ranked_first_and_halves_the_rmse(effect, seed):
    df, key = make_mystery(effect, seed)
    data = Data.from_frame(df)
    # seed 31: the whole search (no second effect may be added); seed 32: one round
    d = diagnose(data, max_effects=4 if seed == 31 else 1)
    ranking = [c.effect for c in d.candidates]
    assert ranking[0] == effect, d.report()
    assert d.verdict == effect
    assert [c.effect for c in d.chain] == [effect], d.report()
    best = d.candidate(effect)
    # RMSE of the speed as the sensor reports it. For encoder_quantization that is counts per
    # sample times 2 pi / (cpr Ts): the model's own counter (fitted on the counts) must tick with
    # the real one; we check that on the counts themselves too.
    assert best.rmse <= 0.5 * d.baseline.rmse, d.report()
    if effect == "encoder_quantization":
        same = np.mean(best.fit.prediction["counts"] == data.counts)
        assert same > 0.97
        q = 2 * math.pi / (360 * data.sample_time)
        assert best.rmse < 0.25 * q < d.baseline.rmse
    assert best.fit.fit_percent > d.baseline.fit_percent


#: the gear-motor effects of issue 17 (the whole search, seed 31): the RMSE left over the base model's, at most
#: (measured on labkit's own mystery runs: backlash 0.57, whose instantaneous speed samples catch an impact
#: at a reversal or not; quadratic_drag 0.51, supply_sag 0.22, gear_efficiency 0.67 with eta within 0.2 %:
#: with the inertia held, the base model's error is the torque a free J would have absorbed)
GEAR_MOTOR = {"backlash": 0.62, "quadratic_drag": 0.56, "supply_sag": 0.3, "gear_efficiency": 0.72}


@pytest.mark.parametrize("effect", list(GEAR_MOTOR))
def test_a_hidden_gear_motor_effect_is_the_whole_chain(effect):
    # gear_efficiency can be seen only with the current logged and the inertia held (# J:, # fixed: J)
    df, key = make_mystery(effect, 31, with_current=effect == "gear_efficiency")
    d = diagnose(Data.from_frame(df))
    assert d.verdict == effect and [c.effect for c in d.chain] == [effect], d.report()
    assert d.chain[0].rmse <= GEAR_MOTOR[effect] * d.baseline.rmse, d.report()
    if effect == "gear_efficiency":
        assert d.chain[0].params["eta"] == pytest.approx(key["params"]["eta"], rel=0.01)


@pytest.mark.parametrize("seed", (31, 32, 33, 34))
def test_data_without_a_hidden_effect_gets_none(seed):
    df, key = make_mystery("none", seed)
    d = diagnose(Data.from_frame(df))
    assert d.verdict == "none", d.report()
    # the residuals are already as small as the noise: nothing left to explain
    assert d.baseline.rmse == pytest.approx(key["noise"]["omega_std"], rel=0.15)
    assert "No candidate pays" in d.explanation


@pytest.mark.parametrize("pair, seed", [(("delay", "load_torque"), 41), (("deadzone", "position_ripple"), 42)])
def test_greedy_rounds_find_two_hidden_effects_one_after_the_other(pair, seed):
    df, key = make_mystery(",".join(pair), seed)
    rounds = diagnose_all(Data.from_frame(df), max_effects=3)
    verdicts = [r.verdict for r in rounds]
    assert set(verdicts[:2]) == set(pair), [r.report() for r in rounds]
    assert verdicts[2:] == ["none"]
    # the second round starts from the model extended with the first effect
    assert rounds[1].baseline.effects == (verdicts[0],)
    assert rounds[1].baseline.rmse == pytest.approx(rounds[0].candidate(verdicts[0]).rmse, rel=1e-6)
    assert rounds[1].candidate(verdicts[1]).rmse < 0.5 * rounds[1].baseline.rmse


def test_json_has_exactly_the_documented_shape():
    df, _ = make_mystery("deadzone", 35, n_samples=1500)
    d = diagnose(Data.from_frame(df), candidates=["deadzone", "load_torque", "delay"])
    j = d.to_json()
    assert set(j) == {"baseline", "candidates", "verdict", "chain", "equivalents", "unexplained", "residual",
                      "contradicts", "not_tried"}
    assert set(j["baseline"]) == {"rmse", "fit_percent", "params"}
    assert set(j["baseline"]["params"]) == {"Ks", "J", "B", "Tc"}
    assert [c["effect"] for c in j["candidates"]][0] == "deadzone"
    for c in j["candidates"]:
        assert set(c) == {"effect", "rmse", "fit_percent", "delta_bic", "params"}
        assert all(isinstance(v, float) for v in c["params"].values())
    assert j["candidates"][0]["params"]["u_dead"] > 0
    assert j["verdict"] == "deadzone"
    assert [c["effect"] for c in j["chain"]] == ["deadzone"] and j["equivalents"] == {}
    # the chain explains the run: nothing is left unexplained, no declared value is contradicted
    assert j["unexplained"] is None and j["contradicts"] == {}
    assert j["residual"]["consistent"] is True and set(j["residual"]["channels"]) == {"speed"}
    # the chain's step is the first round's fit, refitted from its best extension: the same to 1e-6
    first, step = j["candidates"][0], j["chain"][0]
    assert step["effect"] == first["effect"] and set(step) == set(first)
    assert step["rmse"] == pytest.approx(first["rmse"], rel=1e-6)
    assert step["params"] == pytest.approx(first["params"], rel=1e-3)
    # never NaN in the JSON: a non-finite number becomes null
    d.baseline.params["B"] = float("nan")
    j = d.to_json()
    assert j["baseline"]["params"]["B"] is None
    assert "NaN" not in json.dumps(j, allow_nan=False)


@pytest.mark.parametrize("pair, seed", [(("delay", "load_torque"), 41), (("deadzone", "position_ripple"), 42),
                                        (("asymmetric_friction", "delay"), 31)])
def test_the_search_finds_both_hidden_effects_as_one_chain(pair, seed):
    df, key = make_mystery(",".join(pair), seed, n_samples=3000)
    calls = []
    d = diagnose(Data.from_frame(df), progress=lambda done, total, label: calls.append((done, total, label)))
    assert {c.effect for c in d.chain} == set(pair), d.report()
    assert d.verdict == d.chain[0].effect
    # a staircase: every step accepted by the rule, the RMSE falling at each
    rmses = [r for _, r in d.staircase()]
    assert all(b < 0.95 * a for a, b in zip(rmses, rmses[1:])), rmses
    assert all(c.delta_bic < -10 for c in d.chain)
    assert d.chain[-1].rmse == pytest.approx(key["noise"]["omega_std"], rel=0.2)
    # progress: one call per fit, counting up, never past its total
    assert [c[0] for c in calls] == list(range(1, d.fits + 1))
    assert all(done <= total for done, total, _ in calls)
    assert d.fits == len(calls) > 10


def test_torque_input_runs_are_searched_over_the_mechanical_effects_only():
    import pandas as pd

    from labkit.errors import ParameterError
    from labkit.discovery.fitters import MECHANICAL, candidate_effects
    from labkit.measurement.data import is_torque_input

    frame = pd.DataFrame({"t": [0.0, 0.001], "torque": [0.1, 0.2], "theta": [0.0, 0.0]})
    frame.attrs["input"] = "torque"
    assert is_torque_input(frame) and not is_torque_input(Data(np.zeros(2), np.zeros(2), np.zeros(2)))
    assert candidate_effects(frame) == list(MECHANICAL)
    assert candidate_effects(frame, present=("delay",)) == [e for e in MECHANICAL if e != "delay"]
    from labkit.motor.effects import CATALOGUE

    assert candidate_effects(Data(np.zeros(2), np.zeros(2), np.zeros(2))) == list(CATALOGUE)
    with pytest.raises(ParameterError, match="'deadzone' acts on the driver or the voltage"):
        candidate_effects(frame, ["stiction", "deadzone"])


def test_separating_input_finds_the_input_that_tells_two_fits_apart():
    from labkit.discovery.separate import separating_input

    df, _ = make_mystery("deadzone", 35, n_samples=1500)
    d = diagnose(Data.from_frame(df), candidates=["deadzone", "stiction"], max_effects=1)
    plan = separating_input(d, "deadzone", "stiction")
    assert plan.a == "deadzone" and plan.b == "stiction"
    assert plan.t[1] - plan.t[0] == pytest.approx(0.01) and np.max(np.abs(plan.u)) <= 12.0
    assert plan.difference_rms == pytest.approx(np.sqrt(np.mean((plan.omega_a - plan.omega_b) ** 2)))
    # it is the best of its family, and better than the run that was recorded
    from labkit.discovery.separate import _predict, family

    fa, fb = d.candidate("deadzone").fit, d.candidate("stiction").fit
    others = [np.sqrt(np.mean((_predict(fa, d.data, t, u) - _predict(fb, d.data, t, u)) ** 2))
              for _, t, u in family(10.0, 0.01, 12.0)]
    assert plan.difference_rms == pytest.approx(max(others))
    recorded = np.sqrt(np.mean((fa.prediction["omega"] - fb.prediction["omega"]) ** 2))
    assert plan.difference_rms > 1.5 * recorded
    assert plan.ratio == pytest.approx(plan.difference_rms / d.noise)
    assert f"{plan.ratio:.2g} x the noise" in plan.summary()


def test_reveal_waits_for_an_answer():
    df, _ = make_mystery("delay", 37, n_samples=1200)
    buf = io.StringIO()
    with redirect_stdout(buf):
        assert reveal(..., df) is None
    assert "No answer yet" in buf.getvalue() and "verdict" not in buf.getvalue()
    with redirect_stdout(io.StringIO()):
        assert reveal("wobble", df) is None
    buf = io.StringIO()
    with redirect_stdout(buf):
        d = reveal("delay", df)
    assert isinstance(d, Diagnosis) and d.verdict == "delay"
    assert "verdict: delay" in buf.getvalue() and "agree" in buf.getvalue()
