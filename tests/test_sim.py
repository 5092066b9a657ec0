"""The simulator: accuracy against an independent solver, sticking friction, inputs, errors."""

import math

import numpy as np
import pandas as pd
import pytest

from labkit import EMG30, MotorModel, Plant, lab_motor, simulate
from labkit.errors import LabkitError, ParameterError, SignalError
from labkit.motor.sim import COLUMNS, simulate_arrays

from reference import solve_reference


def step_2_to_10(t):
    return 2.0 if t < 1.0 else 10.0


#: Largest speed error against solve_ivp, as a fraction of the peak speed: about 10x (or more)
#: what the kernel achieves (step: 6e-11, the reference solver's own accuracy is ~1e-9;
#: reversal: 6e-4 for the small wheel, where the stop instant is found within one internal step).
STEP_TOL = 1e-6
REVERSAL_TOL = 1e-3


def _reversal(t):
    return 10.0 if t < 0.5 else (-6.0 if t < 1.0 else 0.3)


_STEP_T = np.round(np.arange(0.0, 2.0 + 1e-12, 1e-3), 9)
_REFERENCES: dict = {}


def _step_error(sim_params, ref_params) -> float:
    u = np.array([step_2_to_10(x) for x in _STEP_T])
    df = simulate(sim_params, u, _STEP_T)
    if ref_params not in _REFERENCES:      # solve_ivp once per motor (the slow part)
        _REFERENCES[ref_params] = solve_reference(ref_params, step_2_to_10, 2.0, _STEP_T, breaks=(1.0,))[0]
    ref = _REFERENCES[ref_params]
    assert np.isfinite(ref).all()
    return float(np.max(np.abs(df.omega.to_numpy() - ref)) / np.max(np.abs(ref)))


@pytest.mark.parametrize("params", [lab_motor(), EMG30], ids=["lab-load", "small-wheel"])
def test_step_matches_solve_ivp(params):
    """2 V -> 10 V step with Coulomb + viscous friction, started from rest (stick phase included)."""
    err = _step_error(params, params)
    assert err < STEP_TOL, f"max speed error {err:.2e} of peak"


@pytest.mark.parametrize("name", ["J", "B", "Ks", "Ra", "Tc"])
def test_a_one_percent_parameter_error_fails_the_step_comparison(name):
    """The tolerance is tight enough to see a 1 % error in inertia, viscous friction or torque constant
    (the smallest, viscous friction, moves the speed by 2.5e-4 of the peak: 250x the tolerance)."""
    p = lab_motor()
    wrong = p.replace(**{name: getattr(p, name) * 1.01})
    assert _step_error(wrong, p) > 100 * STEP_TOL


def test_output_columns_and_units_of_counts():
    df = simulate(u=12.0, duration=1.0)
    assert list(df.columns) == COLUMNS
    # counts follow the angle: 360 counts per revolution (datasheet)
    expected = np.floor(df.theta.iloc[-1] * 360 / (2 * math.pi))
    assert df.counts.iloc[-1] == expected
    assert df.counts.iloc[-1] > 100


def test_steady_state_matches_closed_form():
    p = lab_motor()
    for v in (3.0, 6.0, 12.0):
        df = simulate(p, u=v, duration=2.0)
        assert df.omega.iloc[-1] == pytest.approx(p.steady_speed(v), rel=1e-4)


def test_coulomb_friction_truly_sticks_below_breakaway():
    p = EMG30
    v_hold = 0.9 * p.Tc * p.Ra / p.Ks  # drive torque just under Tc
    df = simulate(p, u=v_hold, duration=1.0)
    assert (df.omega == 0.0).all()
    assert (df.theta == 0.0).all()
    # and just above it, it moves
    df = simulate(p, u=1.1 * p.Tc * p.Ra / p.Ks, duration=1.0)
    assert df.omega.iloc[-1] > 0


def test_motor_stops_and_stays_stopped_without_chatter():
    """After the voltage drops to 0 the shaft coasts to rest and stays exactly at 0 (no sign chatter)."""
    t = np.round(np.arange(0.0, 2.0 + 1e-12, 1e-3), 9)
    u = np.where(t < 0.5, 12.0, 0.0)
    df = simulate(lab_motor(), u, t)
    tail = df[df.t > 1.5]
    assert (tail.omega == 0.0).all()
    assert (np.diff(df.omega[df.t > 0.5].to_numpy()) <= 1e-12).all()  # monotone decay, no oscillation


def test_reverse_voltage_runs_backwards_symmetrically():
    fwd = simulate(u=8.0, duration=1.0)
    rev = simulate(u=-8.0, duration=1.0)
    np.testing.assert_allclose(rev.omega, -fwd.omega, atol=1e-12)


def test_supply_clamp():
    a = simulate(u=30.0, duration=1.0)
    b = simulate(u=12.0, duration=1.0)
    np.testing.assert_allclose(a.omega, b.omega)


def test_zero_order_hold_at_controller_rate():
    """An array sampled every 50 ms is held between samples."""
    u = [0.0, 12.0, 12.0, 12.0]
    out = simulate_arrays(EMG30, u, sample_time=0.05)
    v = out["u"]
    t = out["t"]
    assert np.all(v[t < 0.05 - 1e-9] == 0.0)
    assert np.all(v[(t >= 0.05) & (t < 0.2)] == 12.0)


def test_callable_input_and_scalar_callable():
    a = simulate(u=lambda t: 6.0, duration=0.5)
    b = simulate(u=6.0, duration=0.5)
    np.testing.assert_allclose(a.omega, b.omega)
    c = simulate(u=lambda t: 6.0 if t < 0.2 else 0.0, duration=0.5)
    assert c.u.iloc[0] == 6.0 and c.u.iloc[-1] == 0.0


def test_output_at_irregular_measurement_times_interpolates():
    t = np.array([0.0, 0.0105, 0.0333, 0.1, 0.5])
    df = simulate(EMG30, np.full(t.size, 6.0), t)
    fine = simulate(EMG30, u=6.0, duration=0.5)
    assert df.t.tolist() == t.tolist()
    np.testing.assert_allclose(df.omega.iloc[2], np.interp(0.0333, fine.t, fine.omega), rtol=1e-9)


def test_plant_stepping_equals_one_run():
    p = Plant(lab_motor())
    for k in range(40):
        p.hold(2.0 if k < 20 else 10.0, 0.05)
    t = np.round(np.arange(0.0, 2.0 + 1e-12, 1e-3), 9)
    df = simulate(lab_motor(), np.where(t < 1.0, 2.0, 10.0), t)
    assert p.t == pytest.approx(2.0)
    assert p.omega == pytest.approx(df.omega.iloc[-1], rel=1e-12)
    assert p.counts == df.counts.iloc[-1]


def test_torque_disturbance_slows_the_motor():
    a = Plant(lab_motor())
    b = Plant(lab_motor())
    a.hold(10.0, 1.0)
    b.hold(10.0, 0.5)
    b.set_torque_disturbance(-0.05)
    b.hold(10.0, 0.5)
    # While both turn forwards the model is linear (Coulomb friction has a fixed sign), so the
    # difference is the response of dx/dt = A x + b_t T to T = -0.05 N m for 0.5 s from x = 0:
    # dx = A^-1 (e^(A h) - I) b_t T  (Eqs. 1-5; scipy's expm, independent of the kernel)
    from scipy.linalg import expm

    p = lab_motor()
    A = np.array([[-p.Ra / p.La, -p.Ks / p.La], [p.Ks / p.J, -p.B / p.J]])
    dx = np.linalg.solve(A, (expm(A * 0.5) - np.eye(2)) @ np.array([0.0, -0.05 / p.J]))
    assert b.omega - a.omega == pytest.approx(dx[1], rel=1e-6)
    assert dx[1] < -0.5 * 0.05 * p.Ra / (p.Ks**2 + p.B * p.Ra)     # most of the steady drop T Ra/(Ks^2+B Ra)


# --- errors a student can cause ------------------------------------------------

def test_non_monotonic_time_is_one_clear_error():
    with pytest.raises(SignalError, match=r"increase strictly.*t\[2\] = 0\.2 s is followed by t\[3\] = 0\.1 s"):
        simulate(EMG30, [1, 1, 1, 1], [0.0, 0.1, 0.2, 0.1])


def test_duplicated_time_is_rejected():
    with pytest.raises(SignalError, match="increase strictly"):
        simulate(EMG30, [1, 1, 1], [0.0, 0.1, 0.1])


def test_nan_voltage_is_one_clear_error():
    with pytest.raises(SignalError, match=r"u\[2\] is nan"):
        simulate(EMG30, [1.0, 2.0, float("nan")], [0.0, 0.1, 0.2])


def test_nan_from_callable_is_rejected():
    with pytest.raises(SignalError, match="u\\(t\\) returned nan"):
        simulate(u=lambda t: float("nan"), duration=0.1)


def test_length_mismatch_and_missing_time():
    with pytest.raises(SignalError, match="one value per time sample"):
        simulate(EMG30, [1.0, 2.0], [0.0, 0.1, 0.2])
    with pytest.raises(SignalError, match="needs its sample times"):
        simulate(EMG30, [1.0, 2.0])
    with pytest.raises(SignalError, match="duration"):
        simulate(EMG30, 1.0)


def test_bad_dt():
    with pytest.raises(ParameterError, match="dt"):
        simulate(u=1.0, duration=1.0, dt=-1e-3)
    with pytest.raises(ParameterError, match="too coarse"):
        simulate(u=1.0, duration=1.0, dt=0.05)


def test_errors_are_labkit_errors():
    assert issubclass(SignalError, LabkitError) and issubclass(ParameterError, LabkitError)


def test_model_rejects_wrong_types():
    with pytest.raises(ParameterError, match="MotorParams"):
        MotorModel(params={"J": 1})
    with pytest.raises(ParameterError, match="MotorModel or MotorParams"):
        simulate("EMG30", 1.0, duration=0.1)


def test_dataframe_is_pandas():
    assert isinstance(simulate(u=1.0, duration=0.1), pd.DataFrame)


@pytest.mark.parametrize("params", [lab_motor(), EMG30], ids=["lab-load", "small-wheel"])
def test_reversal_through_zero_matches_solve_ivp(params):
    """10 V, then -6 V (the shaft stops and reverses), then 0.3 V (below breakaway: it stops and sticks)."""
    t = np.round(np.arange(0.0, 1.5 + 1e-12, 1e-3), 9)
    df = simulate(params, np.array([_reversal(x) for x in t]), t)
    ref, _, ref_theta = solve_reference(params, _reversal, 1.5, t, breaks=(0.5, 1.0), with_angle=True)
    err = np.max(np.abs(df.omega.to_numpy() - ref)) / np.max(np.abs(ref))
    assert err < REVERSAL_TOL, f"max speed error {err:.2e} of peak"
    # the angle too, through both stops: within 5e-4 rad (the kernel: 2e-5 lab load, 2.3e-4 small
    # wheel; one encoder count is 2 pi / 360 = 0.017 rad)
    theta_err = np.max(np.abs(df.theta.to_numpy() - ref_theta))
    assert theta_err < 5e-4, f"max angle error {theta_err:.2e} rad"
    assert df.omega.iloc[-1] == 0.0 and ref[-1] == 0.0
