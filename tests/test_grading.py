"""Grading: numbers recomputed from the student's own data; every kind of bad submission caught."""

import json
import shutil
from pathlib import Path

import pytest

from labkit.instructor import classroom, grading, results
from labkit.errors import DataFileError

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    """One made-up student who did every lesson correctly on the simulated kit."""
    root = tmp_path_factory.mktemp("good")
    keys = root / "keys"
    # lesson 07 answered with the key's truth (a real diagnosis costs seconds; the shipped example
    # class and the executed notebooks below cover real fits)
    st = classroom.do_lessons(root / "alice", "alice", seed=1, keys_dir=keys, diagnose=False)
    return st.folder, keys


@pytest.fixture
def variant(good, tmp_path):
    """A copy of the good submission to break, in a fresh class folder."""
    folder, keys = good

    def make(name="bob"):
        dst = tmp_path / "class" / name
        shutil.copytree(folder, dst)
        return dst

    return make


def grade_one(folder, keys=None):
    g = grading.Grader(grading.AnswerKeys.load(keys) if keys else None)
    return g.grade_folder(folder)


#: Items of the exercises a class may leave out (lesson 07's last one): the simulated class does not do
#: them, so they are skipped as "not attempted"; the executed notebooks below grade them.
OPTIONAL = {k for k in grading.all_items() if grading.LESSONS[k.split(".")[0]].optional}


def unpassed(grade) -> dict:
    """The items that did not pass, an optional exercise skipped as not attempted left out (checked here)."""
    out = {}
    for k, o in grade.outcomes.items():
        if k in OPTIONAL and o.status == "skip":
            assert o.reason.startswith("not attempted"), (k, o.reason)
        elif not o.passed:
            out[k] = o.reason
    return out


def cells(grade):
    return {k: o.cell() for k, o in grade.outcomes.items()}


def test_correct_submission_passes_every_item(good):
    folder, keys = good
    g = grade_one(folder, keys)
    assert g.problems == []
    assert set(g.outcomes) == set(grading.all_items())
    assert OPTIONAL and unpassed(g) == {}
    assert g.passed == g.graded == len(grading.all_items()) - len(OPTIONAL)


def test_each_number_is_recomputed_from_the_students_own_file(variant, good):
    """Same numbers, different (consistent) data: the grade follows the data, not a fixed answer."""
    folder, keys = good
    other = classroom.do_lessons(variant("carol").parent / "carol2", "carol", seed=7, keys_dir=keys,
                                 diagnose=False).folder
    mine = results.load(folder / "results.json")["lessons"]
    theirs = results.load(other / "results.json")["lessons"]
    # carol's kit (her own load) gives different K, tau, J values ...
    assert theirs["03-step-test"]["values"]["tau"] != mine["03-step-test"]["values"]["tau"]
    assert theirs["02-inertia"]["values"]["J_load"] != mine["02-inertia"]["values"]["J_load"]
    assert unpassed(grade_one(other, keys)) == {}
    # ... and alice's numbers pasted over carol's data fail where they differ by more than the tolerance
    doc = json.loads((other / "results.json").read_text())
    for les in ("02-inertia", "03-step-test", "04-imc-tuning"):
        doc["lessons"][les]["values"] = mine[les]["values"]
    (other / "results.json").write_text(json.dumps(doc))
    g = grade_one(other, keys)
    assert not g.outcomes["02-inertia.J_load"].passed
    assert "recomputed from runs/load.json" in g.outcomes["02-inertia.J_load"].reason


@pytest.mark.parametrize(
    "lesson, name, factor, words",
    [("02-inertia", "J_load", 1e4, "cm^2 instead of m^2"),
     ("02-inertia", "J_estimated", 1.3, "30% off, 2% allowed"),
     ("02-inertia", "J_motor", 0.8, "20% off, 5% allowed"),
     ("03-step-test", "K", 1.15, "off, 5% allowed"),
     ("03-step-test", "tau", 1.0 / 0.632, "off, 10% allowed"),
     ("04-imc-tuning", "Kc", 3.0, "off, 10% allowed"),
     ("04-imc-tuning", "Ti", 0.7, "off, 10% allowed"),
     ("05-windup", "settling_none", 1.3, "off"),
     ("09-position-control", "Kp", 1.3, "off, 10% allowed"),
     ("09-position-control", "Td", 2.0, "off, 10% allowed"),
     ("09-position-control", "cycle_period", 1.5, "off, 15% allowed"),
     ("09-position-control", "cycle_amplitude", 2.0, "off"),
     ("10-frequency-response", "static_gain", 1.12, "off, 5% allowed"),
     ("10-frequency-response", "delay", 2.0, "off"),
     ("10-frequency-response", "phase_margin", 0.8, "off, 10% allowed"),
     ("10-frequency-response", "dz_gain_change_db", 1.6, "off")],
)
def test_wrong_numbers_fail_with_the_reason(variant, lesson, name, factor, words):
    bob = variant()
    classroom.wrong_value(bob, lesson, name, factor)
    g = grade_one(bob)
    o = g.outcomes[f"{lesson}.{name}"]
    assert o.status == "fail" and words in o.reason, o.reason
    others = [k for k, v in g.outcomes.items() if not v.passed and not k.startswith("07-")]
    assert others == [f"{lesson}.{name}"]


def test_percent_gain_instead_of_physical_K_is_named(variant):
    bob = variant()
    grader = grading.Grader()
    path = bob / "runs" / "step-03.csv"
    from labkit.fitting.fopdt import step_632
    from labkit.measurement.files import load_measurement
    df = load_measurement(path)
    classroom.set_value(bob, "03-step-test", "K", step_632(df.t, df.u, df.omega).K_percent)
    o = grader.grade_folder(bob).outcomes["03-step-test.K"]
    assert not o.passed and "percent gain" in o.reason


def test_tampered_data_file_is_a_hash_mismatch(variant):
    bob = variant()
    classroom.tamper_data(bob, "runs/step-03.csv")
    g = grade_one(bob)
    for item in ("03-step-test.K", "03-step-test.tau", "04-imc-tuning.Kc", "04-imc-tuning.Ti"):
        assert "changed after export (sha256 mismatch" in g.outcomes[item].reason
    assert g.outcomes["02-inertia.J_load"].passed


def test_missing_data_file_and_paths_leaving_the_folder(variant):
    bob = variant()
    (bob / "runs" / "load.json").unlink()
    g = grade_one(bob)
    assert "'runs/load.json' is missing" in g.outcomes["02-inertia.J_load"].reason
    doc = json.loads((bob / "results.json").read_text())
    doc["lessons"]["03-step-test"]["data_files"][0]["path"] = "../alice/runs/step-03.csv"
    (bob / "results.json").write_text(json.dumps(doc))
    assert "outside the submission" in grade_one(bob).outcomes["03-step-test.K"].reason


def test_missing_item_and_missing_lesson(variant):
    bob = variant()
    classroom.drop_value(bob, "03-step-test", "tau")
    classroom.drop_lesson(bob, "04-imc-tuning")
    g = grade_one(bob)
    assert g.outcomes["03-step-test.tau"].reason == "missing: 03-step-test exported no 'tau'"
    assert g.outcomes["03-step-test.K"].passed
    assert "lesson 04-imc-tuning not exported" in g.outcomes["04-imc-tuning.Kc"].reason


def test_placeholder_exported_as_missing_is_reported(variant):
    bob = variant()
    classroom.set_value(bob, "03-step-test", "K", None)
    assert "K = None is not a finite number" in grade_one(bob).outcomes["03-step-test.K"].reason


@pytest.mark.parametrize(
    "breakage, words",
    [(classroom.malform, "is not valid JSON"),
     (classroom.future_schema, "unknown schema version 'labkit-results/2'"),
     (lambda f: (f / "results.json").unlink(), "no results file"),
     (lambda f: (f / "results.json").write_text('{"schema": "labkit-results/1", "lessons": []}'),
      "no 'lessons' object")],
)
def test_broken_results_file_is_reported_in_the_row_not_raised(variant, breakage, words):
    bob = variant()
    breakage(bob)
    g = grade_one(bob)
    assert len(g.problems) == 1 and words in g.problems[0]
    assert str(bob.parent) not in g.problems[0]  # reported relative to the class folder
    assert all(o.status == "fail" for o in g.outcomes.values())
    assert g.passed == 0


def test_unreadable_data_file_is_a_reason_not_a_crash(variant):
    bob = variant()
    p = bob / "runs" / "step-03.csv"
    p.write_text("t,u,omega\n0,1,zero\n" * 20)
    doc = json.loads((bob / "results.json").read_text())
    for les in ("03-step-test", "04-imc-tuning"):
        doc["lessons"][les]["data_files"][0]["sha256"] = results.sha256_file(p)  # re-hashed by the student
    (bob / "results.json").write_text(json.dumps(doc))
    o = grade_one(bob).outcomes["03-step-test.K"]
    assert o.status == "fail" and o.reason.startswith("cannot recompute:") and "not a number" in o.reason


def test_grader_bug_is_reported_not_raised(variant, monkeypatch):
    bob = variant()

    def broken(ctx):
        raise ZeroDivisionError("oops")

    les = grading.LESSONS["03-step-test"]
    monkeypatch.setitem(grading.LESSONS, "03-step-test", grading.Lesson(les.name, les.items, broken))
    g = grade_one(bob)
    assert "internal grader error in 03-step-test: ZeroDivisionError" in g.problems[0]
    assert g.outcomes["03-step-test.K"].status == "fail"
    assert g.outcomes["02-inertia.J_load"].passed


def test_class_table_summary_and_chart(variant, tmp_path):
    variant("a")
    b, c = variant("b"), variant("c")
    classroom.wrong_value(b, "03-step-test", "K", 1.5)
    classroom.malform(c)
    (tmp_path / "class" / ".ipynb_checkpoints").mkdir()
    grades = grading.Grader().grade_class(tmp_path / "class")
    assert [s.folder for s in grades.students] == ["a", "b", "c"]
    # a and b are copies of one student: the same id twice is flagged
    assert any("also in ['b']" in p for p in grades.students[0].problems)
    rates = grades.pass_rates()
    assert rates["03-step-test.K"] == (1, 3)
    assert rates["03-step-test.tau"] == (2, 3)
    out = grades.to_csv(tmp_path / "grades.csv")
    import csv
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0])[:4] == ["folder", "student_id", "score", "problems"]
    assert list(rows[0])[4:] == grading.all_items()
    assert rows[1]["03-step-test.K"].startswith("fail: K ")
    assert rows[2]["score"] == f"0/{len(grading.all_items())}"
    text = grades.summary()
    assert "03-step-test.K" in text and " 1/3 " in text
    fig = grades.plot_summary()
    bars = fig.axes[1].patches
    hist = grades.score_histogram()
    assert [b.get_height() for b in bars] == [hist.get(k, 0) for k in range(len(grading.all_items()) + 1)]


def test_folder_errors():
    with pytest.raises(DataFileError, match="does not exist"):
        grading.submission_folders(Path("/nonexistent/class"))


def test_a_single_submission_given_as_the_class_folder(good):
    folder, _ = good
    with pytest.raises(DataFileError, match="one folder per student"):
        grading.submission_folders(folder)


# --- lesson 07: the mystery effect against the answer key --------------------------------------
M = "07-model-vs-measurement"


def test_the_key_is_matched_by_content_and_the_truth_is_not_in_the_submission(good):
    folder, keys = good
    ak = grading.AnswerKeys.load(keys)
    key = ak.for_file(folder / "runs" / "mystery-07.csv")
    assert key is not None and key["key_file"] == "alice.key.json"
    assert key["effect"] in results.load(folder / "results.json")["lessons"][M]["values"]["effect"]
    assert not list(folder.rglob("*.key.json"))


@pytest.mark.parametrize("last", [False, True], ids=["deadzone", "after-the-hidden-one-in-the-alphabet"])
def test_wrong_effect_fails_both_effect_items(variant, good, last):
    from labkit.motor.effects import REGISTRY

    _, keys = good
    bob = variant()
    truth = grading.AnswerKeys.load(keys).for_file(bob / "runs" / "mystery-07.csv")["effect"]
    wrong = "deadzone" if truth != "deadzone" else "delay"
    if last:
        wrong = max(REGISTRY)                        # voltage_saturation: the last name
        assert wrong > truth, truth
    classroom.set_value(bob, M, "effect", wrong)
    g = grade_one(bob, keys)
    assert g.outcomes[f"{M}.effect"].reason.startswith(f"'{wrong}', but the hidden effect is '{truth}'")
    assert "wrong effect" in g.outcomes[f"{M}.effect_params"].reason


def test_effect_parameter_far_from_the_key_fails(variant, good):
    _, keys = good
    bob = variant()
    doc = results.load(bob / "results.json")
    params = doc["lessons"][M]["values"]["effect_params"]
    name = next(k for k in params if k not in ("counts_per_rev", "ripple_n"))
    from labkit.motor.effects import REGISTRY
    spec = {p.name: p for p in REGISTRY[doc["lessons"][M]["values"]["effect"]].parameters}[name]
    if name == "count_phase":  # cyclic: half a count away is the farthest
        far = (params[name] + 0.5) % 1.0
    else:  # the end of the possible range farther from the fitted value
        far = max(spec.bounds, key=lambda b: abs(b - params[name]))
    classroom.set_value(bob, M, "effect_params", {**params, name: far})
    o = grade_one(bob, keys).outcomes[f"{M}.effect_params"]
    assert not o.passed and f"{name} " in o.reason and "vs key" in o.reason


def test_mystery_file_not_handed_out_matches_no_key(variant, good):
    _, keys = good
    bob = variant()
    p = bob / "runs" / "mystery-07.csv"
    p.write_text(p.read_text().replace("\n0.01,", "\n0.0100,", 1))
    doc = json.loads((bob / "results.json").read_text())
    doc["lessons"][M]["data_files"][0]["sha256"] = results.sha256_file(p)  # re-hashed: no mismatch ...
    (bob / "results.json").write_text(json.dumps(doc))
    o = grade_one(bob, keys).outcomes[f"{M}.effect"]
    assert o.status == "fail" and "matches none of the" in o.reason  # ... but no key knows the file


def test_without_keys_the_effect_items_are_skipped_not_failed(good):
    folder, _ = good
    g = grade_one(folder)
    assert g.outcomes[f"{M}.effect"].status == "skip"
    assert g.outcomes[f"{M}.rmse_after"].passed  # recomputed from the data, no key needed
    assert g.graded == len(grading.all_items()) - 2 - len(OPTIONAL)


def test_claimed_rmse_is_recomputed_from_the_fitted_parameters(variant, good):
    _, keys = good
    bob = variant()
    classroom.wrong_value(bob, M, "rmse_after", 0.5)
    o = grade_one(bob, keys).outcomes[f"{M}.rmse_after"]
    assert not o.passed and "with the exported params_after" in o.reason and "50% off" in o.reason
    # fitted parameters that do not give the claimed error
    bob2 = variant("bob2")
    doc = results.load(bob2 / "results.json")
    before = doc["lessons"][M]["values"]["params_before"]
    classroom.set_value(bob2, M, "params_before", {**before, "J": before["J"] * 1.5})
    assert not grade_one(bob2, keys).outcomes[f"{M}.rmse_before"].passed


def test_missing_fitted_parameters_are_named(variant, good):
    _, keys = good
    bob = variant()
    classroom.drop_value(bob, M, "params_after")
    o = grade_one(bob, keys).outcomes[f"{M}.rmse_after"]
    assert o.reason.startswith("missing:") and "params_after" in o.reason


def test_a_load_file_that_is_not_json_is_named(variant):
    """A consistent submission (hash updated) whose load.json is not JSON: one clear reason."""
    bob = variant()
    path = bob / "runs" / "load.json"
    path.write_text("{'record': 0.14}")                         # Python, not JSON
    doc = json.loads((bob / "results.json").read_text())
    for f in doc["lessons"]["02-inertia"]["data_files"]:
        if f["path"] == "runs/load.json":
            f["sha256"] = results.sha256_file(path)
    (bob / "results.json").write_text(json.dumps(doc))
    o = grade_one(bob).outcomes["02-inertia.J_load"]
    assert not o.passed and "'runs/load.json' is not valid JSON" in o.reason, o.reason


@pytest.mark.parametrize("header", ["", "# sample_time: -0.05\n", "# sample_time: 0\n"])
def test_a_windup_file_without_a_usable_sample_time_is_graded_from_its_time_column(variant, header):
    """Consistent submission (hash updated): the sample time comes from the spacing of t."""
    bob = variant()
    path = bob / "runs" / "windup-05.csv"
    path.write_text(path.read_text().replace("# sample_time: 0.05\n", header))
    doc = json.loads((bob / "results.json").read_text())
    for f in doc["lessons"]["05-windup"]["data_files"]:
        if f["path"] == "runs/windup-05.csv":
            f["sha256"] = results.sha256_file(path)
    (bob / "results.json").write_text(json.dumps(doc))
    out = grade_one(bob).outcomes
    failing = {k: o.reason for k, o in out.items() if k.startswith("05-windup") and not o.passed}
    assert failing == {}


@pytest.mark.parametrize("effect, neutral", [("deadzone", "u_dead"), ("stiction", "dT_break")])
def test_no_improvement_is_caught_for_every_effect_name(variant, good, effect, neutral):
    """An effect that changes nothing (its parameter at 0): the recomputed error does not fall. Also for
    names after 'none' in the alphabet (stiction, position_ripple, ...)."""
    _, keys = good
    bob = variant()
    v = results.load(bob / "results.json")["lessons"][M]["values"]
    classroom.set_value(bob, M, "effect", effect)
    classroom.set_value(bob, M, "params_after", {**v["params_before"], neutral: 0.0})
    classroom.set_value(bob, M, "rmse_after", v["rmse_before"])
    o = grade_one(bob, keys).outcomes[f"{M}.rmse_after"]
    assert not o.passed and "not below rmse_before" in o.reason


def test_missing_params_before_does_not_stop_rmse_after_being_graded(variant, good):
    _, keys = good
    bob = variant()
    classroom.drop_value(bob, M, "params_before")
    out = grade_one(bob, keys).outcomes
    assert out[f"{M}.rmse_before"].reason.startswith("missing:") and "params_before" in out[f"{M}.rmse_before"].reason
    assert out[f"{M}.rmse_after"].passed, out[f"{M}.rmse_after"].reason


def test_answer_key_folder_errors(tmp_path):
    with pytest.raises(DataFileError, match="does not exist"):
        grading.AnswerKeys.load(tmp_path / "nope")
    (tmp_path / "k").mkdir()
    (tmp_path / "k" / "notes.json").write_text('{"hello": 1}')
    with pytest.raises(DataFileError, match="no answer keys"):
        grading.AnswerKeys.load(tmp_path / "k")
    (tmp_path / "k" / "bad.key.json").write_text("{")
    with pytest.raises(DataFileError, match="not valid JSON"):
        grading.AnswerKeys.load(tmp_path / "k")


def test_reconstructed_model_reproduces_the_fits_rmse():
    """The grader rebuilds the student's fitted models from their flat parameters; that must give
    exactly the RMSE labkit.fitting.output_error reported (else the rmse items could not be graded). The shipped
    example students did a real fit (labkit.fitting.output_error.fit_model / fit_with_effect after a diagnosis)."""
    folder = ROOT / "data" / "submissions" / "class" / "s01-ana"
    v = results.load(folder / "results.json")["lessons"][M]["values"]
    assert v["effect"] != "none"
    from labkit.fitting.output_error import evaluate
    from labkit.measurement.files import load_measurement
    df = load_measurement(folder / "runs" / "mystery-07.csv")
    assert evaluate(df, grading.model_from_params(v["params_after"], v["effect"]))["rmse"] == pytest.approx(
        v["rmse_after"], rel=1e-9)
    assert evaluate(df, grading.model_from_params(v["params_before"], None))["rmse"] == pytest.approx(
        v["rmse_before"], rel=1e-9)


# --- the shipped example class (data/submissions) ---------------------------------------------


def test_shipped_example_class_grades_as_its_manifest_says():
    ex = ROOT / "data" / "submissions"
    manifest = json.loads((ex / "MANIFEST.json").read_text())
    assert "GENERATED" in manifest["note"]
    grades = grading.grade(ex / "class", ex / "keys")
    by = {s.folder: s for s in grades.students}
    assert sorted(by) == sorted(m["folder"] for m in manifest["students"])
    n = len(grading.all_items())
    for m in manifest["students"]:
        g, did = by[m["folder"]], m["did"]
        failed = unpassed(g)
        if did == "correct":
            assert failed == {} and g.problems == [], (m["folder"], failed, g.problems)
        elif did.startswith("wrong"):
            assert "cm^2 instead of m^2" in failed.pop("02-inertia.J_load")
            assert "percent gain" in failed.pop("03-step-test.K")
            assert "but the hidden effect is" in failed.pop(f"{M}.effect")
            assert set(failed) <= {f"{M}.effect_params", f"{M}.rmse_after"}
        elif did.startswith("tampered"):
            # every lesson computed from runs/step-03.csv: 03, 04, and 09, 10 (their gains and delay)
            uses_step = {"03-step-test", "04-imc-tuning", "09-position-control", "10-frequency-response"}
            assert set(failed) == {k for k in grading.all_items() if k.split(".")[0] in uses_step}
            assert all("sha256 mismatch" in r for r in failed.values())
        elif did.startswith("malformed"):
            assert len(failed) == n and "not valid JSON" in g.problems[0]
        elif did.startswith("incomplete"):
            assert failed.pop("03-step-test.tau").startswith("missing:")
            assert all("not exported" in r for r in failed.values())
            assert {k.split(".")[0] for k in failed} == {"05-windup", M}
        else:  # pragma: no cover
            raise AssertionError(f"manifest entry {did!r} has no expectation")


# --- a submission made by executing the lesson notebooks ------------------------------------------
#: A student's own working, by hand from the data with plain Python and numpy: defined in the
#: kernel before each notebook runs, so that the answers below do not call the labkit function
#: (or repeat the expression) that the notebook's check and the grader compute the reference with.
STUDENT_WORK = """
import numpy as np


def hand_csv(path):
    \"""The columns of a CSV file by name ('#' lines are metadata), read without labkit.\"""
    lines = [x for x in open(path, encoding="utf-8") if x.strip() and not x.startswith("#")]
    names = lines[0].strip().split(",")
    data = np.array([[float(v) for v in x.split(",")] for x in lines[1:]])
    return {n: data[:, k] for k, n in enumerate(names)}


def hand_crossing(t, y, level):
    \"""The first time y reaches level (rising), linearly interpolated between the two samples.\"""
    k = int(np.argmax(y >= level))
    return t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1])


def hand_tau_from_rest(path):
    \"""Time to 63.2 % of the final speed of a step from rest at t = 0.\"""
    d = hand_csv(path)
    return hand_crossing(d["t"], d["omega"], 0.632 * d["omega"][-1])


def hand_step(path):
    \"""K [(rad/s)/V] and tau [s] of a recorded CO step: settled levels, then the 63.2 % time.\"""
    d = hand_csv(path)
    t, u, w = d["t"], d["u"], d["omega"]
    i = int(np.argmax(u != u[0]))            # first row with the new voltage
    t_step = t[i - 1]                        # a row reports the voltage of the period ending there
    y0 = w[(t > t_step - 0.5) & (t <= t_step)].mean()
    y1 = w[t > t[-1] - 0.5].mean()
    tau = hand_crossing(t[i:], w[i:], y0 + 0.632 * (y1 - y0)) - t_step
    return (y1 - y0) / (u[i] - u[0]), tau


def hand_line_zero(u, w):
    \"""Where the straight line through the moving points reaches zero speed [V].\"""
    moving = np.asarray(w) > 0
    slope, intercept = np.polyfit(np.asarray(u)[moving], np.asarray(w)[moving], 1)
    return -intercept / slope


def hand_closed_loop_tau(t, y, t_step, target):
    \"""63.2 % time of a closed-loop step from y(t_step) to target [s].\"""
    after = t >= t_step
    y_start = np.interp(t_step, t, y)
    return hand_crossing(t[after], y[after], y_start + 0.632 * (target - y_start)) - t_step


def hand_overshoot(run):
    \"""Peak above the final setpoint, in % of the setpoint step.\"""
    r0, r1 = run.setpoint[0], run.setpoint[-1]
    return 100.0 * (run.omega_fine.max() - r1) / (r1 - r0)


def hand_mean_last(path, column, seconds):
    \"""Mean of a column over the last seconds of a recording.\"""
    d = hand_csv(path)
    return d[column][d["t"] >= d["t"][-1] - seconds].mean()


def hand_fading_drag():
    \"""Lesson 07's last exercise: the torque a student writes after reading that the error sits in the first
    seconds of the run (a drag that fades as the run goes on), with labkit's @torque_effect as the lesson shows.\"""
    import math
    from labkit.motor.effects import Param, torque_effect

    @torque_effect("fading_drag", params=[Param("c_fade", "N m s/rad", 0.005, (0.0, 0.1), (0.0, 0.02), "drag"),
                                          Param("tau_fade", "s", 10.0, (0.5, 200.0), (3.0, 30.0), "fading time")])
    def fading_drag(omega, theta, i, u, t, c_fade, tau_fade):
        return -c_fade * math.exp(-t / tau_fade) * omega
    return fading_drag


def hand_settling(t, counts, target):
    \"""Time from the first sample after which the count stays within +/-1 of target [s].\"""
    t, c = np.asarray(t, float), np.asarray(counts, float)
    out = np.flatnonzero(np.abs(c - target) > 1)
    return t[out[-1] + 1] - t[0] if out.size else 0.0


def hand_cycle(path, seconds=15.0):
    \"""Half the swing [counts] and the mean time between rises through its middle [s], last seconds.\"""
    d = hand_csv(path)
    keep = d["t"] >= d["t"][-1] - seconds
    t, c = d["t"][keep], d["counts"][keep]
    mid = 0.5 * (c.max() + c.min())
    rises = t[1:][(c[:-1] < mid) & (c[1:] >= mid)]
    return 0.5 * (c.max() - c.min()), np.diff(rises).mean()


def hand_lockin(path, f, settle=0.6):
    \"""y/u at f [Hz] by least squares on the segment tagged f (setpoint column), after settle [s].\"""
    d = hand_csv(path)
    seg = d["setpoint"] == f
    t, u, y = d["t"][seg], d["u"][seg], d["omega"][seg]
    keep = t >= t[0] + settle
    t, u, y = t[keep], u[keep], y[keep]
    X = np.column_stack([np.ones_like(t), t, np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t)])
    cu, cy = (np.linalg.lstsq(X, v, rcond=None)[0] for v in (u, y))
    return complex(cy[2], -cy[3]) / complex(cu[2], -cu[3])


def hand_freqs(path):
    d = hand_csv(path)
    return sorted(set(d["setpoint"][d["setpoint"] > 0]))


def hand_delay(path, tau, f_max=5.0):
    \"""Slope of the phase beyond the lag tau, through the origin: the delay [s].\"""
    fs = np.array([f for f in hand_freqs(path) if f <= f_max])
    ph = np.degrees(np.unwrap(np.angle([hand_lockin(path, f) for f in fs]))) + np.degrees(np.arctan(2 * np.pi * fs * tau))
    return -(fs @ ph) / (fs @ fs) / 360.0


def hand_phase_margin(path, Kc, Ti, Ts=0.05):
    \"""180 + phase of the PI x the measured points where |L| crosses 1 (interpolated in log f).\"""
    fs = np.array(hand_freqs(path))
    z = np.exp(2j * np.pi * fs * Ts)
    L = (Kc + Kc * Ts / Ti / (z - 1)) * np.array([hand_lockin(path, f) for f in fs])
    ph = np.degrees(np.unwrap(np.angle(L)))
    ph -= 360 * np.ceil(ph[0] / 360)
    g = np.log(np.abs(L))
    k = int(np.flatnonzero((g[:-1] >= 0) & (g[1:] < 0))[0])
    a = g[k] / (g[k] - g[k + 1])
    return 180 + ph[k] + a * (ph[k + 1] - ph[k])
"""

#: What a student types for each exercise placeholder (``NAME = ...``), per notebook. Every
#: placeholder of a lesson notebook must be listed here, or the test fails and says which.
SOLUTIONS = {
    "02-inertia": {
        "J_record": "0.5 * 0.14 * 0.15**2",                       # m r^2 / 2
        "J_plate_centre": "0.15 * (0.10**2 + 0.05**2) / 12",        # m (a^2 + b^2) / 12
        "J_plate_axis": "J_plate_centre + 0.15 * 0.11**2",          # + m r_p^2
        "J_estimated": 'hand_tau_from_rest("runs/step-02.csv") * (EMG30.Ks**2 + EMG30.B * EMG30.Ra) / EMG30.Ra',
        "J_motor": "J_estimated - (J_record + 2 * J_plate_axis)",   # the record and two plates
    },
    "03-step-test": {
        "K": 'hand_step("runs/step-03.csv")[0]',
        "K_percent": "K * 12.0 / (216 * 2 * np.pi / 60)",           # 12 V supply, 216 rpm no-load (datasheet)
        "tau": 'hand_step("runs/step-03.csv")[1]',
        "resolution_50ms": "2 * np.pi / (360 * 0.05)",
        "u_threshold": "hand_line_zero(ss.u, ss.omega)",
    },
    "04-imc-tuning": {
        "tau_cl": 'hand_step("runs/step-03.csv")[1]',             # the paper: tau_cl = tau
        "Kc": 'hand_step("runs/step-03.csv")[1] / (hand_step("runs/step-03.csv")[0] * (tau_cl + 0.0))',
        "Ti": 'hand_step("runs/step-03.csv")[1]',
        "tau_closed": "hand_closed_loop_tau(res.t_fine, res.omega_fine, 1.0, 15.0)",
    },
    "05-windup": {
        "u_first": "g.Kc * (15.0 - 0.0)",                           # the printed Kc times the 15 rad/s step
        "reduction_conditional": '100 * (1 - hand_overshoot(runs["conditional"]) / hand_overshoot(runs["none"]))',
    },
    "06-hardware-run": {
        # the in-process simulated kit instead of the simulated Arduino (real time, ~20 s): the
        # notebook's one-variable switch; nbval runs the Arduino path in `make test`
        "PORT": '"sim"',
        "resolution": "2 * np.pi / (360 * 0.05)",
        "Kc": "1.0 / hand_step(step_file)[0]",                      # tau_cl = tau, t_d = 0: Kc = 1/K
        "Ti": "hand_step(step_file)[1]",
        "U_hold": 'hand_mean_last(pi_file, "u", 1.0)',
    },
    "07-model-vs-measurement": {
        "MY_FIT_PERCENT": "100 * (1 - np.linalg.norm(y - y_model) / np.linalg.norm(y - np.mean(y)))",
        # the student's conclusion, typed in: the right answer, i.e. the instructor's key for their
        # file (a student reaches it with the residual plots and the explorer; the notebook's own
        # `reveal` cell still runs labkit's diagnosis)
        "MY_HYPOTHESIS": '__import__("labkit.instructor.grading").instructor.grading.AnswerKeys.load("../data/mystery-keys")'
                         '.for_file(data_file)["effect"]',
        "MY_RMSE_AFTER": "fit_with_effect(df, base, MY_HYPOTHESIS).rmse",
        "MY_ANSWER": "MY_HYPOTHESIS",
        # read off the printed staircase (the report's text), not the chain list the check compares with
        "MY_CHAIN": '[ln.split()[1] for ln in d2.report().split("chain (RMSE staircase):")[1].splitlines()'
                    ' if ln.strip().startswith("+")]',
        # the last exercise: the student's own torque, written from the diagnosis's 'where'
        "MY_EFFECT": "hand_fading_drag()",
    },
    "09-position-control": {
        "Kp": '1 / (hand_step(step_file)[0] * (tau_cl + 0.05 / 2))',      # IMC, theta = Ts/2 (t_d = 0)
        "Td": "hand_step(step_file)[1]",
        "Ti": "4 * (tau_cl + 0.05 / 2)",
        "settling_cascade": 'hand_settling(runs["cascade (P around the speed PI)"].t, runs["cascade (P around the speed PI)"].counts, 90)',
        "overshoot_pid": 'runs["PID on the angle"].counts.max() - 90',
        "following_error": 'np.abs(profile_runs["trapezoid", 0.0].setpoint_counts - profile_runs["trapezoid", 0.0].counts).max()',
        "e_max": "0.040 * 7.10 / (0.510 * Kp_used) * 360 / (2 * np.pi)",   # Tc Ra / (Ks Kp), in counts
        "cycle_amplitude": 'hand_cycle("runs/cycle-09.csv")[0]',
        "cycle_period": 'hand_cycle("runs/cycle-09.csv")[1]',
        "settling_kit": 'hand_settling(hand_csv("runs/move-09.csv")["t"], hand_csv("runs/move-09.csv")["counts"], 90)',
        "overshoot_kit": 'max(hand_csv("runs/move-09.csv")["counts"].max() - 90, 0)',
    },
    "10-frequency-response": {
        "K_bode": 'abs(hand_lockin("runs/sweep-10.csv", hand_freqs("runs/sweep-10.csv")[0]))',
        "delay": 'hand_delay("runs/sweep-10.csv", hand_step("runs/step-03.csv")[1])',
        "dz_change": '20 * np.log10(abs(hand_lockin("runs/amplitude-dz-3.5V-10.csv", 1.5)) '
                     '/ abs(hand_lockin("runs/amplitude-dz-1V-10.csv", 1.5)))',
        "phase_margin": 'hand_phase_margin("runs/sweep-10.csv", Kc, Ti)',
    },
}
_PLACEHOLDER = r"^(\s*)({name})\s*=\s*(\.\.\.|None)(?=\s|$)"


def solve(nb, solutions: dict) -> list[str]:
    """Fill a notebook's placeholders in place; returns the placeholders left without a solution."""
    import re

    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for name, expr in solutions.items():
            cell.source = re.sub(_PLACEHOLDER.format(name=re.escape(name)), rf"\g<1>\g<2> = {expr}",
                                 cell.source, flags=re.M)
    left = []
    for cell in nb.cells:
        if cell.cell_type == "code":
            left += re.findall(r"^\s*(\w+)\s*=\s*\.\.\.(?=\s|$)", cell.source, flags=re.M)
    return left


def run_cells(cells: list[tuple[str, str]], cwd, env: dict, timeout: float = 300) -> dict[str, list[str]]:
    """Execute ``(notebook, source)`` code cells in order in one IPython kernel (jupyter_client's
    blocking client, as nbval uses); returns each notebook's printed/displayed text. A cell that
    raises, or shows error text without raising (tests/lesson_outputs.py, as nbval and the browser
    tests), fails the test with the notebook's name and the error."""
    from jupyter_client.manager import start_new_kernel

    from lesson_outputs import problems

    km, kc = start_new_kernel(kernel_name="python3", cwd=str(cwd), env=env)
    texts: dict[str, list[str]] = {}
    try:
        for name, source in cells:
            out = texts.setdefault(name, [])
            errors, shown = [], []

            def hook(msg, out=out, errors=errors, shown=shown):
                kind, content = msg["msg_type"], msg["content"]
                if kind == "stream":
                    out.append(content["text"])
                    shown.append(("stderr" if content["name"] == "stderr" else "stdout", content["text"]))
                elif kind in ("execute_result", "display_data"):
                    out.append(content["data"].get("text/plain", ""))
                elif kind == "error":
                    errors.append(f"{content['ename']}: {content['evalue']}")

            reply = kc.execute_interactive(source, timeout=timeout, output_hook=hook, allow_stdin=False)
            if reply["content"]["status"] != "ok":
                pytest.fail(f"notebook {name} raised in cell:\n{source[:400]}\n{errors}")
            found = problems(f"{name}.ipynb", shown)
            if found:
                pytest.fail(f"notebook {name} shows error text in cell:\n{source[:400]}\n{found}")
    finally:
        kc.stop_channels()
        km.shutdown_kernel(now=True)
    return texts


@pytest.fixture(scope="module")
def executed_notebooks(tmp_path_factory):
    """The lesson notebooks executed top to bottom in a copy of the course folder, exercises
    filled in as a student would, with LABKIT_STUDENT_ID set.

    To save kernel start-ups (and numba cache loads) the notebooks run one after the other in
    one kernel, with ``%reset -f`` between them so none sees another's variables (``make test``
    runs each in its own kernel under nbval)."""
    import os

    import nbformat

    root = tmp_path_factory.mktemp("course")
    nbdir = root / "notebooks"
    nbdir.mkdir()
    (root / "data").symlink_to(ROOT / "data")
    cells = []
    for name, sol in SOLUTIONS.items():
        nb = nbformat.read(ROOT / "notebooks" / f"{name}.ipynb", as_version=4)
        left = solve(nb, sol)
        assert not left, f"{name}: add solutions for {left!r} to SOLUTIONS"
        cells.append((name, "%reset -f"))
        cells.append((name, STUDENT_WORK))
        cells += [(name, c.source) for c in nb.cells if c.cell_type == "code"]
    env = dict(os.environ, MPLBACKEND="Agg", **{results.STUDENT_ENV: "nb-student"})
    texts = run_cells(cells, nbdir, env)
    crosses = {name: [t for t in out if "✗" in t] for name, out in texts.items()}
    return nbdir, crosses


def test_submission_from_executed_lesson_notebooks_grades_all_pass(executed_notebooks, tmp_path):
    nbdir, crosses = executed_notebooks
    assert {k: v for k, v in crosses.items() if v} == {}, "a notebook check failed with the solutions"
    sub = tmp_path / "class" / "nb-student"
    shutil.copytree(nbdir, sub, ignore=shutil.ignore_patterns("*.ipynb", ".ipynb_checkpoints"))
    doc = results.load(sub / "results.json")
    assert doc["student_id"] == "nb-student"
    assert set(SOLUTIONS) <= set(doc["lessons"])
    graded = list(SOLUTIONS) + ["07-outside-physics"]          # lesson 07 exports its last exercise apart
    g = grading.Grader(grading.AnswerKeys.load(ROOT / "data" / "mystery-keys"), lessons=graded).grade_folder(sub)
    assert g.problems == []
    failing = {k: o.reason for k, o in g.outcomes.items() if not o.passed}
    assert failing == {}
    assert g.passed == len(g.outcomes) == sum(len(grading.LESSONS[n].items) for n in graded)


def test_fast_reader_gives_exactly_what_the_lessons_loader_gives(tmp_path):
    """The grader parses measurement files with pandas (speed); the result must be the lessons'
    load_measurement result, values and metadata, on every shipped measurement."""
    import pandas as pd

    from labkit.instructor.grading_lessons import _fast_measurement
    from labkit.measurement.files import load_measurement

    files = [p for p in (ROOT / "data").rglob("*.csv") if p.parent.name in ("runs", "mystery")
             and not p.name.startswith("windup")]
    assert len(files) > 20
    for p in files:
        fast = _fast_measurement(p)
        assert fast is not None, p
        ref = load_measurement(p)
        pd.testing.assert_frame_equal(fast, ref, check_exact=True)
        assert fast.attrs == ref.attrs
    # not plainly well formed (a unit in the header) -> None, and the loader's own message
    text = (ROOT / "data" / "mystery" / "mystery-1.csv").read_text().replace("t,u,omega", "t,u [mV],omega", 1)
    odd = tmp_path / "odd.csv"
    odd.write_text(text)
    assert _fast_measurement(odd) is None
    with pytest.raises(DataFileError, match=r"column 'u' is in \[mV\]"):
        grading.read_table(odd)


def test_parallel_grading_gives_the_same_grades(variant, tmp_path):
    variant("a")
    b = variant("b")
    classroom.wrong_value(b, "03-step-test", "K", 1.5)
    classroom.malform(variant("c"))
    one = grading.Grader().grade_class(tmp_path / "class")
    two = grading.Grader().grade_class(tmp_path / "class", jobs=2)
    assert [s.row(one.items) for s in one.students] == [s.row(two.items) for s in two.students]
    with pytest.raises(grading.ParameterError, match="jobs"):
        grading.Grader().grade_class(tmp_path / "class", jobs=0)


def test_grading_only_some_lessons(good):
    folder, _ = good
    g = grading.Grader(lessons=["03-step-test", "02-inertia"])
    assert g.items == ["02-inertia.J_load", "02-inertia.J_estimated", "02-inertia.J_motor",
                       "03-step-test.K", "03-step-test.tau"]
    assert set(g.grade_folder(folder).outcomes) == set(g.items)
    with pytest.raises(grading.ParameterError, match="unknown lesson"):
        grading.Grader(lessons=["03-step_test"])


def test_fitted_parameters_that_make_no_model_fail_that_item_only(variant, good):
    _, keys = good
    bob = variant()
    v = results.load(bob / "results.json")["lessons"][M]["values"]
    classroom.set_value(bob, M, "params_after", {**v["params_after"], "J": -1.0})   # a negative inertia
    out = grade_one(bob, keys).outcomes
    o = out[f"{M}.rmse_after"]
    assert not o.passed and o.reason.startswith("the fitted parameters do not make a valid model"), o.reason
    assert out[f"{M}.rmse_before"].passed and out[f"{M}.effect"].passed


def test_claiming_no_effect_with_an_unchanged_error_is_consistent(variant, good):
    """effect 'none' and params_after = params_before: rmse_after = rmse_before is right, not 'no improvement'
    (the effect item fails on its own: the key hides an effect)."""
    _, keys = good
    bob = variant()
    v = results.load(bob / "results.json")["lessons"][M]["values"]
    classroom.set_value(bob, M, "effect", "none")
    classroom.set_value(bob, M, "params_after", v["params_before"])
    classroom.set_value(bob, M, "rmse_after", v["rmse_before"])
    out = grade_one(bob, keys).outcomes
    assert out[f"{M}.rmse_after"].passed, out[f"{M}.rmse_after"].reason
    assert not out[f"{M}.effect"].passed


def test_fitted_parameters_before_that_make_no_model_do_not_stop_rmse_after_being_graded(variant, good):
    _, keys = good
    bob = variant()
    v = results.load(bob / "results.json")["lessons"][M]["values"]
    classroom.set_value(bob, M, "params_before", {**v["params_before"], "J": -1.0})
    out = grade_one(bob, keys).outcomes
    o = out[f"{M}.rmse_before"]
    assert not o.passed and o.reason.startswith("the fitted parameters do not make a valid model"), o.reason
    assert out[f"{M}.rmse_after"].passed, out[f"{M}.rmse_after"].reason
