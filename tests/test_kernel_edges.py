"""Edges of the kernel (labkit.motor.kernel) that whole-run comparisons barely see, pinned exactly.

Found by mutation testing (`make mutate`): the current limit in reverse, the first step of a
breakaway while the driver limits the current (with direction-dependent friction), and a
stick test with no time left in the step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit import EMG30, MotorModel, lab_motor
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


@pytest.mark.parametrize("sign", [1.0, -1.0], ids=["real", "complex"])
def test_discretize_near_a_repeated_eigenvalue_is_the_exact_zero_order_hold(sign):
    """|disc| below 1e-9 m^2 (eigenvalues m +/- sqrt(disc) nearly equal): the closed form uses the
    series C = e^(mh) (1 + disc h^2 / 2), S = e^(mh) h (1 + disc h^2 / 6) (no cancellation in
    sinh(s h) / s). With m h = -10 the correction disc h^2 is 8e-8, so a wrong series term is 1e3
    times the tolerance; the kernel agrees with scipy's expm (Van Loan) to about 5e-14."""
    from scipy.linalg import expm

    Ra, La, J, B, h = 2.0, 1.0, 1.0, 0.0, 10.0       # m = -1 s^-1, (a - d)^2 / 4 = 1
    Ks = math.sqrt(1.0 - sign * 8e-10)               # disc = 1 - Ks^2 = sign * 8e-10 (and m^2 = 1)
    A = np.array([[-Ra / La, -Ks / La], [Ks / J, -B / J]])
    M = np.zeros((4, 4))
    M[:2, :2], M[:2, 2:] = A * h, np.diag([1.0 / La, 1.0 / J]) * h
    E = expm(M)
    out = np.empty(9)
    kernel.discretize(Ra, La, Ks, J, B, h, out)
    np.testing.assert_allclose(out[:4], E[:2, :2].ravel(), rtol=1e-12, atol=0)
    np.testing.assert_allclose(out[[4, 5, 6, 7]], np.concatenate([E[:2, 2], E[:2, 3]]), rtol=1e-12, atol=0)


def test_thermal_drift_settles_at_the_equilibrium_of_eqs_1_to_5_with_the_heated_resistance():
    """A low-resistance motor (0.02 ohm) under a load torque: i^2 heating raises R by 45 % (the Ks drop
    held at 0). At rest of all states Eqs. (1)-(5) with R = R_a (1 + r), K = Ks (1 - ks_drop r),
    r = g i^2 give K i = Tc - T_load + B omega and U = R i + K omega; the kernel (which re-discretises when R moved by 1e-5 of R_a) lands within
    1.6e-7 of that equilibrium."""
    from scipy.optimize import brentq

    Ra, g, V = 0.02, 2.0, 0.5                        # [ohm], [1/A^2], [V]
    # ks_drop 0: the resistance path alone (25 A at the cold start would take a linear Ks drop past zero;
    # the drop at moderate heating: tests/test_effects.py)
    m = MotorModel(P.replace(Ra=Ra), (create("thermal_drift", thermal_gain=g, thermal_tau=0.5, ks_drop=0.0),
                                      create("load_torque", T_load=-0.2)))
    c = m.coefficients()

    def torque_balance(i):
        R, K = Ra * (1.0 + g * i * i), c.Ks * (1.0 - c.thermal_ks * g * i * i)   # the magnets weaken too
        return K * i + c.T_ext - c.Tc_pos - c.B_pos * (V - R * i) / K

    assert c.thermal_ks == 0.0
    i = brentq(torque_balance, 1e-9, V / Ra, xtol=1e-15)
    omega = (V - Ra * (1.0 + g * i * i) * i) / (c.Ks * (1.0 - c.thermal_ks * g * i * i))
    assert Ra * (1.0 + g * i * i) > 1.4 * Ra                # the winding really heats
    out = simulate_arrays(m, V, duration=15.0, dt=1e-3)     # 30 thermal time constants
    assert out["omega"][-1] == pytest.approx(omega, rel=2e-6)
    assert out["i"][-1] == pytest.approx(i, rel=2e-6)


def test_a_delay_buffer_too_short_for_the_fractional_step_delays_by_whole_steps_only():
    """kernel.run with a buffer of nd slots for a delay of nd + 0.5 steps: the fractional part is
    dropped (the kernel docstring), the command arrives exactly nd steps late."""
    h = 1e-3
    coef = MotorModel(P, (create("delay", t_delay=2.5 * h),)).coefficients().to_array(h)
    nd = int(coef[kernel.DELAY_STEPS])
    assert nd == 2 and coef[kernel.DELAY_FRAC] == pytest.approx(0.5)
    v_cmd = np.array([0.0, 6.0, 12.0, 12.0, 3.0, 3.0, 3.0])
    out_v, out_i, out_w, out_th = (np.empty(v_cmd.size) for _ in range(4))
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_STUCK] = 1.0
    kernel.run(coef, state, np.zeros(nd), v_cmd, h, out_v, out_i, out_w, out_th)
    np.testing.assert_array_equal(out_v, np.concatenate([[0.0, 0.0], v_cmd[:-nd]]))


def test_a_reverse_coast_down_to_a_stop_is_exactly_the_shifted_model():
    """-6 V, then 0 V: the shaft coasts down backwards and stops inside a step, where the stop
    instant and the current at it come from the reverse friction (B + dB, Tc + dTc). With
    asymmetric friction this is the base model with those values, step by step, stop included."""
    dTc, dB = 0.01, 4e-3
    t = np.arange(0, 0.6, 0.001)
    u = np.where(t < 0.3, -6.0, 0.0)
    asym = simulate_arrays(MotorModel(P, (create("asymmetric_friction", dTc=dTc, dB=dB),)), u, t)
    shifted = simulate_arrays(MotorModel(P.replace(Tc=P.Tc + dTc, B=P.B + dB)), u, t)
    assert asym["omega"][-1] == 0.0 and np.min(asym["omega"]) < -5.0         # it ran backwards and stopped
    for name in ("omega", "i", "theta"):
        np.testing.assert_allclose(asym[name], shifted[name], rtol=1e-12, atol=1e-12)


def test_a_current_that_reaches_its_limit_inside_a_step_converges_to_the_fine_step_solution():
    """3 V, then 12 V with i_max = 1 A: in the step where the current reaches the limit the shaft
    first moves freely (Eqs. 1-5) for the part of the step before it, then under K_s i_max. At
    1 ms the kernel is within 1.7e-3 rad/s (9e-5 of the peak) and 3.3e-4 rad of the same model
    at 10 us steps; moving under K_s i_max for the whole step would be 1.7e-2 rad/s off."""
    m = MotorModel(P, (create("current_limit", i_max=1.0),))
    t = np.round(np.arange(0, 0.6, 0.001), 9)
    u = np.where(t < 0.3, 3.0, 12.0)
    coarse = simulate_arrays(m, u, t, dt=1e-3)
    fine = simulate_arrays(m, u, t, dt=1e-5)
    assert np.max(coarse["i"][t < 0.3]) < 0.5 and np.max(coarse["i"]) == 1.0       # the limit acts at 12 V
    assert np.max(np.abs(coarse["omega"] - fine["omega"])) < 5e-3
    assert np.max(np.abs(coarse["theta"] - fine["theta"])) < 1e-3


def test_a_slow_shaft_whose_current_reaches_its_limit_inside_a_step_also_moves_freely_first():
    """As above, from a shaft crawling at 0.4 rad/s (0.8 V, just above breakaway): the free part of the step
    before the limit is taken at any positive speed. At 1 ms the kernel is within 3.1e-3 rad/s of 10 us
    steps; skipping the free part below 1 rad/s would be 1.4e-2 off."""
    m = MotorModel(P, (create("current_limit", i_max=1.0),))
    t = np.round(np.arange(0, 0.6, 0.001), 9)
    u = np.where(t < 0.3, 0.8, 12.0)
    coarse = simulate_arrays(m, u, t, dt=1e-3)
    fine = simulate_arrays(m, u, t, dt=1e-5)
    before = coarse["omega"][np.searchsorted(t, 0.3) - 1]
    assert 0.2 < before < 1.0 and np.max(coarse["i"]) == 1.0
    assert np.max(np.abs(coarse["omega"] - fine["omega"])) < 6e-3
    assert np.max(np.abs(coarse["theta"] - fine["theta"])) < 1.5e-3


@pytest.mark.parametrize("volts, T_load", [(6.0, -0.035), (-6.0, 0.035)], ids=["forwards", "backwards"])
def test_breaking_away_against_a_load_torque_is_solved_inside_the_step(volts, T_load):
    """At rest against a load of 0.035 N m (below the 0.04 N m Coulomb friction, so it holds at
    0 V), a voltage step: the shaft breaks away when K_s i = Tc + |T_load| (Eqs. 1-5), an instant
    the kernel solves for inside the 1 ms step. Stepping at 1 ms and at 10 us then agree to ~5e-12
    (rad/s and A): the same trajectory, not an approximation of it."""
    m = MotorModel(P, (create("load_torque", T_load=T_load),))
    t = np.round(np.arange(0, 0.5, 0.001), 9)
    u = np.where(t < 0.05, 0.0, volts)
    coarse = simulate_arrays(m, u, t, dt=1e-3)
    fine = simulate_arrays(m, u, t, dt=1e-5)
    assert np.all(coarse["omega"][t <= 0.05] == 0.0) and abs(coarse["omega"][-1]) > 5.0   # holds, then runs
    np.testing.assert_allclose(coarse["omega"], fine["omega"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(coarse["i"], fine["i"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(coarse["theta"], fine["theta"], rtol=0, atol=5e-5)      # trapezoid angle, O(h^2)


def test_the_current_where_the_shaft_stops_inside_a_step_converges_to_the_fine_step_solution():
    """The small wheel (EMG30 alone) coasts from 6 V to a stop at 0 V, 23 ms after the switch. The
    step with the stop is split: Eqs. (1)-(5) up to the stop instant (found by interpolating omega
    linearly), then the stick test. At 1 ms the current is within 5e-7 A, the speed within 1e-12
    rad/s and the angle within 1e-4 rad of the same model at 10 us steps."""
    m = MotorModel(EMG30)
    t = np.round(np.arange(0, 0.3, 0.001), 9)
    u = np.where(t < 0.15, 6.0, 0.0)
    coarse = simulate_arrays(m, u, t, dt=1e-3)
    fine = simulate_arrays(m, u, t, dt=1e-5)
    assert coarse["omega"][-1] == 0.0 and np.all(coarse["omega"][t < 0.15][1:] > 0)     # ran, then stopped
    np.testing.assert_allclose(coarse["i"], fine["i"], rtol=0, atol=5e-6)
    np.testing.assert_allclose(coarse["omega"], fine["omega"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(coarse["theta"], fine["theta"], rtol=0, atol=1e-3)


@pytest.mark.parametrize("steps", [0.25, 1.5, 3.75])
def test_a_fractional_delay_applies_the_interpolated_command_at_every_step(steps):
    """A delay of nd + fr internal steps: the applied voltage at step k is (1 - fr) u[k - nd] + fr u[k - nd - 1]
    (0 before the first command), exactly, for any command sequence (here seeded random volts)."""
    h = 1e-3
    nd, fr = int(steps), steps - int(steps)
    u = np.random.default_rng(5).uniform(-10.0, 10.0, 40)
    t = np.arange(u.size) * h
    out = simulate_arrays(MotorModel(P, (create("delay", t_delay=steps * h),)), u, t, dt=h)
    padded = np.concatenate([np.zeros(nd + 1), u])
    expected = (1.0 - fr) * padded[1:u.size + 1] + fr * padded[:u.size]
    np.testing.assert_allclose(out["v"][:u.size - 1], expected[:u.size - 1], rtol=1e-12, atol=1e-12)


def test_under_the_current_limit_with_viscous_friction_the_speed_follows_eq_5_with_the_held_torque():
    """12 V from rest, i_max = 0.5 A: the current is held at the limit (the back-EMF stays below
    12 V - R i_max for the 0.3 s), so J domega/dt = K_s i_max - Tc - B omega (Eqs. 2, 5):
    omega = F / B (1 - exp(-B t / J)), F = K_s i_max - Tc. The kernel: within 1.5e-13 of it."""
    m = MotorModel(P, (create("current_limit", i_max=0.5),))
    c = m.coefficients()
    t = np.arange(0, 0.3, 0.001)
    out = simulate_arrays(m, 12.0, t, dt=1e-3)
    assert np.all(out["i"][1:] == 0.5)
    F = c.Ks * 0.5 - c.Tc_pos
    np.testing.assert_allclose(out["omega"], F / c.B_pos * -np.expm1(-c.B_pos * t / c.J), rtol=2e-12, atol=0)


def test_a_shaft_stopped_by_the_held_current_inside_one_step_advances_by_the_area_under_omega():
    """One internal step from omega_0 = 0.025 rad/s with the current held at -i_max (-12 V): the
    torque -K_s i_max - Tc - B omega stops the shaft after t* = 0.5 ms, and it sticks. The angle
    gained is the integral of omega(t) = w_inf + (omega_0 - w_inf) exp(-B t / J) up to t*
    (6.2e-6 rad); the kernel's triangle is within 2.7e-5 of it (relative)."""
    h = 1e-3
    m = MotorModel(P, (create("current_limit", i_max=0.5),))
    c = m.coefficients()
    w0 = 0.025
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_I], state[kernel.S_OMEGA] = -0.5, w0
    out_v, out_i, out_w, out_th = (np.empty(1) for _ in range(4))
    kernel.run(c.to_array(h), state, np.zeros(1), np.array([-12.0]), h, out_v, out_i, out_w, out_th)
    w_inf = (-c.Ks * 0.5 - c.Tc_pos) / c.B_pos
    t_stop = -c.J / c.B_pos * math.log(-w_inf / (w0 - w_inf))
    area = w_inf * t_stop + (w0 - w_inf) * c.J / c.B_pos * -math.expm1(-c.B_pos * t_stop / c.J)
    assert 0.4e-3 < t_stop < 0.6e-3
    assert out_w[0] == 0.0 and state[kernel.S_STUCK] == 1.0 and out_i[0] == -0.5
    assert out_th[0] == pytest.approx(area, rel=3e-4)
