"""Leaving the true effect out of the candidates (issue 17): the model still fails, and the tool says so.

Three short runs of the independent simulator (tests/refsim; specs of their own, not files of the
reference corpus): an asymmetric friction and a current limit, each diagnosed with that effect and its
equivalents removed from the candidates, must get ``unexplained`` (never ``none``, never another
effect with ``unexplained`` null); a run without an effect must keep ``unexplained`` null. One round
(``max_effects=1``) keeps it to seconds; ``benchmarks/bench_leave_one_out.py`` runs the whole corpus
and ``tests/test_discovery_corpus.py`` (marker ``discovery``) its gate.
"""

import pytest

from labkit.discovery.fitters import candidate_effects
from labkit.discovery.search import diagnose
from labkit.measurement.files import load_measurement
from refsim.corpus import Spec, build_one

#: each effect's equivalence class (labkit.discovery.names: a load below the friction is an asymmetry)
CLASS = {"asymmetric_friction": {"asymmetric_friction", "load_torque"},
         "load_torque": {"asymmetric_friction", "load_torque"}}

RUNS = {"asymmetric_friction": ("gm24v15", "speed"), "current_limit": ("gm6v100", "speed"), "none": ("dd12v", "speed")}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    folder = tmp_path_factory.mktemp("loo")
    out = {}
    for effect, (motor, layout) in RUNS.items():
        spec = Spec(f"loo-test-{effect}__{layout}__50ms__{motor}", () if effect == "none" else (effect,), motor,
                    layout, 0.05, True)
        (name, _), = build_one(spec, folder).items()
        out[effect] = load_measurement(folder / name)
    return out


@pytest.mark.parametrize("effect, patterns", [("asymmetric_friction", {"direction", "speed", "voltage"}),
                                              ("current_limit", {"acceleration", "current", "time"})])
def test_the_missing_effect_is_reported_as_unexplained(runs, effect, patterns):
    df = runs[effect]
    cands = [c for c in candidate_effects(df) if c not in CLASS.get(effect, {effect})]
    d = diagnose(df, candidates=cands, max_effects=1)
    j = d.to_json()
    assert j["unexplained"] is not None, d.report()
    assert j["verdict"] == "unexplained" or j["verdict"] in cands
    assert j["unexplained"]["ratio"] > 1.5
    found = {w["pattern"] for w in j["unexplained"]["where"]}
    assert found & patterns, j["unexplained"]["where"]
    assert "the model still fails: the error is" in d.report()


def test_a_run_without_an_effect_leaves_nothing_unexplained(runs):
    d = diagnose(runs["none"], max_effects=1)
    j = d.to_json()
    assert j["verdict"] == "none" and j["unexplained"] is None, d.report()
    assert j["residual"]["consistent"] is True
