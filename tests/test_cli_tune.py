"""`labkit tune STEP.csv [--tau-cl S] [--json]`: output, Eq. (7), and one clear line for bad files."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from labkit.cli import main
from labkit.measurement.experiments import step_test
from labkit.fitting.fopdt import identify_step
from labkit.motor.params import lab_motor
from labkit.control.tuning import imc_tuning


@pytest.fixture(scope="module")
def step_file(tmp_path_factory):
    df = step_test(lab_motor(), sample_time=0.05, noise=0.05, seed=7)[["t", "u", "omega"]]
    path = tmp_path_factory.mktemp("tune") / "step.csv"
    with open(path, "w") as f:
        f.write("# labkit measurement\n# sample_time: 0.05\n# counts_per_rev: 360\n")
        df.to_csv(f, index=False, float_format="%.6g")
    return path


def run_cli(capsys, *argv):
    rc = main(["tune", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_output_is_eq7_on_the_identified_model(step_file, capsys):
    rc, out, err = run_cli(capsys, step_file, "--json")
    assert rc == 0 and err == ""
    res = json.loads(out)
    assert set(res) == {"K", "K_percent", "tau", "td", "tau_cl", "Kc", "Ti"}
    p = lab_motor()
    assert res["K"] == pytest.approx(p.static_gain, rel=0.03)
    assert res["tau"] == pytest.approx(p.tau_mechanical, rel=0.05)
    assert res["tau_cl"] == res["tau"] == res["Ti"]
    assert res["Kc"] == pytest.approx(res["tau"] / (res["K"] * (res["tau_cl"] + res["td"])))
    assert res["K_percent"] == pytest.approx(res["K"] * 12 / (216 * 2 * math.pi / 60))


def test_tau_cl_and_method(step_file, capsys):
    _, out, _ = run_cli(capsys, step_file, "--json", "--tau-cl", "0.08", "--method", "632")
    res = json.loads(out)
    ident = identify_step(np.loadtxt(step_file, delimiter=",", skiprows=4, usecols=0),
                          np.loadtxt(step_file, delimiter=",", skiprows=4, usecols=1),
                          np.loadtxt(step_file, delimiter=",", skiprows=4, usecols=2))
    g = imc_tuning(ident.p632, tau_cl=0.08)
    assert res["td"] == 0.0 and res["tau_cl"] == 0.08
    assert res["Kc"] == pytest.approx(g.Kc, rel=1e-6) and res["tau"] == pytest.approx(ident.p632.tau, rel=1e-6)


def test_human_output(step_file, capsys):
    rc, out, _ = run_cli(capsys, step_file)
    assert rc == 0
    assert "63.2%" in out and "least squares" in out and "<- used" in out
    assert "Kc =" in out and "Ti =" in out and "closed-loop time constant" in out


BAD = {
    "missing.csv": None,
    "empty.csv": "",
    "no_omega.csv": "t,u,speed\n" + "".join(f"{k * 0.05:.2f},{2 if k < 20 else 10},{k}\n" for k in range(60)),
    "text_cell.csv": "t,u,omega\n" + "".join(f"{k * 0.05:.2f},{2 if k < 20 else 10},{'fast' if k == 30 else k}\n"
                                              for k in range(60)),
    "no_step.csv": "t,u,omega\n" + "".join(f"{k * 0.05:.2f},5,{3.0 + 0.01 * (k % 2)}\n" for k in range(60)),
    "torque.csv": "t,torque,omega\n" + "".join(f"{k * 0.05:.2f},0.1,{k}\n" for k in range(60)),
    "backwards.csv": "t,u,omega\n" + "".join(f"{(60 - k) * 0.05:.2f},{2 if k < 20 else 10},{k}\n" for k in range(60)),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_files_one_line_exit_2(tmp_path, capsys, name):
    path = tmp_path / name
    if BAD[name] is not None:
        path.write_text(BAD[name])
    rc, out, err = run_cli(capsys, path, "--json")
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labkit tune: error: ")
    assert "Traceback" not in err


def test_bad_tau_cl(step_file, capsys):
    rc, _, err = run_cli(capsys, step_file, "--tau-cl", "-0.1")
    assert rc == 2 and "--tau-cl must be a positive" in err


def test_console_script_exit_code(tmp_path):
    path = tmp_path / "no_step.csv"
    path.write_text(BAD["no_step.csv"])
    r = subprocess.run([sys.executable, "-m", "labkit.cli", "tune", str(path)], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("labkit tune: error:") and "u never changes" in r.stderr
    assert "Traceback" not in r.stderr
