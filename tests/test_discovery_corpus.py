"""``labkit diagnose`` on data labkit did not make (issue 9 and issue 17, "Done when").

The files of :func:`refsim.corpus.ci_specs` are generated into a temporary folder by the
independent reference simulator (tests/refsim: its own motors, effects, sensors and file
writer; fixed seeds), then diagnosed in-process, as ``labkit diagnose FILE --json`` would:

* the right effect set on at least 95 % of the rotary catalogue and no-effect files (the ten
  effects, backlash, quadratic_drag, supply_sag, gear_efficiency and a Stribeck friction scored as
  stiction); on this small set that is at most one miss; declared equivalents count;
* no false positive on the no-effect files, and their ``unexplained`` is null;
* the out-of-catalogue file: ``unexplained`` is set and its ``where`` points at the truth's;
* the force-input linear axis: verdict ``asymmetric_friction``, mass within 5 %.

Scoring rules: :mod:`refsim.score`. ``benchmarks/bench_discovery.py`` scores the full corpus.
"""

from __future__ import annotations

import json

import pytest

from labkit.discovery.search import diagnose
from labkit.measurement.files import load_measurement
from refsim import score as S
from refsim.corpus import build, ci_specs
from refsim.score import effect_set, fitted_mass

pytestmark = pytest.mark.discovery


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    folder = tmp_path_factory.mktemp("discovery-corpus")
    truth = build(folder, ci_specs())
    return folder, truth


@pytest.fixture(scope="module")
def diagnosed(corpus):
    """file -> (truth entry, diagnosis JSON or the error text) for the rotary files."""
    folder, truth = corpus
    out = {}
    for name, entry in sorted(truth.items()):
        if entry["axis"] != "rotary":
            continue
        try:
            got = diagnose(load_measurement(folder / name)).to_json()
        except Exception as exc:  # noqa: BLE001 - a refusal counts as a miss, with its message
            got = f"{type(exc).__name__}: {exc}"
        out[name] = (entry, got)
    return out


def _table(rows: dict) -> str:
    def said(g):
        if isinstance(g, str):
            return g
        u = S.unexplained_state(g)
        return (f"{sorted(effect_set(g)) or 'none'} (verdict {g.get('verdict')}, unexplained "
                f"{'absent' if u == S.NA else u})")
    return "\n".join(f"{n}: true {sorted(e['effects']) or e['kind']}, got {said(g)}" for n, (e, g) in rows.items())


def _right(entry, got) -> bool:
    return not isinstance(got, str) and S.right_set(got, entry["effects"])


def test_corpus_covers_every_effect_and_layout(corpus):
    _, truth = corpus
    rotary = [e for e in truth.values() if e["axis"] == "rotary"]
    assert {x for e in rotary for x in e["effects"]} >= {
        "stiction", "deadzone", "voltage_saturation", "current_limit", "encoder_quantization", "delay",
        "position_ripple", "asymmetric_friction", "load_torque", "thermal_drift",
        "backlash", "quadratic_drag", "supply_sag", "gear_efficiency"}
    assert "stribeck" in {e["kind"] for e in rotary}
    assert sum(e["outside"] for e in rotary) == 1
    assert {e["layout"] for e in rotary} >= {"speed", "angle", "counts", "speed_current"}
    assert {e["sample_time"] for e in rotary} == {0.01, 0.05}
    assert len({e["motor"] for e in rotary}) == 3


def test_right_effect_set_on_95_percent_of_files(diagnosed):
    scored = {n: r for n, r in diagnosed.items() if not r[0]["outside"]}
    wrong = {n: r for n, r in scored.items() if not _right(*r)}
    assert len(wrong) <= max(1, int(0.05 * len(scored))), (
        f"{len(wrong)} of {len(scored)} files wrong:\n" + _table(wrong))


def _none_files(diagnosed) -> dict:
    return {n: r for n, r in diagnosed.items() if not r[0]["effects"] and not r[0]["outside"]}


def test_no_false_positive_on_no_effect_files(diagnosed):
    none_files = _none_files(diagnosed)
    assert len(none_files) >= 2
    fp = {n: r for n, r in none_files.items() if isinstance(r[1], str) or effect_set(r[1])}
    assert not fp, "effects named on files without one:\n" + _table(fp)


def test_nothing_unexplained_on_no_effect_files(diagnosed):
    left = {n: r for n, r in _none_files(diagnosed).items()
            if isinstance(r[1], str) or S.unexplained_state(r[1]) is not None}
    assert not left, "unexplained set (or no 'unexplained' key) on files without an effect:\n" + _table(left)


def test_out_of_catalogue_file_is_unexplained_where_the_physics_acts(diagnosed):
    outside = {n: r for n, r in diagnosed.items() if r[0]["outside"]}
    assert len(outside) == 1
    (name, (entry, got)), = outside.items()
    assert not isinstance(got, str), got
    u = S.unexplained_state(got)
    assert isinstance(u, dict), "unexplained not set:\n" + _table(outside)
    assert S.points_at(u, entry["where"]), f"where {u.get('where')} does not point at {entry['where']}"


def test_force_input_linear_axis(corpus):
    folder, truth = corpus
    (name, entry), = [(n, e) for n, e in truth.items() if e["axis"] == "linear"]
    js = diagnose(load_measurement(folder / name)).to_json()
    assert js["verdict"] == "asymmetric_friction", json.dumps(js)[:2000]
    m = fitted_mass(js)
    assert m is not None, "no fitted mass (params M, mass, m or J) in the diagnosis JSON"
    assert abs(m / entry["mass"] - 1) <= 0.05, f"mass {m} kg, true {entry['mass']} kg"
