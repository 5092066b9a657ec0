"""Closed-loop simulation: ZOH bookkeeping, encoder measurement (Fig. 5), windup (Fig. 6), metrics."""

import math

import numpy as np
import pytest

from labkit.control.closedloop import (
    ClosedLoopResult, compare_modes, ramps, simulate_closed_loop, step_metrics, steps,
)
from labkit.control.controller import PID
from labkit.errors import ParameterError
from labkit.motor.params import lab_motor
from labkit.motor.sim import Plant, encoder_speed
from labkit.control.tuning import imc_tuning

P = lab_motor()
K, TAU = P.static_gain, P.tau_mechanical


def test_encoder_speed():
    c = np.array([0, 10, 25, 25, 20])
    y = encoder_speed(c, 0.05, 360)
    np.testing.assert_allclose(y, [0, 10, 15, 0, -5] * np.array(2 * math.pi / (360 * 0.05)))


def test_loop_matches_a_hand_written_loop():
    """Same numbers as stepping Plant and PID by hand: measurement, ZOH, timing."""
    g = imc_tuning(K, TAU)
    res = simulate_closed_loop(P, g.pid(), steps((0, 0), (0.3, 12.0)), 1.0)
    plant, pid = Plant(P), g.pid()
    c_prev, us = plant.counts, []
    for k in range(20):
        c = plant.counts
        y = 0.0 if k == 0 else (c - c_prev) * 2 * math.pi / (360 * 0.05)
        c_prev = c
        pid.setpoint = 0.0 if k * 0.05 < 0.3 - 1e-9 else 12.0
        u = pid(y, dt=0.05)
        us.append(u)
        plant.hold(u, 0.05)
    np.testing.assert_allclose(res.u, us, rtol=0, atol=1e-12)
    assert res.omega_fine[-1] == pytest.approx(plant.omega, abs=1e-12)
    # zero-order hold: the applied voltage is constant over each period
    v = res.v_fine[:-1].reshape(20, 50)
    np.testing.assert_allclose(v, np.repeat(res.u[:, None], 50, axis=1))


def test_low_speed_staircase_fig5():
    g = imc_tuning(K, TAU)
    res = simulate_closed_loop(P, g.pid(), 2.0, 4.0)
    q = 2 * math.pi / (360 * 0.05)                       # one count per period: 0.349 rad/s
    levels = res.y[1:] / q
    np.testing.assert_allclose(levels, np.round(levels), atol=1e-9)
    late = res.t > 1.5
    assert len(np.unique(np.round(levels[late[1:]]))) <= 4   # a few steps of the staircase
    assert np.std(res.omega_fine[res.t_fine > 1.5]) < np.std(res.y[late])
    assert np.mean(res.y[late]) == pytest.approx(2.0, abs=q)


@pytest.mark.parametrize("mode", ["none", "conditional", "back-calculation"])
def test_output_stays_within_limits_in_closed_loop(mode):
    g = imc_tuning(K, TAU, tau_cl=TAU / 4)
    sp = steps((0, 0), (0.2, 20), (1.5, -20), (3.0, 5))
    res = simulate_closed_loop(P, g.pid(anti_windup=mode, output_limits=(-12, 12)), sp, 4.0)
    assert res.u.max() <= 12 and res.u.min() >= -12
    assert np.abs(res.v_fine).max() <= 12
    assert res.metrics()["max_abs_u"] == 12.0


WINDUP_SCENARIOS = [  # (tau_cl / tau, setpoint step [rad/s])
    (1.0, 20.0),      # the paper's tau_cl = tau, a step close to the top speed
    (0.5, 15.0),
    (0.5, 18.0),
    (0.25, 15.0),
    (0.25, 18.0),
]


@pytest.mark.parametrize("frac, r1", WINDUP_SCENARIOS)
def test_anti_windup_cuts_overshoot_by_half(frac, r1):
    g = imc_tuning(K, TAU, tau_cl=frac * TAU)
    table = compare_modes(P, g.pid(), steps((0, 0), (0.5, r1)), 4.0)
    none = table.loc["none"]
    assert none["time_saturated"] >= 0.2           # the output really saturates
    assert none["overshoot"] > 3.0                 # and winds up
    for mode in ("conditional", "back-calculation"):
        assert table.loc[mode, "overshoot"] <= 0.5 * none["overshoot"], (mode, table)


def test_without_saturation_the_modes_agree():
    g = imc_tuning(K, TAU)
    table = compare_modes(P, g.pid(), steps((0, 5), (0.5, 10)), 2.0)
    assert table["time_saturated"].max() == 0.0
    assert np.ptp(table["overshoot"]) < 1e-9 and np.ptp(table["IAE"]) < 1e-9


def test_torque_disturbance_is_rejected():
    g = imc_tuning(K, TAU)
    base = simulate_closed_loop(P, g.pid(), 10.0, 4.0)
    dist = simulate_closed_loop(P, g.pid(), 10.0, 4.0, disturbance=(2.013, -0.15))
    before = dist.t_fine < 2.013
    np.testing.assert_allclose(dist.omega_fine[before], base.omega_fine[before], rtol=0, atol=1e-12)
    assert not np.allclose(dist.omega_fine[dist.t_fine > 2.014][:5], base.omega_fine[base.t_fine > 2.014][:5])
    dip = 10.0 - dist.omega_fine[(dist.t_fine > 2) & (dist.t_fine < 2.6)].min()
    assert dip > 0.5
    late = dist.t > 3.5
    assert np.mean(dist.y[late]) == pytest.approx(10.0, abs=0.3)        # integral action restores it
    assert np.mean(dist.u[late]) > np.mean(base.u[late]) + 0.15 * P.Ra / P.Ks * 0.8


def test_ramp_is_tracked():
    g = imc_tuning(K, TAU)
    res = simulate_closed_loop(P, g.pid(), ramps((0, 0), (0.5, 0), (2.5, 15), (4, 15)), 4.0,
                               measurement="true")
    mid = (res.t > 1.5) & (res.t < 2.5)
    lag = np.mean(res.setpoint[mid] - res.omega[mid])
    assert 0 < lag < 7.5 / 2 * 0.5     # ramp rate 7.5 rad/s^2 times about tau_cl
    assert res.omega[-1] == pytest.approx(15, abs=0.3)


def _first_order_result(tau=0.2, d=10.0, Ts=0.05, dt=1e-3, T=3.0):
    tf = np.arange(0, T + dt / 2, dt)
    w = np.where(tf >= 0.5, d * (1 - np.exp(-(tf - 0.5) / tau)), 0.0)
    t = np.arange(0, T - Ts / 2, Ts)
    sp = np.where(t >= 0.5 - 1e-9, d, 0.0)
    u = np.where(t >= 0.5 - 1e-9, 10.0, 0.0)
    uu = np.where((t >= 0.5 - 1e-9) & (t < 0.7 - 1e-9), 20.0, u)          # saturated for 4 periods
    z = np.zeros_like(t)
    return ClosedLoopResult(t, sp, np.interp(t, tf, w), np.interp(t, tf, w), np.clip(uu, -12, 12), uu,
                            z, z, z, tf, w, z, z, np.append(np.repeat(sp, round(Ts / dt)), sp[-1])[: tf.size],
                            Ts, (-12, 12), "none")


def test_metrics_of_a_known_first_order_response():
    tau, d = 0.2, 10.0
    m = step_metrics(_first_order_result(tau, d))
    assert m["overshoot"] == 0.0
    assert m["rise_time"] == pytest.approx(tau * math.log(9), rel=0.01)
    assert m["settling_time"] == pytest.approx(tau * math.log(50), rel=0.01)
    assert m["time_constant"] == pytest.approx(tau, rel=0.01)
    assert m["IAE"] == pytest.approx(tau * d, rel=0.01)
    assert m["max_abs_u"] == 12.0
    assert m["time_saturated"] == pytest.approx(0.2)
    m5 = step_metrics(_first_order_result(tau, d), band=0.05)
    assert m5["settling_time"] == pytest.approx(tau * math.log(20), rel=0.01)


def test_overshoot_metric():
    g = imc_tuning(K, TAU, tau_cl=TAU / 4)
    res = simulate_closed_loop(P, g.pid(anti_windup="none"), steps((0, 0), (0.5, 15)), 3.0)
    m = res.metrics()
    peak = res.omega_fine[res.t_fine >= 0.5].max()
    assert m["overshoot"] == pytest.approx(100 * (peak - 15) / 15)


@pytest.mark.parametrize("kw, words", [
    ({"controller": None}, "pass controller"),
    ({"sample_time": 0.0125}, "whole number of internal steps"),
    ({"duration": -1}, "duration must be a positive"),
    ({"disturbance": "big"}, "disturbance must be"),
    ({"setpoint": "fast"}, "setpoint must be"),
    ({"measurement": "laser"}, "measurement must be"),
])
def test_bad_options(kw, words):
    args = {"controller": PID(0.5, 0.15), "setpoint": 10.0, "duration": 1.0}
    args.update(kw)
    with pytest.raises(ParameterError, match=words):
        simulate_closed_loop(P, **args)


def test_the_callers_controller_is_untouched():
    pid = PID(0.5, 0.15)
    simulate_closed_loop(P, pid, 10.0, 1.0)
    assert pid.integral == 0.0 and pid.last_output is None and pid.setpoint == 0.0
