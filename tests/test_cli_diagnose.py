"""``labkit diagnose`` and ``labkit mystery`` from the command line."""

import json
import math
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
    assert set(j) == {"baseline", "candidates", "verdict", "chain", "equivalents", "unexplained", "residual",
                      "contradicts", "not_tried"}
    assert set(j["baseline"]) == {"rmse", "fit_percent", "params"}
    assert set(j["baseline"]["params"]) == {"Ks", "J", "B", "Tc"}
    # every effect of the catalogue but gear_efficiency, which a run without the current cannot tell (not_tried)
    assert list(j["not_tried"]) == ["gear_efficiency"]
    assert len(j["candidates"]) == len(CATALOGUE) - 1
    assert sorted(c["effect"] for c in j["candidates"]) == sorted(set(CATALOGUE) - {"gear_efficiency"})
    for c in j["candidates"]:
        assert set(c) == {"effect", "rmse", "fit_percent", "delta_bic", "params"}
    rmses = [c["rmse"] for c in j["candidates"]]
    # the load (1.3-2.5 x the friction) turns the shaft at 0 V: no friction can, so it is first by far
    assert j["candidates"][0]["effect"] == "load_torque" and rmses[0] == min(rmses)
    asym = next(c for c in j["candidates"] if c["effect"] == "asymmetric_friction")
    assert asym["rmse"] > 2 * rmses[0]
    assert j["verdict"] == "load_torque"
    assert j["candidates"][0]["rmse"] < 0.5 * j["baseline"]["rmse"]
    # one effect is hidden: the chain is that effect alone, with the round-1 fit
    assert [c["effect"] for c in j["chain"]] == ["load_torque"]
    assert set(j["chain"][0]) == {"effect", "rmse", "fit_percent", "delta_bic", "params"}
    # (its model may be refitted once from the second round's best extension: never worse)
    assert j["candidates"][0]["rmse"] * 0.99 < j["chain"][0]["rmse"] <= j["candidates"][0]["rmse"]
    assert j["chain"][0]["delta_bic"] < -10
    assert j["chain"][0]["params"]["T_load"] < -j["chain"][0]["params"]["Tc"]
    assert j["equivalents"] == {}
    assert j["unexplained"] is None and j["contradicts"] == {} and j["residual"]["consistent"] is True


def test_diagnose_prints_a_ranked_table_a_staircase_and_a_verdict_with_a_reason(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--candidates", "load_torque,delay,stiction"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    table = [ln.split()[0] for ln in lines[2:6]]
    assert table == ["(baseline)", "load_torque", "delay", "stiction"]
    stairs = lines[lines.index("chain (RMSE staircase):") + 1:][:2]
    # the staircase: the baseline's RMSE, then the chain's, as in the table
    assert [ln.split()[:3] for ln in stairs] == [["base", lines[2].split()[1], "rad/s"],
                                                 ["+", "load_torque", lines[3].split()[1]]]
    assert "verdict: load_torque" in out
    assert "lowers the RMSE from" in out and "rule:" in out and "T_load =" in out
    # asymmetric_friction was not a candidate: delay is a runner-up that really is worse
    assert "The runner-up, delay, reaches only" in out


def test_leaving_the_hidden_effect_out_says_the_model_still_fails_and_where(mystery_file, capsys):
    # the file hides a load that turns the shaft at 0 V; neither candidate can explain it
    assert main(["diagnose", str(mystery_file), "--candidates", "delay,stiction", "--max-effects", "1",
                 "--json"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert j["verdict"] == "unexplained" and j["chain"] == []
    left = j["unexplained"]
    assert left["ratio"] > 5 and left["where"] and {"pattern", "share"} <= set(left["where"][0])
    assert all(0 <= w["share"] <= 1 for w in left["where"])
    assert main(["diagnose", str(mystery_file), "--candidates", "delay,stiction", "--max-effects", "1"]) == 0
    out = capsys.readouterr().out
    assert "verdict: unexplained" in out
    assert f"the model still fails: the error is {left['ratio']:.3g}x the noise" in out
    assert "verdict unexplained, not none" in out


def test_a_tie_is_said_in_words_not_as_a_runner_up(tmp_path, capsys):
    from test_canonical import _coulomb_asymmetry_run

    df = _coulomb_asymmetry_run(duration=15.0)
    path = tmp_path / "asym.csv"
    path.write_text("# sample_time: 0.01\n# counts_per_rev: 360\n" + df.to_csv(index=False))
    assert main(["diagnose", str(path), "--candidates", "load_torque,asymmetric_friction,delay"]) == 0
    out = capsys.readouterr().out
    assert "verdict: asymmetric_friction" in out
    # a load below the friction is the same model: said in words, with what would tell them apart
    assert "A constant load of" in out and "never turns the shaft by itself" in out
    assert "to tell them apart: a load acts at standstill too" in out
    assert "reaches only" not in out


def test_second_round_with_the_found_effect_finds_nothing_more(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--with", "load_torque", "--json",
                 "--candidates", "delay,stiction,asymmetric_friction"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert set(j["baseline"]["params"]) == {"Ks", "J", "B", "Tc", "T_load"}
    assert j["verdict"] == "none" and j["chain"] == [] and j["equivalents"] == {}
    assert [c["effect"] for c in j["candidates"]] and {c["effect"] for c in j["candidates"]} == {
        "delay", "stiction", "asymmetric_friction"}


def test_with_takes_a_comma_list(mystery_file, capsys):
    assert main(["diagnose", str(mystery_file), "--with", "load_torque,delay", "--json",
                 "--candidates", "stiction"]) == 0
    j = json.loads(capsys.readouterr().out)
    assert {"T_load", "t_delay"} <= set(j["baseline"]["params"])
    assert [c["effect"] for c in j["candidates"]] == ["stiction"]


def test_separate_designs_a_run_and_writes_it_safely(mystery_file, tmp_path, capsys):
    plan = tmp_path / "plan.csv"
    assert main(["diagnose", str(mystery_file), "--separate", "deadzone,stiction", "--out", str(plan)]) == 0
    out = capsys.readouterr().out
    assert "deadzone and stiction predict speeds" in out and "x the noise" in out and f"wrote {plan}" in out
    lines = plan.read_text().splitlines()
    assert lines[0] == "t,u" and len(lines) == 1002          # 10 s at the file's 10 ms
    u = [float(ln.split(",")[1]) for ln in lines[1:]]
    assert max(abs(v) for v in u) <= 12.0 and len(set(u)) > 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.csv"]      # no temporary file left
    before = plan.read_bytes()
    # an existing plan is never replaced without --force
    r = subprocess.run(LABKIT + ["diagnose", str(mystery_file), "--separate", "deadzone,stiction", "--out",
                                 str(plan)], capture_output=True, text=True)
    assert r.returncode == 2 and plan.read_bytes() == before
    assert r.stderr.strip() == (f"labkit diagnose: error: --out {str(plan)!r} already exists; pass --force to "
                                "replace it (or choose another name).")
    plan.write_text("old\n")
    assert main(["diagnose", str(mystery_file), "--separate", "deadzone,stiction", "--out", str(plan),
                 "--force"]) == 0
    assert plan.read_text().splitlines() == lines


def test_ctrl_c_says_what_was_interrupted_and_that_nothing_was_written(mystery_file, monkeypatch, capsys):
    import labkit.discovery.search as diag

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(diag, "diagnose", interrupted)
    assert main(["diagnose", str(mystery_file)]) == 130
    cap = capsys.readouterr()
    assert cap.out == ""
    assert cap.err == f"labkit diagnose: interrupted; {mystery_file} was being diagnosed; nothing was written.\n"


def _run(tmp_path, name, rows):
    f = tmp_path / name
    f.write_text("t,u,omega\n" + "".join(f"{0.01 * k:.2f},{u:g},{w:g}\n" for k, (u, w) in enumerate(rows)))
    return subprocess.run(LABKIT + ["diagnose", str(f), "--json"], capture_output=True, text=True, cwd=tmp_path)


@pytest.mark.parametrize("name, rows, message", [
    ("still-input.csv", [(0.0, 5 + 3 * math.sin(0.05 * k)) for k in range(400)],
     "no excitation: the voltage u stays at 0.0 V while the shaft moves (|omega| up to 8 rad/s"),
    ("constant-input.csv", [(6.0, 5 + 3 * math.sin(0.05 * k)) for k in range(400)],
     "no excitation: the voltage u stays at 6.0 V while the shaft moves"),
    ("constant-speed.csv", [(6.0 if k % 100 < 50 else 3.0, 4.2) for k in range(400)],
     "the speed is constant or takes fewer than 3 values ([4.2])"),
    ("two-speeds.csv", [(6.0 if k % 100 < 50 else 3.0, 4.0 if k % 2 else 0.0) for k in range(400)],
     "the speed is constant or takes fewer than 3 values ([0.0, 4.0])"),
])
def test_runs_that_cannot_be_diagnosed_get_one_clear_line(tmp_path, name, rows, message):
    r = _run(tmp_path, name, rows)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"labkit diagnose: error: {tmp_path / name}: ")
    assert message in lines[0], lines[0]
    assert "Traceback" not in r.stderr and "ZeroDivision" not in r.stderr


def test_progress_counter_waits_5_s_then_updates_one_line_on_a_terminal():
    import io

    from labkit.cli.diagnose import Counter

    now = [0.0]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    tty = Tty()
    c = Counter(tty, clock=lambda: now[0])
    c(1, 50, "stiction")
    assert tty.getvalue() == ""                  # fast runs print nothing
    now[0] = 6.0
    c(7, 50, "delay")
    c(8, 50, "load_torque")
    assert tty.getvalue().count("\r") == 2 and "\n" not in tty.getvalue()
    assert "labkit diagnose: fit 8/50 (6 s) load_torque" in tty.getvalue()
    # not a terminal (a log file): whole lines, at most one every 10 s
    log = io.StringIO()
    now[0] = 0.0
    c = Counter(log, clock=lambda: now[0])
    for k, t in enumerate((1.0, 5.5, 9.0, 15.0, 16.0, 26.0)):
        now[0] = t
        c(k + 1, 40, "x")
    assert log.getvalue().splitlines() == ["labkit diagnose: fit 2/40 (6 s) x", "labkit diagnose: fit 5/40 (16 s) x",
                                           "labkit diagnose: fit 6/40 (26 s) x"]


@pytest.mark.parametrize("args, message", [
    (["diagnose", "nope.csv"], "does not exist"),
    (["diagnose", "{bad}"], "line 3, column 'omega'"),
    (["diagnose", "{bad}", "--candidates", "wobble"], "--candidates 'wobble': unknown effect(s) ['wobble']"),
    (["diagnose", "{bad}", "--with", "wobble"], "--with 'wobble': unknown effect(s) ['wobble']"),
    (["diagnose", "{bad}", "--with", "delay,wobble"], "--with 'delay,wobble': unknown effect(s) ['wobble']"),
    (["diagnose", "{bad}", "--separate", "delay"], "--separate 'delay': give exactly two effects"),
    (["diagnose", "{bad}", "--out", "{tmp}/p.csv"], "add --separate"),
    (["diagnose", "{bad}", "--separate", "delay,stiction", "--out", "{tmp}/no/p.csv"], "does not exist"),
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
