"""Effects the user writes (labkit.motor.effects.user): the API, compiled hooks, fitting, ``labkit diagnose
--effects``, and one clear error for each way a file or a function can be wrong."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from labkit import MotorModel, lab_motor
from labkit.cli.app import main
from labkit.errors import EffectError
from labkit.motor.effects import REGISTRY, Param, create, load_effects, torque_effect, voltage_effect
from labkit.motor.effects.user import UserEffect
from labkit.motor.params import EMG30
from labkit.motor.sim import Plant, simulate_arrays

from reference import solve_reference_gearmotor

P = lab_motor()

FAN_FILE = '''
from labkit.motor.effects import Param, torque_effect

@torque_effect("fan", params=[Param("c", "N m s^2/rad^2", 1e-4, (0.0, 1e-2), (0.0, 5e-4), "drag coefficient")],
               summary="a fan on the shaft")
def fan(omega, theta, i, u, t, c):
    return -c * omega * abs(omega)      # extra torque on the output shaft [N m]
'''



def _fan():
    @torque_effect("fan", params=[Param("c", "N m s^2/rad^2", 1e-4, (0.0, 1e-2), (0.0, 5e-4), "drag coefficient")],
                   summary="a fan on the shaft")
    def fan(omega, theta, i, u, t, c):
        return -c * omega * abs(omega)
    return fan


def test_the_api_makes_a_registered_effect_that_simulates_as_the_built_in_drag(clean_registry):
    fan = _fan()
    assert issubclass(fan, UserEffect) and REGISTRY["fan"] is fan and fan.kind == "torque"
    assert fan.summary == "a fan on the shaft" and [p.name for p in fan.parameters] == ["c"]
    t = np.arange(0, 4, 0.01)
    u = np.where(t < 2, 12.0, -8.0)
    user = simulate_arrays(MotorModel(P, (create("fan", c=2e-4),)), u, t)
    builtin = simulate_arrays(MotorModel(P, (create("quadratic_drag", c_drag=2e-4),)), u, t)
    base = simulate_arrays(MotorModel(P), u, t)
    assert np.max(np.abs(user["omega"] - base["omega"])) > 1.5
    # the same held torque up to the built-in's 1 / (1 + c |w| h / J) (3e-4 here): within 1.5e-3 rad/s
    assert np.max(np.abs(user["omega"] - builtin["omega"])) < 1.5e-3


def test_a_voltage_effect_gives_the_winding_its_voltage(clean_registry):
    @voltage_effect("weak_driver", params=[Param("gain", "1", 0.8, (0.1, 1.0), (0.5, 1.0), "driver gain")])
    def weak_driver(omega, theta, i, u, t, gain):
        return gain * u

    out = simulate_arrays(MotorModel(P, (create("weak_driver", gain=0.75),)), 8.0, duration=3.0)
    assert out["v"][-1] == pytest.approx(6.0)
    assert out["omega"][-1] == pytest.approx(P.steady_speed(6.0), rel=1e-4)


def test_torques_of_several_user_effects_add_and_time_reaches_the_hook(clean_registry):
    @torque_effect("push", params=[Param("T_push", "N m", 0.0, (-1.0, 1.0), (-0.1, 0.1), "a push")])
    def push(omega, theta, i, u, t, T_push):
        return T_push if t >= 1.0 else 0.0

    @torque_effect("push2", params=[Param("T_push2", "N m", 0.0, (-1.0, 1.0), (-0.1, 0.1), "another push")])
    def push2(omega, theta, i, u, t, T_push2):
        return T_push2

    t = np.arange(0, 3, 0.01)
    both = simulate_arrays(MotorModel(P, (create("push", T_push=-0.05), create("push2", T_push2=0.02))), 6.0, t)
    load = simulate_arrays(MotorModel(P, (create("load_torque", T_load=-0.03),)), 6.0, t)
    late = t >= 1.5
    # after t = 1 s the two add to the load of -0.03 N m; before, only push2's +0.02 acts
    assert both["omega"][-1] == pytest.approx(load["omega"][-1], rel=1e-4)
    early = simulate_arrays(MotorModel(P, (create("load_torque", T_load=0.02),)), 6.0, t)
    assert both["omega"][90] == pytest.approx(early["omega"][90], rel=1e-9)
    assert np.all(both["omega"][late] < early["omega"][late])


def test_a_plant_with_a_user_effect_steps_as_one_run(clean_registry):
    _fan()
    m = MotorModel(P, (create("fan", c=3e-4),))
    plant = Plant(m)
    for _ in range(40):
        plant.hold(9.0, 0.05)
    whole = simulate_arrays(m, 9.0, duration=2.0)
    assert plant.omega == pytest.approx(whole["omega"][-1], rel=1e-12)


def _drag_file(folder: Path, c: float = 2e-4, sigma: float = 0.03, seed: int = 1) -> Path:
    """A 20 s, 10 ms speed run of a motor with a fan (T = -c omega |omega|) made by independent code:
    scipy's solve_ivp of the written physics (tests/reference.py), white speed noise, our own CSV writer."""
    p = EMG30.replace(J=5e-3, Tc=0.045, B=8e-4)
    levels = [3, 8, 12, 5, -4, -10, -12, 0, 6, 10, -7, 2, 12, -12, 7, 0, 4, -3, 9, -9]

    def u(t):
        return float(levels[min(int(t // 1.0), len(levels) - 1)])

    t = np.round(np.arange(len(levels) * 100) * 0.01, 9)
    w, _ = solve_reference_gearmotor(p, u, float(t[-1]), t, drag=c, breaks=tuple(range(1, len(levels))), rtol=1e-8)
    w = w + np.random.default_rng(seed).normal(0.0, sigma, t.size)
    path = folder / "fan.csv"
    rows = "".join(f"{a:.2f},{u(a):g},{b:.6f}\n" for a, b in zip(t, w))
    path.write_text("# sample_time: 0.01\n# v_supply: 12\nt,u,omega\n" + rows, encoding="utf-8")
    return path


def test_the_fan_written_by_the_student_is_found_from_data_made_by_independent_code(tmp_path, clean_registry,
                                                                                    capsys):
    """The "done when" of the user effects: on a file with T = -c omega |omega| made by independent code (not
    labkit's kernel), ``labkit diagnose FILE --effects my_effects.py`` with the student's function finds c
    within 25 % (measured: 5 %) and the RMSE falls to within 1.2x the noise floor (measured: 1.006x)."""
    c_true, sigma = 2e-4, 0.03
    data = _drag_file(tmp_path, c_true, sigma)
    effects = tmp_path / "my_effects.py"
    effects.write_text(FAN_FILE, encoding="utf-8")
    assert main(["diagnose", str(data), "--effects", str(effects), "--candidates", "fan", "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["verdict"] == "fan"
    step = js["chain"][0]
    assert abs(step["params"]["c"] / c_true - 1) <= 0.25
    assert js["baseline"]["rmse"] > 3 * sigma                 # the base model fails on it
    assert step["rmse"] <= 1.2 * sigma


def _small_run(folder: Path) -> Path:
    path = folder / "run.csv"
    if not path.exists():
        t = np.arange(0, 3.0, 0.01)
        u = np.where(t < 1.5, 6.0, -6.0)
        out = simulate_arrays(MotorModel(P), u, t)
        rows = "".join(f"{a:.2f},{b:g},{c:.6f}\n" for a, b, c in zip(t, u, out["omega"]))
        path.write_text("# sample_time: 0.01\nt,u,omega\n" + rows, encoding="utf-8")
    return path


BAD_FILES = {
    "syntax": ("def fan(omega, theta, i, u, t, c)\n    return 0\n", r"bad_effects\.py, line 1: .*fix the syntax"),
    "signature": ('''
        from labkit.motor.effects import Param, torque_effect
        @torque_effect("fan_sig", params=[Param("c_sig", "N m", 0.0, (0.0, 1.0), (0.0, 0.1), "x")])
        def fan(omega, c_sig):
            return 0.0
        ''', r"effect 'fan_sig' \(bad_effects\.py, line 3\): fan\(omega, c_sig\) has the wrong arguments; "
             r"write def fan\(omega, theta, i, u, t, c_sig\)"),
    "nan": ('''
        from labkit.motor.effects import Param, torque_effect
        @torque_effect("fan_nan", params=[Param("c_nan", "N m", 0.01, (0.0, 1.0), (0.0, 0.1), "x")])
        def fan(omega, theta, i, u, t, c_nan):
            return c_nan * float("nan") if omega > 1.0 else 0.0
        ''', r"effect 'fan_nan'.*fan\(omega=3, .*\) returned nan; it must return a finite torque"),
    "exception": ('''
        from labkit.motor.effects import Param, torque_effect
        @torque_effect("fan_div", params=[Param("c_div", "N m", 0.01, (0.0, 1.0), (0.0, 0.1), "x")])
        def fan(omega, theta, i, u, t, c_div):
            return -c_div / omega
        ''', r"effect 'fan_div'.*raised ZeroDivisionError: float division by zero; it must return a torque"),
    "not a number": ('''
        from labkit.motor.effects import torque_effect
        @torque_effect("fan_none")
        def fan(omega, theta, i, u, t):
            x = -omega
        ''', r"returned None; it must return the torque \[N m\] as one number \(did the function forget 'return'\?\)"),
    "runs badly": ("import math\nx = math.sqrt(-1)\n", r"bad_effects\.py, line 2: running the file raised ValueError"),
    "nothing": ("x = 1\n", r"defines no effect: decorate a function with @torque_effect"),
    "built-in name": ('''
        from labkit.motor.effects import torque_effect
        @torque_effect("stiction")
        def mine(omega, theta, i, u, t):
            return 0.0
        ''', r"'stiction' is a built-in effect of labkit; give yours another name"),
    "numba": ('''
        from fractions import Fraction
        from labkit.motor.effects import torque_effect
        @torque_effect("fan_fraction")
        def fan(omega, theta, i, u, t):
            return float(Fraction(1, 3)) * 0.0 * omega
        ''', r"effect 'fan_fraction' \(bad_effects\.py, line 4\): numba cannot compile fan: .*use plain arithmetic"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_bad_effects_file_is_one_clear_line_and_exit_2(tmp_path, case, capsys, clean_registry):
    """What the command prints (labkit.cli.app.main, as the console script runs it)."""
    import re

    body, pattern = BAD_FILES[case]
    f = tmp_path / "bad_effects.py"
    f.write_text(textwrap.dedent(body), encoding="utf-8")
    assert main(["diagnose", str(_small_run(tmp_path)), "--effects", str(f)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith("labkit diagnose: error: ") and re.search(pattern, lines[0]), lines[0]


def test_the_console_command_prints_no_traceback_for_a_bad_effects_file(tmp_path):
    f = tmp_path / "bad_effects.py"
    f.write_text(BAD_FILES["exception"][0].replace("\n        ", "\n"), encoding="utf-8")
    f.write_text(textwrap.dedent(BAD_FILES["exception"][0]), encoding="utf-8")
    r = subprocess.run([sys.executable, "-m", "labkit.cli", "diagnose", str(_small_run(tmp_path)), "--effects", str(f)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "ZeroDivisionError" in r.stderr


def test_a_missing_or_non_python_effects_file_is_refused(tmp_path):
    for path, pattern in ((tmp_path / "nope.py", "does not exist"), (tmp_path / "x.txt", "expected a Python file")):
        with pytest.raises(EffectError, match=pattern):
            load_effects(path)


def test_a_function_that_fails_only_during_the_simulation_names_itself_and_the_state(clean_registry):
    """Outside the checked states (t > 10 s) the function returns NaN: the simulation stops with one error naming
    the effect, its line, the time and the state at the step where it happened."""
    @torque_effect("late_nan", params=[Param("k_late", "N m", 0.01, (0.0, 1.0), (0.0, 0.1), "x")])
    def late(omega, theta, i, u, t, k_late):
        return math.nan if t > 12.0 else -k_late

    with pytest.raises(EffectError, match=r"effect 'late_nan' \(test_user_effects\.py, line \d+\): the simulation "
                                          r"stopped at t = 12\.00\d* s: late\(omega=.*, t=12.*\) returned nan"):
        simulate_arrays(MotorModel(P, (create("late_nan", k_late=0.01),)), 5.0, duration=14.0)

    @torque_effect("late_raise", params=[Param("k_raise", "N m", 0.01, (0.0, 1.0), (0.0, 0.1), "x")])
    def late_raise(omega, theta, i, u, t, k_raise):
        if t > 12.0:
            raise RuntimeError("the brake broke")
        return -k_raise

    with pytest.raises(EffectError, match=r"'late_raise'.*raised RuntimeError: the brake broke"):
        Plant(MotorModel(P, (create("late_raise", k_raise=0.01),))).hold(5.0, 14.0)


def test_bad_parameters_are_refused_with_the_reason(clean_registry):
    def f(omega, theta, i, u, t, k):
        return 0.0

    for params, pattern in (
            ([Param("k", "N m", 5.0, (0.0, 1.0), (0.0, 0.5))], r"default 5\.0 outside its bounds"),
            ([Param("k", "N m", 0.1, (0.0, 1.0), (0.0, 2.0))], r"typical range"),
            ([Param("omega", "N m", 0.1, (0.0, 1.0), (0.0, 0.5))], r"name of a signal"),
            ([Param("k", "", 0.1, (0.0, 1.0), (0.0, 0.5))], r"needs its unit"),
            (["k"], r"must be Param\(")):
        with pytest.raises(EffectError, match=pattern):
            torque_effect("bad_params", params=params)(f)
    # a parameter name another effect already has (flat tables hold one value per name)
    with pytest.raises(EffectError, match=r"'c_drag' is already a parameter of the built-in effect 'quadratic_drag'"):
        def g(omega, theta, i, u, t, c_drag):
            return 0.0
        torque_effect("dup", params=[Param("c_drag", "N m", 0.0, (0.0, 1.0), (0.0, 0.5))])(g)


def test_defining_an_effect_again_replaces_it(clean_registry):
    a = _fan()
    b = _fan()
    assert REGISTRY["fan"] is b and a is not b
