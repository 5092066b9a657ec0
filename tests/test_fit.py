"""Fitting: output error from poor starts, inverse dynamics, standard errors, and the error measures."""

import math

import numpy as np
import pytest

from labkit import MotorModel
from labkit.motor.effects import create
from labkit.errors import DataFileError
from labkit.measurement.data import Data
from labkit.fitting.simulator import Simulator
from labkit.fitting.output_error import evaluate, fit_model
from labkit.fitting.inverse_dynamics import fit_inverse_dynamics
from labkit.fitting.add_effect import fit_with_effect
from labkit.discovery.mystery import make_mystery
from labkit.motor.params import EMG30
from labkit.fitting.residuals import (Comparison, autocorrelation, cross_correlation, effective_samples, fit_percent,
                              lattice_step, read_patterns, residual_table, rmse)
from labkit.motor.sim import simulate_arrays


@pytest.fixture(scope="module")
def plain():
    df, key = make_mystery("none", 21)
    return Data.from_frame(df), key


def _identifiable(p, ra):
    """What speed data determine: static gain, time constant, friction voltage (labkit.fitting.output_error docstring)."""
    c = p["Ks"] ** 2 + p["B"] * ra
    return np.array([p["Ks"] / c, p["J"] * ra / c, p["Tc"] * ra / p["Ks"]])


def test_metrics_follow_the_matlab_definitions():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    assert rmse(y, y + 0.5) == pytest.approx(0.5)
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y, np.full(4, y.mean())) == pytest.approx(0.0)
    # 100 (1 - ||y - yhat|| / ||y - mean y||)
    yhat = np.array([0.0, 1.0, 2.0, 2.0])
    assert fit_percent(y, yhat) == pytest.approx(100 * (1 - 1.0 / math.sqrt(5.0)))


def test_simulator_is_simulate_arrays_with_the_grid_prepared_once(plain):
    data, _ = plain
    model = MotorModel(EMG30.replace(J=5e-3), (create("delay", t_delay=0.0234), create("deadzone", u_dead=0.4)))
    sim = Simulator(data, dt=1e-3)
    ref = simulate_arrays(model, data.u, data.t, dt=1e-3, x0={"theta": data.theta[0]})
    out = sim.run(model)
    for k in ("omega", "theta", "i", "v", "counts"):
        np.testing.assert_array_equal(out[k], ref[k])


def test_output_error_fit_recovers_what_speed_data_determine(plain):
    data, key = plain
    fit = fit_model(data)
    truth = _identifiable(key["motor"], key["motor"]["Ra"])
    got = _identifiable(fit.params, EMG30.Ra)
    np.testing.assert_allclose(got, truth, rtol=0.01)
    assert fit.rmse == pytest.approx(key["noise"]["omega_std"], rel=0.1)   # down to the noise
    assert fit.fit_percent > 98
    # Ks rests on the +/-10 % datasheet prior: its standard error says so; J follows it
    assert fit.stderr["Ks"] == pytest.approx(0.1 * EMG30.Ks, rel=0.3)
    assert any("prior" in n for n in fit.notes)


@pytest.mark.parametrize("factor", [0.2, 5.0])
def test_fit_converges_from_a_poor_start(plain, factor):
    data, key = plain
    p = EMG30.replace(J=EMG30.J * 10 * factor, Tc=0.04 / factor, B=3e-3, Ks=0.4)
    start = MotorModel(p)
    fit = fit_model(data, start, starts=[start])
    good = fit_model(data)
    assert fit.rmse == pytest.approx(good.rmse, rel=0.02)
    np.testing.assert_allclose(_identifiable(fit.params, EMG30.Ra), _identifiable(good.params, EMG30.Ra), rtol=0.01)


def test_standard_errors_cover_the_truth_for_an_effect_parameter():
    df, key = make_mystery("delay", 22)
    data = Data.from_frame(df)
    base = fit_model(data)
    fit = fit_with_effect(data, base, "delay")
    d, s = fit.params["t_delay"], fit.stderr["t_delay"]
    assert 0 < s < 0.05 * d
    assert abs(d - key["params"]["t_delay"]) < max(5 * s, 0.5e-3)


def test_inverse_dynamics_is_exact_on_noise_free_data_with_the_right_constants():
    p = EMG30.replace(J=5e-3, B=1.2e-3, Tc=0.05)
    t = np.round(np.arange(0, 12, 0.005), 6)
    u = np.where((t % 3) < 1.5, 9.0, -6.0) + 2.0 * np.sin(2 * np.pi * 0.7 * t)   # steps and reversals
    out = simulate_arrays(MotorModel(p), u, t)
    import pandas as pd
    df = pd.DataFrame({"t": t, "u": u, "omega": out["omega"]})
    r = fit_inverse_dynamics(df, Ra=p.Ra, Ks=p.Ks)
    assert r.params["J"] == pytest.approx(p.J, rel=0.03)
    assert r.params["Tc"] == pytest.approx(p.Tc, rel=0.05)
    assert r.params["B"] == pytest.approx(p.B, abs=3e-4)
    assert r.stderr["J"] > 0


def test_inverse_dynamics_uses_a_measured_current_for_ks_and_ra():
    df, key = make_mystery("none", 23, with_current=True)
    r = fit_inverse_dynamics(df)
    assert r.params["Ra"] == pytest.approx(key["motor"]["Ra"], rel=0.05)
    assert r.params["Ks"] == pytest.approx(key["motor"]["Ks"], rel=0.05)
    fit = fit_model(df)
    assert "Ra" in fit.params
    assert fit.params["Ks"] == pytest.approx(key["motor"]["Ks"], rel=0.03)
    assert fit.params["Ra"] == pytest.approx(key["motor"]["Ra"], rel=0.05)


def test_fit_rejects_a_torque_driven_run_with_a_clear_message():
    import pandas as pd
    df = pd.DataFrame({"t": np.arange(50) * 0.01, "torque": 0.1, "omega": 0.0})
    with pytest.raises(DataFileError, match="input is 'torque'"):
        fit_model(df)


def test_evaluate_gives_the_same_rmse_as_the_fit(plain):
    data, _ = plain
    fit = fit_model(data)
    assert evaluate(data, fit.model)["rmse"] == pytest.approx(fit.rmse, rel=1e-12)


# ----------------------------------------------------------------------------- residual analysis

def test_white_noise_stays_in_the_99_percent_band_and_a_delay_does_not():
    rng = np.random.default_rng(0)
    e = rng.normal(size=4000)
    _, r, b = autocorrelation(e, 25)
    assert r[0] == 1.0 and np.mean(np.abs(r[1:]) > b) <= 0.08
    assert effective_samples(e) > 3500
    u = rng.normal(size=4000)
    y_err = np.roll(u, 3) * 0.5 + 0.1 * rng.normal(size=4000)   # residual driven by the input 3 samples earlier
    lags, x, xb = cross_correlation(y_err, u, 10)
    assert lags[np.argmax(np.abs(x))] == 3 and np.max(np.abs(x)) > 5 * xb
    assert effective_samples(np.cumsum(e)) < 100   # a random walk is far from white


def test_residual_table_and_reading_point_at_the_missing_effect():
    # a load torque pushes one way: measured minus model speed has the same sign in both directions
    df, _ = make_mystery("load_torque", 24)
    data = Data.from_frame(df)
    base = fit_model(data)
    c = Comparison(data.t, data.u, data.omega, base.prediction["omega"], data.theta)
    tab = residual_table(c)
    assert set(tab) >= {"speed", "sign", "voltage", "acceleration", "time", "angle"}
    sg = tab["sign"].set_index("center")["mean"]
    assert np.sign(sg[1.0]) == np.sign(sg[-1.0]) == 1.0     # T_load > 0 for this seed
    assert min(abs(sg[1.0]), abs(sg[-1.0])) > 0.5 * c.rmse
    assert "by_sign" in [k for k, _ in read_patterns(c)][:3]
    # quantised speed: the measured values sit on a lattice (and at fast sampling the residuals
    # alternate: a strongly negative lag-1 autocorrelation)
    for ts in (0.01, 0.02):
        df, _ = make_mystery("encoder_quantization", 24, sample_time=ts)
        data = Data.from_frame(df)
        base = fit_model(data)
        c = Comparison(data.t, data.u, data.omega, base.prediction["omega"], data.theta)
        kinds = [k for k, _ in read_patterns(c)]
        assert kinds[0] == "quantised"
        if ts == 0.01:
            assert "negative_lag1" in kinds
    # a noisy speed is not mistaken for a quantised one
    df, _ = make_mystery("none", 24)
    assert lattice_step(df.omega) is None
    assert lattice_step(make_mystery("encoder_quantization", 24, sample_time=0.01)[0].omega) == pytest.approx(
        2 * math.pi / 3.6, rel=1e-3)
