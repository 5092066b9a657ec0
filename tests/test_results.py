"""The results file: export (one call per lesson), load, schema checks, data-file verification."""

import json
import math

import numpy as np
import pytest

from labkit.instructor import results
from labkit.errors import DataFileError, ParameterError


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(results.STUDENT_ENV, raising=False)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs" / "step.csv").write_text("t,u,omega\n0,2,0\n0.05,10,1\n")
    return tmp_path


def test_export_creates_the_documented_document(folder, monkeypatch):
    monkeypatch.setenv(results.STUDENT_ENV, "s1234")
    p = results.export("03-step-test", {"K": np.float64(1.87), "tau": 0.157}, ["runs/step.csv"])
    assert p.name == "results.json"
    doc = json.loads(p.read_text())
    assert doc["schema"] == "labkit-results/1" and doc["student_id"] == "s1234"
    from labkit import __version__
    assert doc["labkit_version"] == __version__
    les = doc["lessons"]["03-step-test"]
    assert les["values"] == {"K": 1.87, "tau": 0.157}
    assert les["data_files"] == [{"path": "runs/step.csv", "sha256": results.sha256_file("runs/step.csv")}]
    assert "T" in les["exported_at"]
    assert results.load(p) == doc


def test_export_adds_lessons_and_replaces_a_re_exported_one(folder):
    results.export("03-step-test", {"K": 1.0}, student_id="ann")
    results.export("04-imc-tuning", {"Kc": 0.5, "Ti": 0.15, "tau_cl": 0.15})
    results.export("03-step-test", {"K": 2.0, "tau": 0.2})
    doc = results.load()
    assert list(doc["lessons"]) == ["03-step-test", "04-imc-tuning"]
    assert doc["lessons"]["03-step-test"]["values"] == {"K": 2.0, "tau": 0.2}
    assert doc["student_id"] == "ann"  # kept from the first export


def test_nested_values_are_kept_and_non_numbers_rejected(folder):
    results.export("07-model-vs-measurement", {"effect": "deadzone", "effect_params": {"u_dead": 0.8}})
    assert results.load()["lessons"]["07-model-vs-measurement"]["values"]["effect_params"] == {"u_dead": 0.8}
    with pytest.raises(ParameterError, match="'03-step-test.tau'.*not finite"):
        results.export("03-step-test", {"K": 1.0, "tau": math.nan})
    with pytest.raises(ParameterError, match="not a number"):
        results.export("03-step-test", {"K": object()})
    with pytest.raises(ParameterError, match="lesson must be"):
        results.export("", {"K": 1})


def test_data_files_must_exist_and_live_in_the_results_folder(folder, tmp_path_factory):
    with pytest.raises(DataFileError, match="does not exist"):
        results.export("03-step-test", {"K": 1}, ["runs/nope.csv"])
    outside = tmp_path_factory.mktemp("elsewhere") / "x.csv"
    outside.write_text("t\n0\n")
    with pytest.raises(DataFileError, match="outside the results folder"):
        results.export("03-step-test", {"K": 1}, [outside])


@pytest.mark.parametrize(
    "text, words",
    [("{not json", "not valid JSON"),
     ('{"schema": "labkit-results/1", "lessons": {}', "not valid JSON"),
     ("[1, 2]", "JSON list"),
     ('{"lessons": {}}', "not a labkit results file"),
     ('{"schema": "labkit-results/2", "lessons": {}}', "unknown schema version 'labkit-results/2', newer"),
     ('{"schema": "labkit-results/0", "lessons": {}}', "unknown schema version 'labkit-results/0', older"),
     ('{"schema": "labkit-results/x", "lessons": {}}', "not a labkit results file"),
     ('{"schema": "labkit-results/1"}', "no 'lessons'"),
     ('{"schema": "labkit-results/1", "lessons": {}, "student_id": 7}', "student_id 7"),
     ],
)
def test_unusable_results_files_raise_with_the_reason(text, words):
    with pytest.raises(DataFileError, match=words):
        results.parse(text)


def test_load_missing_file(tmp_path):
    with pytest.raises(DataFileError, match="no results file"):
        results.load(tmp_path / "results.json")
    (tmp_path / "results.json").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(DataFileError, match="not UTF-8"):
        results.load(tmp_path / "results.json")


def test_export_refuses_to_overwrite_an_unreadable_results_file(folder):
    (folder / "results.json").write_text("{broken")
    with pytest.raises(DataFileError, match="not valid JSON"):
        results.export("03-step-test", {"K": 1})
    assert (folder / "results.json").read_text() == "{broken"


def test_verify_data_files_catches_changes_missing_files_and_escapes(folder):
    results.export("03-step-test", {"K": 1.0}, ["runs/step.csv"])
    doc = results.load()
    entry = results.lesson_entry(doc, "03-step-test")
    assert results.verify_data_files(entry, folder) == [(folder / "runs" / "step.csv").resolve()]
    # one changed byte
    (folder / "runs" / "step.csv").write_text("t,u,omega\n0,2,0\n0.05,10,2\n")
    with pytest.raises(DataFileError, match="changed after export"):
        results.verify_data_files(entry, folder)
    (folder / "runs" / "step.csv").unlink()
    with pytest.raises(DataFileError, match="missing from the submission"):
        results.verify_data_files(entry, folder)
    for bad in ("../secret.csv", "/etc/passwd"):
        e = {"values": {}, "data_files": [{"path": bad, "sha256": "0" * 64}]}
        with pytest.raises(DataFileError, match="outside the submission"):
            results.verify_data_files(e, folder)


@pytest.mark.parametrize("entry", [[], {"values": 3}, {"values": {}, "data_files": "x"},
                                   {"values": {}, "data_files": [{"path": "a"}]}])
def test_malformed_lesson_entries(entry):
    doc = {"schema": results.SCHEMA, "lessons": {"03-step-test": entry}}
    with pytest.raises(DataFileError, match="03-step-test"):
        results.lesson_entry(doc, "03-step-test")
    with pytest.raises(KeyError):
        results.lesson_entry(doc, "04-imc-tuning")


def test_placeholders_are_exported_as_missing_with_a_warning(folder, capsys):
    results.export("03-step-test", {"K": ..., "tau": 0.15})
    assert results.load()["lessons"]["03-step-test"]["values"] == {"K": None, "tau": 0.15}
    out = capsys.readouterr().out
    assert "✗ 03-step-test.K has no value yet" in out
