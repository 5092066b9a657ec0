"""Step-test identification: known FOPDT plants (clean and encoder-quantised), the motor model, steady state."""

import math

import numpy as np
import pandas as pd
import pytest

from labkit.errors import ParameterError, SignalError
from labkit.hardware.connect import open_motor
from labkit.hardware.runs import run_step
from labkit.measurement.experiments import step_test, steady_state_test
from labkit.fitting.fopdt import (
    CO_SPAN, PV_SPAN, fit_fopdt, fit_steady_state, fopdt_step, identify_step, step_632, step_two_point,
)
from labkit.measurement.files import load_measurement
from labkit.motor.params import lab_motor

PLANTS = [  # K [(rad/s)/V], tau [s], td [s]
    (1.91, 0.157, 0.0),     # the lab motor with its load
    (0.80, 0.30, 0.02),
    (3.00, 0.08, 0.0),
    (1.20, 0.20, 0.04),
]


def fopdt_record(K, tau, td, Ts, *, u0=2.0, u1=10.0, t_step=1.0, duration=3.0, y_init=None):
    """Exact samples of Eq. (6') and the exact shaft angle (its integral), settled at u0 before the step."""
    t = Ts * np.arange(int(round(duration / Ts)) + 1)
    u = np.where(t < t_step - 1e-9, u0, u1)
    y0 = K * u0 if y_init is None else y_init
    A = K * (u1 - u0)
    y = fopdt_step(t, K, tau, td, t_step=t_step, u0=u0, u1=u1, y0=y0)
    x = np.maximum(t - t_step - td, 0.0)
    theta = y0 * t + A * (x + tau * np.expm1(-x / tau))
    return t, u, y, theta


def encoder_record(K, tau, td, Ts, cpr=360, noise=0.0, seed=0, **kw):
    """Speed as the firmware measures it: counts per period, plus optional extra noise."""
    t, u, y, theta = fopdt_record(K, tau, td, Ts, **kw)
    rng = np.random.default_rng(seed)
    theta = theta + rng.uniform(0, 2 * math.pi / cpr)   # unknown encoder phase
    counts = np.floor(theta * cpr / (2 * math.pi))
    w = np.zeros_like(t)
    w[1:] = np.diff(counts) * 2 * math.pi / (cpr * Ts)
    w[0] = w[1]
    return t, u, w + rng.normal(0, noise, t.size)


def rel(a, b):
    return abs(a - b) / abs(b)


@pytest.mark.parametrize("K, tau, td", PLANTS)
@pytest.mark.parametrize("Ts", [0.01, 0.05])
def test_clean_data_within_2_percent(K, tau, td, Ts):
    t, u, y, _ = fopdt_record(K, tau, td, Ts)
    fit = fit_fopdt(t, u, y)
    assert rel(fit.K, K) < 0.02 and rel(fit.tau, tau) < 0.02
    assert abs(fit.td - td) < 0.02 * tau + 1e-6
    assert fit.fit_percent > 99
    two = step_two_point(t, u, y)
    assert rel(two.K, K) < 0.02 and rel(two.tau, tau) < 0.02 + 0.1 * Ts / tau
    if td == 0:
        p = step_632(t, u, y)      # the paper's method is exact when there is no dead time
        assert rel(p.K, K) < 0.02 and rel(p.tau, tau) < 0.02


@pytest.mark.parametrize("K, tau, td", PLANTS)
@pytest.mark.parametrize("Ts", [0.01, 0.02, 0.05])
def test_noisy_quantised_encoder_within_10_percent(K, tau, td, Ts):
    """360 counts/rev read every Ts, random encoder phase, plus 0.1 rad/s extra noise; five seeds each."""
    for seed in range(5):
        t, u, w = encoder_record(K, tau, td, Ts, cpr=360, noise=0.1, seed=seed)
        fit = fit_fopdt(t, u, w)
        assert rel(fit.K, K) < 0.10, (seed, fit.K, K)
        assert rel(fit.tau, tau) < 0.10, (seed, fit.tau, tau)
        # the per-period average lags by about half a period: it shows up as dead time
        assert abs(fit.td - (td + Ts / 2)) < 0.25 * tau + Ts / 2


def test_identification_fails_when_it_should():
    """The tolerance tests can fail: a wrong plant is not 'recovered'."""
    t, u, w = encoder_record(1.91, 0.157, 0.0, 0.05, noise=0.1, seed=1)
    fit = fit_fopdt(t, u, w)
    assert rel(fit.tau, 0.157 * 1.2) > 0.10 and rel(fit.K, 1.91 * 1.2) > 0.10


def test_the_632_method_with_td_zero_absorbs_the_encoder_lag():
    t, u, w = encoder_record(1.91, 0.157, 0.0, 0.05, noise=0.0, seed=3)
    p = step_632(t, u, w)
    lsq = fit_fopdt(t, u, w)
    assert p.td == 0.0
    assert p.tau - lsq.tau == pytest.approx(lsq.td, abs=0.02)


def test_the_simulated_motor_gives_its_own_gain_and_time_constant():
    p = lab_motor()
    df = step_test(p, sample_time=0.05)          # 2 V -> 10 V, encoder speed
    ident = identify_step(df)
    assert rel(ident.lsq.K, p.static_gain) < 0.02
    assert rel(ident.lsq.tau, p.tau_mechanical) < 0.05
    assert 0.0 < ident.lsq.td < 0.05
    tab = ident.table()
    assert list(tab.index) == ["63.2%", "two-point", "least squares"]
    assert "K [%/%]" in tab.columns


def test_percent_gain_uses_the_stated_spans():
    t, u, y, _ = fopdt_record(1.9, 0.15, 0.0, 0.01)
    f = fit_fopdt(t, u, y)
    assert f.co_span == CO_SPAN == (0.0, 12.0)
    assert PV_SPAN[1] == pytest.approx(216 * 2 * math.pi / 60)
    assert f.K_percent == pytest.approx(f.K * 12.0 / PV_SPAN[1])
    g = fit_fopdt(t, u, y, co_span=(0, 10), pv_span=(0, 20))
    assert g.K_percent == pytest.approx(g.K * 10 / 20)


def test_fitted_curve_follows_the_data():
    t, u, w = encoder_record(1.9, 0.157, 0.0, 0.02, noise=0.2, seed=5)
    f = fit_fopdt(t, u, w)
    yhat = f.response(t)
    late = t > 2.0
    assert abs(np.mean(yhat[late] - w[late])) < 0.1
    assert f.rmse < 1.0


def test_dataframe_input_and_column_errors():
    t, u, y, _ = fopdt_record(1.9, 0.15, 0.0, 0.05)
    ident = identify_step(pd.DataFrame({"t": t, "u": u, "omega": y}))
    assert rel(ident.best.K, 1.9) < 0.02
    with pytest.raises(SignalError, match=r"no column\(s\) \['omega'\]"):
        identify_step(pd.DataFrame({"t": t, "u": u, "speed": y}))


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda t, u, y: (t, np.full_like(u, 5.0), y), "u never changes"),
        (lambda t, u, y: (t, u, np.where(np.arange(t.size) == 7, np.nan, y)), r"omega\[7\] is nan"),
        (lambda t, u, y: (t[::-1].copy(), u, y), "t must increase strictly"),
        (lambda t, u, y: (t, u, y[:-1]), "same length"),
        (lambda t, u, y: (t, u, np.full_like(y, 3.0)), "did not respond"),
        (lambda t, u, y: (t[:30], u[:30], y[:30]), "has not settled"),
    ],
)
def test_bad_step_data_raise_clear_errors(mutate, words):
    t, u, y, _ = fopdt_record(1.9, 0.15, 0.0, 0.05, t_step=1.0, duration=3.0)
    # for the 'not settled' case, make the step nearly at the end of the kept samples
    with pytest.raises(SignalError, match=words):
        identify_step(*mutate(t, u, y))


def test_bad_spans():
    t, u, y, _ = fopdt_record(1.9, 0.15, 0.0, 0.05)
    with pytest.raises(ParameterError, match="co_span"):
        fit_fopdt(t, u, y, co_span=(12, 0))


def test_steady_state_line_and_where_it_fails():
    p = lab_motor()
    df = steady_state_test(p, [0.25, 0.5, 1.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
    np.testing.assert_allclose(df["omega"], df["omega_model"], atol=2 * math.pi / 360 + 0.02)
    fit = fit_steady_state(df["u"], df["omega"])
    assert rel(fit.slope, p.static_gain) < 0.01
    threshold = p.Tc * p.Ra / p.Ks              # Eq. (2) at rest: Ks U / Ra = Tc
    assert fit.u_threshold == pytest.approx(threshold, rel=0.05)
    # below the threshold the shaft sticks; the proportional line is badly off at low voltage
    assert not fit.data.loc[fit.data.u < threshold, "moving"].any()
    assert fit.fails_below >= 1.0
    assert abs(fit.data.loc[fit.data.u == 12.0, "origin_error_percent"].item()) < 10
    assert fit.predict([0.25])[0] == 0.0
    with pytest.raises(SignalError, match="at least two voltages"):
        fit_steady_state([0.1, 0.2, 3.0], [0.0, 0.0, 5.0])


def test_step_test_options_are_checked():
    with pytest.raises(ParameterError, match=r"at = 5.0 s must lie inside the record \[0, 3.0\) s"):
        step_test(at=5.0, duration=3.0)
    with pytest.raises(ParameterError, match="sample_time must be a positive number of seconds, got 0"):
        step_test(sample_time=0)
    with pytest.raises(ParameterError, match=r"speed must be one of \('encoder', 'shaft'\)"):
        step_test(speed="tacho")
    df = step_test(noise=0.5, seed=1, duration=1.5)
    assert list(df.columns) == ["t", "u", "omega", "omega_true", "i", "theta", "counts"]
    assert np.all(np.diff(df["counts"]) >= 0)
    again = step_test(noise=0.5, seed=1, duration=1.5)
    np.testing.assert_array_equal(df["omega"], again["omega"])          # seeded


def test_step_test_defaults_are_the_papers_2_to_10_volt_step_at_one_second():
    df = step_test()
    assert df["t"].iloc[-1] == pytest.approx(3.0) and df["t"].iloc[1] == pytest.approx(0.05)
    assert set(df.loc[df.t < 1.0 - 1e-9, "u"]) == {2.0}
    assert set(df.loc[df.t >= 1.0 - 1e-9, "u"]) == {10.0}
    # encoder speed: counts per 50 ms, so every reading is a whole number of counts
    q = 2 * np.pi / (360 * 0.05)
    np.testing.assert_allclose(df["omega"] / q, np.round(df["omega"] / q), atol=1e-9)
    assert df["omega"].iloc[-1] != df["omega_true"].iloc[-1]
    shaft = step_test(speed="shaft")
    np.testing.assert_array_equal(shaft["omega"], shaft["omega_true"])
    np.testing.assert_array_equal(shaft["omega_true"], df["omega_true"])


def test_step_from_rest_at_time_zero_reaches_the_steady_speed():
    """Fig. 2a: 12 V from rest at t = 0; the shaft settles at the model's steady speed (Eqs. 1-5)."""
    p = lab_motor()
    df = step_test(p, 0.0, 12.0, at=0.0, duration=3.0, sample_time=1e-3, speed="shaft")     # 19 tau
    assert df["u"].iloc[0] == 12.0
    assert df["omega"].iloc[-1] == pytest.approx(p.steady_speed(12.0), rel=1e-6)


def test_steady_state_shaft_and_encoder_agree_within_one_count():
    p = lab_motor()
    enc = steady_state_test(p, [0.25, 3.0, 12.0])
    shaft = steady_state_test(p, [0.25, 3.0, 12.0], speed="shaft")
    assert list(enc.columns) == ["u", "omega", "omega_model"]
    np.testing.assert_allclose(enc["omega"], shaft["omega"], atol=2 * np.pi / 360 / 1.0)
    # settled for 8 tau by default: within exp(-8) of the steady speed; 3 s (19 tau): exact
    np.testing.assert_allclose(shaft["omega"], shaft["omega_model"], rtol=np.exp(-8.0))
    late = steady_state_test(p, [3.0, 12.0], settle=3.0, speed="shaft")
    np.testing.assert_allclose(late["omega"], late["omega_model"], rtol=1e-6)
    assert enc["omega"].iloc[0] == 0.0                          # below the friction threshold: stuck
    with pytest.raises(ParameterError, match="average must be a positive number of seconds"):
        steady_state_test(p, [1.0], average=0)


@pytest.mark.parametrize("Ts", [0.01, 0.02, 0.05])
@pytest.mark.parametrize("K, tau, td", PLANTS)
def test_u_timing_is_detected(K, tau, td, Ts):
    """A record whose u row reports the voltage of the period ending there ("end") is recognised.

    Only without real dead time: a dead time of a period looks the same as the
    other convention, so then only the fit's K and tau are checked.
    """
    from labkit.fitting.fopdt import find_step

    t, u, w = encoder_record(K, tau, td, Ts, noise=0.1, seed=4)
    assert find_step(t, u, w).u_timing == "start"
    u_end = np.empty_like(u)           # the same run logged the board's way: u one row later
    u_end[1:], u_end[0] = u[:-1], u[0]
    win = find_step(t, u_end, w)
    if td == 0:
        assert win.u_timing == "end" and win.t_step == pytest.approx(1.0)
    fit = fit_fopdt(t, u_end, w)
    assert rel(fit.K, K) < 0.10 and rel(fit.tau, tau) < 0.10
    forced = fit_fopdt(t, u_end, w, u_timing="start")     # the wrong convention cannot fit better
    assert forced.fit_percent <= fit.fit_percent + 1e-9
    with pytest.raises(ParameterError, match="u_timing must be one of"):
        find_step(t, u, w, u_timing="middle")


def test_recorded_step_on_the_simulated_board(tmp_path):
    """The kit's workflow: open_motor('sim'), run_step 2 -> 10 V, recorded CSV, identified."""
    p = lab_motor()
    path = tmp_path / "step.csv"
    with open_motor("sim") as m:
        run_step(m, 2.0, 10.0, at=1.0, duration=3.0, record=path)
    df = load_measurement(path)
    ident = identify_step(df)
    assert ident.lsq.window.u_timing == "end"
    assert rel(ident.lsq.K, p.static_gain) < 0.02
    assert rel(ident.lsq.tau, p.tau_mechanical) < 0.05


def test_a_response_the_opposite_way_is_named_as_such_not_as_no_response():
    """Issue 20: "the motor did not respond" about a run whose speed changed by 15 rad/s was untrue; a
    reversed response says what is likely swapped."""
    from labkit.fitting.fopdt import identify_step

    t = np.arange(0, 3, 0.01)
    u = np.where(t < 1, 2.0, 10.0)
    y = -fopdt_step(t, 1.9, 0.15, 0.0, t_step=1.0, u0=2.0, u1=10.0, y0=3.8)
    with pytest.raises(SignalError, match=r"changed by -15.2 rad/s for a CO step of \+8 V: the opposite way"):
        identify_step(t, u, y)
