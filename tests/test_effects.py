"""The effect catalogue: names, documentation, and that each effect does the physics its docstring says."""

import math

import numpy as np
import pytest

from labkit import MotorModel, lab_motor
from labkit.motor.effects import CATALOGUE, REGISTRY, create
from labkit.motor.effects.sensor import EncoderQuantization
from labkit.motor.params import UNITS
from labkit.motor.sim import simulate_arrays

P = lab_motor()


def run(effects, u, duration=None, t=None, dt=1e-3):
    m = MotorModel(P, tuple(effects))
    return simulate_arrays(m, u, t, duration=duration, dt=dt)


def test_catalogue_has_exactly_the_fourteen_names_the_cli_prints():
    assert CATALOGUE == ("stiction", "deadzone", "voltage_saturation", "current_limit", "encoder_quantization",
                         "delay", "position_ripple", "asymmetric_friction", "load_torque", "thermal_drift",
                         "backlash", "quadratic_drag", "supply_sag", "gear_efficiency")
    for name in CATALOGUE:
        assert REGISTRY[name].name == name


@pytest.mark.parametrize("name", CATALOGUE)
def test_each_effect_is_documented_with_physics_ranges_signature_and_bench_check(name):
    cls = REGISTRY[name]
    doc = cls.__doc__
    for section in ("Physics", "Parameters", "Residual signature", "Confirm on the bench"):
        assert section in doc, f"{name}: docstring lacks {section!r}"
    assert cls.summary
    for p in cls.parameters:
        assert p.unit, f"{name}.{p.name} has no unit"
        assert p.name in doc, f"{name}: parameter {p.name} not documented"
        lo, hi = p.bounds
        assert lo <= p.typical[0] <= p.typical[1] <= hi, f"{name}.{p.name}: typical range outside bounds"
        assert lo <= p.default <= hi
        # flat parameter tables put base and effect parameters side by side; the encoder's
        # counts_per_rev is the same quantity as the motor's (taken from the file), so it may share it
        if p.name != "counts_per_rev":
            assert p.name not in UNITS, f"{name}.{p.name} would clash with a base parameter in flat tables"


def test_effect_parameter_names_are_unique_across_the_catalogue():
    names = [p.name for n in CATALOGUE for p in REGISTRY[n].parameters]
    assert len(names) == len(set(names))


@pytest.mark.parametrize("name, neutral", [
    ("stiction", {"dT_break": 0.0}), ("deadzone", {"u_dead": 0.0}), ("voltage_saturation", {"v_max": 50.0}),
    ("current_limit", {"i_max": 20.0}), ("delay", {"t_delay": 0.0}),
    ("position_ripple", {"T_sin": 0.0, "T_cos": 0.0}), ("asymmetric_friction", {"dTc": 0.0, "dB": 0.0}),
    ("load_torque", {"T_load": 0.0}), ("thermal_drift", {"thermal_gain": 0.0}),
])
def test_neutral_values_give_exactly_the_paper_model(name, neutral):
    t = np.arange(0, 2, 0.01)
    u = np.where(t < 1, 6.0, -4.0)
    base = run([], u, t=t)
    with_effect = run([create(name, **neutral)], u, t=t)
    np.testing.assert_array_equal(base["omega"], with_effect["omega"])


def test_stiction_holds_the_shaft_until_the_breakaway_torque_then_jumps():
    # a voltage whose torque is above Tc but below Tc + dT_break: base turns, stiction does not
    u = 1.15 * P.Tc * P.Ra / P.Ks
    assert run([], u, duration=2.0)["omega"][-1] > 0.05
    stuck = run([create("stiction", dT_break=0.3 * P.Tc)], u, duration=2.0)
    assert np.all(stuck["omega"] == 0.0)
    # once broken away it runs at the Coulomb-friction speed (same steady state)
    u2 = 1.5 * P.Tc * P.Ra / P.Ks
    a = run([], u2, duration=3.0)["omega"][-1]
    b = run([create("stiction", dT_break=0.3 * P.Tc)], u2, duration=3.0)["omega"][-1]
    assert b == pytest.approx(a, rel=1e-3)


def test_deadzone_removes_small_commands_and_shifts_large_ones():
    dz = 0.8
    assert np.all(run([create("deadzone", u_dead=dz)], dz, duration=1.0)["omega"] == 0.0)
    w = run([create("deadzone", u_dead=dz)], 8.0, duration=3.0)["omega"][-1]
    assert w == pytest.approx(P.steady_speed(8.0 - dz), rel=1e-3)


def test_voltage_saturation_caps_the_applied_voltage():
    out = run([create("voltage_saturation", v_max=9.0)], 12.0, duration=3.0)
    assert out["v"].max() == pytest.approx(9.0)
    assert out["omega"][-1] == pytest.approx(P.steady_speed(9.0), rel=1e-3)
    low = run([create("voltage_saturation", v_max=9.0)], 6.0, duration=3.0)
    assert low["omega"][-1] == pytest.approx(P.steady_speed(6.0), rel=1e-3)


def test_current_limit_caps_the_current_and_gives_a_constant_acceleration():
    i_max = 0.8
    out = run([create("current_limit", i_max=i_max)], 12.0, t=np.arange(0, 1.0, 0.001))
    assert np.max(np.abs(out["i"])) <= i_max + 1e-12
    # while limited: J domega/dt = Ks i_max - Tc - B omega
    k = np.flatnonzero((out["t"] > 0.02) & (out["t"] < 0.06))
    acc = np.gradient(out["omega"], out["t"])[k]
    expect = (P.Ks * i_max - P.Tc - P.B * out["omega"][k]) / P.J
    np.testing.assert_allclose(acc, expect, rtol=0.02)
    # the steady speed at no load is unaffected (the current is small there)
    assert out["omega"][-1] == pytest.approx(P.steady_speed(12.0), rel=0.02)


def test_current_limit_is_accurate_at_the_fits_internal_steps():
    """Held-current steps (kernel) make the limit nearly independent of the internal step."""
    t = np.arange(0, 4, 0.01)
    u = np.where((t % 2) < 1, 12.0, -12.0)
    eff = [create("current_limit", i_max=1.0)]
    ref = run(eff, u, t=t, dt=1e-4)["omega"]
    for dt in (1e-3, 2e-3):
        err = np.sqrt(np.mean((run(eff, u, t=t, dt=dt)["omega"] - ref) ** 2))
        assert err < 0.02, (dt, err)


def test_encoder_quantization_reports_whole_counts_per_sample():
    t = np.arange(0, 3, 0.01)
    eff = EncoderQuantization(counts_per_rev=360, count_phase=0.3)
    out = run([eff], np.where(t < 1, 1.5, 8.0), t=t)
    q = 2 * math.pi / (360 * 0.01)
    steps = out["omega"] / q
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    assert len(np.unique(np.round(steps))) > 5
    # counts follow floor(theta cpr / 2 pi + phase), and their sum gives the angle back
    np.testing.assert_array_equal(out["counts"], np.floor(out["theta"] * 360 / (2 * math.pi) + 0.3 + 1e-9))
    smooth = run([], np.where(t < 1, 1.5, 8.0), t=t)
    assert np.max(np.abs(out["omega"] - smooth["omega"])) > 0.5 * q


def test_delay_shifts_the_response_including_fractions_of_a_step():
    t = np.arange(0, 1.5, 0.001)
    u = np.where(t >= 0.2, 6.0, 0.0)
    base = run([], u, t=t)["omega"]
    for d in (0.03, 0.0305):
        out = run([create("delay", t_delay=d)], u, t=t)["omega"]
        shifted = np.interp(t - d, t, base, left=0.0)
        assert np.max(np.abs(out - shifted)) < 0.02 * base.max()
    # a half-step delay lies between the two whole-step ones
    a = run([create("delay", t_delay=0.030)], u, t=t)["omega"]
    b = run([create("delay", t_delay=0.0305)], u, t=t)["omega"]
    c = run([create("delay", t_delay=0.031)], u, t=t)["omega"]
    k = np.flatnonzero((t > 0.23) & (t < 0.4))
    assert np.all((b[k] <= a[k] + 1e-12) & (b[k] >= c[k] - 1e-12))
    assert np.max(np.abs(b - 0.5 * (a + c))) < 0.05 * np.max(np.abs(a - c))


def test_position_ripple_makes_the_speed_repeat_with_the_angle():
    T = 0.02
    for n in (1, 2):
        out = run([create("position_ripple", T_sin=T, T_cos=0.0, ripple_n=n)], 4.0, t=np.arange(0, 8, 0.002))
        k = out["t"] > 3
        th, w = out["theta"][k], out["omega"][k]
        # the speed deviation correlates with -cos(n theta) (speed integrates the sin torque)
        X = np.column_stack([np.sin(n * th), np.cos(n * th), np.ones(th.size)])
        coef, *_ = np.linalg.lstsq(X, w, rcond=None)
        assert math.hypot(coef[0], coef[1]) > 0.05
        other = 3 - n
        X2 = np.column_stack([np.sin(other * th), np.cos(other * th), np.ones(th.size)])
        coef2, *_ = np.linalg.lstsq(X2, w, rcond=None)
        assert math.hypot(coef2[0], coef2[1]) < 0.3 * math.hypot(coef[0], coef[1])


def test_asymmetric_friction_changes_only_the_reverse_direction():
    eff = [create("asymmetric_friction", dTc=0.03, dB=2e-3)]
    fwd = run(eff, 8.0, duration=3.0)["omega"][-1]
    rev = run(eff, -8.0, duration=3.0)["omega"][-1]
    assert fwd == pytest.approx(P.steady_speed(8.0), rel=1e-3)
    assert rev == pytest.approx(-P.replace(Tc=P.Tc + 0.03, B=P.B + 2e-3).steady_speed(8.0), rel=1e-3)


def test_thermal_drift_raises_the_resistance_towards_gain_times_i_squared():
    g, tau = 0.3, 5.0
    # stalled shaft (huge breakaway torque) at 6 V: i -> 6 / (R (1 + r)), r -> g i^2
    eff = [create("stiction", dT_break=0.45), create("thermal_drift", thermal_gain=g, thermal_tau=tau)]
    out = run(eff, 6.0, duration=40.0)
    i = out["i"][-1]
    r = 6.0 / (P.Ra * i) - 1
    assert r == pytest.approx(g * i * i, rel=0.01)
    assert out["i"][50] > i * 1.05          # cold at the start: more current


@pytest.mark.parametrize("ks_drop", [0.51, 0.0, 0.8])
def test_thermal_drift_weakens_the_torque_constant_with_the_heat(ks_drop):
    # turning at 10 V until the winding is warm: r = g i^2, R (1 + r), K = Ks (1 - k r), and the steady state
    # of Eqs. (1)-(5) with those: U = K omega + R (1 + r) i and K i = B omega + Tc
    from scipy.optimize import fsolve

    g, tau, u = 0.5, 2.0, 10.0
    out = run([create("thermal_drift", thermal_gain=g, thermal_tau=tau, ks_drop=ks_drop)], u, duration=40.0)
    w, i = out["omega"][-1], out["i"][-1]

    def balance(x):
        w_, i_ = x
        r = g * i_ * i_
        k = P.Ks * (1 - ks_drop * r)
        return [u - k * w_ - P.Ra * (1 + r) * i_, k * i_ - P.B * w_ - P.Tc]

    w_ss, i_ss = fsolve(balance, [w, i], xtol=1e-13)
    # (the kernel re-discretises when R has moved by 1e-5 of Ra: it achieves ~4e-6)
    assert w == pytest.approx(w_ss, rel=2e-5) and i == pytest.approx(i_ss, rel=2e-5)
    assert abs(out["i"][-1] * P.Ks - P.B * w - P.Tc) > 1e-4 if ks_drop else True   # the drop is visible
    # the fit holds it at the ferrite value, it does not fit it
    assert create("thermal_drift").ks_drop == 0.51 and "ks_drop" in REGISTRY["thermal_drift"].fixed


@pytest.mark.parametrize("t_sin, t_cos", [(0.0, 0.07), (0.0, -0.07), (0.05, 0.05)])
def test_position_ripple_pushes_a_resting_shaft_with_its_torque_at_that_angle(t_sin, t_cos):
    # at theta = 0 the ripple torque is T_sin sin(0) + T_cos cos(0) = T_cos; above the friction (0.04 N m) it
    # turns the shaft at 0 V that way, and the first motion follows J domega/dt = T_cos - sgn Tc (Eq. 5)
    out = run([create("position_ripple", T_sin=t_sin, T_cos=t_cos, ripple_n=1.0)], 0.0, duration=0.02)
    assert np.sign(out["omega"][-1]) == np.sign(t_cos)
    # early on (theta still ~ 0, current ~ 0): omega ~ (T_cos - sgn Tc) t / J, back-EMF and viscous small
    k = 5
    t = out["t"][k]
    expected = (t_cos - np.sign(t_cos) * P.Tc) * t / P.J
    assert out["omega"][k] == pytest.approx(expected, rel=0.05)
