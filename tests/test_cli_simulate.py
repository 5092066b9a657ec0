"""`labkit simulate` and the CLI's handling of expected mistakes."""

import io
from contextlib import redirect_stderr, redirect_stdout

import pandas as pd
import pytest

from labkit import lab_motor
from labkit.cli import main


def test_simulate_writes_a_csv(tmp_path):
    out = tmp_path / "step.csv"
    assert main(["simulate", "--lab-load", "--duration", "4", "--out", str(out)]) == 0
    df = pd.read_csv(out)
    assert list(df.columns) == ["t", "u", "omega", "theta", "i", "counts"]
    assert df.u.iloc[0] == 2.0 and df.u.iloc[-1] == 10.0
    assert df.omega.iloc[-1] == pytest.approx(lab_motor().steady_speed(10.0), rel=1e-3)


def test_bad_option_is_one_line_and_exit_2(tmp_path):
    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        code = main(["simulate", "--sample-time", "-1"])
    assert code == 2
    lines = err.getvalue().strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("labkit simulate: error:")
    assert "-1.0" in lines[0]
