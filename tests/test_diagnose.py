"""Diagnosis on data whose hidden effect the tool is not told: found, ranked first, error halved.

Two seeds per effect here (each seed: another motor, load, noise, sample time and
excitation); ``benchmarks/bench_diagnose.py`` runs the larger sweep and reports
the success rates.
"""

import io
import math
from contextlib import redirect_stdout

import numpy as np
import pytest

from labkit.identification.diagnose import Diagnosis, diagnose, diagnose_all, reveal
from labkit.motor.effects import CATALOGUE
from labkit.identification.fit import Data
from labkit.identification.mystery import make_mystery

SEEDS = (31, 32)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("effect", CATALOGUE)
def test_hidden_effect_is_ranked_first_and_halves_the_rmse(effect, seed):
    df, key = make_mystery(effect, seed)
    data = Data.from_frame(df)
    d = diagnose(data)
    ranking = [c.effect for c in d.candidates]
    assert ranking[0] == effect, d.report()
    assert d.verdict == effect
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


@pytest.mark.parametrize("seed", (31, 32, 33, 34))
def test_data_without_a_hidden_effect_gets_none(seed):
    df, key = make_mystery("none", seed)
    d = diagnose(Data.from_frame(df))
    assert d.verdict == "none", d.report()
    # the residuals are already as small as the noise: nothing left to explain
    assert d.baseline.rmse == pytest.approx(key["noise"]["omega_std"], rel=0.15)
    assert "No candidate pays" in d.explanation


@pytest.mark.parametrize("pair, seed", [(("delay", "load_torque"), 41), (("deadzone", "position_ripple"), 42)])
def test_two_hidden_effects_are_found_one_after_the_other(pair, seed):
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
    assert set(j) == {"baseline", "candidates", "verdict"}
    assert set(j["baseline"]) == {"rmse", "fit_percent", "params"}
    assert set(j["baseline"]["params"]) == {"Ks", "J", "B", "Tc"}
    assert [c["effect"] for c in j["candidates"]][0] == "deadzone"
    for c in j["candidates"]:
        assert set(c) == {"effect", "rmse", "fit_percent", "params"}
        assert all(isinstance(v, float) for v in c["params"].values())
    assert j["candidates"][0]["params"]["u_dead"] > 0
    assert j["verdict"] == "deadzone"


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
