"""``labkit diagnose`` and ``labkit mystery`` from the command line."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from labkit.cli import main
from labkit.motor.effects import CATALOGUE

LABKIT = [sys.executable, "-m", "labkit.cli"]


@pytest.fixture(scope="module")
def mystery_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("m")
    out = d / "m.csv"
    assert main(["mystery", "--effect", "load_torque", "--seed", "51", "--out", str(out), "--samples", "1500"]) == 0
    return out


def test_mystery_writes_the_measurement_and_a_separate_key(mystery_file):
    key_file = mystery_file.with_name("m.key.json")
    key = json.loads(key_file.read_text())
    assert key["effect"] == "load_torque" and key["seed"] == 51
    assert key["command"] == f"labkit mystery --effect load_torque --seed 51 --out {mystery_file} --samples 1500"
    assert "load_torque" not in mystery_file.read_text()


def test_mystery_key_out_none_and_random(tmp_path, capsys):
    assert main(["mystery", "--effect", "none", "--seed", "3", "--out", str(tmp_path / "a.csv"),
                 "--key-out", str(tmp_path / "keys" / "a.json"), "--samples", "400"]) == 0
    assert json.loads((tmp_path / "keys" / "a.json").read_text())["effect"] == "none"
    assert "keep the key from students" in capsys.readouterr().out
    assert main(["mystery", "--seed", "4", "--out", str(tmp_path / "b.csv"), "--samples", "400"]) == 0
    assert json.loads((tmp_path / "b.key.json").read_text())["effect"] in CATALOGUE


def test_diagnose_json_is_one_object_of_the_documented_shape(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--json"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1
    j = json.loads(out)
    assert set(j) == {"baseline", "candidates", "verdict"}
    assert set(j["baseline"]) == {"rmse", "fit_percent", "params"}
    assert [c["effect"] for c in j["candidates"]] and len(j["candidates"]) == 10
    assert sorted(c["effect"] for c in j["candidates"]) == sorted(CATALOGUE)
    for c in j["candidates"]:
        assert set(c) == {"effect", "rmse", "fit_percent", "params"}
    rmses = [c["rmse"] for c in j["candidates"]]
    assert j["candidates"][0]["effect"] == "load_torque" and rmses[0] == min(rmses)
    assert j["verdict"] == "load_torque"
    assert j["candidates"][0]["rmse"] < 0.5 * j["baseline"]["rmse"]


def test_diagnose_prints_a_ranked_table_and_a_verdict_with_a_reason(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--candidates", "load_torque,delay,stiction"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    table = [ln.split()[0] for ln in lines[2:6]]
    assert table == ["(baseline)", "load_torque", "delay", "stiction"] or table[:2] == ["(baseline)", "load_torque"]
    assert "verdict: load_torque" in out
    assert "lowers the RMSE from" in out and "rule:" in out and "T_load =" in out


def test_second_round_with_the_found_effect_finds_nothing_more(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--with", "load_torque", "--json",
                 "--candidates", "delay,stiction,asymmetric_friction"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert "T_load" in j["baseline"]["params"]
    assert j["verdict"] == "none"


@pytest.mark.parametrize("args, message", [
    (["diagnose", "nope.csv"], "does not exist"),
    (["diagnose", "{bad}"], "line 3, column 'omega'"),
    (["diagnose", "{bad}", "--candidates", "wobble"], "--candidates: unknown effect(s) ['wobble']"),
    (["diagnose", "{bad}", "--with", "wobble"], "--with 'wobble' is not an effect"),
    (["mystery", "--effect", "wobble", "--out", "{tmp}/x.csv"], "--effect 'wobble' is not known"),
    (["mystery", "--out", "{tmp}/no/such/dir/x.csv"], "does not exist; create it first"),
])
def test_mistakes_exit_2_with_one_line(tmp_path, args, message):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u,omega\n0,1,0\n0.01,1,fast\n" + "".join(f"{0.01 * k:.2f},1,1\n" for k in range(2, 30)))
    args = [a.replace("{bad}", str(bad)).replace("{tmp}", str(tmp_path)) for a in args]
    r = subprocess.run(LABKIT + args, capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"labkit {args[0]}: error:")
    assert message in lines[0]
    assert "Traceback" not in r.stderr


def test_console_script_runs_diagnose(mystery_file):
    exe = Path(sys.executable).with_name("labkit")
    r = subprocess.run([str(exe), "diagnose", str(mystery_file), "--json", "--candidates", "load_torque"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["verdict"] == "load_torque"
