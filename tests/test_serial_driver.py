"""The serial driver (labkit.hardware.serial_motor) and port discovery (labkit.hardware.ports).

Deterministic cases run against :class:`FakeBoard`, a scripted peer on a pty
(``os.openpty()``) that answers protocol v1 like the firmware and sends sample
lines only when a test tells it to, so nothing depends on timing. The same
cases against the real firmware on the simulated Arduino are at the end
(marked ``hil``).
"""

from __future__ import annotations

import math
import os
import random
import select
import signal
import subprocess
import sys
import threading
import time
import tty
from types import SimpleNamespace

import numpy as np
import pytest
import serial

from labkit.hardware import serial_motor
from labkit.hardware.hil import SimulatedArduino, build_dir
from labkit.hardware.interface import Sample
from labkit.errors import (
    DeviceError,
    DeviceFault,
    DeviceReset,
    DeviceTimeout,
    FirmwareVersionError,
    ParameterError,
    PortLost,
)
from labkit.hardware.ports import find_board, list_ports
from labkit.hardware.serial_motor import SerialMotor


class FakeBoard:
    """A scripted protocol-v1 peer on a pty.

    It answers every command line as the firmware would (``OK ...``), records
    what it received, and sends a sample line only on :meth:`emit` (plus one
    on ``STREAM 1``, which the driver waits for). ``stream_period`` makes it
    stream by itself (for the subprocess tests).
    """

    def __init__(self, version: str = "1.0.0", *, cpr: int = 360, vsup_mv: int = 12000, answer_id: bool = True,
                 ignore: tuple = (), stream_period: float | None = None, boot: str | None = None,
                 vanish_after: int | None = None) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.version, self.cpr, self.vsup_mv = version, cpr, vsup_mv
        self.answer_id = answer_id
        self.ignore = set(ignore)
        self.replies: dict[str, str] = {}      # command word -> scripted reply line
        self.received: list[str] = []
        self.times: list[float] = []
        self.cond = threading.Condition()
        self.seq, self.t_ms, self.counts = 0, 0, 0
        self.u_mv, self.sp_mrad, self.fault = 0, 0, 0
        self.streaming = False
        self.alive = True
        self.stream_period = stream_period
        self.vanish_after = vanish_after        # streaming: pull the cable after this many lines
        self.emitted: list[str] = []
        self._wlock = threading.Lock()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()
        if stream_period:
            threading.Thread(target=self._stream, daemon=True).start()
        # "bootloader": the first ID is eaten by the bootloader, then the sketch boots (banner);
        # "late-reset": the first ID is answered, then the board resets (port-open race)
        self.boot = boot
        self.ids = 0

    # --- sending -------------------------------------------------------
    def send(self, data) -> None:
        if isinstance(data, str):
            data = (data + "\n").encode()
        with self._wlock:
            if self.alive:
                os.write(self.master, data)

    def sample_line(self, *, seq=None, dcounts=10, i_ma=150) -> str:
        if seq is not None:
            self.seq = seq
        line = f"D {self.seq} {self.t_ms} {self.counts} {self.u_mv} {i_ma} {self.sp_mrad} {self.fault}"
        self.seq = (self.seq + 1) % (1 << 32)
        self.t_ms += 50
        self.counts += dcounts
        return line

    def emit(self, n: int = 1, **kw) -> list[str]:
        lines = [self.sample_line(**kw) for _ in range(n)]
        self.send("".join(x + "\n" for x in lines).encode())
        return lines

    # --- serving -------------------------------------------------------
    def _serve(self) -> None:
        buf = b""
        while self.alive:
            try:
                r, _, _ = select.select([self.master], [], [], 0.05)
                if not r:
                    continue
                data = os.read(self.master, 1024)
            except (OSError, ValueError):
                return
            if not data:
                return
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                self._handle(line.decode(errors="replace").strip())

    def _handle(self, line: str) -> None:
        with self.cond:
            self.received.append(line)
            self.times.append(time.monotonic())
            self.cond.notify_all()
        if not line:
            return
        word, *args = line.split()
        if word in self.ignore:
            return
        if word in self.replies:
            self.send(self.replies[word])
            return
        if word == "ID":
            self.ids += 1
            if self.boot == "bootloader" and self.ids == 1:
                self.send("# labkit-motor 1.0.0 ready")
                return
            if self.answer_id:
                self.send(f"OK ID labkit-motor {self.version} drv=MC33926 cpr={self.cpr} "
                          f"vsup={self.vsup_mv} ts=50 wd=500")
            if self.boot == "late-reset" and self.ids == 2:
                self.send("# labkit-motor 1.0.0 ready")
        elif word == "V":
            mv = round(max(-self.vsup_mv, min(self.vsup_mv, float(args[0]) * 1000)))
            self.u_mv = mv
            self.send(f"OK V {mv}")
        elif word == "SP":
            self.sp_mrad = round(float(args[0]) * 1000)
            self.send(f"OK SP {self.sp_mrad}")
        elif word == "STOP":
            self.u_mv, self.sp_mrad = 0, 0
            self.send("OK STOP")
        elif word == "STREAM":
            self.send(f"OK STREAM {args[0]}")
            self.streaming = args[0] == "1"
            if self.streaming and not self.stream_period:
                self.emit(1)   # the first line, as the firmware sends within Ts
        elif word in ("TS", "WD"):
            self.send(f"OK {word} {args[0]}")
        elif word in ("PI", "CLR", "ZERO", "PING"):
            if word == "ZERO":
                self.counts = 0
            self.send(f"OK {word}")
        else:
            self.send("ERR 1 unknown command")

    def _stream(self) -> None:
        while self.alive:
            time.sleep(self.stream_period)   # the peer's own clock, not the test's
            if self.streaming:
                try:
                    self.emitted += self.emit(1)
                except OSError:
                    return
                if self.vanish_after and len(self.emitted) >= self.vanish_after:
                    self.vanish()
                    return

    # --- test helpers --------------------------------------------------
    def wait_for(self, predicate, timeout: float = 3.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: predicate(self.received), timeout)

    def commands(self, word: str) -> list[str]:
        with self.cond:
            return [x for x in self.received if x.split()[:1] == [word]]

    def vanish(self) -> None:
        """The USB cable is pulled: the pty master goes away."""
        with self._wlock:
            self.alive = False
        # let the serving thread leave its select() first: a closed fd number is soon reused
        # by the next test's pty, and a stale reader would steal its bytes
        if threading.current_thread() is not self._thread:
            self._thread.join(1.0)
        os.close(self.master)
        os.close(self.slave)

    def close(self) -> None:
        if self.alive:
            self.vanish()


@pytest.fixture
def board():
    b = FakeBoard()
    yield b
    b.close()


def connect(board, **kw) -> SerialMotor:
    kw.setdefault("reply_timeout", 1.0)
    kw.setdefault("connect_timeout", 2.0)
    return SerialMotor(board.port, **kw)


def csv_rows(path) -> list[list[str]]:
    lines = [x for x in open(path, encoding="utf-8").read().splitlines() if not x.startswith("#")]
    assert lines[0] == "t,u,omega,counts,i,setpoint"
    return [x.split(",") for x in lines[1:]]


# ---------------------------------------------------------------- connecting
def test_connect_checks_id_and_configures_the_board():
    b = FakeBoard(cpr=400, vsup_mv=11500)
    try:
        with connect(b) as m:
            assert m.firmware == "labkit-motor 1.0.0"
            assert m.counts_per_rev == 400 and m.v_supply == 11.5
            meta = m.metadata
            assert meta["sample_time"] == 0.05 and meta["v_supply"] == 11.5 and meta["counts_per_rev"] == 400
            assert meta["firmware"] == "labkit-motor 1.0.0" and meta["source"] == f"serial {b.port}"
        words = [x.split()[0] for x in b.received]
        # version first, then a clean state, then the stream; nothing actuates before ID
        assert words[0] == "ID"
        assert b.received[1:8] == ["STREAM 0", "CLR", "STOP", "WD 500", "TS 50", "ZERO", "STREAM 1"]
        assert "V" not in words
        # closing: STOP at once (not waiting for a reply), STOP confirmed, stream off (PINGs are keep-alives)
        assert [x for x in b.received[8:] if x != "PING"] == ["STOP", "STOP", "STREAM 0"]
    finally:
        b.close()


def test_version_mismatch_fails_at_once_and_says_what_to_flash():
    b = FakeBoard(version="2.1.0")
    try:
        with pytest.raises(FirmwareVersionError) as e:
            connect(b)
        msg = str(e.value)
        assert "'2.1.0'" in msg and "1.x" in msg and "make firmware" in msg and "firmware/labkit_motor" in msg
        assert b.received == ["ID"]          # nothing else was sent: no actuation
        with pytest.raises(FirmwareVersionError):  # the port was released: it can be opened again
            connect(b)
    finally:
        b.close()


def test_other_firmware_answering_id_is_rejected():
    b = FakeBoard()
    b.replies["ID"] = "OK ID tclab 1.6.0"
    try:
        with pytest.raises(FirmwareVersionError, match="not labkit-motor firmware"):
            connect(b)
    finally:
        b.close()


def test_silent_or_foreign_device_gives_a_clear_error_listing_what_it_sent():
    b = FakeBoard()
    b.replies["ID"] = "TCLab Firmware 2.0.1 Arduino Leonardo/Micro"   # a board with another sketch
    try:
        t0 = time.monotonic()
        with pytest.raises(DeviceError) as e:
            connect(b, connect_timeout=0.6)
        assert time.monotonic() - t0 < 3.0
        assert "no labkit firmware answered 'ID'" in str(e.value) and "TCLab Firmware" in str(e.value)
    finally:
        b.close()


def test_a_loopback_port_is_not_mistaken_for_the_board():
    # an adapter that echoes what we send (or a wrong device): our own "ID" comes back, never "OK ID"
    port = serial.serial_for_url("loop://", timeout=0.05)
    with pytest.raises(DeviceError, match=r"it sent: \['ID'"):
        SerialMotor("loop://", serial_port=port, connect_timeout=0.4)


def test_boot_banner_while_connecting_is_not_a_reset():
    b = FakeBoard(boot="bootloader")      # the Uno reboots when the port opens
    try:
        with connect(b) as m:
            b.emit(2)
            assert [m.read(2).seq for _ in range(2)] == [1, 2]
            assert m.banners == 1 and m.error is None
        assert b.ids == 2                  # the first ID went unanswered and was repeated
    finally:
        b.close()


def test_reset_right_after_the_handshake_redoes_it():
    b = FakeBoard(boot="late-reset")
    try:
        # the banner comes while configuring: the driver identifies and configures again
        b.ids = 1
        with connect(b) as m:
            b.emit(1)
            assert m.read(2).seq >= 1 and m.error is None
        assert b.commands("STREAM").count("STREAM 1") == 2 and b.ids == 3
    finally:
        b.close()


def test_missing_port_gives_a_clear_error():
    with pytest.raises(DeviceError) as e:
        SerialMotor("/dev/labkit-no-such-port")
    msg = str(e.value)
    assert "'/dev/labkit-no-such-port'" in msg and "no such port" in msg and "labkit ports" in msg


# ---------------------------------------------------------------- samples
def test_sample_lines_become_samples_with_speed_from_counts(board):
    with connect(board) as m:
        board.u_mv, board.sp_mrad = 3300, 12500
        board.emit(1, dcounts=18)
        board.emit(1, dcounts=0)
        s1, s2 = m.read(2), m.read(2)
    assert isinstance(s1, Sample)
    assert (s1.seq, s2.seq) == (1, 2)
    assert s1.t == pytest.approx(0.05) and s2.t == pytest.approx(0.10)
    # the prime line had counts 0 and advanced 10; then 10 -> 28
    assert s1.counts == 10 and s2.counts == 28
    assert s1.omega == pytest.approx(10 * 2 * math.pi / (360 * 0.05))
    assert s2.omega == pytest.approx(18 * 2 * math.pi / (360 * 0.05))
    assert s1.u == 3.3 and s1.i == 0.15 and s1.setpoint == 12.5 and s1.fault == 0


def test_garbage_bytes_are_skipped_and_counted(board):
    rng = random.Random(5)
    with connect(board) as m:
        good = board.emit(3)
        junk = bytes(rng.randrange(256) for _ in range(200)).replace(b"\n", b"") + b"\n"
        board.send(junk)
        board.send(b"\x00\xff\xfe OK? D 1 2\n")
        board.send(b"x" * 500)              # no newline at all: dropped
        board.send(b"\nERRx\n#comment\n")
        good += board.emit(3)
        got = [m.read(2) for _ in range(6)]
        assert [s.seq for s in got] == [int(x.split()[1]) for x in good]
        assert m.lost_samples == 0
        assert m.garbage_lines >= 3
        assert m.set_voltage(2.0) == 2.0     # a stray reply-looking line did not confuse the command
        assert m.error is None


def test_a_line_corrupted_by_noise_is_counted_as_lost(board):
    with connect(board) as m:
        board.emit(1)
        board.send(b"\x13\x7f" + board.sample_line().encode() + b" 99\n")  # 9 fields: unusable
        board.emit(1)
        a, b_ = m.read(2), m.read(2)
        assert b_.seq - a.seq == 2 and m.lost_samples == 1 and m.gaps == [(a.seq + 1, 1)]


def test_sequence_gaps_are_counted_and_speed_spans_the_gap(board):
    with connect(board) as m:
        board.emit(2)                           # seq 1, 2
        board.sample_line()                     # seq 3 and 4 are never sent (counts still advance)
        board.sample_line()
        board.emit(2)                           # seq 5, 6
        got = [m.read(2) for _ in range(4)]
        assert [s.seq for s in got] == [1, 2, 5, 6]
        assert m.lost_samples == 2 and m.gaps == [(3, 2)]
        # 30 counts over 3 periods at 10 counts per period: the same speed, not 3x
        assert got[2].omega == pytest.approx(got[1].omega)


def test_sequence_wrap_is_not_a_gap():
    b = FakeBoard()
    b.seq = (1 << 32) - 3                  # the prime line is 2^32-3
    try:
        with connect(b) as m:
            b.emit(4)                      # 2^32-2, 2^32-1, 0, 1
            got = [m.read(2).seq for _ in range(4)]
            assert got == [(1 << 32) - 2, (1 << 32) - 1, 0, 1]
            assert m.lost_samples == 0 and m.error is None
    finally:
        b.close()


def test_device_reset_mid_run_raises_after_the_samples_already_received(board, tmp_path):
    out = tmp_path / "run.csv"
    with connect(board) as m:
        m.record_to(out)
        board.emit(3)
        board.send("# labkit-motor 1.0.0 ready")
        assert [m.read(2).seq for _ in range(3)] == [1, 2, 3]
        with pytest.raises(DeviceReset, match="rebooted during the run"):
            m.read(2)
        with pytest.raises(DeviceReset):
            m.set_voltage(1.0)
    assert len(csv_rows(out)) == 3


def test_sequence_restart_without_banner_is_a_reset(board):
    with connect(board) as m:
        board.emit(5)
        board.emit(1, seq=0)
        for _ in range(5):
            m.read(2)
        with pytest.raises(DeviceReset, match="restarted its sample numbering"):
            m.read(2)


def test_vanished_port_keeps_every_sample_on_disk_and_says_so(board, tmp_path):
    out = tmp_path / "unplugged.csv"
    m = connect(board)
    m.record_to(out)
    sent = board.emit(7)
    got = [m.read(2) for _ in range(7)]
    board.vanish()
    with pytest.raises(PortLost) as e:
        m.read(2)
    msg = str(e.value)
    assert board.port in msg and str(out) in msg and "7 samples" in msg
    with pytest.raises(PortLost):
        m.set_voltage(3.0)
    m.close()                                  # no exception, no hang
    rows = csv_rows(out)
    assert [int(r[3]) for r in rows] == [s.counts for s in got] == [int(x.split()[3]) for x in sent]


def test_recording_is_flushed_as_samples_arrive(board, tmp_path):
    out = tmp_path / "live.csv"
    with connect(board) as m:
        m.record_to(out, experiment="flush test")
        board.emit(4)
        for _ in range(4):
            m.read(2)
        # the file is complete while the motor is still open (no close, no flush call)
        text = open(out, encoding="utf-8").read()
        assert "# experiment: flush test" in text and "# firmware: labkit-motor 1.0.0" in text
        assert len(csv_rows(out)) == 4
        assert m.recorder.rows == 4


# ---------------------------------------------------------------- commands
def test_set_voltage_sends_clamped_volts_and_rejects_nonsense(board):
    with connect(board) as m:
        assert m.set_voltage(3.3) == 3.3
        assert m.set_voltage(50) == 12.0
        assert m.set_voltage(-50) == -12.0
        n = len(board.received)
        for bad in (math.nan, math.inf, "fast", None, True):
            with pytest.raises(ParameterError):
                m.set_voltage(bad)
        assert len(board.received) == n       # nothing was sent
    assert board.commands("V") == ["V 3.300", "V 12.000", "V -12.000"]


def test_run_pi_sends_plain_decimal_numbers(board):
    with connect(board) as m:
        with pytest.raises(ParameterError, match="run_pi"):
            m.set_setpoint(3.0)
        m.run_pi(0.0001234, 0.157, 12.5, anti_windup="back-calculation", tt=0.2)
        m.set_setpoint(-4.25)
        with pytest.raises(ParameterError):
            m.run_pi(0.5, 0.1, 10, anti_windup="sometimes")
        with pytest.raises(ParameterError):
            m.run_pi(-0.5, 0.1, 10)
    assert board.commands("PI") == ["PI 0.0001234 0.157 backcalc 0.2"]
    assert board.commands("SP") == ["SP 12.5", "SP -4.25"]
    assert not any("e" in x.split(None, 1)[1].replace("backcalc", "") for x in board.commands("PI"))


def test_latched_fault_gives_a_teaching_error(board):
    with connect(board) as m:
        board.fault = 1
        board.send("F 1 watchdog")
        board.emit(1)
        s = m.read(2)
        assert s.fault == 1 and m.faults == [(1, "watchdog")]
        board.replies["V"] = "ERR 5 fault latched"
        with pytest.raises(DeviceFault) as e:
            m.set_voltage(5.0)
        assert "watchdog" in str(e.value) and "clear_fault()" in str(e.value)
        del board.replies["V"]
        m.clear_fault()
        assert m.set_voltage(5.0) == 5.0


def test_protocol_error_and_out_of_range_replies(board):
    with connect(board) as m:
        board.replies["SP"] = "ERR 3 sp range"
        with pytest.raises(ParameterError, match="out of range"):
            m.run_pi(0.5, 0.15, 5000)
        board.replies["V"] = "ERR 1 unknown command"
        with pytest.raises(DeviceError, match="disagree on the protocol"):
            m.set_voltage(1.0)


def test_missing_reply_times_out_with_a_clear_message():
    b = FakeBoard(ignore=("V",))
    try:
        with connect(b, reply_timeout=0.2) as m:
            with pytest.raises(DeviceTimeout, match=r"did not answer 'V 1.000' within 0.2 s"):
                m.set_voltage(1.0)
            assert m.error is None                                  # the link itself is fine:
            b.ignore.discard("V")
            assert m.set_voltage(2.0) == 2.0                        # the next command is answered
            m.stop()
    finally:
        b.close()


def test_no_samples_times_out(board):
    with connect(board) as m:
        with pytest.raises(DeviceTimeout, match="no sample from the board"):
            m.read(timeout=0.2)


def test_keepalive_feeds_the_watchdog_while_the_host_is_idle(board):
    with connect(board, watchdog=0.5, keepalive=0.05) as m:
        start = len(board.received)
        assert board.wait_for(lambda r: sum(x == "PING" for x in r[start:]) >= 5, timeout=3.0)
        assert m.pings >= 4
        with board.cond:
            gaps = [b - a for a, b in zip(board.times[start:-1], board.times[start + 1:], strict=True)]
        assert max(gaps) < 0.5                       # never silent for a watchdog period


def test_keepalive_must_be_shorter_than_the_watchdog(board):
    with pytest.raises(ParameterError, match="keepalive"):
        connect(board, watchdog=0.2, keepalive=0.3)


# ---------------------------------------------------------------- 0 V on every exit path
def test_context_manager_stops_the_motor_on_an_exception(board):
    with pytest.raises(ZeroDivisionError):
        with connect(board) as m:
            m.set_voltage(6.0)
            raise ZeroDivisionError("student code")
    assert board.received.index("STOP", board.received.index("V 6.000")) > 0
    assert m.closed


def test_ctrl_c_while_reading_stops_the_motor(board):
    with connect(board) as m:
        m.set_voltage(6.0)
        main_waiting = threading.Event()

        def interrupt():
            # only once the main thread is blocked inside read()
            while not m._cond._waiters:
                if main_waiting.wait(0.01):
                    return
            # to the main thread itself, whose wait it interrupts and where Python runs the handler
            # (sent to the process, under pytest-xdist it once went unhandled until read's 5 s timeout)
            signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)

        th = threading.Thread(target=interrupt, daemon=True)
        th.start()
        with pytest.raises(KeyboardInterrupt):
            m.read(timeout=5)
        main_waiting.set()
        th.join()
        after = board.received[board.received.index("V 6.000"):]
        assert "STOP" in after


def test_atexit_hook_stops_open_motors(board):
    m = connect(board)
    m.set_voltage(4.0)
    serial_motor._close_all_at_exit()
    assert m.closed and "STOP" in board.received[board.received.index("V 4.000"):]


def test_reopening_a_port_closes_the_earlier_connection(board):
    m1 = connect(board)
    m1.set_voltage(4.0)
    with pytest.warns(RuntimeWarning, match="still open"):
        m2 = connect(board)
    assert m1.closed and not m2.closed
    r = board.received
    second_id = r.index("ID", r.index("V 4.000"))
    assert "STOP" in r[r.index("V 4.000"):second_id]      # the old one stopped before the new one connected
    m2.close()


def test_closed_motor_says_how_to_reopen(board):
    m = connect(board)
    m.close()
    m.close()
    with pytest.raises(DeviceError, match="closed"):
        m.set_voltage(1.0)


# ---------------------------------------------------------------- discovery
def _port(device, vid=None, pid=None, desc="n/a"):
    return SimpleNamespace(device=device, vid=vid, pid=pid, description=desc, serial_number=None)


def test_find_board_by_usb_id_only():
    ports = [_port("/dev/ttyUSB0", 0x10C4, 0xEA60, "CP2102 USB to UART"),   # some other adapter
             _port("/dev/ttyACM0", 0x2341, 0x0043, "Arduino Uno"),
             _port("/dev/ttyS0", None, None, "ttyS0")]
    assert find_board("auto", comports=lambda: ports) == "/dev/ttyACM0"
    clone = [_port("/dev/ttyUSB3", 0x1A86, 0x7523, "USB2.0-Serial")]
    assert find_board(None, comports=lambda: clone) == "/dev/ttyUSB3"
    # an explicit port always wins, even one that is not listed
    assert find_board("/dev/ttyUSB9", comports=lambda: ports) == "/dev/ttyUSB9"
    marked = list_ports(lambda: ports)
    assert marked[0].device == "/dev/ttyACM0" and "Uno" in marked[0].board
    assert [p.device for p in marked] == ["/dev/ttyACM0", "/dev/ttyS0", "/dev/ttyUSB0"]   # the board first
    assert marked[1].board is None and marked[2].board is None
    assert "10c4:ea60" in marked[2].line() and "----:----" in marked[1].line()


def test_find_board_none_found_lists_what_is_there():
    ports = [_port("/dev/ttyUSB0", 0x10C4, 0xEA60, "CP2102 USB to UART")]
    with pytest.raises(DeviceError) as e:
        find_board("auto", comports=lambda: ports)
    msg = str(e.value)
    assert "no Arduino motor board found" in msg and "/dev/ttyUSB0" in msg and "10c4:ea60" in msg
    assert "2341:0043" in msg and "'sim'" in msg
    with pytest.raises(DeviceError, match="no serial ports at all"):
        find_board("auto", comports=lambda: [])


def test_find_board_several_found_asks_which():
    ports = [_port("/dev/ttyACM0", 0x2341, 0x0043), _port("/dev/ttyACM1", 0x2341, 0x0001)]
    with pytest.raises(DeviceError) as e:
        find_board("auto", comports=lambda: ports)
    assert "2 boards found" in str(e.value) and "/dev/ttyACM1" in str(e.value) and "port=" in str(e.value)


def test_a_stray_error_reply_before_ours_is_not_taken_as_the_answer(board):
    with connect(board) as m:
        board.replies["V"] = "ERR 1 unknown command\nOK V 1500"   # noise reached the board first
        assert m.set_voltage(1.5) == 1.5
        assert m.stray_errors == 1


# ---------------------------------------------------------------- against the real firmware (simulated Arduino)
def _needs_firmware():
    """Fail (never skip): the firmware build is labkit's own, and ``make test`` builds it first."""
    for name in ("labkit-hil", "labkit_motor.elf"):
        if not (build_dir() / name).is_file():
            pytest.fail(f"{build_dir() / name} is missing: run `make firmware` (make test does it first).")


@pytest.fixture
def arduino(tmp_path):
    _needs_firmware()
    # real time, and the longest watchdog (5 s), so that a busy machine stalling this process
    # cannot trip it; the watchdog test below uses the default 0.5 s
    b = SimulatedArduino(realtime=True, truth_log=tmp_path / "truth.csv", truth_period=0.01).start()
    yield b
    b.close()


@pytest.mark.hil
def test_firmware_survives_garbage_and_never_actuates_on_it(arduino):
    with SerialMotor(arduino.port, watchdog=5.0) as m:
        m.set_voltage(5.0)
        m.drain()
        rng = random.Random(11)
        noise = bytes(rng.randrange(256) for _ in range(300)).replace(b"\n", b"\r")
        for junk in (noise + b"\n", b"V 1e5\n", b"V nan\n", b"V 7 8\n", b"v 9\n", b"SP\n",
                     b"V " + b"9" * 80 + b"\n", b"\x00\x01\x02V 11\n", b"STREAM 0 junk\n"):
            m._ser.write(junk)
        seen = [m.read() for _ in range(20)]
        assert {round(s.u, 1) for s in seen} == {5.0}          # nothing above changed the voltage
        assert m.set_voltage(3.0) == pytest.approx(3.0, abs=0.03)
        after = [m.read() for _ in range(10)]
        assert round(after[-1].u, 1) == 3.0
        assert m.lost_samples == 0 and m.error is None


@pytest.mark.hil
def test_firmware_reset_mid_run_is_reported_and_the_samples_are_kept(arduino, tmp_path):
    out = tmp_path / "reset.csv"
    m = SerialMotor(arduino.port, watchdog=5.0)
    m.record_to(out)
    m.set_voltage(6.0)
    got = [m.read() for _ in range(10)]
    arduino.reset_board()
    with pytest.raises(DeviceReset, match="rebooted during the run"):
        while True:
            got.append(m.read())
    m.close()
    rows = csv_rows(out)
    assert [int(r[3]) for r in rows] == [s.counts for s in got]
    # the board is usable again after opening it anew
    with SerialMotor(arduino.port, watchdog=5.0) as m2:
        assert m2.read().fault == 0


@pytest.mark.hil
def test_killed_simulator_is_a_lost_port_with_every_sample_on_disk(arduino, tmp_path):
    out = tmp_path / "killed.csv"
    m = SerialMotor(arduino.port, watchdog=5.0)
    m.record_to(out)
    m.set_voltage(6.0)
    got = [m.read() for _ in range(15)]
    os.kill(arduino.pid, signal.SIGKILL)
    with pytest.raises(PortLost) as e:
        while True:
            got.append(m.read())
    assert "samples received so far are saved" in str(e.value)
    m.close()
    rows = csv_rows(out)
    assert len(rows) == len(got) and [int(r[3]) for r in rows] == [s.counts for s in got]
    assert m.lost_samples == 0


@pytest.mark.hil
def test_keepalive_holds_off_the_real_watchdog_until_the_host_stalls(tmp_path):
    """Real time: 1 s without commands stays fault-free; a host stalled for 0.8 s trips the 0.5 s watchdog."""
    _needs_firmware()
    with SimulatedArduino(realtime=True) as b, SerialMotor(b.port, watchdog=0.5, keepalive=0.05) as m:
        m.set_voltage(4.0)
        idle = list(m.samples(1.0))
        assert all(s.fault == 0 for s in idle) and m.pings >= 5
        with m._cmd_lock:                 # the host stalls: nothing can be sent
            stalled = list(m.samples(0.8))
        assert stalled[-1].fault == 1 and stalled[-1].u == 0.0
        assert (1, "watchdog") in m.faults
        with pytest.raises(DeviceFault, match="watchdog"):
            m.set_voltage(4.0)
        m.clear_fault()
        assert m.set_voltage(4.0) == pytest.approx(4.0, abs=0.03)


@pytest.mark.hil
def test_driver_fault_is_reported(arduino):
    with SerialMotor(arduino.port, watchdog=5.0) as m:
        m.set_voltage(6.0)
        arduino.inject_driver_fault()
        s = m.read()
        while s.fault == 0:
            s = m.read()
        assert s.fault == 2 and s.u == 0.0
        with pytest.raises(DeviceFault, match="motor-driver fault"):
            m.set_voltage(6.0)


def test_a_port_held_by_another_program_is_named_as_busy(board):
    other = serial.Serial(board.port, 115200, exclusive=True)     # e.g. the Arduino IDE's serial monitor
    try:
        with pytest.raises(DeviceError, match="another program holds it"):
            connect(board)
    finally:
        other.close()


HOST_SCRIPT = """
import os, signal, sys
from labkit.hardware.serial_motor import SerialMotor
m = SerialMotor(sys.argv[1], watchdog=float(sys.argv[3]))
m.set_voltage(float(sys.argv[2]))
s = m.read()
while s.u == 0:
    s = m.read()
for _ in range(4):
    s = m.read()           # running at the voltage for 4 more periods
print("running", m.device_t0 + s.t, flush=True)
if sys.argv[4] == "kill":
    os.kill(os.getpid(), signal.SIGKILL)    # the kernel dies: no finally, no atexit
# else: the script ends without closing the motor; atexit must set 0 V
"""


def test_interpreter_exit_without_close_sets_zero_volts(tmp_path):
    board = FakeBoard(stream_period=0.02)
    try:
        script = tmp_path / "host.py"
        script.write_text(HOST_SCRIPT)
        r = subprocess.run([sys.executable, str(script), board.port, "3.0", "0.5", "exit"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        after = board.received[board.received.index("V 3.000"):]
        assert "STOP" in after
    finally:
        board.close()


@pytest.mark.hil
def test_kernel_death_is_covered_by_the_firmware_watchdog(tmp_path):
    """A host process killed outright (SIGKILL): the board's watchdog sets 0 V within 0.5 s."""
    _needs_firmware()
    script = tmp_path / "host.py"
    script.write_text(HOST_SCRIPT)
    with SimulatedArduino(realtime=True, truth_log=tmp_path / "truth.csv", truth_period=0.005) as b:
        r = subprocess.run([sys.executable, str(script), b.port, "6.0", "0.5", "kill"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == -signal.SIGKILL
        t_alive = float(r.stdout.split()[1])          # board time [s] when the host was last alive
        deadline = time.monotonic() + 10
        while b.read_truth().t.iloc[-1] < t_alive + 1.0 and time.monotonic() < deadline:
            time.sleep(0.05)
    truth = b.read_truth()
    running = truth[(truth.t > t_alive - 0.15) & (truth.t < t_alive)]
    assert np.all(np.abs(running.v - 6.0) < 0.1)
    stopped = truth[truth.t >= t_alive + 0.5 + 0.15]   # watchdog time + the last ping interval and a margin
    assert len(stopped) and np.all(stopped.v == 0.0)
