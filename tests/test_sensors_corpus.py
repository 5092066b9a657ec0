"""The sensor path against the independent reference corpus (files made outside labkit).

The corpus is not part of this branch: point ``LABKIT_CORPUS`` at a folder written by
the reference simulator (``python -m tests.refsim.corpus OUTDIR --small``) with its
``truth.json``. Without it these tests are skipped with that instruction (an optional
external input, not labkit's own build).
"""

import json
import os
from pathlib import Path

import pytest

from labkit.discovery.search import diagnose
from labkit.measurement.data import as_data
from labkit.measurement.files import load_measurement

CORPUS = Path(os.environ.get("LABKIT_CORPUS", "/nonexistent"))
pytestmark = pytest.mark.skipif(not (CORPUS / "truth.json").is_file(),
                                reason="set LABKIT_CORPUS to a reference corpus folder (with truth.json)")


def _truth():
    return json.loads((CORPUS / "truth.json").read_text())


def test_encoder_resolution_declared_inferred_or_effective_matches_the_truth():
    checked = 0
    for name, t in _truth().items():
        if t.get("axis") == "linear" or t["layout"] == "counts":
            continue
        a = load_measurement(CORPUS / name).attrs
        assert a["counts_per_rev"] == t["counts_per_rev"], (name, a["counts_per_rev_source"])
        assert a["counts_per_rev_source"].startswith("declared" if t["counts_per_rev_declared"] else "inferred"), name
        assert a.get("effective_counts_per_rev", t["counts_per_rev"]) == t["effective_counts_per_rev"], name
        checked += 1
    assert checked >= 5


def test_no_false_effect_on_the_corpus_files_without_one():
    none = [n for n, t in _truth().items() if not t["effects"] and not t.get("outside") and t.get("axis") != "linear"]
    assert none
    for name in none:
        d = diagnose(as_data(CORPUS / name), candidates=["thermal_drift", "delay", "stiction", "deadzone"])
        assert d.verdict == "none", (name, d.report())
