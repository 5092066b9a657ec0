"""`labkit ports`, `labkit step`, `labkit run`: on the in-process simulator, on scripted and
simulated boards, and how they fail (one line, exit 2; Ctrl-C: 0 V, exit 130)."""

from __future__ import annotations

import signal
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from labkit import cli
from labkit.measurement.files import load_measurement
from labkit.motor.params import lab_motor
from test_serial_driver import FakeBoard, _needs_firmware, csv_rows

PARAMS = lab_motor()


def labkit(*argv) -> int:
    return cli.main([str(a) for a in argv])


def fake_ports(monkeypatch, ports):
    import serial.tools.list_ports

    monkeypatch.setattr(serial.tools.list_ports, "comports", lambda: ports)


def one_error_line(capsys, command: str) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"labkit {command}: error: ")
    return err[0]


# ---------------------------------------------------------------- ports
def test_ports_marks_the_board(monkeypatch, capsys):
    fake_ports(monkeypatch, [
        SimpleNamespace(device="/dev/ttyUSB0", vid=0x10C4, pid=0xEA60, description="CP2102", serial_number=None),
        SimpleNamespace(device="/dev/ttyACM0", vid=0x2341, pid=0x0043, description="Arduino Uno", serial_number="1"),
    ])
    assert labkit("ports") == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("/dev/ttyACM0") and "2341:0043" in out[0] and "<- Arduino Uno R3" in out[0]
    assert out[1].startswith("/dev/ttyUSB0") and "<-" not in out[1]


def test_ports_with_nothing_plugged_in(monkeypatch, capsys):
    fake_ports(monkeypatch, [])
    assert labkit("ports") == 0
    assert "no serial ports found" in capsys.readouterr().out


# ---------------------------------------------------------------- the simulator
def test_step_on_the_simulator_writes_a_measurement(tmp_path, capsys):
    out = tmp_path / "step.csv"
    assert labkit("step", "--port", "sim", "--from", 2, "--to", 10, "--duration", 3, "--out", out) == 0
    text = capsys.readouterr().out
    assert "60 samples, 0 lost" in text and str(out) in text
    df = load_measurement(out)
    header_row = [x for x in open(out).read().splitlines() if not x.startswith("#")][0]
    assert header_row == "t,u,omega,counts,i,setpoint"                       # the recorder's order
    assert list(df.columns) == ["t", "u", "omega", "theta", "i", "counts", "setpoint"]   # load_measurement's
    assert len(df) == 60 and df.attrs["sample_time"] == pytest.approx(0.05)
    assert df.u.iloc[0] == 2.0 and df.u.iloc[-1] == 10.0
    t_step = df.t[df.u == 10.0].iloc[0]
    assert t_step == pytest.approx(1.0, abs=0.051)
    assert df.omega[(df.t > t_step - 0.3) & (df.t < t_step)].mean() == pytest.approx(PARAMS.steady_speed(2), rel=0.1)
    assert df.omega.iloc[-10:].mean() == pytest.approx(PARAMS.steady_speed(10), rel=0.05)
    header = [x for x in open(out).read().splitlines() if x.startswith("#")]
    assert "# experiment: step 2 V -> 10 V at 1 s" in header and "# command: labkit step" in header


def test_run_on_the_simulator_tracks_the_setpoint(tmp_path, capsys):
    out = tmp_path / "run.csv"
    code = labkit("run", "--port", "sim", "--kc", 0.52, "--ti", 0.157, "--setpoint", 12, "--duration", 3,
                  "--anti-windup", "back-calculation", "--out", out)
    assert code == 0
    assert "setpoint 12 rad/s" in capsys.readouterr().out
    df = load_measurement(out)
    assert len(df) == 60
    assert np.all(df.setpoint == 12.0)
    assert df.omega[df.t >= 2].mean() == pytest.approx(12.0, rel=0.03)
    meta = open(out).read()
    assert "# kc: 0.52" in meta and "# anti_windup: backcalc" in meta and "# setpoints: 0s:12" in meta


@pytest.mark.parametrize("argv, fragment", [
    (["step", "--port", "sim", "--at", 5, "--duration", 3], "--at"),
    (["step", "--port", "sim", "--to", 30], "supply"),
    (["step", "--port", "sim", "--sample-time", 0.0123], "whole number of milliseconds"),
    (["run", "--port", "sim", "--kc", -1, "--ti", 0.15, "--setpoint", 5], "kc must be > 0"),
    (["run", "--port", "sim", "--kc", 1, "--ti", 0.15, "--setpoint", 5, "--anti-windup", "sometimes"], "anti_windup"),
])
def test_bad_options_are_one_line_errors(argv, fragment, tmp_path, capsys):
    assert labkit(*argv, "--out", tmp_path / "x.csv") == 2
    assert fragment in one_error_line(capsys, argv[0])


def test_wrong_port_and_no_board(monkeypatch, tmp_path, capsys):
    assert labkit("step", "--port", "/dev/labkit-none", "--out", tmp_path / "x.csv") == 2
    assert "cannot open serial port '/dev/labkit-none'" in one_error_line(capsys, "step")
    fake_ports(monkeypatch, [])
    assert labkit("run", "--kc", 1, "--ti", 0.1, "--setpoint", 5, "--out", tmp_path / "y.csv") == 2
    assert "no Arduino motor board found" in one_error_line(capsys, "run")


# ---------------------------------------------------------------- a scripted board
def test_board_unplugged_mid_run_is_one_line_and_keeps_the_samples(tmp_path, capsys):
    out = tmp_path / "unplugged.csv"
    board = FakeBoard(stream_period=0.005, vanish_after=40)
    try:
        assert labkit("step", "--port", board.port, "--duration", 5, "--out", out) == 2
        line = one_error_line(capsys, "step")
        assert "lost the connection" in line and str(out) in line
        rows = csv_rows(out)
        sent = [int(x.split()[3]) for x in board.emitted]
        assert 10 < len(rows) < 40
        assert [int(r[3]) for r in rows] == sent[-len(rows):]     # every line up to the end is there
    finally:
        board.close()


def test_ctrl_c_leaves_zero_volts_and_exits_130(tmp_path):
    out = tmp_path / "interrupted.csv"
    board = FakeBoard(stream_period=0.02)
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "labkit.cli", "step", "--port", board.port, "--duration", "30", "--out", str(out)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        )
        assert board.wait_for(lambda r: "V 2.000" in r, timeout=30), board.received
        assert board.wait_for(lambda r: len(r) > r.index("V 2.000") + 2, timeout=10)  # running (pings)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 130
        assert "interrupted" in err and "Traceback" not in err
        after = board.received[board.received.index("V 2.000"):]
        assert "STOP" in after
        assert len(csv_rows(out)) >= 1
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
        board.close()


# ---------------------------------------------------------------- the simulated Arduino
@pytest.mark.hil
def test_step_and_run_on_the_simulated_arduino(tmp_path, capsys):
    _needs_firmware()
    from labkit.hardware.hil import SimulatedArduino

    # --watchdog 2: robust against a busy CI machine stalling the test process (default 0.5 s)
    with SimulatedArduino(realtime=True) as board:
        out = tmp_path / "hil-step.csv"
        assert labkit("step", "--port", board.port, "--watchdog", 2, "--at", 0.5, "--duration", 2, "--out", out) == 0
        df = load_measurement(out)
        assert df.attrs["firmware"] == "labkit-motor 1.1.0"
        assert len(df) == 40
        assert df.omega.iloc[-8:].mean() == pytest.approx(PARAMS.steady_speed(10), rel=0.10)
        out = tmp_path / "hil-run.csv"
        assert labkit("run", "--port", board.port, "--watchdog", 2, "--kc", 0.52, "--ti", 0.157,
                      "--setpoint", 8, "--duration", 2, "--out", out) == 0
        df = load_measurement(out)
        assert df.omega[df.t >= 1.2].mean() == pytest.approx(8.0, rel=0.05)
    capsys.readouterr()
