"""IMC tuning, Eq. (7), and the closed-loop time constant it gives."""

import control
import numpy as np
import pytest

from labkit.control.controller import PID
from labkit.errors import ParameterError
from labkit.fitting.fopdt import fit_fopdt, fopdt_step
from labkit.control.tuning import imc_tuning


@pytest.mark.parametrize("K, tau, td, tau_cl", [(1.91, 0.157, 0.0, None), (0.8, 0.3, 0.02, 0.1), (3.0, 0.08, 0.01, 0.2)])
def test_eq7(K, tau, td, tau_cl):
    g = imc_tuning(K, tau, td, tau_cl=tau_cl)
    tcl = tau if tau_cl is None else tau_cl
    assert g.Kc == pytest.approx(tau / (K * (tcl + td)), rel=1e-12)
    assert g.Ti == tau and g.Td == 0.0 and g.tau_cl == tcl
    assert g.closed_loop_time_constant == pytest.approx(tcl)


def test_paper_choice_tau_cl_equals_tau_gives_kc_one_over_k():
    g = imc_tuning(1.91, 0.157)
    assert g.Kc == pytest.approx(1 / 1.91)


def test_from_a_fitted_model():
    t = np.arange(0, 3, 0.01)
    u = np.where(t < 1, 2.0, 10.0)
    y = fopdt_step(t, 1.5, 0.2, 0.03, t_step=1.0, u0=2.0, u1=10.0, y0=3.0)
    fit = fit_fopdt(t, u, y)
    g = imc_tuning(fit, tau_cl=0.1)
    assert g.Kc == pytest.approx(0.2 / (1.5 * (0.1 + 0.03)), rel=1e-3)
    assert isinstance(g.pid(setpoint=5.0), PID) and g.pid().Kc == g.Kc


def test_continuous_closed_loop_time_constant_is_tau_cl():
    """PI with Ti = tau cancels the plant pole: the closed loop is first order with tau_cl."""
    K, tau = 1.91, 0.157
    for tcl in (0.05, 0.157, 0.4):
        g = imc_tuning(K, tau, tau_cl=tcl)
        G = control.tf([K], [tau, 1])
        C = control.tf([g.Kc * g.Ti, g.Kc], [g.Ti, 0])
        T = control.feedback(C * G, 1)
        t = np.linspace(0, 5 * tcl, 2001)
        _, y = control.step_response(T, t)
        np.testing.assert_allclose(y, g.closed_loop_step(t), atol=1e-6)
        t63 = t[np.argmax(y >= 1 - np.exp(-1))]
        assert t63 == pytest.approx(tcl, rel=0.01)


@pytest.mark.parametrize("args, kw, words", [
    ((-1.0, 0.15), {}, "K must be finite and > 0"),
    ((1.0, 0.0), {}, "tau must be finite and > 0"),
    ((1.0, 0.15, -0.1), {}, "td must be finite and >= 0"),
    ((1.0, 0.15), {"tau_cl": 0}, "tau_cl must be finite and > 0"),
    ((None, None), {}, "pass K"),
    (("fast", 0.15), {}, "K must be a number"),
])
def test_bad_inputs(args, kw, words):
    with pytest.raises(ParameterError, match=words):
        imc_tuning(*args, **kw)
