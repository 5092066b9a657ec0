"""Frequency response: the sampled model, lock-in and chirp estimates, loop margins, describing functions
(labkit.control.frequency, labkit.fitting.lockin, labkit.hardware.axis.run_sweep on the simulated motor)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from labkit.control import frequency as fr
from labkit.control.tuning import imc_tuning
from labkit.errors import ParameterError, SignalError
from labkit.fitting.lockin import chirp_response, lockin, sweep_response
from labkit.hardware.axis import run_chirp, run_sweep, segment_seconds, sweep_frequencies
from labkit.hardware.simdevice import SimulatedMotor
from labkit.motor.effects import create
from labkit.motor.model import MotorModel
from labkit.motor.params import lab_motor

P = lab_motor()
TS = 0.05


def test_lockin_recovers_gain_phase_and_its_interval_covers_the_truth():
    rng = np.random.default_rng(4)
    t = TS * np.arange(400)
    f, gain, phase = 0.7, 1.9, -0.8
    u = 6 + 3 * np.sin(2 * math.pi * f * t)
    hits = gain_hits = 0
    for _ in range(40):
        y = 11 + 0.2 * t + gain * 3 * np.sin(2 * math.pi * f * t + phase) + rng.normal(0, 0.5, t.size)
        p = lockin(t, u, y, f)
        assert p.gain_db == pytest.approx(20 * math.log10(gain), abs=0.3)
        hits += abs(p.phase_deg - math.degrees(phase)) <= p.phase_ci_deg
        gain_hits += abs(p.gain_db - 20 * math.log10(gain)) <= p.gain_ci_db
    # a 95 % interval covers the truth about 95 % of the time (38 of 40; binomial 5-95 %: 36-40)
    assert 34 <= hits <= 40 and 34 <= gain_hits <= 40
    with pytest.raises(SignalError, match="periods"):
        lockin(t[:10], u[:10], u[:10], 0.1)


def test_sampled_model_is_the_simulated_kit_within_1_db_and_5_degrees():
    """The issue's gate: stepped sines on the simulated plant (no effects) against the model's Bode plot
    from 0.1 Hz to half the Nyquist frequency."""
    freqs = sweep_frequencies(TS, f_max=0.25 / TS, n=10)
    with SimulatedMotor(P) as m:
        df = run_sweep(m, freqs, offset=6.0, amplitude=3.0)
    pts = sweep_response(df)
    H = fr.response(fr.sampled_speed_model(fr.speed_tf(P), TS), freqs)
    assert [p.frequency for p in pts] == pytest.approx(list(freqs))
    for p, h in zip(pts, H):
        assert abs(p.gain_db - fr.gain_db(h)) < 1.0 and abs(p.phase_deg - math.degrees(np.angle(h))) < 5.0, p
    # and against the continuous model the phase falls by about 360 f Ts more: the kit's own delay
    Hc = fr.response(fr.speed_tf(P), freqs)
    lag = np.degrees(np.angle(H / Hc))
    assert lag == pytest.approx(-360 * freqs * TS, abs=2.0)


def test_loop_margins_from_measured_points_match_the_models():
    freqs = sweep_frequencies(TS, n=20)
    with SimulatedMotor(P) as m:
        pts = sweep_response(run_sweep(m, freqs, offset=6.0, amplitude=3.0))
    f = np.array([p.frequency for p in pts])
    H = np.array([p.H for p in pts])
    g = imc_tuning(P.static_gain, P.tau_mechanical, tau_cl=P.tau_mechanical / 2)
    meas = fr.margins_from_response(f, fr.pi_response(g.Kc, g.Ti, TS, f) * H)
    model = fr.model_margins(fr.pi_tf(g.Kc, g.Ti, TS) * fr.sampled_speed_model(fr.speed_tf(P), TS))
    assert meas.gain_margin == pytest.approx(model.gain_margin, rel=0.10)
    assert meas.phase_margin == pytest.approx(model.phase_margin, rel=0.10)
    assert 40 < model.phase_margin < 70 and model.gain_margin > 2


def test_margins_of_a_known_loop():
    # L = K e^(-s T) / s: PM = 90 - w_c T [deg], w_c = K; phase -180 at w = pi / (2 T), GM = pi / (2 T K)
    K, T = 2.0, 0.1
    f = np.geomspace(0.01, 10, 3000)
    s = 2j * math.pi * f
    m = fr.margins_from_response(f, K * np.exp(-s * T) / s)
    assert m.phase_margin == pytest.approx(90 - math.degrees(K * T), abs=0.05)
    assert m.gain_margin == pytest.approx(math.pi / (2 * T * K), rel=1e-3)
    assert m.f_gain_crossover == pytest.approx(K / (2 * math.pi), rel=1e-3)
    # on a coarse grid (as a sweep measures) the crossings are interpolated between the points
    fc = np.geomspace(0.01, 10, 12)
    sc = 2j * math.pi * fc
    coarse = fr.margins_from_response(fc, K * np.exp(-sc * T) / sc)
    assert coarse.phase_margin == pytest.approx(90 - math.degrees(K * T), abs=1.0)
    assert coarse.gain_margin == pytest.approx(math.pi / (2 * T * K), rel=0.05)


def test_pi_response_is_the_pid_algorithm():
    g = imc_tuning(1.9, 0.157)
    z = np.exp(2j * math.pi * np.array([0.3, 2.0]) * TS)
    C_tf = np.array([complex(control.evalfr(fr.pi_tf(g.Kc, g.Ti, TS), zz)) for zz in z])
    np.testing.assert_allclose(fr.pi_response(g.Kc, g.Ti, TS, [0.3, 2.0]), C_tf)


def test_describing_function_of_the_deadzone():
    for A, d in ((1.0, 0.4), (3.0, 1.5), (10.0, 0.6)):
        N = fr.describing_function(lambda u, d=d: fr.deadzone(u, d), A)
        assert N.real == pytest.approx(fr.deadzone_df(A, d), abs=1e-5) and abs(N.imag) < 1e-9
    assert fr.deadzone_df(1.0, 1.5) == 0.0
    assert fr.describing_function(lambda u: 2 * u, 3.0, offset=5.0) == pytest.approx(2.0)


def test_amplitude_dependence_linear_versus_deadzone():
    dz = MotorModel(P).with_effects(create("deadzone", u_dead=1.5))
    gains = {}
    for name, model in (("linear", P), ("deadzone", dz)):
        for A in (1.0, 3.5):
            with SimulatedMotor(model) as m:
                gains[name, A] = [p.gain_db for p in sweep_response(run_sweep(m, [0.3, 1.5], offset=4.0, amplitude=A))]
    lin = np.subtract(gains["linear", 3.5], gains["linear", 1.0])
    dead = np.subtract(gains["deadzone", 3.5], gains["deadzone", 1.0])
    assert np.all(np.abs(lin) < 0.2)
    N = [abs(fr.describing_function(lambda u: fr.deadzone(u, 1.5), A, 4.0)) for A in (1.0, 3.5)]
    predicted = 20 * math.log10(N[1] / N[0])
    assert predicted < -0.5 and np.all(dead < predicted + 0.3)        # at least the deadzone's own loss


def test_chirp_estimate_follows_the_model():
    with SimulatedMotor(P) as m:
        df = run_chirp(m, 0.2, 6.0, 60.0, offset=6.0, amplitude=3.0)
    est = chirp_response(df["t"], df["u"], df["omega"], f_min=0.3, f_max=3.0, segment=10.0)
    H = fr.response(fr.sampled_speed_model(fr.speed_tf(P), TS), est.frequency)
    good = est.coherence > 0.9
    assert good.mean() > 0.8
    assert np.median(np.abs(est.gain_db[good] - fr.gain_db(H[good]))) < 1.0


def test_sweep_arguments():
    assert sweep_frequencies(0.05)[-1] == pytest.approx(9.0)
    assert segment_seconds(0.1) == pytest.approx(30.6)
    with pytest.raises(ParameterError, match="Nyquist"):
        sweep_frequencies(0.05, f_max=11.0)
    with SimulatedMotor(P) as m, pytest.raises(ParameterError, match="supply"):
        run_sweep(m, [1.0], offset=10.0, amplitude=3.0)
