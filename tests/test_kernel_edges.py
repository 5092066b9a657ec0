"""Edges of the kernel (labkit.motor.kernel) that whole-run comparisons barely see, pinned exactly.

Found by mutation testing (`make mutate`): the current limit in reverse, the first step of a
breakaway while the driver limits the current (with direction-dependent friction), and a
stick test with no time left in the step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit import MotorModel, lab_motor
from labkit.motor import kernel
from labkit.motor.effects import create
from labkit.motor.sim import simulate_arrays

P = lab_motor()


def test_current_limit_below_one_amp_is_symmetric_in_reverse():
    m = MotorModel(P, (create("current_limit", i_max=0.5),))
    t = np.arange(0, 0.5, 0.001)
    fwd = simulate_arrays(m, 12.0, t)
    rev = simulate_arrays(m, -12.0, t)
    assert np.min(rev["i"]) == -0.5 and np.max(fwd["i"]) == 0.5
    np.testing.assert_allclose(rev["omega"], -fwd["omega"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(rev["i"], -fwd["i"], rtol=0, atol=1e-12)


def test_breakaway_under_the_current_limit_moves_by_eq_5_with_the_reverse_friction():
    """First internal step from rest at -12 V: the current hits -i_max at once, so the shaft breaks
    away under the held torque -Ks i_max against Coulomb friction Tc_neg and viscous B_neg:
    omega_1 = F / B_neg (1 - exp(-B_neg h / J)), F = -Ks i_max + Tc_neg  (Eqs. 2, 5)."""
    m = MotorModel(P, (create("asymmetric_friction", dTc=0.01, dB=4e-3), create("current_limit", i_max=0.5)))
    c = m.coefficients()
    assert c.B_neg > 2 * c.B_pos                     # the two directions differ clearly
    h = 1e-3
    out = simulate_arrays(m, -12.0, np.array([0.0, h]), dt=h)
    F = -c.Ks * c.i_max + c.Tc_neg
    assert out["i"][1] == -0.5
    assert out["omega"][1] == pytest.approx(F / c.B_neg * (1.0 - math.exp(-c.B_neg * h / c.J)), rel=1e-12)


def test_from_rest_with_no_time_left_stays_at_rest():
    c = P.replace()
    coef = MotorModel(c).coefficients().to_array(1e-3)
    got = kernel._from_rest(0.3, 5.0, 0.0, 0.0, c.Ra, c.La, c.Ks, c.J, coef, np.empty(9))
    assert tuple(got) == (0.3, 0.0, 0.0, True)


def test_deadzone_is_symmetric_in_reverse():
    m = MotorModel(P, (create("deadzone", u_dead=1.5),))
    for v in (1.0, 4.0, 12.0):
        fwd = simulate_arrays(m, v, duration=0.3)
        rev = simulate_arrays(m, -v, duration=0.3)
        np.testing.assert_array_equal(rev["u"], -fwd["u"])
        np.testing.assert_allclose(rev["omega"], -fwd["omega"], rtol=0, atol=1e-12)
    assert simulate_arrays(m, -4.0, duration=0.1)["v"][-1] == -2.5      # -4 V loses 1.5 V


def test_a_current_limit_too_low_to_break_away_holds_the_current_at_the_limit_both_ways():
    i_max = 0.5 * P.Tc / P.Ks                        # Ks i_max = Tc / 2: the shaft cannot move
    m = MotorModel(P, (create("current_limit", i_max=i_max),))
    for v in (12.0, -12.0):
        out = simulate_arrays(m, v, duration=0.2)
        assert np.all(out["omega"] == 0.0)
        assert out["i"][-1] == math.copysign(i_max, v)
        assert np.max(np.abs(out["i"])) <= i_max


def test_the_angle_is_the_integral_of_the_speed_through_a_current_limited_reversal():
    """theta advances by the trapezoid of omega each internal step; in a step where the shaft stops
    only the part before the stop counts (at most 0.5 |omega| h = 6e-5 rad here, 1/300 of a count)."""
    m = MotorModel(P, (create("current_limit", i_max=1.0),))
    t = np.arange(0, 0.6, 0.001)
    out = simulate_arrays(m, np.where(t < 0.3, 12.0, -12.0), t, dt=1e-3)
    assert np.any(np.diff(np.sign(out["omega"][t > 0.3])) != 0)            # it does reverse
    trapezoid = np.concatenate([[0.0], np.cumsum(0.5 * (out["omega"][1:] + out["omega"][:-1]) * 1e-3)])
    assert np.max(np.abs(out["theta"] - trapezoid)) < 1e-4


def test_breakaway_step_under_the_limit_advances_the_angle_by_half_its_speed_times_h():
    m = MotorModel(P, (create("current_limit", i_max=0.5),))
    out = simulate_arrays(m, 12.0, np.array([0.0, 1e-3]), dt=1e-3)
    assert out["omega"][1] > 0
    assert out["theta"][1] == pytest.approx(0.5 * out["omega"][1] * 1e-3, rel=1e-12)


def test_under_the_current_limit_without_viscous_friction_the_speed_rises_linearly():
    """B = 0: J domega/dt = Ks i_max - Tc exactly (Eqs. 2, 5), from the first internal step on."""
    p = P.replace(B=0.0)
    i_max = 0.5
    m = MotorModel(p, (create("current_limit", i_max=i_max),))
    t = np.arange(0, 0.05, 0.001)
    out = simulate_arrays(m, 12.0, t, dt=1e-3)
    slope = (p.Ks * i_max - p.Tc) / p.J
    np.testing.assert_allclose(out["omega"], slope * t, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("Ra, La, Ks, J, B", [
    (7.1, 0.0066, 0.51, 2.2e-3, 9.3e-4),     # the lab motor: two real eigenvalues (overdamped)
    (2.0, 1.0, 1.0, 1.0, 0.0),               # a repeated eigenvalue: disc = 0 exactly
    (1.0, 1.0, 2.0, 1.0, 0.0),               # complex eigenvalues: electrical-mechanical ringing
])
def test_discretize_is_the_exact_zero_order_hold_of_eqs_1_to_5(Ra, La, Ks, J, B):
    """Phi = e^(A h), [g_v g_t] = A^-1 (Phi - I) [b_v b_t] (kernel docstring), against scipy's expm
    of the augmented matrix [[A, Bu], [0, 0]] (Van Loan), for each branch of the closed form."""
    from scipy.linalg import expm

    h = 0.1 if La == 1.0 else 1e-3
    A = np.array([[-Ra / La, -Ks / La], [Ks / J, -B / J]])
    Bu = np.array([[1.0 / La, 0.0], [0.0, 1.0 / J]])
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:] = A * h, Bu * h
    E = expm(M)
    out = np.empty(9)
    kernel.discretize(Ra, La, Ks, J, B, h, out)
    np.testing.assert_allclose(out[:4], E[:2, :2].ravel(), rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(out[[4, 5]], E[:2, 2], rtol=1e-9, atol=1e-14)     # g_v
    np.testing.assert_allclose(out[[6, 7]], E[:2, 3], rtol=1e-9, atol=1e-14)     # g_t
    assert out[8] == pytest.approx(math.exp(-Ra * h / La), rel=1e-15)


def test_voltage_saturation_is_symmetric_in_reverse():
    m = MotorModel(P, (create("voltage_saturation", v_max=6.0),))
    assert simulate_arrays(m, -12.0, duration=0.05)["v"][-1] == -6.0
    assert simulate_arrays(m, 12.0, duration=0.05)["v"][-1] == 6.0


def test_a_command_inside_the_deadzone_gives_zero_volts():
    m = MotorModel(P, (create("deadzone", u_dead=1.5),))
    for v in (0.5, -0.5, 1.5, -1.5):
        assert np.all(simulate_arrays(m, v, duration=0.05)["v"] == 0.0)


def test_asymmetric_friction_is_exactly_the_base_model_forwards_and_the_shifted_one_backwards():
    """Forwards nothing changes; backwards the motor is the base model with Tc + dTc and B + dB,
    from the breakaway on, also under a current limit (every branch picks the reverse coefficients)."""
    dTc, dB = 0.01, 4e-3
    limit = create("current_limit", i_max=0.5)
    asym = MotorModel(P, (create("asymmetric_friction", dTc=dTc, dB=dB), limit))
    base = MotorModel(P, (limit,))
    shifted = MotorModel(P.replace(Tc=P.Tc + dTc, B=P.B + dB), (limit,))
    t = np.arange(0, 0.4, 0.001)
    np.testing.assert_array_equal(simulate_arrays(asym, 12.0, t)["omega"], simulate_arrays(base, 12.0, t)["omega"])
    np.testing.assert_allclose(simulate_arrays(asym, -12.0, t)["omega"], simulate_arrays(shifted, -12.0, t)["omega"],
                               rtol=1e-12, atol=1e-12)
    free = MotorModel(P, (create("asymmetric_friction", dTc=dTc, dB=dB),))
    np.testing.assert_allclose(simulate_arrays(free, -3.0, t)["omega"],
                               simulate_arrays(MotorModel(P.replace(Tc=P.Tc + dTc, B=P.B + dB)), -3.0, t)["omega"],
                               rtol=1e-12, atol=1e-12)


def test_a_long_fractional_delay_shifts_the_command_by_exactly_that_time():
    """300.5 internal steps: a ring buffer of 301 commands (longer than CPython's small-int cache)."""
    t = np.arange(0, 0.8, 0.001)
    u = np.where(t < 0.05, 0.0, 12.0)
    late = simulate_arrays(MotorModel(P, (create("delay", t_delay=0.3005),)), u, t)
    k = np.flatnonzero(late["v"] > 0)[0]
    assert t[k] == pytest.approx(0.05 + 0.300, abs=1e-9)
    assert late["v"][k] == pytest.approx(6.0, rel=1e-12)          # half a step late: half the command
    assert late["v"][k + 1] == 12.0
