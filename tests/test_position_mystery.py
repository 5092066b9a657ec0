"""`labkit mystery --experiment position`: each student's own backlash, in a run that limit-cycles."""

from __future__ import annotations

import json
import math

import pytest

from labkit import cli
from labkit.control.position import limit_cycle
from labkit.discovery.mystery import sha256_of
from labkit.instructor.position_mystery import GAP_DEG, make_position_mystery
from labkit.measurement.files import load_measurement


def test_each_seed_is_its_own_backlash_and_every_run_cycles():
    gaps = set()
    for seed in range(4):
        df, key = make_position_mystery(seed)
        assert GAP_DEG[0] <= key["gap_deg"] <= GAP_DEG[1] and key["effect"] == "backlash"
        lc = limit_cycle(df.t, df.counts, t_from=df.t.iloc[-1] - 25.0)
        assert lc.cycling and lc.amplitude_counts == key["cycle"]["amplitude_counts"]
        assert lc.period == pytest.approx(key["cycle"]["period"], rel=1e-9)      # the file's times are rounded
        assert (df.setpoint == 90).all()
        gaps.add(round(key["gap_deg"], 6))
    assert len(gaps) == 4
    again, key_again = make_position_mystery(2)
    assert key_again["gap_deg"] == make_position_mystery(2)[1]["gap_deg"]


def test_cli_writes_the_file_and_its_key_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "handout" / "pos.csv"
    out.parent.mkdir()
    assert cli.main(["mystery", "--experiment", "position", "--seed", "3", "--out", str(out)]) == 0
    key = json.loads((tmp_path / "handout" / "pos.key.json").read_text())
    assert key["sha256"] == sha256_of(out) and key["experiment"] == "position"
    df = load_measurement(out)
    assert df.attrs["setpoint_unit"] == "counts" and {"t", "u", "omega", "counts", "setpoint"} <= set(df.columns)
    assert limit_cycle(df.t, df.counts, t_from=df.t.iloc[-1] - 25).amplitude_counts == key["cycle"]["amplitude_counts"]
    assert math.isclose(key["params"]["gap"], math.radians(key["gap_deg"]))
    capsys.readouterr()
    assert cli.main(["mystery", "--experiment", "position", "--seed", "3", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


@pytest.mark.parametrize("extra", [["--effect", "deadzone"], ["--samples", "500"], ["--current"]])
def test_options_that_do_not_apply_are_refused(tmp_path, capsys, extra):
    assert cli.main(["mystery", "--experiment", "position", "--out", str(tmp_path / "p.csv"), *extra]) == 2
    assert "--experiment position" in capsys.readouterr().err
    assert not (tmp_path / "p.csv").exists()
