"""Hardware-in-the-loop tests on the simulated Arduino (firmware/build/labkit-hil).

The real firmware runs on simavr's ATmega328P; the harness integrates labkit's
motor model and logs the true motor state (the "truth log"). These tests talk
to the firmware with raw pyserial over the harness's pty, as the protocol
(firmware/PROTOCOL.md) specifies, and judge it by the truth log. They run the
simulation unthrottled (``realtime=False``) and time everything by simulated
time, except the one test of real-time pacing.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from labkit.errors import SimulatorError
from labkit.hardware.hil import SimulatedArduino, build_dir, read_truth_log
from labkit.motor.params import EMG30, lab_motor
from labkit.motor.sim import simulate

pytestmark = pytest.mark.hil

PARAMS = lab_motor()
CPR = PARAMS.counts_per_rev


@pytest.fixture(autouse=True)
def _built():
    for name in ("labkit-hil", "labkit_motor.elf"):
        if not (build_dir() / name).is_file():
            pytest.fail(f"{build_dir() / name} is missing: run `make firmware` (make test does it first).")


class Link:
    """Raw protocol v1 over pyserial: commands, replies, and the D/F/# lines in between."""

    def __init__(self, port: str, wall_timeout: float = 20.0):
        self.ser = serial.Serial(port, 115200, timeout=0.02)
        self.buf = b""
        self.samples: list[list[int]] = []   # D lines as ints: seq t_ms counts u_mV i_mA sp fault
        self.faults: list[str] = []
        self.banners: list[str] = []
        self.other: list[str] = []           # e.g. the tail of a banner that arrived as we opened
        self.wall_timeout = wall_timeout

    def close(self):
        self.ser.close()

    def _lines(self):
        while True:
            n = self.buf.find(b"\n")
            if n >= 0:
                line, self.buf = self.buf[:n].decode("ascii", "replace"), self.buf[n + 1:]
                yield line
                continue
            self.buf += self.ser.read(max(1, self.ser.in_waiting))
            yield None   # no complete line yet (lets callers check their deadline)

    def _note(self, line: str) -> bool:
        """Record a non-reply line; True if it was one."""
        if line.startswith("D ") and len(line.split()) == 8:
            self.samples.append([int(v) for v in line.split()[1:]])
        elif line.startswith("F "):
            self.faults.append(line)
        elif line.startswith("#"):
            self.banners.append(line)
        elif line.startswith(("OK ", "ERR ")):
            return False
        else:
            self.other.append(line)
        return True

    def send_raw(self, data: bytes) -> str:
        self.ser.write(data)
        deadline = time.monotonic() + self.wall_timeout
        for line in self._lines():
            if line is None:
                if time.monotonic() > deadline:
                    raise AssertionError(f"no reply to {data!r}")
                continue
            if not self._note(line):
                return line

    def cmd(self, line: str) -> str:
        return self.send_raw((line + "\n").encode("ascii"))

    def wait(self, until) -> None:
        """Read lines until until(self) is true.

        The condition is checked before the next line is taken, never after: a line taken
        from the buffer is always recorded (checking after taking it dropped that line
        whenever the host had fallen behind, e.g. on a loaded machine)."""
        deadline = time.monotonic() + self.wall_timeout
        lines = self._lines()
        while not until(self):
            line = next(lines)
            if line is None:
                if time.monotonic() > deadline:
                    raise AssertionError(f"timed out; last samples {self.samples[-3:]}, faults {self.faults}")
                continue
            if not self._note(line):
                raise AssertionError(f"unexpected line {line!r}")

    def wait_ms(self, ms: int) -> None:
        """Wait for ms of device time (needs STREAM 1)."""
        self.wait(lambda s: bool(s.samples))
        t_end = self.samples[-1][1] + ms
        self.wait(lambda s: s.samples[-1][1] >= t_end)


def _board(tmp_path, **kw) -> SimulatedArduino:
    kw.setdefault("realtime", False)
    kw.setdefault("truth_log", tmp_path / "truth.csv")
    return SimulatedArduino(kw.pop("params", PARAMS), **kw)


def _speed(samples, t_from, t_to) -> float:
    """Mean speed [rad/s] from the counts of the D lines with t_from <= t_ms <= t_to."""
    s = np.array([x for x in samples if t_from <= x[1] <= t_to])
    return (s[-1, 2] - s[0, 2]) * 2 * math.pi / CPR / ((s[-1, 1] - s[0, 1]) / 1000)


def test_id_and_boot_banner(tmp_path):
    with _board(tmp_path) as board:
        link = Link(board.port)
        reply = link.cmd("ID")
        assert reply == "OK ID labkit-motor 1.1.0 drv=MC33926 cpr=360 vsup=12000 ts=50 wd=500"
        assert link.cmd("PING") == "OK PING"
        # opening the port flushes what the board said before; a reset shows the whole banner
        board.reset_board()
        link.wait(lambda s: s.banners)
        assert link.banners[-1] == "# labkit-motor 1.1.0 ready"
        assert link.cmd("ID") == reply
        link.close()


def test_open_loop_step_2_to_10_volts(tmp_path):
    with _board(tmp_path) as board:
        link = Link(board.port)
        assert link.cmd("WD 5000") == "OK WD 5000"
        assert link.cmd("STREAM 1") == "OK STREAM 1"
        u_lo = int(link.cmd("V 2").split()[2]) / 1000
        link.wait_ms(1500)
        t_step = link.samples[-1][1]
        u_hi = int(link.cmd("V 10").split()[2]) / 1000
        link.wait_ms(2000)
        t_end = link.samples[-1][1]
        assert link.cmd("STOP") == "OK STOP"
        link.close()
    s = np.array(link.samples)
    # one line per 50 ms, none lost
    assert np.all(np.diff(s[:, 0]) == 1) and np.all(np.diff(s[:, 1]) == 50)
    w_lo = _speed(link.samples, t_step - 500, t_step)
    w_hi = _speed(link.samples, t_end - 500, t_end)
    assert w_lo == pytest.approx(PARAMS.steady_speed(u_lo), rel=0.10)
    assert w_hi == pytest.approx(PARAMS.steady_speed(u_hi), rel=0.10)
    # in fact much closer: the same physics, only encoder quantisation
    assert w_hi == pytest.approx(PARAMS.steady_speed(u_hi), rel=0.01)
    # current sense (A0, 525 mV/A, 10-bit ADC: ~9.3 mA steps) against Eq. (1) at steady state
    i_ss = (u_hi - PARAMS.Ks * PARAMS.steady_speed(u_hi)) / PARAMS.Ra
    assert np.mean(s[-5:, 4]) / 1000 == pytest.approx(i_ss, abs=0.012)
    # the reported voltage is the applied one, from the first sample after the step on
    first_hi = np.flatnonzero(s[:, 3] == round(u_hi * 1000))[0]
    assert s[first_hi - 1, 3] == round(u_lo * 1000) and s[first_hi - 1, 1] >= t_step
    assert set(s[first_hi:, 3]) == {round(u_hi * 1000)}


def test_harness_physics_is_labkits(tmp_path):
    """The harness's motor, driven by the firmware's real voltage, matches labkit.motor.sim."""
    step = 50e-6
    with _board(tmp_path, params=EMG30, truth_period=step) as board:   # log every physics step
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        for v in ("V 3", "V 11", "V -6", "V 0.4"):   # 0.4 V: below breakaway, the shaft sticks
            link.cmd(v)
            link.wait_ms(400)
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    t, v = truth["t"].to_numpy(), truth["v"].to_numpy()
    # row k: the state at t[k] after v[k] was applied over the step before it; labkit
    # holds u[k] over [t[k], t[k+1]), so it gets the next row's voltage
    ref = simulate(EMG30, np.append(v[1:], v[-1]), t, dt=step)
    w, w_ref = truth["omega"].to_numpy(), ref["omega"].to_numpy()
    assert np.max(np.abs(w - w_ref)) < 1e-3 * np.max(np.abs(w_ref))
    np.testing.assert_allclose(truth["i"], ref["i"], atol=1e-3 * truth["i"].abs().max())
    assert np.all(w[-100:] == 0.0)                     # stuck at 0.4 V, as labkit's model
    assert abs(truth["counts"].iloc[-1] - ref["counts"].iloc[-1]) <= 1


def test_no_lost_counts_at_full_speed(tmp_path):
    with _board(tmp_path, params=EMG30) as board:     # the light load: fastest
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("TS 20")
        link.cmd("STREAM 1")
        link.cmd("V 12")
        link.wait_ms(1500)
        link.cmd("V -12")
        link.wait_ms(1000)
        assert link.samples[-1][3] == -12000 and link.samples[-1][4] < 0   # current signed by direction
        link.cmd("STOP")
        link.wait_ms(600)                             # coasts to a stop
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    top = truth["omega"].abs().max()
    assert top > 21.0                                 # ~22 rad/s, ~1260 counts/s
    assert truth["omega"].iloc[-1] == 0.0
    assert link.samples[-1][2] == truth["counts"].iloc[-1]     # every edge counted, both ways
    assert link.samples[-1][2] != 0


def _imc_gains(params):
    """IMC (paper Eq. 7) with tau_cl = tau and no dead time: Kc = 1/K, Ti = tau."""
    return 1.0 / params.static_gain, params.tau_mechanical


def test_onboard_pi_tracks_its_setpoint(tmp_path):
    kc, ti = _imc_gains(PARAMS)
    with _board(tmp_path) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        link.cmd("V 3")
        link.wait_ms(500)
        u_before = link.samples[-1][3]
        assert link.cmd(f"PI {kc:.6f} {ti:.6f} conditional") == "OK PI"
        assert link.cmd("SP 10") == "OK SP 10000"
        n0 = len(link.samples)
        link.wait_ms(3000)
        link.cmd("STOP")
        link.close()
    s = np.array(link.samples[n0:])
    assert s[0, 3] == u_before                         # bumpless: starts at the present voltage
    assert np.all(s[:, 5] == 10000)                    # setpoint reported
    t_end = s[-1, 1]
    assert _speed(link.samples, t_end - 1000, t_end) == pytest.approx(10.0, rel=0.02)
    assert np.all(np.abs(s[-20:, 3]) < 12000)          # not saturated at the end


def _overshoot(tmp_path, mode: str) -> float:
    """Overshoot [rad/s] of a 0 -> 19 rad/s setpoint step with a fast PI (tau_cl = tau/3)."""
    kc, ti = _imc_gains(PARAMS)
    with _board(tmp_path / mode) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        link.cmd(f"PI {3 * kc:.6f} {ti:.6f} {mode}")
        link.cmd("SP 19")                              # needs ~10.5 V; the rise saturates at 12 V
        link.wait_ms(2500)
        link.close()
    return read_truth_log(tmp_path / mode / "truth.csv")["omega"].max() - 19.0


def test_onboard_anti_windup(tmp_path):
    for mode in ("none", "conditional", "backcalc"):
        (tmp_path / mode).mkdir()
    # without anti-windup the integral winds up while the output saturates and the
    # speed overshoots (the paper's Fig. 6a); conditional integration fixes it (Fig. 6b),
    # and so does back-calculation
    over_none = _overshoot(tmp_path, "none")
    assert over_none > 0.6
    assert _overshoot(tmp_path, "conditional") < 0.4 * over_none
    assert _overshoot(tmp_path, "backcalc") < 0.4 * over_none


def test_watchdog_stops_the_motor_within_500_ms(tmp_path):
    with _board(tmp_path) as board:
        link = Link(board.port)
        assert link.cmd("STREAM 1") == "OK STREAM 1"
        assert link.cmd("V 8") == "OK V 8010"
        # the host goes silent
        link.wait(lambda s: s.faults)
        assert link.faults == ["F 1 watchdog"]
        link.wait_ms(300)
        assert link.samples[-1][3] == 0 and link.samples[-1][6] == 1
        assert link.faults == ["F 1 watchdog"]         # sent once
        assert link.cmd("V 5").startswith("ERR 5 ")
        assert link.cmd("CLR") == "OK CLR"
        assert link.samples[-1][3] == 0                # stays at 0 V after CLR ...
        assert link.cmd("V 5") == "OK V 5010"          # ... until the next V
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    t, v = truth["t"].to_numpy(), truth["v"].to_numpy()
    on = np.flatnonzero(v > 7.9)[0]                    # V 8 took effect (within 1 ms of its OK)
    off = on + np.flatnonzero(v[on:] == 0.0)[0]
    silent = t[off] - t[on]
    assert 0.495 <= silent <= 0.501, f"watchdog stopped the motor {silent * 1e3:.1f} ms after the last command"
    assert np.all(v[on:off] > 7.9)


MALFORMED = [
    (b"v 5\n", 1), (b"HELLO\n", 1), (b"V\t5\n", 1), (b"V 5\x00\n", 1), (b"\xff\xfe\x00garbage\n", 1),
    (b"V\n", 2), (b"V 1 2\n", 2), (b"V 1e3\n", 2), (b"V inf\n", 2), (b"V nan\n", 2), (b"V 0x10\n", 2),
    (b"V 1.2.3\n", 2), (b"TS 5.5\n", 2), (b"PI 1 0.1\n", 2), (b"PI 1 0.1 back-calculation\n", 2),
    (b"ID now\n", 2), (b"STOP 0\n", 2), (b"V 99999999999\n", 3), (b"SP 1000.5\n", 3), (b"TS 0\n", 3),
    (b"TS 1001\n", 3), (b"WD 10\n", 3), (b"STREAM 2\n", 3), (b"PI 0 0.1 none\n", 3),
    (b"PI 1 0.1 backcalc 0\n", 3), (b"V " + b"1" * 70 + b"\n", 4), (b"X" * 200 + b"\r\n", 4),
]


def test_malformed_lines_get_err_and_do_not_actuate(tmp_path):
    with _board(tmp_path) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        assert link.cmd("V 6") == "OK V 6000"
        link.wait_ms(100)
        for data, code in MALFORMED:
            reply = link.send_raw(data)
            assert reply.startswith(f"ERR {code} "), (data, reply)
        # a partial line of garbage, then a newline: one ERR, then the link works
        link.ser.write(b"\x01\x02 V 9")
        assert link.send_raw(b"\n").startswith("ERR 1 ")
        assert link.cmd("PING") == "OK PING"
        link.wait_ms(100)
        n_garbage = len(link.samples)
        assert link.cmd("STOP") == "OK STOP"
        # STOP acts at the next 1 ms tick: see it happen before the harness is stopped
        link.wait(lambda s: s.samples[-1][3] == 0)
        link.close()
    assert {s[3] for s in link.samples[2:n_garbage]} == {6000}
    truth = read_truth_log(tmp_path / "truth.csv")
    v = truth["v"].to_numpy()
    on = np.flatnonzero(v > 5.9)[0]
    off = on + np.flatnonzero(v[on:] == 0.0)[0]
    assert np.all(v[on:off] == 6.0)                    # never moved while the garbage came in
    assert truth["t"].iloc[off] - truth["t"].iloc[on] > 0.2


def test_driver_fault_latches_and_clears(tmp_path):
    with _board(tmp_path, fault_for=0.02) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        link.cmd("V 6")
        link.wait_ms(200)
        board.inject_driver_fault()                    # nSF low for 20 ms
        link.wait(lambda s: s.faults)
        assert link.faults == ["F 2 driver"]
        link.wait_ms(100)
        assert link.samples[-1][3] == 0 and link.samples[-1][6] == 2
        assert link.cmd("V 6").startswith("ERR 5 ")
        assert link.cmd("SP 3").startswith("ERR 5 ")
        assert link.cmd("CLR") == "OK CLR"
        assert link.cmd("V 6") == "OK V 6000"
        link.wait_ms(200)
        assert link.samples[-1][3] == 6000 and link.samples[-1][6] == 0
        link.close()
    truth = read_truth_log(tmp_path / "truth.csv")
    low = np.flatnonzero(truth["nsf"].to_numpy() == 0)[0]
    off = np.flatnonzero(truth["v"].to_numpy()[low:] == 0.0)[0]
    # the bridge output stops at once; the firmware latches within its 2 ms debounce
    assert truth["t"].iloc[low + off] - truth["t"].iloc[low] <= 0.003
    assert truth["v"].iloc[-1] == 6.0


def test_fault_at_option_and_board_reset(tmp_path):
    with _board(tmp_path, fault_at=0.3) as board:
        link = Link(board.port)
        link.cmd("STREAM 1")
        link.cmd("WD 5000")
        link.wait(lambda s: s.faults)
        assert link.faults == ["F 2 driver"]
        link.cmd("CLR")
        link.cmd("V 4")
        link.wait_ms(200)
        seq_before = link.samples[-1][0]
        board.reset_board()
        link.wait(lambda s: len(s.banners) >= 1)       # the boot banner
        assert link.banners[-1] == "# labkit-motor 1.1.0 ready"
        reply = link.cmd("ID")                         # settings back to defaults
        assert reply.endswith("ts=50 wd=500")
        link.cmd("STREAM 1")
        link.wait(lambda s: s.samples[-1][0] < seq_before)
        assert link.samples[-1][3] == 0                 # boots at 0 V
        link.close()


def test_l6207_build(tmp_path):
    with _board(tmp_path, driver="l6207") as board:
        link = Link(board.port)
        # WD first, as in the other tests: the first OK arms the 500 ms watchdog, and the fast
        # simulation can pass 500 ms before a busy host sends its second line (fault latched)
        link.cmd("WD 5000")
        assert link.cmd("ID").startswith("OK ID labkit-motor 1.1.0 drv=L6207 ")
        link.cmd("STREAM 1")
        for volts in (8, -5):
            u = int(link.cmd(f"V {volts}").split()[2]) / 1000
            link.wait_ms(1200)
            t = link.samples[-1][1]
            assert _speed(link.samples, t - 400, t) == pytest.approx(PARAMS.steady_speed(u), rel=0.02)
        link.close()


def _truth_end(path) -> float:
    """Simulated time [s] of the last complete row of a truth log (-1 if none yet)."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        f.seek(max(0, f.tell() - 512))
        rows = f.read().split(b"\n")[:-1]         # the harness flushes every 50 ms: drop a partial tail
    for row in reversed(rows):
        try:
            return float(row.split(b",")[0])
        except ValueError:                        # the header
            continue
    return -1.0


@pytest.mark.parametrize("mode, ts_ms", [("fast", 10), ("realtime", 4)])
def test_a_host_that_stops_reading_loses_no_line(tmp_path, mode, ts_ms):
    """The host stops reading while the board streams; the harness stops the simulation until the
    host reads again, rather than dropping lines, so the board's clock stands still. The stall is
    wall-clock time on purpose: it is what a busy host does, and the truth log shows whether and
    when the simulation waited.

    * --fast at Ts = 10 ms: the harness asks the pty how much the host has not read (FIONREAD)
      and waits above about 1 kB, so the board runs at most some 40 lines ahead of its host: a
      stalled host never lets it run seconds ahead and trip the watchdog (the pty alone holds
      ~20 kB: 7 s of device time at this rate).
    * --realtime at Ts = 4 ms (~9 kB per second, near what 115200 baud carries): the pty fills,
      the bridge's own backlog grows past 4 kB, and the harness waits for it."""
    truth = tmp_path / "truth.csv"
    with _board(tmp_path, truth_period=0.01, realtime=mode == "realtime") as board:
        link = Link(board.port)
        assert link.cmd("WD 5000") == "OK WD 5000"
        assert link.cmd(f"TS {ts_ms}") == f"OK TS {ts_ms}"
        assert link.cmd("STREAM 1") == "OK STREAM 1"
        link.wait(lambda s: len(s.samples) >= 10)
        # the host stops reading for at least 1.5 s, until the simulation has stood still for 1 s
        start = time.monotonic()
        t_stall = t_dev = _truth_end(truth)
        still_since = time.monotonic()
        while time.monotonic() - start < 12.0:
            time.sleep(0.05)
            now, t = time.monotonic(), _truth_end(truth)
            if t != t_dev:
                t_dev, still_since = t, now
            elif now - still_since >= 1.0 and now - start >= 1.5:
                break
        stood_still = time.monotonic() - still_since
        # the host is back: a command first (the watchdog counts device time since the last one; the
        # reply comes after every line the board waited with), then everything and 0.5 s more
        assert link.cmd("PING") == "OK PING"
        link.wait(lambda s: s.samples[-1][1] >= 1000 * t_dev + 500)
        assert link.cmd("STREAM 0") == "OK STREAM 0"
        link.close()
        os.kill(board.pid, signal.SIGTERM)        # the harness prints its statistics as it stops
        assert board.wait(10) == 0
        stats = [ln for ln in board.log_tail(5).split(" | ") if "stopped at" in ln][0]
    s = np.array(link.samples)
    # every line arrived: no sequence gap, the device clock contiguous
    assert np.all(np.diff(s[:, 0]) == 1), f"lost lines after seq {s[np.flatnonzero(np.diff(s[:, 0]) != 1), 0]}"
    assert np.all(np.diff(s[:, 1]) == ts_ms)
    assert not link.faults, link.faults            # the watchdog never saw the host as gone
    # because the board waited for the host (not because the host was fast enough)
    assert stood_still >= 1.0, f"the simulation never stood still (truth log at t = {t_dev:.3f} s)"
    waits = int(stats.split("waited ")[1].split()[0])
    backlog = int(stats.split("max backlog ")[1].split(",")[0])
    unread = int(stats.split("max unread ")[1].split(",")[0])
    assert waits >= 1, stats
    if mode == "fast":
        # at most about 1 kB unread (some 40 lines, 0.4 s of device time) while the host did not read
        assert t_dev - t_stall <= 1.0, (t_stall, t_dev, stats)
        assert unread <= 1024 + 256 + 64 and backlog < 4096, stats
    else:
        assert backlog > 4096, stats


def test_realtime_pacing(tmp_path):
    with _board(tmp_path, realtime=True, truth_log=None) as board:
        link = Link(board.port)
        link.cmd("WD 5000")
        link.cmd("STREAM 1")
        link.wait(lambda s: s.samples)
        t0_dev, t0_wall = link.samples[-1][1], time.monotonic()
        link.wait_ms(1500)
        rate = (link.samples[-1][1] - t0_dev) / 1000 / (time.monotonic() - t0_wall)
        link.close()
    assert rate == pytest.approx(1.0, abs=0.06)


def test_two_harnesses_at_once(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    with _board(tmp_path / "a") as a, _board(tmp_path / "b", params=EMG30) as b:
        assert a.port != b.port
        la, lb = Link(a.port), Link(b.port)
        assert la.cmd("ID").startswith("OK ID labkit-motor")
        assert lb.cmd("V 3") == "OK V 3000"
        la.close()
        lb.close()
    assert not a.alive and not b.alive


def test_missing_build_says_make_firmware(tmp_path, monkeypatch):
    monkeypatch.setenv("LABKIT_FIRMWARE_BUILD", str(tmp_path))
    with pytest.raises(SimulatorError, match="run `make firmware`"):
        SimulatedArduino().start()


def test_parameters_the_firmware_cannot_follow_are_refused():
    from labkit.errors import ParameterError
    from labkit.motor.effects import LoadTorque
    from labkit.motor.model import MotorModel

    with pytest.raises(ParameterError, match="v_supply = 24.0"):
        SimulatedArduino(PARAMS.replace(v_supply=24.0))
    with pytest.raises(ParameterError, match="counts_per_rev = 720"):
        SimulatedArduino(PARAMS.replace(counts_per_rev=720))
    with pytest.raises(ParameterError, match="load_torque"):
        SimulatedArduino(MotorModel(PARAMS).with_effects(LoadTorque(T_load=0.01)))
    assert SimulatedArduino(MotorModel(PARAMS)).params == PARAMS


def test_harness_requires_labkit_parameters():
    r = subprocess.run([str(build_dir() / "labkit-hil"), "--firmware", str(build_dir() / "labkit_motor.elf")],
                       capture_output=True, text=True, timeout=20)
    assert r.returncode == 2
    assert "missing --Ra" in r.stderr and "labkit hil" in r.stderr


def test_cli_hil_runs_until_ctrl_c(tmp_path):
    link = tmp_path / "uno"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "labkit.cli", "hil", "--fast", "--link", str(link)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        first = p.stdout.readline()
        assert " on /dev/pts/" in first, first + p.stderr.read()
        assert os.path.realpath(link) == first.split(" on ")[1].strip()
        lk = Link(str(link))
        assert lk.cmd("PING") == "OK PING"
        lk.close()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=20)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert "Traceback" not in err
    assert "stopped" in out
    assert not link.exists()
