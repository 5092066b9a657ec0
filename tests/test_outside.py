"""Physics outside the catalogue: ``labkit mystery --outside``, lesson 07's last exercise (the student's torque
refitted, the fall to the noise) and its grading (the fall checked against the file; the student's code never
run by the grader)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from labkit.cli.app import main
from labkit.discovery.mystery import make_mystery
from labkit.discovery.outside import OUTSIDE_KINDS, make_outside_mystery
from labkit.fitting.output_error import fit_model
from labkit.instructor import grading, results
from labkit.measurement.files import load_measurement
from labkit.motor.effects import CATALOGUE, REGISTRY, Param, torque_effect

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "data" / "mystery" / "outside-1.csv"
KEYS = REPO / "data" / "mystery-keys"



def test_outside_physics_is_kept_out_of_the_catalogue_and_the_registry():
    for kind in OUTSIDE_KINDS:
        df, key = make_outside_mystery(kind, 2, n_samples=300)
        assert key["effect"] == "outside" and key["effects"] == [] and key["outside"]["kind"] == kind
        assert not any(kind in n for n in REGISTRY) and not any(kind in n for n in CATALOGUE)
        assert key["outside"]["rms_change"] > 0.01


def test_the_brake_acts_only_while_it_is_held_on_the_same_motor_excitation_and_noise():
    """Same seed as the plain mystery: the same motor, input and noise; the speed is the plain run's until the
    brake goes on, and differs while it is on (the eddy-current brake takes c_b omega)."""
    plain, kp = make_mystery("none", 5)
    braked, kb = make_outside_mystery("magnet_brake", 5)
    assert kp["motor"] == kb["motor"] and kp["excitation"] == kb["excitation"]
    np.testing.assert_array_equal(plain.u, braked.u)
    on, off = kb["outside"]["params"]["t_on"], kb["outside"]["params"]["t_off"]
    before = plain.t < on - 0.02
    np.testing.assert_allclose(braked.omega[before], plain.omega[before], atol=2e-5)
    during = (plain.t > on + 0.5) & (plain.t < off)
    assert np.sqrt(np.mean((braked.omega[during] - plain.omega[during]) ** 2)) > 0.1


def test_the_command_writes_the_run_and_its_key_and_refuses_a_bad_kind(tmp_path, capsys):
    out = tmp_path / "o.csv"
    assert main(["mystery", "--outside", "--seed", "3", "--samples", "400", "--out", str(out)]) == 0
    key = json.loads((tmp_path / "o.key.json").read_text())
    assert key["outside"]["kind"] in OUTSIDE_KINDS and key["file"] == "o.csv"
    assert "outside" not in out.read_text().lower()           # nothing in the file says what is hidden
    assert main(["mystery", "--outside", "wind", "--out", str(tmp_path / "p.csv")]) == 2
    assert "--outside 'wind' is not known" in capsys.readouterr().err
    assert main(["mystery", "--outside", "--effect", "stiction", "--out", str(tmp_path / "q.csv")]) == 2


@pytest.fixture(scope="module")
def shipped():
    df = load_measurement(SHIPPED)
    return df, fit_model(df)


def _fading_drag():
    """What a student writes after reading that the error sits in the first seconds: a drag that fades."""
    import math

    @torque_effect("student_drag", params=[Param("c_student", "N m s/rad", 0.005, (0.0, 0.1), (0.0, 0.02),
                                                 "drag at the start"),
                                           Param("tau_student", "s", 10.0, (0.5, 200.0), (3.0, 30.0),
                                                 "how fast it fades")], summary="a drag that fades")
    def student_drag(omega, theta, i, u, t, c_student, tau_student):
        return -c_student * math.exp(-t / tau_student) * omega
    return student_drag


def test_the_exercise_from_no_answer_to_the_fall_to_the_noise(shipped, clean_registry, capsys):
    """The lesson's cells on the shipped file: no answer, a torque left at 0, then the torque a student writes
    from the 'where' (most of the excess in the first seconds: a drag that fades with time): the error falls to
    within 1.2x the noise floor (measured 0.89x), its parameters near the key's."""
    from labkit.lessons.outside_cells import outside_results, refit_with, where_it_fails
    from labkit.lessons.printing import WIDTH

    df, base = shipped
    left = where_it_fails(df, base)
    said = capsys.readouterr().out
    assert not left.consistent and said.startswith("the model still fails: the error is")
    window = next(w for w in left.where if w["pattern"] == "time")
    assert window["to"] < 0.2 * df.t.iloc[-1]                 # the excess is early in the run
    assert refit_with(df, base, ...).fit is None and "No answer yet" in (said := capsys.readouterr().out)
    assert max(map(len, said.splitlines())) <= WIDTH, said      # wrapped at spaces (printing.say)

    @torque_effect("nothing_yet", params=[Param("a_zero", "N m", 0.0, (-1.0, 1.0), (-0.05, 0.05))])
    def nothing_yet(omega, theta, i, u, t, a_zero):
        return 0.0
    assert refit_with(df, base, nothing_yet).fit is None and "returns 0 at every state" in capsys.readouterr().out
    drag = _fading_drag()
    after = refit_with(df, base, drag)
    said = capsys.readouterr().out
    assert after.at_the_noise and said.startswith("✓ the RMSE went from"), said
    assert max(map(len, said.splitlines())) <= WIDTH, said
    truth = json.loads((KEYS / "outside-1.key.json").read_text())["outside"]["params"]
    assert abs(after.fit.params["c_student"] / truth["dB_cold"] - 1) < 0.25
    assert abs(after.fit.params["tau_student"] / truth["tau_warm"] - 1) < 0.25
    values = outside_results(base, after, drag)
    assert values["rmse_after"] == after.fit.rmse and "def student_drag" in values["effect_source"]
    missing = outside_results(base, refit_with(df, base, ...), drag)
    assert missing["rmse_after"] is ... and missing["effect_source"] is ...


def _submission(tmp_path, df_path, values, name="s1", extra=None):
    sub = tmp_path / "class" / name
    (sub / "runs").mkdir(parents=True)
    data = sub / "runs" / "outside-07.csv"
    shutil.copyfile(df_path, data)
    results.export("07-outside-physics", values, data_files=[data], path=sub / "results.json", verbose=False)
    if extra:
        for fname, text in extra.items():
            (sub / fname).write_text(text, encoding="utf-8")
    return sub


def _grade(sub, keys=KEYS):
    g = grading.Grader(grading.AnswerKeys.load(keys) if keys else None, lessons=["07-outside-physics"])
    return g.grade_folder(sub).outcomes


@pytest.fixture(scope="module")
def honest(shipped):
    """What the lesson exports for a right answer (the student's numbers, computed as the lesson does)."""
    from labkit.discovery.unexplained import check_residual
    from labkit.fitting.add_effect import fit_with_effect
    from labkit.measurement.data import as_data

    df, base = shipped
    data = as_data(df)
    before = set(REGISTRY)
    try:
        _fading_drag()
        fit = fit_with_effect(data, base, "student_drag")
    finally:
        for n in set(REGISTRY) - before:
            del REGISTRY[n]
    floor = check_residual(data, base).floor["speed"]
    return {"rmse_before": base.rmse, "params_before": base.params, "noise_floor": floor, "rmse_after": fit.rmse,
            "effect": "student_drag", "effect_params": {"c_student": fit.params["c_student"]},
            "effect_source": "def student_drag(omega, theta, i, u, t, c_student, tau_student): ..."}


MARKER_CODE = '''
from pathlib import Path
Path(__file__).with_name("IMPORTED").write_text("the grader ran the student's code")
raise SystemExit("the grader must never import this")
'''


def test_the_grader_passes_the_fall_without_running_the_students_code(tmp_path, honest, monkeypatch):
    """A right answer passes; the student's effects file next to their results is never imported (no marker
    appears), and nothing in the grading path may even compile a user effect."""
    import labkit.motor.effects.user as user

    def forbidden(*a, **k):
        raise AssertionError("the grader compiled or loaded a user effect")

    monkeypatch.setattr(user, "load_effects", forbidden)
    monkeypatch.setattr(user, "make_effect", forbidden)
    sub = _submission(tmp_path, SHIPPED, honest, extra={"my_effects.py": MARKER_CODE, "student_drag.py": MARKER_CODE})
    out = _grade(sub)
    assert out["07-outside-physics.rmse_before"].passed, out["07-outside-physics.rmse_before"].reason
    assert out["07-outside-physics.fall"].passed, out["07-outside-physics.fall"].reason
    assert "fell to the noise" in out["07-outside-physics.fall"].reason
    assert not (sub / "IMPORTED").exists()


@pytest.mark.parametrize("change, pattern", [
    ({"rmse_after": "2 floor"}, r"not down to the noise"),
    ({"rmse_after": "0.3 floor"}, r"below the noise, which no model simulated from the input reaches"),
    ({"rmse_after": "1.3 floor"}, r"not down to the noise"),
    ({"rmse_after": ...}, r"rmse_after = None is not a finite number"),
])
def test_the_grader_fails_a_planted_wrong_fall(tmp_path, honest, change, pattern):
    import re

    values = dict(honest)
    for k, v in change.items():
        values[k] = (float(v.split()[0]) * honest["noise_floor"]) if isinstance(v, str) else v
    out = _grade(_submission(tmp_path, SHIPPED, values))
    fall = out["07-outside-physics.fall"]
    assert not fall.passed and re.search(pattern, fall.reason), fall.reason


def test_the_grader_recomputes_the_base_model_and_refuses_a_file_that_is_not_an_outside_mystery(tmp_path, honest):
    values = dict(honest, rmse_before=honest["rmse_before"] * 1.1)
    out = _grade(_submission(tmp_path, SHIPPED, values))
    assert not out["07-outside-physics.rmse_before"].passed
    plain = REPO / "data" / "mystery" / "mystery-1.csv"
    out = _grade(_submission(tmp_path, plain, honest, name="s2"))
    assert not out["07-outside-physics.fall"].passed
    assert "not one with physics outside the catalogue" in out["07-outside-physics.fall"].reason


def test_a_class_that_leaves_the_exercise_out_is_not_failed_for_it(tmp_path):
    sub = tmp_path / "class" / "s9"
    sub.mkdir(parents=True)
    results.export("03-step-test", {"K": 1.0}, path=sub / "results.json", verbose=False)
    out = _grade(sub)
    assert {o.status for o in out.values()} == {"skip"}
    assert all("not attempted" in o.reason for o in out.values())
