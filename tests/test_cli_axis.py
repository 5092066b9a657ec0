"""`labkit move` and `labkit sweep`: on the in-process simulator and through the real firmware on the
simulated Arduino; CSV as samples arrive, progress on stderr, one-line errors (exit 2), Ctrl-C: 0 V."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from labkit import cli
from labkit.measurement.files import load_measurement
from test_serial_driver import FakeBoard, _needs_firmware


def labkit(*argv) -> int:
    return cli.main([str(a) for a in argv])


def test_move_on_the_simulator_settles_and_says_so(tmp_path, capsys):
    out = tmp_path / "move.csv"
    assert labkit("move", "--port", "sim", "--to", 90, "--out", out) == 0
    text = capsys.readouterr().out
    df = load_measurement(out)
    assert df.attrs["setpoint_unit"] == "counts" and df.setpoint.iloc[-1] == 90
    assert abs(df.counts.iloc[-1] - 90) <= 1
    assert "settled to +/-1 count after" in text and "no limit cycle" in text


def test_move_reproduces_the_backlash_limit_cycle_and_its_fix(tmp_path, capsys):
    common = ("move", "--port", "sim", "--to", 90, "--structure", "pid", "--tau-cl", 0.05, "--backlash", 2,
              "--encoder", "load", "--duration", 30)
    assert labkit(*common, "--out", tmp_path / "a.csv") == 0
    assert "limit cycle over the second half: +/-2 counts" in capsys.readouterr().out
    assert labkit(*common, "--deadband", 1, "--out", tmp_path / "b.csv") == 0
    assert "no limit cycle" in capsys.readouterr().out


def test_move_along_a_profile(tmp_path, capsys):
    out = tmp_path / "trap.csv"
    assert labkit("move", "--port", "sim", "--to", 180, "--profile", "s-curve", "--feedforward", 0.5,
                  "--duration", 3, "--out", out) == 0
    df = load_measurement(out)
    assert np.all(np.diff(df.setpoint) >= 0) and df.setpoint.nunique() > 20     # streamed, one POS per sample
    assert abs(df.counts.iloc[-1] - 180) <= 1
    capsys.readouterr()


def test_sweep_prints_the_bode_points_and_the_margins(tmp_path, capsys):
    out = tmp_path / "sweep.csv"
    assert labkit("sweep", "--port", "sim", "--n", 4, "--f-min", 0.5, "--f-max", 4, "--min-seconds", 2,
                  "--kc", 0.52, "--ti", 0.157, "--json", "--out", out) == 0
    res = json.loads(capsys.readouterr().out)
    assert [round(p["f"], 3) for p in res["points"]] == [0.5, 1.0, 2.0, 4.0]
    assert res["points"][0]["gain_db"] > res["points"][-1]["gain_db"]
    assert res["margins"]["phase_margin"] > 40
    df = load_measurement(out)
    assert set(np.round(df.setpoint, 3)) == {0.5, 1.0, 2.0, 4.0}
    assert labkit("sweep", "--port", "sim", "--chirp", "0.5:4:20", "--out", tmp_path / "chirp.csv") == 0
    assert "chirp around 6 V" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (("move", "--port", "sim", "--to", "90", "--structure", "cascade", "--no-integral"), "--no-integral is for"),
    (("move", "--port", "sim", "--to", "9000"), "--to"),
    (("move", "--port", "sim", "--to", "90", "--feedforward", "2"), "--feedforward"),
    (("move", "--port", "/dev/ttyS99", "--to", "90", "--backlash", "2"), "--port sim"),
    (("sweep", "--port", "sim", "--offset", "10", "--amplitude", "3"), "supply"),
    (("sweep", "--port", "sim", "--f-max", "30"), "Nyquist"),
    (("sweep", "--port", "sim", "--chirp", "1:2"), "--chirp must be F0:F1:T"),
    (("sweep", "--port", "sim", "--kc", "0.5"), "both --kc and --ti"),
])
def test_bad_arguments_are_one_line_exit_2(tmp_path, capsys, argv, words):
    assert labkit(*argv, "--out", tmp_path / "x.csv") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0] and "Traceback" not in err[0], err
    assert not (tmp_path / "x.csv").exists()


def test_ctrl_c_in_a_move_leaves_zero_volts_and_exits_130(tmp_path):
    out = tmp_path / "interrupted.csv"
    board = FakeBoard("1.1.0", stream_period=0.02)
    board.replies.update({"PC": "OK PC", "POS": "OK POS 90"})       # protocol 1.1's position commands
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "labkit.cli", "move", "--port", board.port, "--to", "90", "--duration", "30",
             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert board.wait_for(lambda r: any(x.startswith("POS") for x in r), timeout=30), board.received
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err
        first = next(i for i, x in enumerate(board.received) if x.startswith("POS"))
        assert "STOP" in board.received[first:]
        assert out.exists()           # the recording, written as samples arrived
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        board.close()


@pytest.mark.hil
def test_move_and_sweep_through_the_firmware_on_the_simulated_arduino(tmp_path, capsys):
    _needs_firmware()
    from labkit.hardware.hil import SimulatedArduino

    with SimulatedArduino(realtime=True) as board:
        out = tmp_path / "hil-move.csv"
        assert labkit("move", "--port", board.port, "--watchdog", 2, "--to", 90, "--duration", 3, "--out", out) == 0
        df = load_measurement(out)
        assert df.attrs["firmware"] == "labkit-motor 1.1.0" and abs(df.counts.iloc[-1] - 90) <= 1
        out = tmp_path / "hil-sweep.csv"
        assert labkit("sweep", "--port", board.port, "--watchdog", 2, "--n", 2, "--f-min", 1, "--f-max", 3,
                      "--min-seconds", 2, "--out", out) == 0
        df = load_measurement(out)
        assert set(np.round(df.setpoint[df.setpoint > 0], 3)) == {1.0, 3.0}
    assert "stepped sines" in capsys.readouterr().out
