"""The generic fitter knows no effect: effect hooks, starting ranges per motor, starts, errors, N_eff."""

import io
import math

import numpy as np
import pandas as pd
import pytest

from labkit.errors import ParameterError
from labkit.fitting import output_error as fitmod
from labkit.measurement.data import Data
from labkit.fitting.simulator import Simulator
from labkit.fitting.output_error import _Problem, _free_params, fit_model
from labkit.fitting.add_effect import fit_with_effect, motor_scales
from labkit.measurement.files import load_measurement
from labkit.discovery.mystery import make_mystery
from labkit.fitting.residuals import effective_samples
from labkit.motor.effects import REGISTRY, Delay, EncoderQuantization, PositionRipple, Stiction, ThermalDrift
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30


@pytest.fixture(scope="module")
def plain():
    df, _ = make_mystery("none", 21)
    return Data.from_frame(df)


def test_encoder_resolution_comes_from_the_data_and_the_coarser_one_wins():
    n = 400
    t = np.arange(n) * 0.01
    counts = 4 * np.floor(np.linspace(0, 300, n))            # moves in steps of 4 counts
    w = np.zeros(n)
    w[1:] = np.diff(counts) * 2 * math.pi / (1200 * 0.01)
    text = "# counts_per_rev: 1200\n" + pd.DataFrame({"t": t, "u": 3.0, "omega": w}).to_csv(index=False)
    df = load_measurement(io.StringIO(text))
    assert df.attrs["counts_per_rev"] == 1200 and df.attrs["effective_counts_per_rev"] == 300
    data = Data.from_frame(df)
    assert EncoderQuantization.fixed_from_data(data) == {"counts_per_rev": 300.0}
    assert data.coarser_encoder.startswith("the data move in steps of 4 counts")
    fine = Data.from_frame(make_mystery("none", 21)[0])
    assert EncoderQuantization.fixed_from_data(fine) == {"counts_per_rev": 360.0}
    assert fine.coarser_encoder is None


def test_ripple_starts_come_from_the_unexplained_torque_against_the_angle(plain):
    th = plain.theta
    res = 0.03 * np.sin(2 * th) - 0.01 * np.cos(2 * th)
    starts = PositionRipple.fit_starts(plain, lambda: (res, np.ones(th.size, dtype=bool)))
    assert starts[0]["ripple_n"] == 2.0
    # the effect adds +T sin(n theta) to the torque: the residual torque is that torque
    assert starts[0]["T_sin"] == pytest.approx(0.03, rel=1e-6) and starts[0]["T_cos"] == pytest.approx(-0.01, rel=1e-6)
    no_angle = Data(t=plain.t, u=plain.u, omega=plain.omega)
    assert PositionRipple.fit_starts(no_angle, lambda: (res, None)) == []


def test_starting_ranges_follow_the_motor_not_the_emg30(plain):
    big = EMG30.replace(Ks=1.02, Ra=3.55)                 # four times the EMG30's stall torque
    s = motor_scales(big, plain)
    assert s["N m"] == pytest.approx(4.0)
    p = next(q for q in Stiction.parameters if q.name == "dT_break")
    assert Stiction.start_range(p, s) == pytest.approx((0.08, 0.32))
    assert Stiction.start_range(p, motor_scales(EMG30, plain)) == pytest.approx(p.typical)
    d = Delay.parameters[0]
    assert Delay.start_range(d, {"sample_time": 0.05})[1] == pytest.approx(0.12)
    tau = next(q for q in ThermalDrift.parameters if q.name == "thermal_tau")
    assert ThermalDrift.start_range(tau, {"duration": 40.0}) == (12.0, 40.0)


def test_every_start_built_is_searched(plain, monkeypatch):
    calls = []
    real = fitmod._solve

    def counting(data, sim, model, *args, **kw):
        calls.append(model)
        return real(data, sim, model, *args, **kw)

    monkeypatch.setattr(fitmod, "_solve", counting)
    monkeypatch.setattr(fitmod, "fit_percent", lambda y, yhat: 0.0)      # never "good enough" early
    fit_model(plain)
    assert len(calls) == 3 and len({id(m) for m in calls}) == 3
    calls.clear()
    mine = [MotorModel(EMG30.replace(J=EMG30.J * f)) for f in (0.5, 1.0, 2.0, 4.0)]
    fit_model(plain, mine[0], starts=mine, max_nfev=2)
    assert sorted(map(id, calls)) == sorted(map(id, mine))


def test_a_simulation_that_fails_raises_instead_of_a_constant_residual(plain):
    sim = Simulator(plain)
    model = MotorModel(EMG30)
    free = _free_params(model, ("Ks", "J", "B", "Tc"), True)
    pr = _Problem(plain, sim, model, free, EMG30.Ks)

    class Broken:
        def run(self, m, before_sense=None):
            return {"omega": np.full(plain.n, np.nan), "i": np.zeros(plain.n)}

    pr.sim = Broken()
    with pytest.raises(ParameterError, match="non-finite"):
        pr(np.zeros(len(free)))


def test_fit_stages_are_separate_problems_in_order(plain):
    """The encoder's two stages run as two problems; no shared mode is switched back and forth."""
    base = fit_model(plain)
    seen = []
    real = EncoderQuantization.fit_residual

    def spy(self, stage, pre, data):
        seen.append(stage)
        return real(self, stage, pre, data)

    EncoderQuantization.fit_residual = spy
    try:
        fit_with_effect(plain, base, "encoder_quantization", max_nfev=3)
    finally:
        EncoderQuantization.fit_residual = real
    first_interval = seen.index("interval")
    assert set(seen[:first_interval]) == {"counts"} and set(seen[first_interval:]) == {"interval"}
    assert [s for s, _ in REGISTRY["encoder_quantization"].fit_stages] == ["counts", "interval"]


def test_effective_samples_honours_max_lag():
    rng = np.random.default_rng(0)
    e = rng.normal(size=40000)
    ma = np.convolve(e, np.ones(5) / 5, "same")        # N_eff = N / 5 for a 5-sample moving average
    r1 = np.corrcoef(ma[1:], ma[:-1])[0, 1]
    assert effective_samples(ma) == pytest.approx(ma.size * (1 - r1) / (1 + r1), rel=1e-3)
    assert effective_samples(ma, max_lag=1) == effective_samples(ma)
    assert effective_samples(ma, max_lag=8) == pytest.approx(ma.size / 5, rel=0.1)
    with pytest.raises(ValueError, match="max_lag must be at least 1"):
        effective_samples(ma, max_lag=0)
