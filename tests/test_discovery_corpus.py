"""``labkit diagnose`` on data labkit did not make (issue 9, "Done when").

The 14 files of :func:`refsim.corpus.ci_specs` are generated into a temporary folder by the
independent reference simulator (tests/refsim: its own motors, effects, sensors and file
writer; fixed seeds), then diagnosed in-process, as ``labkit diagnose FILE --json`` would:

* the right effect set on at least 95 % of the rotary files; on this small set (13 files) that
  is at most one miss;
* no false positive on the no-effect files;
* the force-input linear axis: verdict ``asymmetric_friction``, mass within 5 %;
* ``unexplained`` null on the no-effect files, and leave-one-out (issue 17): each single-effect file
  diagnosed without its effect gets ``unexplained`` in at least 90 % of the files, and never another
  effect with ``unexplained`` null.

The diagnosed set is ``{c["effect"] for c in chain}`` when the JSON has a ``chain``, else
``{verdict} - {"none"}``. ``benchmarks/bench_discovery.py`` scores the full corpus.
"""

from __future__ import annotations

import json

import pytest

from labkit.discovery.search import diagnose
from labkit.measurement.files import load_measurement
from refsim.corpus import build, ci_specs
from refsim.score import effect_set, fitted_mass

pytestmark = pytest.mark.discovery


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("discovery-corpus")
    truth = build(folder, ci_specs())
    return folder, truth


@pytest.fixture(scope="module")
def diagnosed_json(corpus):
    """file -> the diagnosis JSON (or the error text) of the rotary files."""
    folder, truth = corpus
    out = {}
    for name, entry in sorted(truth.items()):
        if entry["axis"] != "rotary":
            continue
        try:
            out[name] = diagnose(load_measurement(folder / name)).to_json()
        except Exception as exc:  # noqa: BLE001 - a refusal counts as a miss, with its message
            out[name] = f"{type(exc).__name__}: {exc}"
    return out


@pytest.fixture(scope="module")
def diagnosed(corpus, diagnosed_json):
    """file -> (true set, diagnosed set or the error text) for the rotary files."""
    _, truth = corpus
    return {name: (set(truth[name]["effects"]), js if isinstance(js, str) else effect_set(js))
            for name, js in diagnosed_json.items()}


def _table(rows: dict) -> str:
    return "\n".join(f"{n}: true {sorted(t) or 'none'}, got {g if isinstance(g, str) else sorted(g) or 'none'}"
                     for n, (t, g) in rows.items())


def test_corpus_covers_every_effect_and_layout(corpus):
    _, truth = corpus
    rotary = [e for e in truth.values() if e["axis"] == "rotary"]
    assert {x for e in rotary for x in e["effects"]} >= {
        "stiction", "deadzone", "voltage_saturation", "current_limit", "encoder_quantization", "delay",
        "position_ripple", "asymmetric_friction", "load_torque", "thermal_drift"}
    assert {e["layout"] for e in rotary} == {"speed", "angle", "counts", "speed_current"}
    assert {e["sample_time"] for e in rotary} == {0.01, 0.05}
    assert len({e["motor"] for e in rotary}) == 3


def test_right_effect_set_on_95_percent_of_files(diagnosed):
    wrong = {n: r for n, r in diagnosed.items() if r[0] != r[1]}
    assert len(wrong) <= max(1, int(0.05 * len(diagnosed))), (
        f"{len(wrong)} of {len(diagnosed)} files wrong:\n" + _table(wrong))


def test_no_false_positive_on_no_effect_files(diagnosed):
    none_files = {n: r for n, r in diagnosed.items() if not r[0]}
    assert len(none_files) >= 2
    fp = {n: r for n, r in none_files.items() if r[1] != set()}
    assert not fp, "effects named on files without one:\n" + _table(fp)


def test_force_input_linear_axis(corpus):
    folder, truth = corpus
    (name, entry), = [(n, e) for n, e in truth.items() if e["axis"] == "linear"]
    js = diagnose(load_measurement(folder / name)).to_json()
    assert js["verdict"] == "asymmetric_friction", json.dumps(js)[:2000]
    m = fitted_mass(js)
    assert m is not None, "no fitted mass (params M, mass, m or J) in the diagnosis JSON"
    assert abs(m / entry["mass"] - 1) <= 0.05, f"mass {m} kg, true {entry['mass']} kg"


#: an effect's equivalence class (labkit.discovery.names: a load below the friction is an asymmetry)
CLASS = {"asymmetric_friction": {"asymmetric_friction", "load_torque"},
         "load_torque": {"asymmetric_friction", "load_torque"}}


def test_no_false_alarm_on_no_effect_files(corpus, diagnosed_json):
    _, truth = corpus
    none_files = {n: js for n, js in diagnosed_json.items() if not truth[n]["effects"]}
    alarms = {n: js if isinstance(js, str) else js["unexplained"] for n, js in none_files.items()
              if isinstance(js, str) or js["unexplained"] is not None}
    assert not alarms, f"unexplained set on files without an effect: {alarms}"


def test_leaving_the_true_effect_out_says_the_model_still_fails(corpus):
    """Issue 17, "Done when": each single-effect file diagnosed without its effect (and the effect's
    equivalents): at least 90 % get unexplained, none a verdict outside the class with unexplained null."""
    from labkit.discovery.fitters import candidate_effects

    folder, truth = corpus
    rows = {}
    for name, entry in sorted(truth.items()):
        if entry["axis"] != "rotary" or len(entry["effects"]) != 1:
            continue
        (e,) = entry["effects"]
        df = load_measurement(folder / name)
        js = diagnose(df, candidates=[c for c in candidate_effects(df) if c not in CLASS.get(e, {e})]).to_json()
        rows[name] = (e, js["verdict"], js["unexplained"] is not None)
    missed = {n: r for n, r in rows.items() if not r[2]}
    wrong = {n: r for n, r in missed.items() if r[1] not in CLASS.get(r[0], {r[0]}) | {"none"}}
    assert len(rows) >= 10
    assert len(missed) <= int(0.1 * len(rows)), f"{len(missed)} of {len(rows)} without unexplained: {missed}"
    assert not wrong, f"a wrong effect named with unexplained null: {wrong}"
