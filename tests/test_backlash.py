"""Backlash (labkit.motor.effects.gearbox, kernel GAP/LOAD_SHARE): against an independent two-inertia
solve_ivp reference with events, and the kernel's edges (impact inside a step, contact, separation)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit import MotorModel, lab_motor
from labkit.motor import kernel
from labkit.motor.effects import create
from labkit.motor.sim import Plant, simulate_arrays

from reference_backlash import solve_backlash

P = lab_motor()
GAP = math.radians(3.0)


def _u(t):
    return 6.0 if t < 0.4 else (-6.0 if t < 0.8 else (0.0 if t < 1.2 else 2.0))


_T = np.round(np.arange(0.0, 1.6, 1e-3), 9)
_REF: dict = {}


def _reference(gap, share):
    if (gap, share) not in _REF:
        _REF[gap, share] = solve_backlash(P, gap, share, _u, 1.6, _T, breaks=(0.4, 0.8, 1.2))
    return _REF[gap, share]


def _kernel(gap, share, dt=1e-3):
    m = MotorModel(P, (create("backlash", gap=gap, load_share=share),))
    return simulate_arrays(m, np.array([_u(x) for x in _T]), _T, dt=dt)


def test_backlash_matches_an_independent_two_inertia_solution_through_reversals_and_stops():
    """6 V, -6 V, 0 V (coast to a stop), 2 V: at each reversal the motor side leaves the load, crosses the 3
    degree gap with a tenth of the inertia and picks the load up again (the speed jumps by 8 rad/s against
    the base model). The kernel at 1 ms follows the event-driven solve_ivp of the two inertias within
    2.6e-3 rad/s (2.7e-4 of the peak; the contact is decided once per step) and 1e-4 rad."""
    ref = _reference(GAP, 0.9)
    out = _kernel(GAP, 0.9)
    base = simulate_arrays(MotorModel(P), np.array([_u(x) for x in _T]), _T)
    assert np.max(np.abs(base["omega"] - ref["omega"])) > 5.0          # the effect is large
    assert np.max(np.abs(out["omega"] - ref["omega"])) < 4e-3
    assert np.max(np.abs(out["theta"] - ref["theta"])) < 2e-4
    # the load's angle is the motor side's less its place in the gap
    assert np.all(np.abs(ref["theta"] - ref["theta_load"]) <= GAP / 2 + 1e-9)


@pytest.mark.parametrize("other", [{"supply_sag": {"R_s": 2.0, "supply_voltage": 12.0}},
                                   {"thermal_drift": {"thermal_gain": 2.0, "thermal_tau": 0.5}}])
def test_a_massless_load_changes_nothing_also_when_the_resistance_moves(other):
    """With a massless load the motor side alone is the whole inertia, so backlash changes nothing, also when
    the winding's resistance moves every step (the supply's sag with the duty, the heating): the motor side's
    own steps are re-discretised with the resistance as the pair's are."""
    (name, values), = other.items()
    t = np.arange(0, 1.2, 0.001)
    u = np.where(t < 0.4, 6.0, np.where(t < 0.8, -6.0, 0.0))
    alone = simulate_arrays(MotorModel(P, (create(name, **values),)), u, t)
    both = simulate_arrays(MotorModel(P, (create("backlash", gap=GAP, load_share=0.0), create(name, **values))), u, t)
    assert np.max(np.abs(alone["omega"] - simulate_arrays(MotorModel(P), u, t)["omega"])) > 0.1
    np.testing.assert_allclose(both["omega"], alone["omega"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("gap, share", [(GAP * 1.1, 0.9), (GAP, 0.85), (GAP * 0.9, 0.9)])
def test_the_reference_comparison_sees_a_ten_percent_error_in_the_gap_or_the_inertia_split(gap, share):
    ref = _reference(GAP, 0.9)
    out = _kernel(gap, share)
    assert np.max(np.abs(out["omega"] - ref["omega"])) > 10 * 4e-3


@pytest.mark.parametrize("share", [0.0, 0.5, 0.9])
def test_no_gap_is_exactly_the_base_model(share):
    t = np.arange(0, 1.0, 0.01)
    u = np.where(t < 0.5, 8.0, -5.0)
    with_effect = simulate_arrays(MotorModel(P, (create("backlash", gap=0.0, load_share=share),)), u, t)
    np.testing.assert_array_equal(with_effect["omega"], simulate_arrays(MotorModel(P), u, t)["omega"])


def test_a_massless_load_changes_nothing_but_rounding():
    """load_share 0: the impacts exchange no momentum, the motor side is the whole inertia."""
    t = np.arange(0, 1.2, 0.001)
    u = np.where(t < 0.4, 6.0, np.where(t < 0.8, -6.0, 0.0))
    out = simulate_arrays(MotorModel(P, (create("backlash", gap=GAP, load_share=0.0),)), u, t)
    np.testing.assert_allclose(out["omega"], simulate_arrays(MotorModel(P), u, t)["omega"], rtol=0, atol=1e-9)


def _free_motor():
    """A motor that exerts no torque (Ks tiny, no friction): sides coast, only impacts change the speeds."""
    p = P.replace(Ks=1e-9, Tc=0.0, B=0.0)
    return MotorModel(p, (create("backlash", gap=0.02, load_share=0.75),))


def test_an_impact_inside_a_step_conserves_angular_momentum_and_happens_where_the_gap_closes():
    """The motor side coasts at 2 rad/s towards a load at rest, 0.3 of a step from contact: after the step
    both turn at 2 J_m / J = 0.5 rad/s (inelastic impact), and the angle gained is 2 x 0.3 h + 0.5 x 0.7 h."""
    m = _free_motor()
    h = 1e-3
    coef = m.coefficients().to_array(h)
    hg = 0.01
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_OMEGA] = 2.0
    state[kernel.S_GAP] = (hg - 0.3 * h * 2.0) / hg        # 0.6 mrad from the forward face
    out = [np.empty(1) for _ in range(4)]
    kernel.run(coef, state, np.zeros(1), np.zeros(1), h, *out)
    assert out[2][0] == pytest.approx(0.5, rel=1e-9)
    assert state[kernel.S_LOAD_OMEGA] == pytest.approx(0.5, rel=1e-9)
    assert state[kernel.S_CONTACT] == 1.0 and state[kernel.S_GAP] == 1.0
    assert out[3][0] == pytest.approx(2.0 * 0.3 * h + 0.5 * 0.7 * h, rel=1e-9)


def test_the_load_catches_a_resting_motor_side_from_behind():
    """Load at -1 rad/s, motor side stuck at rest (Coulomb friction holds it), contact ahead on the reverse
    face: the impact shares the momentum, J_l (-1) / J, and the two then slide together (Eq. 5 with Coulomb
    and viscous friction, the exact solution over the rest of the step)."""
    p = P.replace(Ks=1e-9, B=1e-4)
    m = MotorModel(p, (create("backlash", gap=0.02, load_share=0.75),))
    h = 1e-3
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_STUCK] = 1.0
    state[kernel.S_LOAD_OMEGA] = -1.0
    # delta = theta_m - theta_l grows as the load runs backwards: 0.5 of a step from +g/2
    state[kernel.S_GAP] = (0.01 - 0.5 * h * 1.0) / 0.01
    out = [np.empty(1) for _ in range(4)]
    kernel.run(m.coefficients().to_array(h), state, np.zeros(1), np.zeros(1), h, *out)
    w_impact = 0.75 * -1.0
    # after the impact the two slide together for 0.5 h: J dw/dt = Tc - B w (backwards, Eq. 5)
    w_inf = p.Tc / p.B
    assert out[2][0] == pytest.approx(w_inf + (w_impact - w_inf) * math.exp(-p.B * 0.5 * h / p.J), rel=1e-9)
    assert state[kernel.S_CONTACT] == 1.0


def test_the_contact_holds_under_a_steady_drive_and_breaks_when_the_drive_falls_back():
    m = MotorModel(P, (create("backlash", gap=GAP, load_share=0.9),))
    plant = Plant(m)
    plant.hold(6.0, 0.6)
    assert plant._state[kernel.S_CONTACT] == 1.0 and plant._state[kernel.S_GAP] == 1.0
    assert plant.omega_load == plant.omega > 5.0
    assert plant.theta - plant.theta_load == pytest.approx(GAP / 2, rel=1e-12)
    w_load = plant.omega_load
    plant.hold(0.0, 0.002)      # the drive falls back: the motor side brakes, the free load runs on
    assert plant._state[kernel.S_CONTACT] == 0.0
    assert plant.omega < w_load - 0.5 and plant.omega_load == w_load
    assert plant.theta - plant.theta_load < GAP / 2


def test_a_stuck_pair_driven_the_other_way_moves_the_motor_side_alone():
    m = MotorModel(P, (create("backlash", gap=GAP, load_share=0.9),))
    plant = Plant(m)
    plant.hold(6.0, 0.5)
    plant.hold(0.0, 1.0)        # coast: the motor side brakes, the load runs across the gap onto its other face
    assert plant.omega == 0.0 and plant.omega_load == 0.0
    assert plant._state[kernel.S_CONTACT] == -1.0 and plant._state[kernel.S_GAP] == -1.0
    load_at_rest = plant.theta_load
    plant.hold(3.0, 0.02)       # forwards: away from the load, which stays where it stopped
    assert plant.omega > 0 and plant.theta_load == pytest.approx(load_at_rest, abs=1e-12)
    assert plant.theta - plant.theta_load > -0.9 * GAP / 2
    plant.hold(-3.0, 0.3)       # backwards: the motor side crosses back and pushes the load
    assert plant._state[kernel.S_CONTACT] == -1.0 and plant.omega_load == plant.omega < 0


def _position_loop(gap, Ki, feedback, Kp=15.0, Kd=0.3, ts=0.01, duration=20.0):
    """A PID position loop (derivative on the measurement) on the 360-count angle, 90 degree step;
    returns the peak-to-peak motor-side angle and load angle over the last half [deg]."""
    effects = (create("backlash", gap=gap, load_share=0.9),) if gap > 0 else ()
    plant = Plant(MotorModel(P, effects))
    q = 2 * math.pi / 360
    integ, prev, motor, load = 0.0, 0.0, [], []
    for _ in range(int(duration / ts)):
        y = math.floor((plant.theta if feedback == "motor" else plant.theta_load) / q) * q
        e = math.pi / 2 - y
        integ += Ki * e * ts
        u = Kp * e + integ - Kd * (y - prev) / ts
        prev = y
        plant.hold(max(-12.0, min(12.0, u)), ts)
        motor.append(plant.theta)
        load.append(plant.theta_load)
    half = len(motor) // 2
    return math.degrees(np.ptp(motor[half:])), math.degrees(np.ptp(load[half:]))


def test_a_position_loop_on_the_load_angle_limit_cycles_with_integral_action_only_with_backlash():
    """2 degrees of backlash, the load's angle fed back (360 counts): with integral action the load hunts
    across the gap (about 3 degrees peak to peak, for ever); without integral action, or without backlash,
    it settles. (With the motor-side angle fed back, as the EMG30's encoder, the gap is outside the loop and
    the same loop settles: tests the physics, not a lesson's tuning.)"""
    gap = math.radians(2.0)
    _, load_cycle = _position_loop(gap, 100.0, "load")
    assert 1.5 < load_cycle < 5.0
    assert _position_loop(gap, 0.0, "load") == (0.0, 0.0)
    assert _position_loop(0.0, 100.0, "load") == (0.0, 0.0)
    assert _position_loop(gap, 100.0, "motor")[0] == 0.0
