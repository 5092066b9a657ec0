"""Torque/force-input drives: IDIM-LS recovers the mechanics and tells the effects apart.

The force-input runs are made by a small integrator written here, independent of
labkit's kernel: ``M dv/dt = F(t - delay) + F_load - B v - Fc(dir) sgn(v)`` with
sticking (the axis holds while ``|F| <= Fc(dir) + dF_break``), sub-stepped 10 times per
sample with the force held (zero-order hold), position read by a 1 um encoder.
"""

import io
import math

import numpy as np
import pandas as pd
import pytest

from labkit.errors import DataFileError, ParameterError
from labkit.fitting.torque_input import fit_torque_model, fit_torque_with_effect
from labkit.measurement.data import is_torque_input
from labkit.measurement.files import load_measurement


def force_run(M=2.0, B=20.0, Fc=10.0, dFc=0.0, F_load=0.0, dF_break=0.0, delay=0.0, n=12000, Ts=1e-3, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * Ts
    hold = max(10, int(round(0.4 / Ts)))
    levels = rng.uniform(-60, 60, size=n // hold + 1)
    F = levels[np.arange(n) // hold] + 15 * np.sin(2 * math.pi * 1.3 * t)
    Fd = np.interp(t - delay, t, F) if delay else F
    sub, h = 10, Ts / 10
    x = v = 0.0
    stuck = True
    xs = np.empty(n)
    for k in range(n):
        xs[k] = x
        f = Fd[k] + F_load
        for _ in range(sub):
            if stuck:
                if abs(f) <= (Fc if f >= 0 else Fc + dFc) + dF_break:
                    continue
                stuck = False
            direction = v if v != 0 else f
            fr = math.copysign(Fc if direction > 0 else Fc + dFc, direction)
            vn = v + h * (f - B * v - fr) / M
            if v != 0 and vn * v < 0:
                vn, stuck = 0.0, True
            x += 0.5 * h * (v + vn)
            v = vn
    text = f"# axis: linear\n# sample_time: {Ts}\n" + pd.DataFrame(
        {"t": t, "force": np.round(F, 4), "x": np.round(xs, 6)}).to_csv(index=False, float_format="%.6f")
    return load_measurement(io.StringIO(text))


def _dbic(base, cand):
    return cand.n_eff * math.log(cand.sse / base.sse) + (cand.k - base.k) * math.log(cand.n_eff)


@pytest.fixture(scope="module")
def asym():
    return force_run(dFc=6.0)


def test_linear_axis_file_reads_as_force_and_position(asym):
    assert asym.attrs["axis"] == "linear" and asym.attrs["input"] == "torque"
    assert is_torque_input(asym)


def test_asymmetric_friction_is_found_with_the_mass_within_5_percent(asym):
    base = fit_torque_model(asym)
    r = fit_torque_with_effect(asym, base, "asymmetric_friction")
    assert r.params["M"] == pytest.approx(2.0, rel=0.05)
    assert r.params["B"] == pytest.approx(20.0, rel=0.05)
    assert r.params["Tc"] == pytest.approx(10.0, rel=0.05)
    assert r.params["dTc"] == pytest.approx(6.0, rel=0.1)
    assert r.units["M"] == "kg" and r.units["Tc"] == "N" and r.units["rmse"] == "N"
    assert _dbic(base, r) < -10 and r.rmse < 0.95 * base.rmse
    # the error is Janot et al.'s relative error, ||tau - tau_hat|| / ||tau||: a few percent here
    assert 0 < r.relative_error < 0.05
    assert r.relative_error < 0.5 * base.relative_error
    for other in ("stiction", "delay"):
        worse = fit_torque_with_effect(asym, r, other)
        assert not (_dbic(r, worse) < -10 and worse.rmse < 0.95 * r.rmse), other


@pytest.mark.parametrize("truth, kw", [("stiction", dict(dF_break=8.0)), ("delay", dict(delay=0.012)),
                                       ("load_torque", dict(F_load=4.0))])
def test_each_mechanical_effect_is_the_best_candidate_for_its_own_run(truth, kw):
    df = force_run(seed=3, **kw)
    base = fit_torque_model(df)
    fits = {e: fit_torque_model(df, (e,)) for e in ("stiction", "delay", "load_torque")}
    gains = {e: _dbic(base, f) for e, f in fits.items()}
    assert min(gains, key=gains.get) == truth, gains
    assert gains[truth] < -10 and fits[truth].rmse < 0.95 * base.rmse
    if truth == "delay":
        assert fits["delay"].params["t_delay"] == pytest.approx(0.012, abs=1.5e-3)
    if truth == "stiction":
        # judged at the breakaways too: a larger breakaway than the data show is not free
        assert 0.6 * 8.0 < fits["stiction"].params["dT_break"] < 1.3 * 8.0


def test_the_zero_order_hold_is_no_delay_at_10_ms():
    """A force held over each 10 ms sample acts on average half a sample late: that is the drive, not
    a delay effect."""
    df = force_run(Ts=0.01, n=3000, seed=6)
    base = fit_torque_model(df)
    r = fit_torque_model(df, ("delay",))
    assert r.params["t_delay"] == 0.0
    assert base.params["M"] == pytest.approx(2.0, rel=0.05)


def test_clean_run_gets_no_effect():
    df = force_run(seed=4)
    base = fit_torque_model(df)
    for e in ("asymmetric_friction", "load_torque", "stiction", "delay"):
        r = fit_torque_model(df, (e,))
        assert not (_dbic(base, r) < -10 and r.rmse < 0.95 * base.rmse), (e, r)


def test_bad_requests_get_one_clear_message(asym):
    with pytest.raises(ParameterError, match="cannot be fitted on a torque-input run"):
        fit_torque_model(asym, ("deadzone",))
    with pytest.raises(ParameterError, match="needs a rotary axis"):
        fit_torque_model(asym, ("position_ripple",))
    with pytest.raises(DataFileError, match="input is 'u'"):
        fit_torque_model(pd.DataFrame({"t": np.arange(50) * 0.01, "u": 1.0, "omega": 1.0}))
