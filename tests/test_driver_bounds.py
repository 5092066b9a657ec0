"""The serial driver checks what the board says (issue 20, item 4): every sample against physical bounds.

A sample outside :mod:`labkit.hardware.bounds` (|u| above the supply + 10 %, a speed beyond 3x the
no-load speed, counts jumping further than that speed allows, time not advancing by about Ts, an
absurd current, setpoint or fault code) stops the run at 0 V with one error naming that sample.
Against a fake board over a pty (:class:`test_serial_driver.FakeBoard`, deterministic: it sends a line
only when told), through ``labkit step`` (one line, exit 2), and on the simulated Arduino (the real
firmware) with a man in the middle rewriting one sample line.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

import pytest

from labkit.cli import main
from labkit.errors import ImplausibleSample
from labkit.hardware.bounds import SampleBounds
from labkit.hardware.serial_motor import SerialMotor
from test_serial_driver import FakeBoard, _needs_firmware, connect, csv_rows

#: (name, how the bad line differs from a good one): each breaks one bound of labkit.hardware.bounds
BAD = {
    "u-a-million-volts": dict(u_mv=10**9),
    "u-just-over-supply-plus-10-percent": dict(u_mv=13_300),
    "counts-jump-2-to-the-31": dict(dcounts=2**31 - 1),
    "counts-faster-than-3x-no-load": dict(dcounts=400),        # 400 counts in 50 ms: 140 rad/s
    "time-backwards": dict(t_ms=-500),
    "time-stands-still": dict(t_ms=-50),
    "time-jumps-a-second": dict(t_ms=1000),
    "current-a-kiloamp": dict(i_ma=10**6),
    "setpoint-absurd": dict(sp_mrad=10**8),
    "fault-code-unknown": dict(fault=9),
}


def bad_line(board: FakeBoard, *, u_mv=None, dcounts=None, t_ms=0, i_ma=None, sp_mrad=None, fault=None) -> str:
    """The next sample line with one field made impossible (``t_ms``: added to its time)."""
    line = board.sample_line(dcounts=10 if dcounts is None else 0)
    f = line.split()
    if u_mv is not None:
        f[4] = str(u_mv)
    if dcounts is not None:
        f[3] = str(int(f[3]) + dcounts)
    f[2] = str(int(f[2]) + t_ms)
    if i_ma is not None:
        f[5] = str(i_ma)
    if sp_mrad is not None:
        f[6] = str(sp_mrad)
    if fault is not None:
        f[7] = str(fault)
    return " ".join(f)


@pytest.mark.parametrize("kind", sorted(BAD))
def test_an_impossible_sample_stops_the_run_at_zero_volts_naming_it(kind, tmp_path):
    board = FakeBoard()
    out = tmp_path / "run.csv"
    try:
        m = connect(board)
        m.record_to(out)
        m.set_voltage(6.0)
        good = board.emit(3)
        line = bad_line(board, **BAD[kind])
        board.send(line)
        board.emit(2)                              # after the bad line nothing more is taken
        got = [m.read(2) for _ in range(3)]
        assert [s.seq for s in got] == [int(x.split()[1]) for x in good]
        with pytest.raises(ImplausibleSample) as err:
            m.read(2)
        msg = str(err.value)
        assert repr(line) in msg and "motor commanded to 0 V" in msg and str(out) in msg
        assert board.wait_for(lambda r: "STOP" in r[r.index("V 6.000"):]), board.received
        assert board.u_mv == 0                     # the board was told to stop, at once
        with pytest.raises(ImplausibleSample):     # and nothing else is commanded any more
            m.set_voltage(3.0)
        with pytest.raises(ImplausibleSample):
            m.latest(0.2)
        m.close()
        assert len(csv_rows(out)) == 3             # the impossible sample is not in the recording
        assert "# status: complete" not in out.read_text()
    finally:
        board.close()


def test_samples_within_the_bounds_are_taken():
    """Gaps (lost lines), a wrapping sequence number, the full supply and a fast shaft are all possible."""
    b = FakeBoard()
    b.seq = (1 << 32) - 2
    try:
        with connect(b) as m:
            b.u_mv = 12_000
            b.emit(2, dcounts=120)                 # 120 counts in 50 ms: 42 rad/s, under 3 x 23.5
            b.sample_line()                        # one line lost: 2 periods, twice the counts
            b.emit(1, dcounts=-120)
            got = [m.read(2) for _ in range(3)]
            assert m.lost_samples == 1 and m.error is None and [s.u for s in got] == [12.0] * 3
    finally:
        b.close()


def test_the_bounds_follow_the_board_and_the_motor():
    from labkit.motor.params import EMG30

    b = SampleBounds(0.05, 360, 12.0, EMG30)
    assert b.max_speed == pytest.approx(3 * 12.0 / EMG30.Ks)
    assert b.check_values(13.2, 0, 0, 0) is None and "supply" in b.check_values(13.3, 0, 0, 0)
    assert b.check_step(50, 1, b.max_counts(1)) is None and "encoder count" in b.check_step(50, 1, b.max_counts(1) + 1)
    assert b.check_step(150, 3, 0) is None and "advanced by 100 ms" in b.check_step(100, 3, 0)
    fast = SampleBounds(0.05, 360, 24.0, EMG30)     # a 24 V board: twice the speed is possible
    assert fast.check_step(50, 1, b.max_counts(1) + 1) is None


class LyingBoard(FakeBoard):
    """Streams by itself and, from its ``lie_after``-th line on, reports a million volts."""

    def __init__(self, lie_after: int, **kw) -> None:
        self.lie_after = lie_after
        self.lines = 0
        super().__init__(stream_period=0.01, **kw)

    def sample_line(self, **kw) -> str:
        line = super().sample_line(**kw)
        self.lines += 1
        if self.lines > self.lie_after:
            f = line.split()
            f[4] = "1000000000"
            return " ".join(f)
        return line


def test_labkit_step_on_an_absurd_board_is_one_line_and_zero_volts(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    board = LyingBoard(lie_after=12)
    try:
        code = main(["step", "--port", board.port, "--duration", "3", "--out", "step.csv"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, err
        assert err[0].startswith("labkit step: error: the board on") and "impossible sample" in err[0]
        assert "1000000000" in err[0] and "0 V" in err[0]
        assert board.u_mv == 0 and "STOP" in board.received[-4:]
        text = (tmp_path / "step.csv").read_text()
        assert "# status: running" in text and "# status: complete" not in text
        assert "1000000" not in text                # no absurd value was recorded
    finally:
        board.close()


# ---------------------------------------------------------------- the real firmware, one line rewritten on the way
class Tamper:
    """A pty between the driver and the simulated Arduino: passes every byte, except that the
    ``nth`` sample line from the board gets ``u = 1000000 mV``."""

    def __init__(self, board_port: str, nth: int) -> None:
        self.board = os.open(board_port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.board)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.nth, self.seen, self.rewritten = nth, 0, None
        self.alive = True
        self.from_host: list[bytes] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        buf = b""
        while self.alive:
            r, _, _ = select.select([self.master, self.board], [], [], 0.05)
            try:
                if self.master in r:
                    data = os.read(self.master, 4096)
                    self.from_host.append(data)
                    os.write(self.board, data)
                if self.board in r:
                    buf += os.read(self.board, 4096)
                    while b"\n" in buf:
                        line, buf = buf.split(b"\n", 1)
                        if line.startswith(b"D "):
                            self.seen += 1
                            if self.seen == self.nth:
                                f = line.split()
                                f[4] = b"1000000"
                                line = b" ".join(f)
                                self.rewritten = line.decode().strip()
                        os.write(self.master, line + b"\n")
            except OSError:
                return

    def close(self) -> None:
        self.alive = False
        time.sleep(0.1)
        for fd in (self.master, self.slave, self.board):
            os.close(fd)


@pytest.mark.hil
def test_on_the_simulated_arduino_a_rewritten_sample_stops_the_real_firmware(tmp_path):
    from labkit.hardware.hil import SimulatedArduino

    _needs_firmware()
    with SimulatedArduino(realtime=True, truth_log=tmp_path / "truth.csv", truth_period=0.005) as arduino:
        tamper = Tamper(arduino.port, nth=40)
        try:
            m = SerialMotor(tamper.port, watchdog=5.0)
            m.set_voltage(8.0)
            n = 0
            with pytest.raises(ImplausibleSample, match="impossible sample") as err:
                while True:
                    s = m.read(5)
                    n += 1
                    assert abs(s.u) <= 12.0 * 1.1 and s.fault == 0   # the real samples pass the bounds
            assert tamper.rewritten and repr(tamper.rewritten) in str(err.value)
            m.close()
            assert n >= 30                          # the real board's samples up to the rewritten one
            time.sleep(0.3)
        finally:
            tamper.close()
        truth = arduino.read_truth()
    assert b"STOP" in b"".join(tamper.from_host)
    assert truth["v"].iloc[-5:].abs().max() < 0.05      # the firmware really applied 0 V
    assert truth["v"].abs().max() > 7.0                 # (after running at 8 V)
