"""Widgets of lessons 09 and 10, driven from Python: set a control's value, check the figure and the numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit.control import frequency as fr
from labkit.control.position import imc_position_tuning, simulate_position
from labkit.control.tuning import imc_tuning
from labkit.lessons.axis_widgets import margins_widget, position_widget
from labkit.motor.params import lab_motor

P = lab_motor()
K, TAU = P.static_gain, P.tau_mechanical


def test_position_widget_recomputes_the_imc_gains_and_the_step():
    lf = position_widget(K, TAU, tau_cl=0.2)
    assert lf.controls["tau_cl"].value == 0.2 and lf.controls["structure"].value == "cascade"
    g = imc_position_tuning(K, TAU, tau_cl=0.2, structure="cascade")
    assert lf.metrics["Kp"] == pytest.approx(g.Kp)
    ref = simulate_position(P, g.controller(), math.radians(90), 4.0)
    np.testing.assert_array_equal(lf.lines["counts"].get_ydata(), ref.counts)
    assert lf.metrics["settling time (+/-1 count) [s]"] == pytest.approx(ref.metrics()["settling_time"])
    slow = lf.metrics["settling time (+/-1 count) [s]"]
    lf.controls["tau_cl"].value = 0.5
    assert lf.metrics["Kp"] == pytest.approx(imc_position_tuning(K, TAU, tau_cl=0.5, structure="cascade").Kp)
    assert lf.metrics["settling time (+/-1 count) [s]"] > slow
    lf.controls["structure"].value = "pid"
    assert "Td [s]" in lf.metrics and lf.metrics["Td [s]"] == TAU
    assert lf.last["run"].controller.startswith("PID on the angle")
    before = lf.metrics["overshoot [counts]"]
    lf.controls["tau_cl"].value = 0.05
    assert lf.metrics["overshoot [counts]"] != before
    lf.controls["deadband"].value = 2
    assert "dead band 2 counts" in lf.last["run"].controller
    assert lf.updates == 5          # the first drawing and four moves


def test_margins_widget_follows_the_pi_and_agrees_with_the_model():
    f = np.geomspace(0.1, 9.0, 30)
    P_model = fr.sampled_speed_model(fr.speed_tf(P), 0.05)
    H = fr.response(P_model, f)                         # a "measurement" that is the model itself
    lf = margins_widget(f, H, K, TAU, model_tf=fr.speed_tf(P))
    g = imc_tuning(K, TAU)
    assert lf.metrics["Kc [V/(rad/s)]"] == pytest.approx(g.Kc, rel=5e-3)
    assert lf.metrics["phase margin (measured) [deg]"] == pytest.approx(lf.metrics["phase margin (model) [deg]"], rel=0.02)
    pm_slow = lf.metrics["phase margin (measured) [deg]"]
    lf.controls["tau_cl"].value = 0.05
    g = imc_tuning(K, TAU, tau_cl=0.05)
    L = fr.pi_response(g.Kc, g.Ti, 0.05, f) * H
    np.testing.assert_allclose(lf.lines["meas_g"].get_ydata(), fr.gain_db(L))
    assert lf.metrics["phase margin (measured) [deg]"] < pm_slow
    assert lf.metrics["gain margin (measured)"] == pytest.approx(lf.metrics["gain margin (model)"], rel=0.05)
