"""A load below the friction is one model with an asymmetric Coulomb friction, and gets that one name."""

import math

import numpy as np
import pandas as pd
import pytest

from labkit import MotorModel, lab_motor
from labkit.discovery import names as canonical
from labkit.discovery.search import diagnose
from labkit.measurement.data import Data
from labkit.fitting.output_error import FitResult
from labkit.discovery.mystery import excitation
from labkit.motor.effects import AsymmetricFriction, LoadTorque, Stiction
from labkit.motor.sim import simulate_arrays


def _program(seed=5, duration=12.0, ts=0.01):
    t, u, _ = excitation(np.random.default_rng(seed), duration, ts)
    return t, u


@pytest.mark.parametrize("t_load, stick", [(0.02, 0.0), (-0.03, 0.0), (0.025, 0.04)])
def test_the_kernel_runs_a_load_below_the_friction_as_an_asymmetric_friction(t_load, stick):
    p = lab_motor()                      # Tc 0.04 N m > |T_load|
    extra = (Stiction(dT_break=stick),) if stick else ()
    load = MotorModel(p, (LoadTorque(T_load=t_load),) + extra)
    fric = MotorModel(p.replace(Tc=p.Tc - t_load), (AsymmetricFriction(dTc=2 * t_load, dB=0.0),) + extra)
    t, u = _program()
    a, b = simulate_arrays(load, u, t), simulate_arrays(fric, u, t)
    peak = np.max(np.abs(a["omega"]))
    assert np.max(np.abs(a["omega"] - b["omega"])) < 1e-9 * peak
    assert np.max(np.abs(a["theta"] - b["theta"])) < 1e-9 * np.max(np.abs(a["theta"]))
    # and the run is not trivial: the shaft rests and turns both ways
    assert np.mean(a["omega"] > 1) > 0.1 and np.mean(a["omega"] < -1) > 0.1 and np.mean(a["omega"] == 0) > 0.02


def test_a_load_above_the_friction_is_not_a_friction():
    p = lab_motor()
    load = MotorModel(p, (LoadTorque(T_load=-2 * p.Tc),))
    t = np.arange(0, 2.0, 0.01)
    out = simulate_arrays(load, np.zeros_like(t), t)
    assert out["omega"][-1] < -0.5          # back-driven at 0 V: no friction turns a shaft
    fit = _fake_fit(load, {"T_load": -2 * p.Tc, "Tc": p.Tc})
    assert not canonical.load_below_friction(fit)
    with pytest.raises(ValueError, match="below the friction"):
        canonical.as_friction(fit)


def _fake_fit(model, params, stderr=None):
    n = 10
    return FitResult(model=model, params=dict(params), stderr=dict(stderr or {k: 0.0 for k in params}),
                     units={k: ("N m" if k != "B" else "N m s/rad") for k in params}, rmse=1.0, fit_percent=50.0,
                     sse=float(n), n=n, k=len(params), n_eff=float(n), residuals=np.zeros(n),
                     prediction={"omega": np.zeros(n)})


def test_as_friction_re_expresses_the_fit_exactly():
    p = lab_motor().replace(Tc=0.05)
    load = MotorModel(p, (LoadTorque(T_load=0.02),))
    fit = _fake_fit(load, {"Tc": 0.05, "T_load": 0.02}, {"Tc": 3e-3, "T_load": 4e-3})
    assert canonical.load_below_friction(fit)
    f = canonical.as_friction(fit)
    assert f.effects == ("asymmetric_friction",)
    assert f.params["Tc"] == pytest.approx(0.03) and f.params["dTc"] == pytest.approx(0.04)
    assert f.params["dB"] == 0.0 and "T_load" not in f.params and f.held == ("dB",)
    assert f.stderr["dTc"] == pytest.approx(8e-3) and f.stderr["Tc"] == pytest.approx(5e-3)
    assert f.k == fit.k and f.sse == fit.sse            # the same model: same evidence
    assert f.model.params.Tc == pytest.approx(0.03)
    assert f.model.effect("asymmetric_friction").dTc == pytest.approx(0.04)
    t, u = _program(seed=9)
    a, b = simulate_arrays(load, u, t), simulate_arrays(f.model, u, t)
    assert np.max(np.abs(a["omega"] - b["omega"])) < 1e-9 * np.max(np.abs(a["omega"]))


def _coulomb_asymmetry_run(seed=3, ts=0.01, duration=30.0):
    """Voltage-input data of a motor whose reverse Coulomb friction is 2.2x the forward one (no viscous
    asymmetry), with an edge-timing speed noise."""
    p = lab_motor().replace(Tc=0.03)
    truth = MotorModel(p, (AsymmetricFriction(dTc=0.036, dB=0.0),))
    t, u = _program(seed, duration, ts)
    out = simulate_arrays(truth, u, t, dt=5e-4)
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"t": t, "u": u, "omega": np.round(out["omega"] + rng.normal(0, 0.02, t.size), 5),
                       "counts": np.floor(out["theta"] * 360 / (2 * math.pi) + 0.3).astype(int)})
    df.attrs.update(sample_time=ts, counts_per_rev=360, source="coulomb asymmetry")
    return df


def test_diagnose_names_a_coulomb_asymmetry_asymmetric_friction_with_the_load_as_its_equivalent():
    d = diagnose(Data.from_frame(_coulomb_asymmetry_run()), max_effects=1)
    assert d.verdict == "asymmetric_friction", d.report()
    assert [c.effect for c in d.chain] == ["asymmetric_friction"]
    assert d.equivalents.get("asymmetric_friction", [None])[0] == "load_torque", d.report()
    names = [c.effect for c in d.candidates]
    assert names.count("asymmetric_friction") == 1 and "load_torque" not in names
    dtc = d.chain[0].params["dTc"]
    assert dtc == pytest.approx(0.036, rel=0.15)
    assert "never turns the shaft by itself" in d.explanation
    assert d.extended.effect("asymmetric_friction").dTc == pytest.approx(dtc)
