"""Widgets of lessons 03-05, driven from Python: set a control's value, check the figure and metrics."""

import math

import numpy as np
import pytest

from labkit.control.closedloop import simulate_closed_loop, steps
from labkit.lessons.closedloop_widgets import imc_widget, sample_time_widget, windup_scenario, windup_widget
from labkit.motor.params import lab_motor
from labkit.control.tuning import imc_tuning

P = lab_motor()


def test_sample_time_widget():
    lf = sample_time_widget()
    m = lf.metrics
    assert m["K [(rad/s)/V]"] == pytest.approx(P.static_gain, rel=0.03)
    assert m["speed resolution [rad/s]"] == pytest.approx(2 * math.pi / (360 * 0.05))
    x = lf.lines["measured"].get_xdata()
    assert np.diff(x)[0] == pytest.approx(0.05)
    lf.controls["Ts"].value = 0.01
    assert lf.metrics["speed resolution [rad/s]"] == pytest.approx(2 * math.pi / (360 * 0.01))
    assert np.diff(lf.lines["measured"].get_xdata())[0] == pytest.approx(0.01)
    y = np.asarray(lf.lines["measured"].get_ydata())
    q = 2 * math.pi / (360 * 0.01)
    np.testing.assert_allclose(y / q, np.round(y / q), atol=1e-9)       # the staircase of counts
    lf.controls["cpr"].value = 90
    assert lf.metrics["speed resolution [rad/s]"] == pytest.approx(4 * q)
    assert lf.updates == 3


def test_imc_widget_follows_eq7_and_the_simulation():
    K, tau = P.static_gain, P.tau_mechanical
    lf = imc_widget(K, tau)
    assert lf.metrics["Kc [V/(rad/s)]"] == pytest.approx(1 / K, rel=5e-3)    # tau_cl = tau (to the slider step)
    lf.controls["tau_cl"].value = 0.08
    g = imc_tuning(K, tau, tau_cl=0.08)
    assert lf.metrics["Kc [V/(rad/s)]"] == pytest.approx(g.Kc)
    assert lf.metrics["tau_cl (design) [s]"] == pytest.approx(0.08)
    # the plotted response is the closed-loop simulation with these gains
    ref = simulate_closed_loop(P, g.pid(), steps((0.0, 5.0), (1.0, 15.0)), 3.0)
    np.testing.assert_allclose(lf.lines["true"].get_ydata(), ref.omega_fine)
    assert lf.metrics["overshoot [%]"] == pytest.approx(ref.metrics()["overshoot"])
    fast = lf.metrics["time constant (simulated) [s]"]
    lf.controls["tau_cl"].value = 0.3
    assert lf.metrics["time constant (simulated) [s]"] > fast
    lf.controls["Ts"].value = 0.02
    assert np.diff(lf.lines["u"].get_xdata())[0] == pytest.approx(0.02)
    assert np.max(np.abs(lf.lines["u"].get_ydata())) <= 12.0


def test_windup_widget_toggles_the_mode():
    lf = windup_widget()
    none = lf.metrics["overshoot [%]"]
    assert none == pytest.approx(lf.metrics["overshoot without anti-windup [%]"])
    assert lf.metrics["time saturated [s]"] > 0.1
    grey = np.array(lf.lines["none"].get_ydata())
    lf.controls["mode"].value = "conditional"
    assert lf.metrics["overshoot [%]"] <= 0.5 * none
    np.testing.assert_allclose(lf.lines["none"].get_ydata(), grey)            # reference unchanged
    assert not np.allclose(lf.lines["true"].get_ydata(), grey)
    lf.controls["mode"].value = "back-calculation"
    bc = lf.metrics["overshoot [%]"]
    assert bc <= 0.5 * none
    lf.controls["Tt_over_Ti"].value = 3.0                                     # slow tracking: closer to none
    assert bc < lf.metrics["overshoot [%]"] < none
    lf.controls["step"].value = 4.0                                           # small step: no saturation
    assert lf.metrics["time saturated [s]"] == 0.0
    assert lf.metrics["overshoot [%]"] == pytest.approx(lf.metrics["overshoot without anti-windup [%]"])


def test_windup_scenario_saturates():
    sc = windup_scenario()
    assert sc["tuning"].tau_cl == pytest.approx(P.tau_mechanical / 2)
    u_first = sc["tuning"].Kc * (sc["points"][-1][1] - 0.0)
    assert u_first > 12.0
