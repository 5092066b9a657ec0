"""Position control: motion profiles, the controller, IMC tuning for the integrating plant, the closed loop,
settling/overshoot/limit-cycle metrics (labkit.control.profiles, labkit.control.position)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.control.position import (PositionController, imc_position_tuning, limit_cycle, position_metrics,
                                     simulate_position)
from labkit.control.profiles import hold, s_curve_move, trapezoidal_move
from labkit.errors import ParameterError, SignalError
from labkit.motor.effects import create
from labkit.motor.model import MotorModel
from labkit.motor.params import lab_motor

P = lab_motor()
K, TAU = P.static_gain, P.tau_mechanical
STALL_V = P.Tc * P.Ra / P.Ks          # the voltage that just holds against Coulomb friction [V]


# --- profiles -------------------------------------------------------------------------
def _derivative(f, t, h=1e-6):
    return (f(t + h) - f(t - h)) / (2 * h)


@pytest.mark.parametrize("D, v, a", [(math.pi, 4.0, 10.0), (0.2, 4.0, 10.0), (-2.0, 3.0, 30.0)])
def test_trapezoid_respects_its_limits_and_arrives(D, v, a):
    m = trapezoidal_move(D, v, a, start=0.3, t0=0.5)
    t = np.linspace(0, m.t_end + 1, 4001)
    assert m.kind == ("trapezoid" if abs(D) >= v * v / a else "triangle")
    assert np.max(np.abs(m.velocity(t))) <= v + 1e-9 and np.max(np.abs(m.acceleration(t))) <= a + 1e-9
    assert m.position(0.0) == pytest.approx(0.3) and m.position(m.t_end + 0.5) == pytest.approx(0.3 + D)
    # the pieces are consistent: velocity is the derivative of position, acceleration of velocity
    inner = t[(t > 0.51) & (t < m.t_end - 0.01)]
    np.testing.assert_allclose(_derivative(m.position, inner), m.velocity(inner), atol=1e-6)
    # the trapezoid's duration: D / v + v / a (or 2 sqrt(D / a) for the triangle)
    want = abs(D) / v + v / a if m.kind == "trapezoid" else 2 * math.sqrt(abs(D) / a)
    assert m.duration == pytest.approx(want)


def test_s_curve_limits_the_jerk_and_keeps_distance_and_limits():
    D, v, a, j = math.pi, 4.0, 10.0, 80.0
    s, tr = s_curve_move(D, v, a, j), trapezoidal_move(D, v, a)
    t = np.linspace(-0.1, s.t_end + 0.5, 20001)
    acc = s.acceleration(t)
    jerk = np.diff(acc) / np.diff(t)
    assert np.max(np.abs(jerk)) <= j * 1.001                     # the trapezoid's jump is a ramp now
    assert np.max(np.abs(np.diff(tr.acceleration(t)) / np.diff(t))) > 100 * j
    assert np.max(np.abs(s.velocity(t))) <= v + 1e-9 and np.max(np.abs(acc)) <= a + 1e-9
    assert s.position(s.t_end) == pytest.approx(D) and s.duration == pytest.approx(tr.duration + a / j)
    np.testing.assert_allclose(_derivative(s.velocity, t[100:-100]), acc[100:-100], atol=1e-3)


def test_bad_profile_arguments_name_the_value():
    with pytest.raises(ParameterError, match="v_max"):
        trapezoidal_move(1.0, 0.0, 1.0)
    with pytest.raises(ParameterError, match="j_max"):
        s_curve_move(1.0, 1.0, 1.0, -5)
    with pytest.raises(ParameterError, match="distance"):
        trapezoidal_move(float("nan"), 1.0, 1.0)
    assert hold(0.5).position(np.array([0.0, 9.0])).tolist() == [0.5, 0.5]


# --- tuning ------------------------------------------------------------------------------
def test_imc_for_the_integrating_plant():
    g = imc_position_tuning(K, TAU, 0.01, tau_cl=0.2, sample_time=0.05)
    theta = 0.01 + 0.025
    assert g.Kp == pytest.approx(1 / (K * (0.2 + theta))) and g.Td == TAU and g.Ti == pytest.approx(4 * (0.2 + theta))
    assert imc_position_tuning(K, TAU, tau_cl=0.2, integral=False).Ti is None
    c = imc_position_tuning(K, TAU, tau_cl=0.2, structure="cascade")
    assert c.speed_Kc == pytest.approx(1 / K) and c.speed_Ti == TAU                # lesson 04, tau_cl = tau
    assert c.Kp == pytest.approx(1 / (0.2 + TAU + 0.05 + 0.025))
    with pytest.raises(ParameterError, match="tau_cl"):
        imc_position_tuning(K, TAU, tau_cl=0.0)
    with pytest.raises(ParameterError, match="structure"):
        imc_position_tuning(K, TAU, tau_cl=0.1, structure="pi")


def test_a_faster_tau_cl_gives_a_faster_loop():
    times = [simulate_position(P, imc_position_tuning(K, TAU, tau_cl=tc, structure="cascade").controller(),
                               math.pi / 2, 4.0).metrics()["settling_time"] for tc in (0.1, 0.4)]
    assert times[0] < times[1]


# --- the controller ------------------------------------------------------------------------
def test_pid_arithmetic_and_the_dead_band():
    c = PositionController("pid", 2.0, 1.0, 0.1, deadband=2)
    k = 2 * math.pi / 360
    assert c(0, 10, 0.05) == pytest.approx(2.0 * 10 * k)                          # P only at first
    assert c(4, 10, 0.05) == pytest.approx(2.0 * 6 * k + 2.0 * 0.05 * 10 * k - 2.0 * 0.1 * 4 * k / 0.05)
    assert c.integral > 0
    assert c(9, 10, 0.05) == 0.0 and c.inside and c.integral == 0.0               # at rest in the band
    assert c(7, 10, 0.05) != 0.0 and not c.inside


def test_cascade_limits_the_speed_setpoint_and_feeds_the_setpoint_speed_forward():
    c = PositionController("cascade", 3.0, speed_Kc=0.5, speed_Ti=0.157, w_max=5.0)
    c(0, 360, 0.05)
    assert c.speed_setpoint == 5.0
    f = PositionController("cascade", 3.0, speed_Kc=0.5, speed_Ti=None, w_max=50.0, velocity_feedforward=1.0)
    k = 2 * math.pi / 360
    f(0, 10, 0.05)
    f(0, 12, 0.05)
    assert f.speed_setpoint == pytest.approx(3.0 * 12 * k + 2 * k / 0.05)
    with pytest.raises(ParameterError, match="speed_Kc"):
        PositionController("cascade", 1.0)
    with pytest.raises(ParameterError, match="deadband"):
        PositionController("pid", 1.0, deadband=-1)


def test_retune_keeps_the_integral_unless_there_is_none():
    c = PositionController("pid", 2.0, 1.0, 0.1)
    for n in range(5):
        c(n, 50, 0.05)
    before = c.integral
    c.retune(PositionController("pid", 3.0, 2.0, 0.1))
    assert c.integral == before and c.Kp == 3.0
    c.retune(PositionController("pid", 3.0, None, 0.1))
    assert c.integral == 0.0
    with pytest.raises(ParameterError, match="pid"):
        c.retune(PositionController("cascade", 1.0, speed_Kc=0.5))


# --- the physics in the loop ---------------------------------------------------------------
def test_coulomb_friction_stops_a_p_controller_short_and_integral_action_removes_it():
    g = imc_position_tuning(K, TAU, tau_cl=0.2, integral=False)
    r = simulate_position(P, g.controller(), math.pi / 2, 6.0)
    err_rad = r.metrics()["final_error"] * 2 * math.pi / 360
    assert err_rad > 0.3 * STALL_V / g.Kp                        # short of the target ...
    assert err_rad <= STALL_V / g.Kp + 2 * math.pi / 360         # ... by at most Tc Ra / (Ks Kp) (+1 count)
    free = MotorModel(P.replace(Tc=0.0))
    assert abs(simulate_position(free, g.controller(), math.pi / 2, 6.0).metrics()["final_error"]) <= 1
    gi = imc_position_tuning(K, TAU, tau_cl=0.2)
    assert abs(simulate_position(P, gi.controller(), math.pi / 2, 20.0).metrics()["final_error"]) <= 1


def test_stiction_makes_the_integral_hunt():
    model = MotorModel(P).with_effects(create("stiction", dT_break=0.04))
    g = imc_position_tuning(K, TAU, tau_cl=0.2)
    hunt = simulate_position(model, g.controller(), math.pi / 2, 60.0).limit_cycle(tail=40.0)
    assert hunt.cycling and hunt.amplitude_counts >= 2
    calm = simulate_position(model, g.controller(deadband=1), math.pi / 2, 60.0).limit_cycle(tail=40.0)
    assert not calm.cycling


def test_backlash_limit_cycle_needs_the_encoder_on_the_load():
    bl = MotorModel(P).with_effects(create("backlash", gap=math.radians(2), load_share=0.9))
    g = imc_position_tuning(K, TAU, tau_cl=0.05)
    load = simulate_position(bl, g.controller(), math.pi / 2, 30.0, sensor="load").limit_cycle(tail=15)
    assert load.cycling and load.amplitude_counts == 2.0 and 2.0 < load.period < 6.0
    motor = simulate_position(bl, g.controller(), math.pi / 2, 30.0)
    assert not motor.limit_cycle(tail=15).cycling
    # the loop closes on the motor side: the load is off by up to half the gap, unseen
    assert np.max(np.abs(motor.theta[-20:] - motor.load[-20:])) <= math.radians(1.0) + 1e-9
    fixed = simulate_position(bl, g.controller(deadband=1), math.pi / 2, 30.0, sensor="load")
    assert not fixed.limit_cycle(tail=15).cycling
    with pytest.raises(ParameterError, match="sensor"):
        simulate_position(bl, g.controller(), 1.0, 1.0, sensor="shaft")


# --- metrics -------------------------------------------------------------------------------
def test_metrics_of_a_made_up_run():
    t = 0.05 * np.arange(100)
    sp = np.where(t >= 0.5, 90.0, 0.0)
    c = np.clip((t - 0.5) * 200, 0, None)
    c = np.where(c > 95, 95 - (c - 95) * 0.2, c)
    c = np.where(t >= 2.0, 90.0, c)
    c = np.where(t >= 2.0 + 0.05 * 10, 91.0, c)
    m = position_metrics(t, sp, c)
    assert m["step"] == 90 and m["overshoot_counts"] == pytest.approx(c.max() - 90) and m["final_error"] == -1
    assert m["settling_time"] == pytest.approx(2.0 - 0.5)
    assert not m["cycling"]


def test_limit_cycle_reads_amplitude_and_period_and_ignores_the_flicker():
    t = 0.05 * np.arange(600)
    square = 90 + 2 * np.sign(np.sin(2 * math.pi * t / 3.0))
    lc = limit_cycle(t, square)
    assert lc.cycling and lc.amplitude_counts == 2.0 and lc.period == pytest.approx(3.0, abs=0.06)
    flicker = 90 + (np.arange(600) % 2)
    assert not limit_cycle(t, flicker).cycling                   # one count of encoder flicker
    with pytest.raises(SignalError):
        limit_cycle(t[:3], square[:3])
