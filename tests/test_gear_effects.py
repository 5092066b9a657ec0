"""The gear-motor effects quadratic_drag, supply_sag and gear_efficiency: their physics against an independent
solve_ivp (tests/reference.py), their neutral values, and the kernel's hooks at their edges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from labkit import MotorModel, lab_motor
from labkit.errors import DataFileError
from labkit.measurement.files import load_measurement
from labkit.measurement.data import as_data
from labkit.motor import kernel
from labkit.motor.effects import REGISTRY, create
from labkit.motor.sim import simulate_arrays

from reference import solve_reference_gearmotor

P = lab_motor()


def _u(t):
    return 2.0 if t < 0.5 else (10.0 if t < 1.5 else (-12.0 if t < 2.5 else 0.0))


_T = np.round(np.arange(0.0, 3.5, 1e-3), 9)
_U = np.array([_u(x) for x in _T])
_REF: dict = {}


def _reference(**kw):
    key = tuple(sorted(kw.items()))
    if key not in _REF:
        _REF[key] = solve_reference_gearmotor(P, _u, 3.5, _T, breaks=(0.5, 1.5, 2.5), **kw)
    return _REF[key]


#: effect, its parameters, the reference's physics, the largest relative speed error at 1 ms (about 5x
#: what the kernel achieves; the drag is held over a step: 1.5e-4, 2.6x; the sag and the efficiency are exact
#: steps, 2.2e-6, set by the stop after the reversal)
CASES = [
    ("quadratic_drag", {"c_drag": 2e-4}, {"drag": 2e-4}, 4e-4),
    ("supply_sag", {"R_s": 1.5, "supply_voltage": 12.0}, {"Rs": 1.5, "Vs": 12.0}, 1.2e-5),
    ("gear_efficiency", {"eta": 0.7}, {"eta": 0.7}, 1.2e-5),
]


@pytest.mark.parametrize("name, values, physics, tol", CASES, ids=[c[0] for c in CASES])
def test_effect_matches_its_physics_solved_independently(name, values, physics, tol):
    """2 V, a step to 10 V, a reversal to -12 V, coasting to a stop at 0 V: each effect moves the speed by
    2-5 rad/s against the base model; the kernel (1 ms steps) follows solve_ivp of the written physics."""
    w, i = _reference(**physics)
    out = simulate_arrays(MotorModel(P, (create(name, **values),)), _U, _T)
    base = simulate_arrays(MotorModel(P), _U, _T)
    peak = np.max(np.abs(w))
    assert np.max(np.abs(base["omega"] - w)) > 1.5
    assert np.max(np.abs(out["omega"] - w)) < tol * peak
    assert np.max(np.abs(out["i"] - i)) < tol * 2 * np.max(np.abs(i))


@pytest.mark.parametrize("name, values, physics, tol", CASES, ids=[c[0] for c in CASES])
def test_the_physics_comparison_sees_a_five_percent_error_in_the_parameter(name, values, physics, tol):
    w, _ = _reference(**physics)
    key = next(k for k in values if k != "supply_voltage")
    off = {**values, key: values[key] * (1.05 if key != "eta" else 1.0 / 1.05)}
    out = simulate_arrays(MotorModel(P, (create(name, **off),)), _U, _T)
    assert np.max(np.abs(out["omega"] - w)) > 3 * tol * np.max(np.abs(w))


@pytest.mark.parametrize("name, neutral", [("quadratic_drag", {"c_drag": 0.0}), ("supply_sag", {"R_s": 0.0}),
                                           ("gear_efficiency", {"eta": 1.0}), ("backlash", {"gap": 0.0})])
def test_neutral_values_give_exactly_the_paper_model(name, neutral):
    t = np.arange(0, 2, 0.01)
    u = np.where(t < 1, 6.0, -4.0)
    base = simulate_arrays(MotorModel(P), u, t)
    with_effect = simulate_arrays(MotorModel(P, (create(name, **neutral),)), u, t)
    np.testing.assert_array_equal(base["omega"], with_effect["omega"])
    np.testing.assert_array_equal(base["i"], with_effect["i"])


def test_gear_efficiency_alone_is_the_base_model_with_j_b_and_tc_scaled_by_one_over_eta():
    """The documented identity: eta K_s i = J domega/dt + ... divided by eta. Same speed and current for
    every input, also with a load torque (scaled too) and a current limit: the run cannot tell them."""
    eta = 0.68
    t = np.arange(0, 3, 0.005)
    u = np.where(t < 1, 12.0, np.where(t < 2, -7.0, 1.0))
    extra = (create("load_torque", T_load=-0.02), create("current_limit", i_max=0.9))
    a = simulate_arrays(MotorModel(P, (create("gear_efficiency", eta=eta),) + extra), u, t)
    scaled = P.replace(J=P.J / eta, B=P.B / eta, Tc=P.Tc / eta)
    b = simulate_arrays(MotorModel(scaled, (create("load_torque", T_load=-0.02 / eta), extra[1])), u, t)
    np.testing.assert_allclose(a["omega"], b["omega"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a["i"], b["i"], rtol=1e-12, atol=1e-12)


def test_gear_efficiency_is_identifiable_only_with_the_current_and_a_held_inertia():
    cls = REGISTRY["gear_efficiency"]

    class Run:
        i = np.zeros(3)
        fixed = ("J",)
        motor_keys = ("J", "Ra")

    assert cls.identifiable(Run()) is None
    Run.fixed = ()
    assert "not held (add '# fixed: J')" in cls.identifiable(Run())
    Run.i, Run.fixed = None, ("J",)
    assert "current i is not logged" in cls.identifiable(Run())
    Run.motor_keys, Run.fixed = (), ()
    why = cls.identifiable(Run())
    assert "J, B and Tc scaled by 1/eta" in why and "not declared" in why


def test_quadratic_drag_never_reverses_the_speed_however_coarse_the_step():
    """The largest drag (1e-2 N m s^2/rad^2: 1 N m at 10 rad/s) on a 2e-5 kg m^2 shaft would stop it within a
    fifth of one 1 ms step: held as the exact solution of the drag alone, the speed falls to
    10 / (1 + c 10 h / J) = 1.67 rad/s, never below 0 (a held -c w|w| would give -40 rad/s)."""
    p = P.replace(Ks=1e-9, Tc=0.0, B=1e-7, J=2e-5)
    m = MotorModel(p, (create("quadratic_drag", c_drag=1e-2),))
    h = 1e-3
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_OMEGA] = 10.0
    out = [np.empty(1) for _ in range(4)]
    kernel.run(m.coefficients().to_array(h), state, np.zeros(1), np.zeros(1), h, *out)
    drag = -1e-2 * 100.0 / (1.0 + 1e-2 * 10.0 * h / 2e-5)     # the held torque [N m]
    decay = math.exp(-1e-7 * h / 2e-5)                       # and the tiny viscous B over the step (Eq. 5)
    assert out[2][0] == pytest.approx(10.0 * decay + drag / 1e-7 * (1.0 - decay), rel=1e-6)
    assert out[2][0] == pytest.approx(10.0 / 6.0, rel=1e-4)


def test_supply_sag_reports_the_voltage_at_the_winding_and_rises_while_regenerating():
    """The applied voltage is d (V_s - R_s sgn(d) i): below the command while the motor draws current, above
    it while the current flows against the duty (after a reversal the back-EMF drives the current)."""
    m = MotorModel(P, (create("supply_sag", R_s=2.0, supply_voltage=12.0),))
    t = np.arange(0, 1.0, 0.001)
    u = np.where(t < 0.5, 10.0, -10.0)
    out = simulate_arrays(m, u, t)
    k = np.searchsorted(t, 0.05)
    # (the voltage of the step that starts at t[k], from the current at that instant)
    assert out["v"][k] == pytest.approx(10.0 - (10.0 / 12.0) * 2.0 * out["i"][k], rel=1e-9)
    assert out["v"][k] < 10.0
    j = np.searchsorted(t, 0.5)              # the reversal: i > 0 still, against d < 0
    # d (V_s - R_s sgn(d) i) = -(10/12) (12 + 2 i): the source voltage rises, the magnitude with it
    assert out["i"][j] > 0 and out["v"][j] == pytest.approx(-10.0 - (10.0 / 12.0) * 2.0 * out["i"][j], rel=1e-9)
    assert out["v"][j] < -10.0


def test_supply_voltage_is_read_from_the_file_header(tmp_path):
    t = np.arange(0, 1.0, 0.01)
    rows = "\n".join(f"{x:.2f},{6.0 if x > 0.1 else 0.0},{0.0 if x < 0.2 else 5.0 + 0.01 * k}"
                     for k, x in enumerate(t))
    f = tmp_path / "run.csv"
    f.write_text(f"# sample_time: 0.01\n# supply_voltage: 11.1\nt,u,omega\n{rows}\n", encoding="utf-8")
    data = as_data(load_measurement(f))
    assert data.supply_voltage == 11.1
    assert REGISTRY["supply_sag"].fixed_from_data(data) == {"supply_voltage": 11.1}
    f.write_text(f"# sample_time: 0.01\n# v_supply: 9\nt,u,omega\n{rows}\n", encoding="utf-8")
    data = as_data(load_measurement(f))
    assert data.supply_voltage is None and REGISTRY["supply_sag"].fixed_from_data(data) == {"supply_voltage": 9.0}
    f.write_text(f"# sample_time: 0.01\n# supply_voltage: -3\nt,u,omega\n{rows}\n", encoding="utf-8")
    with pytest.raises(DataFileError, match=r"supply_voltage.*-3.*'# supply_voltage: 12.6'"):
        as_data(load_measurement(f))


def test_every_parameter_slot_of_the_user_hooks_reaches_its_function():
    """A user torque and a user voltage effect with eight parameters each, weighted 2^k: the kernel passes
    slot k of the coefficient vector as parameter k (a torque of sum 2^k p_k is the constant load it equals,
    a voltage gain of sum 2^k q_k the voltage it gives), so a swapped or repeated slot changes the run."""
    from labkit.motor.effects import REGISTRY, Param, torque_effect, voltage_effect

    names = [f"p{k}_slots" for k in range(8)]
    gains = [f"q{k}_slots" for k in range(8)]
    src = ("def f(omega, theta, i, u, t, {a}):\n    return {s}\n")
    ns: dict = {}
    exec(src.format(a=", ".join(names), s=" + ".join(f"{2 ** k} * {n}" for k, n in enumerate(names))), ns)
    torque = torque_effect("slots_torque", params=[Param(n, "N m", 0.0, (-1.0, 1.0), (-0.01, 0.01)) for n in names])(
        ns["f"])
    exec(src.format(a=", ".join(gains), s="u * (" + " + ".join(f"{2 ** k} * {n}" for k, n in enumerate(gains)) + ")"),
         ns)
    volts = voltage_effect("slots_voltage", params=[Param(n, "1", 0.0, (0.0, 1.0), (0.0, 0.01)) for n in gains])(ns["f"])
    try:
        p = {n: -(k + 1) * 1e-5 for k, n in enumerate(names)}          # sum 2^k p_k = -0.01793 N m
        q = {n: (k + 1) * 2e-4 for k, n in enumerate(gains)}            # sum 2^k q_k = 0.3586
        t = np.arange(0, 1.5, 0.01)
        out = simulate_arrays(MotorModel(P, (torque(**p), volts(**q))), 10.0, t)
        ref = simulate_arrays(MotorModel(P, (create("load_torque", T_load=-0.01793),)), 10.0 * 0.3586, t)
        np.testing.assert_allclose(out["omega"], ref["omega"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(out["v"], 3.586, rtol=1e-12)
    finally:
        for n in ("slots_torque", "slots_voltage"):
            REGISTRY.pop(n, None)
