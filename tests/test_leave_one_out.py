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


def test_a_fast_counts_per_sample_speed_is_tested_on_its_10_ms_means(tmp_path):
    # at 1 ms, a 4000-count encoder's per-sample rounding (1.6 rad/s steps) is a function of the held speed
    # itself: per sample, functions of the input 'explain' it; its 10 ms means, where it cancels, do not
    from dataclasses import replace

    import numpy as np

    from labkit.discovery import unexplained as U
    from labkit.fitting.output_error import fit_model
    from labkit.measurement.data import as_data

    (name, _), = build_one(Spec("lattice-a__speed__1ms__dd12v", (), "dd12v", "speed", 0.001, True),
                           tmp_path).items()
    data = as_data(load_measurement(tmp_path / name))
    fit = fit_model(data)
    check = U.check_residual(data, fit)
    assert check.consistent and check.strongest("speed").log10_p > -3
    (speed,) = U.channels_of(data, fit)
    assert speed.block == 10
    per_sample = replace(speed, block=1)
    feats = U.model_features(data.t, data.u, fit.prediction["omega"], fit.prediction["theta"], fit.prediction["i"])
    lattice = U.input_dependence(per_sample.thinned(per_sample.e), {k: per_sample.thinned(v) for k, v in feats.items()})
    assert lattice[0].log10_p < -12 and np.isfinite(lattice[0].F)
