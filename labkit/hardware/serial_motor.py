"""The real motor board (or the simulated Arduino's pty) over a serial port.

Speaks protocol v1 (``firmware/PROTOCOL.md``): ASCII lines at 115200 baud;
every command gets one ``OK``/``ERR`` reply; while streaming, the board sends
one ``D <seq> <t_ms> <counts> <u_mV> <i_mA> <sp_mrad_s> <fault>`` line per
sample period.

What the driver guarantees:

* **Version check on connect** (``ID``): a board with another firmware fails at
  once with :class:`~labkit.errors.FirmwareVersionError` saying what to flash.
* **A reader thread** parses sample lines as they arrive, writes them to the
  recording (flushed per line) and queues them; replies go to the waiting
  command; ``F`` fault lines are noted; a boot banner mid-run means the board
  reset (:class:`~labkit.errors.DeviceReset`); other lines count as garbage.
* **Lost lines are counted** from sequence gaps (:attr:`SerialMotor.lost_samples`,
  :attr:`SerialMotor.gaps`); speed over a gap is taken over the whole gap.
* **Keep-alive**: a ``PING`` whenever no command went out for ``keepalive`` s,
  so the firmware watchdog (default 500 ms) stops the motor only if this
  process stalls or dies.
* **0 V on every exit path**: ``close()`` (context manager, ``finally``),
  ``atexit``, Ctrl-C inside :meth:`read`; a dead kernel stops feeding the
  watchdog, which sets 0 V on the board.
* **A vanished port** (USB pulled, harness killed) becomes
  :class:`~labkit.errors.PortLost` on the next call; samples received before
  are on disk and can still be read.
"""

from __future__ import annotations

import atexit
import collections
import os
import queue
import threading
import time
import warnings
import weakref

import serial

from labkit.hardware.base import MotorBase
from labkit.hardware.bounds import SampleBounds
from labkit.hardware.interface import DEFAULT_SAMPLE_TIME, FAULTS, Sample, omega_from_counts
from labkit.hardware.validate import (check_number, check_pi, check_position, check_position_controller,
                                     check_sample_time, check_sine)
from labkit.errors import (
    DeviceError,
    DeviceFault,
    DeviceReset,
    DeviceTimeout,
    FirmwareVersionError,
    ImplausibleSample,
    LabkitError,
    ParameterError,
    PortLost,
)

#: Firmware major version this driver speaks (protocol v1).
PROTOCOL_MAJOR = 1
#: Name the firmware reports in its ``ID`` reply and boot banner.
FIRMWARE_NAME = "labkit-motor"
BAUD = 115200
#: The longest line the firmware accepts, terminator included (PROTOCOL_SPEC).
MAX_LINE = 64

FLASH_HINT = (
    "flash firmware/labkit_motor: build it with `make firmware`, then upload "
    "firmware/build/labkit_motor.hex with the Arduino IDE, arduino-cli or avrdude "
    "(`avrdude -p atmega328p -c arduino -P PORT -b 115200 -U flash:w:firmware/build/labkit_motor.hex`; see README)"
)

_ERR_TEXT = {
    1: "unknown command",
    2: "bad number or argument count",
    3: "value out of range",
    4: "line too long",
    5: "fault latched",
}

_U32 = 1 << 32


def format_number(x: float) -> str:
    """A number as the firmware parses it: plain decimal, no exponent, at most 7 significant digits."""
    import numpy as np

    text = np.format_float_positional(float(x), precision=7, unique=True, fractional=False, trim="-")
    return text


# processes' open motors, so a notebook cell run twice closes the old connection first,
# and an atexit hook can set 0 V on every one still open.
_OPEN: "weakref.WeakValueDictionary[str, SerialMotor]" = weakref.WeakValueDictionary()
_OPEN_LOCK = threading.Lock()


def _close_all_at_exit() -> None:
    for m in list(_OPEN.values()):
        try:
            m.close()
        except (DeviceError, OSError, serial.SerialException) as exc:  # pragma: no cover - exit path
            print(f"labkit: could not confirm 0 V on {m.port} at exit ({exc}); the board's watchdog stops it.")


atexit.register(_close_all_at_exit)


def _port_key(port: str) -> str:
    return os.path.realpath(port) if os.path.exists(port) else port


class SerialMotor(MotorBase):
    """The motor board on a serial port, protocol v1.

    Parameters
    ----------
    port : str
        Serial device (``"/dev/ttyACM0"``, ``"COM3"``, the simulated Arduino's
        pty) or a pyserial URL. Use :func:`labkit.hardware.connect.open_motor` for
        ``"auto"`` discovery.
    sample_time : float
        Sample and on-board controller period Ts [s] (whole ms, 1 ms..1 s);
        default 0.05 (the paper's).
    watchdog : float
        Firmware watchdog time [s] (0.05..5): the board sets 0 V if no command
        arrives for this long. Default 0.5 s (firmware default).
    keepalive : float, optional
        Send ``PING`` when no command went out for this long [s] of this
        computer's clock. Default ``min(0.1, watchdog / 5)``. A simulated Arduino
        in ``--fast`` mode runs its clock ~10x faster than the host's: give it
        ``watchdog=5`` (the firmware's maximum).
    reply_timeout : float
        How long to wait for a command's reply [s] (default 1).
    connect_timeout : float
        How long to wait for the board to answer ``ID`` after opening [s]
        (default 5: an Uno reboots when the port opens and its bootloader waits ~1 s).
    read_timeout : float, optional
        Default timeout of :meth:`read` [s]; default ``max(2, 20 Ts)``.
    serial_port : serial.SerialBase, optional
        An already open pyserial port (tests); ``port`` is then only a name.
    max_backlog : int
        Unread samples kept in memory (default 100000, > 1 h at 50 ms); the
        recording always gets every sample.
    motor : MotorParams, optional
        The motor on the board (default the EMG30), for the physical bounds every sample is
        checked against (:mod:`labkit.hardware.bounds`): a sample outside them stops the run
        at 0 V with :class:`~labkit.errors.ImplausibleSample` naming it.
    """

    def __init__(self, port: str, *, sample_time: float = DEFAULT_SAMPLE_TIME, watchdog: float = 0.5,
                 keepalive: float | None = None, reply_timeout: float = 1.0, connect_timeout: float = 5.0,
                 read_timeout: float | None = None, serial_port=None, max_backlog: int = 100_000,
                 motor=None) -> None:
        super().__init__()
        self.motor = motor
        self._bounds: SampleBounds | None = None
        self._bad_sample: ImplausibleSample | None = None
        self.port = str(port)
        self.sample_time = check_sample_time(sample_time)
        watchdog = check_number("watchdog", watchdog, "s", positive=True)
        if not 0.05 <= watchdog <= 5.0:
            raise ParameterError(f"watchdog must be between 0.05 and 5 s (firmware WD range), got {watchdog!r}.")
        self.watchdog = round(watchdog * 1000) / 1000.0
        self.keepalive = check_number("keepalive", keepalive if keepalive is not None
                                      else min(0.1, self.watchdog / 5), "s", positive=True)
        if self.keepalive >= self.watchdog:
            raise ParameterError(
                f"keepalive ({self.keepalive!r} s) must be shorter than the watchdog ({self.watchdog!r} s), "
                "or the board stops the motor between two pings."
            )
        self.reply_timeout = check_number("reply_timeout", reply_timeout, "s", positive=True)
        self.connect_timeout = check_number("connect_timeout", connect_timeout, "s", positive=True)
        self.read_timeout = (max(2.0, 20 * self.sample_time) if read_timeout is None
                             else check_number("read_timeout", read_timeout, "s", positive=True))
        self.source = f"serial {self.port}"
        # state shared with the reader thread (guarded by self._cond)
        self._cond = threading.Condition()
        self._samples: collections.deque[Sample] = collections.deque(maxlen=max_backlog)
        self._replies: queue.Queue = queue.Queue()
        self._error: DeviceError | None = None
        self._accept_samples = False
        self._running = False          # handshake done: a banner now means a reset
        self._prev: tuple[int, int, int] | None = None  # (seq, t_ms, counts) of the last line
        self._t0_ms = 0
        self._t0_wall = 0.0
        self._last_sample: Sample | None = None
        self.lost_samples = 0
        self.gaps: list[tuple[int, int]] = []      #: (first missing seq, how many) per gap
        self.garbage_lines = 0                     #: lines that were neither samples, replies, faults nor banners
        self.faults: list[tuple[int, str]] = []    #: (code, reason) of every ``F`` line
        self.banners = 0                           #: boot banners seen
        self._banners_at_id = 0
        self.pings = 0                             #: keep-alive pings answered
        self.stray_errors = 0                      #: ERR replies that answered no command of ours (line noise)
        self.received = 0                          #: sample lines parsed
        self.recent: collections.deque[str] = collections.deque(maxlen=8)  # last raw lines (for error messages)
        self.firmware = "?"
        self.driver_chip = "?"
        self._cmd_lock = threading.RLock()
        self._wlock = threading.Lock()
        self._last_command = time.monotonic()
        self._closing = threading.Event()
        self._pi_ready = False
        self._position = None          # structure of the running position loop, or None

        with _OPEN_LOCK:
            old = _OPEN.get(_port_key(self.port))
        if old is not None and not old.closed:
            warnings.warn(
                f"closing the earlier connection to {self.port} that was still open "
                "(a notebook cell run twice?); its motor is set to 0 V first.",
                RuntimeWarning, stacklevel=3,
            )
            old.close()

        self._ser = serial_port if serial_port is not None else self._open_port()
        self._reader = threading.Thread(target=self._read_loop, name=f"labkit-reader {self.port}", daemon=True)
        self._reader.start()
        try:
            self._connect()
        except BaseException:
            self._shutdown_threads()
            self._closed = True
            raise
        with _OPEN_LOCK:
            _OPEN[_port_key(self.port)] = self
        self._keeper = threading.Thread(target=self._keepalive_loop, name=f"labkit-keepalive {self.port}",
                                        daemon=True)
        self._keeper.start()

    # ------------------------------------------------------------ opening
    def _open_port(self):
        try:
            return serial.serial_for_url(self.port, baudrate=BAUD, timeout=0.1, write_timeout=2.0, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            from labkit.hardware.ports import _listing, list_ports

            text = str(exc)
            if "lock" in text.lower() or "busy" in text.lower():
                why = ("another program holds it (Arduino IDE serial monitor, another notebook kernel, "
                       "`labkit` in another terminal): close that first")
            elif "No such file" in text or "could not open" in text.lower():
                why = "no such port (unplugged? wrong name?)"
            else:
                why = "check the cable and the name"
            try:
                found = _listing(list_ports())
            except (OSError, serial.SerialException):  # pragma: no cover - listing is best effort
                found = "(could not list ports)"
            raise DeviceError(
                f"cannot open serial port {self.port!r}: {why} ({text}). Ports found: {found}. "
                "Use `labkit ports` to see them, port='auto' to pick the board by USB id, or 'sim'."
            ) from None

    def _connect(self) -> None:
        """Handshake: ID (version check), then a clean configuration, then the stream."""
        for attempt in range(2):
            reply = self._identify()
            self._parse_id(reply)
            banners = self._banners_at_id    # counted by the reader when the ID reply came in
            self._configure()
            if self._wait_first_sample() and self.banners == banners:
                self._running = True
                return
            if attempt == 0 and self.banners != banners:
                continue  # the board rebooted right after answering (port-open reset race): do it again
            break
        raise DeviceTimeout(
            f"the board on {self.port} answered ID ({self.firmware}) but sent no sample within "
            f"{self.read_timeout:g} s after STREAM 1 (last lines: {list(self.recent)!r}). Unplug and replug it; "
            f"if it persists, {FLASH_HINT}."
        )

    def _identify(self) -> str:
        deadline = time.monotonic() + self.connect_timeout
        while True:
            self._drain_replies()
            self._write("ID")
            wait_until = min(deadline, time.monotonic() + 0.3)
            while True:
                left = wait_until - time.monotonic()
                if left <= 0:
                    break
                try:
                    reply = self._replies.get(timeout=left)
                except queue.Empty:
                    break
                if reply is _FAILED:
                    raise self._error
                if reply.startswith("OK ID"):
                    return reply
            if time.monotonic() >= deadline:
                seen = list(self.recent)
                raise DeviceError(
                    f"no labkit firmware answered 'ID' on {self.port} within {self.connect_timeout:g} s "
                    f"(it sent: {seen!r}). Is this the motor board (see `labkit ports`)? "
                    f"If it is, {FLASH_HINT}."
                )

    def _parse_id(self, reply: str) -> None:
        tokens = reply.split()
        # OK ID labkit-motor <version> drv=<..> cpr=360 vsup=<mV> ts=<ms> wd=<ms>
        if len(tokens) < 4 or tokens[2] != FIRMWARE_NAME:
            raise FirmwareVersionError(
                f"the board on {self.port} answered {reply!r}: that is not labkit-motor firmware. {FLASH_HINT}."
            )
        version = tokens[3]
        self.firmware = f"{FIRMWARE_NAME} {version}"
        try:
            major = int(version.split(".")[0])
        except ValueError:
            major = None
        if major != PROTOCOL_MAJOR:
            from labkit import __version__

            raise FirmwareVersionError(
                f"the board on {self.port} runs {FIRMWARE_NAME} {version!r}, this labkit ({__version__}) needs "
                f"{PROTOCOL_MAJOR}.x: {FLASH_HINT}."
            )
        fields = dict(t.split("=", 1) for t in tokens[4:] if "=" in t)
        try:
            self.counts_per_rev = int(fields.get("cpr", 360))
            self.v_supply = int(fields.get("vsup", 12000)) / 1000.0
        except ValueError:
            raise FirmwareVersionError(
                f"the board's ID reply {reply!r} has unreadable fields; {FLASH_HINT}."
            ) from None
        if self.counts_per_rev <= 0 or self.v_supply <= 0:
            raise FirmwareVersionError(f"the board's ID reply {reply!r} reports impossible values; {FLASH_HINT}.")
        self.driver_chip = fields.get("drv", "?")

    def _configure(self) -> None:
        with self._cond:
            self._accept_samples = False
        self._command("STREAM 0")
        self._command("CLR")         # a fault latched by an earlier session (dead kernel) is not ours
        self._command("STOP")
        self._command(f"WD {round(self.watchdog * 1000)}")
        self._command(f"TS {round(self.sample_time * 1000)}")
        self._command("ZERO")
        with self._cond:
            self._samples.clear()
            self._prev = None
            self._last_sample = None
            self._bounds = None        # the board's cpr and supply (ID) may have changed
            self._accept_samples = True
        self._command("STREAM 1")

    def _wait_first_sample(self) -> bool:
        deadline = time.monotonic() + self.read_timeout
        with self._cond:
            while self._prev is None:
                if self._error is not None:
                    raise self._error
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    # ------------------------------------------------------------ reader thread
    def _read_loop(self) -> None:
        buf = bytearray()
        ser = self._ser
        try:
            while not self._closing.is_set():
                data = ser.read(ser.in_waiting or 1)
                if not data:
                    continue
                buf.extend(data)
                while True:
                    n = buf.find(b"\n")
                    if n < 0:
                        break
                    line = bytes(buf[:n])
                    del buf[: n + 1]
                    self._handle_line(line)
                if len(buf) > 4 * MAX_LINE:  # no newline in sight: noise on the line
                    self.garbage_lines += 1
                    self.recent.append(repr(bytes(buf[:40])))
                    buf.clear()
        except (serial.SerialException, OSError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial's fd vanished under us while closing
            if self._closing.is_set():
                return
            rec = self._recorder
            kept = (f"; the {rec.rows} samples received so far are saved in {str(rec.path)!r}"
                    if rec is not None else f"; {self.received} samples were received")
            self._fail(PortLost(
                f"lost the connection to the board on {self.port} ({exc}): USB cable pulled, board unpowered "
                f"or the simulated Arduino stopped{kept}. Reconnect and open the motor again "
                "(the board's watchdog has set 0 V)."
            ))

    def _handle_line(self, raw: bytes) -> None:
        text = raw.decode("ascii", errors="replace").strip()
        if not text:
            return
        self.recent.append(text[:80])
        head = text.split(None, 1)[0]
        if head == "D":
            self._handle_sample(text)
        elif head in ("OK", "ERR"):
            if text == "OK PING":
                self.pings += 1
            elif text.startswith("OK ID"):
                self._banners_at_id = self.banners
            self._replies.put(text)
        elif head == "F":
            parts = text.split(None, 2)
            try:
                code = int(parts[1])
            except (IndexError, ValueError):
                self.garbage_lines += 1
                return
            self.faults.append((code, parts[2] if len(parts) > 2 else ""))
        elif text.startswith("#"):
            if FIRMWARE_NAME in text and "ready" in text:
                self.banners += 1
                if self._running:
                    self._fail(DeviceReset(
                        f"the board on {self.port} rebooted during the run (boot banner {text!r} after "
                        f"sample {self._prev[0] if self._prev else '?'}): it is at 0 V and has forgotten its "
                        "settings. Usual causes: the motor's start current browning out the supply, a loose "
                        "USB cable, or another program opening the port. Open the motor again."
                    ))
        else:
            self.garbage_lines += 1

    def _handle_sample(self, text: str) -> None:
        tokens = text.split()
        try:
            if len(tokens) != 8:
                raise ValueError
            seq, t_ms, counts, u_mv, i_ma, sp, fault = (int(x) for x in tokens[1:])
        except ValueError:
            self.garbage_lines += 1
            return
        with self._cond:
            if not self._accept_samples:
                return
            self.received += 1
            prev = self._prev
            bad = self._implausible(prev, seq, t_ms, counts, u_mv, i_ma, sp, fault)
            if bad is not None:
                self._reject(text, bad)
                return
            self._prev = (seq, t_ms, counts)
            if prev is None:
                self._t0_ms = t_ms        # the first line only primes the speed estimate
                self._t0_wall = time.monotonic()
                self._cond.notify_all()
                return
            gap = (seq - prev[0] - 1) % _U32
            if gap >= _U32 // 2:
                error = DeviceReset(
                    f"the board on {self.port} restarted its sample numbering (seq {prev[0]} -> {seq}) "
                    "without a boot banner: it probably rebooted. Open the motor again."
                )
            else:
                error = None
                if gap:
                    self.lost_samples += gap
                    self.gaps.append(((prev[0] + 1) % _U32, gap))
                dcounts = ((counts - prev[2] + (1 << 31)) % _U32) - (1 << 31)
                sample = Sample(
                    t=((t_ms - self._t0_ms) % _U32) / 1000.0,
                    seq=seq,
                    counts=counts,
                    omega=omega_from_counts(dcounts, gap + 1, self.sample_time, self.counts_per_rev),
                    u=u_mv / 1000.0,
                    i=i_ma / 1000.0,
                    setpoint=sp / 1000.0,
                    fault=fault,
                )
                self._samples.append(sample)
                self._last_sample = sample
                try:
                    self._record(sample)
                except LabkitError as exc:  # pragma: no cover - disk full, file removed
                    error = exc
                self._cond.notify_all()
        if error is not None:
            self._fail(error)

    def _implausible(self, prev, seq: int, t_ms: int, counts: int, u_mv: int, i_ma: int, sp: int,
                     fault: int) -> str | None:
        """Why a sample line is physically impossible (:mod:`labkit.hardware.bounds`), or None."""
        if self._bounds is None:
            from labkit.motor.params import EMG30

            self._bounds = SampleBounds(self.sample_time, self.counts_per_rev, self.v_supply, self.motor or EMG30)
        why = self._bounds.check_values(u_mv / 1000.0, i_ma / 1000.0, sp / 1000.0, fault,
                                        position=self._position is not None)
        if why is None and prev is not None:
            gap = (seq - prev[0] - 1) % _U32
            if gap < _U32 // 2:       # (a restarted numbering is a reset, reported as such)
                dcounts = ((counts - prev[2] + (1 << 31)) % _U32) - (1 << 31)
                why = self._bounds.check_step((t_ms - prev[1]) % _U32, gap + 1, dcounts)
        return why

    def _reject(self, text: str, why: str) -> None:
        """A sample outside the bounds: no more samples are taken, the motor is commanded to 0 V at once
        (and again, confirmed, when the motor is closed), and :meth:`read` raises after the good samples."""
        self._accept_samples = False
        rec = self._recorder
        kept = f"; the {rec.rows} samples before it are in {str(rec.path)!r}" if rec is not None else ""
        self._bad_sample = ImplausibleSample(
            f"the board on {self.port} sent an impossible sample {text[:80]!r} ({why}); the run was stopped and "
            f"the motor commanded to 0 V{kept}. A faulty or wrong firmware, a loose encoder or power wire, or "
            f"not the motor board: check it with `labkit ports` and, if it persists, {FLASH_HINT}.")
        self._cond.notify_all()
        try:
            with self._wlock:
                self._ser.write(b"STOP\n")       # at once, from this thread; confirmed again by close()
        except (serial.SerialException, OSError):
            pass

    def _fail(self, error: DeviceError) -> None:
        with self._cond:
            if self._error is None:
                self._error = error
            self._cond.notify_all()
        self._replies.put(_FAILED)

    # ------------------------------------------------------------ commands
    def _write(self, line: str) -> None:
        data = (line + "\n").encode("ascii")
        if len(data) > MAX_LINE:  # pragma: no cover - our own commands are short
            raise ParameterError(f"command {line!r} is longer than the protocol's {MAX_LINE} characters.")
        try:
            with self._wlock:
                self._ser.write(data)
        except (serial.SerialException, OSError) as exc:
            self._fail(PortLost(
                f"cannot write to the board on {self.port} ({exc}): USB cable pulled or board unpowered? "
                "Reconnect and open the motor again."
            ))
            raise self._error from None
        self._last_command = time.monotonic()

    def _drain_replies(self) -> None:
        while True:
            try:
                r = self._replies.get_nowait()
                if r is _FAILED or r is _CLOSING:
                    self._replies.put(r)
                    return
            except queue.Empty:
                return

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise self._error

    def _command(self, line: str, *, timeout: float | None = None) -> str:
        """Send one command line and return its ``OK`` reply (raises on ``ERR`` or timeout)."""
        timeout = self.reply_timeout if timeout is None else timeout
        word = line.split()[0]
        if self._bad_sample is not None and word not in ("STOP", "STREAM"):
            raise self._bad_sample     # after an impossible sample only stopping is sent
        with self._cmd_lock:
            self._raise_if_failed()
            self._drain_replies()      # a late reply to an earlier, timed-out command
            self._write(line)
            deadline = time.monotonic() + timeout
            stray = None
            while True:
                left = deadline - time.monotonic()
                try:
                    if left <= 0:
                        raise queue.Empty
                    reply = self._replies.get(timeout=left)
                except queue.Empty:
                    if stray is not None:
                        raise self._error_for(line, stray) from None
                    raise DeviceTimeout(
                        f"the board on {self.port} did not answer {line!r} within {timeout:g} s "
                        f"(last lines: {list(self.recent)[-3:]!r}). Is it still powered and connected? "
                        "Unplug/replug the USB cable and open the motor again."
                    ) from None
                if reply is _FAILED:
                    raise self._error
                if reply is _CLOSING:
                    self._replies.put(_CLOSING)
                    raise DeviceError(f"the connection to {self.port} is closing; {line!r} was not confirmed.")
                if reply.startswith("ERR"):
                    if reply.split()[1:2] in (["1"], ["2"], ["4"]):
                        # a syntax error: our line was well formed, so this may answer noise that
                        # reached the board (ERR lines do not name their command); our OK may follow
                        if stray is None:
                            deadline = min(deadline, time.monotonic() + 0.25)
                        stray = reply
                        continue
                    raise self._error_for(line, reply)
                tokens = reply.split()
                if len(tokens) >= 2 and tokens[1] == word:
                    if stray is not None:
                        self.stray_errors += 1
                    return reply
                # an OK for another command (late): keep waiting for ours

    def _error_for(self, line: str, reply: str) -> DeviceError | ParameterError:
        tokens = reply.split(None, 2)
        try:
            code = int(tokens[1])
        except (IndexError, ValueError):
            code = 0
        if code == 5:
            code_f, reason = self.faults[-1] if self.faults else (0, "")
            what = FAULTS.get(code_f, reason or "a fault")
            extra = ""
            ratio = self.clock_ratio
            if code_f == 1 and ratio > 1.5:
                extra = (f" The board's clock runs {ratio:.0f}x faster than this computer's (a simulated Arduino "
                         "in fast mode?): open it with watchdog=5.")
            return DeviceFault(
                f"the board refused {line!r}: a fault is latched ({what}). The motor is at 0 V. "
                f"Fix the cause, then call motor.clear_fault() and command it again.{extra}"
            )
        if code == 3:
            return ParameterError(f"the board rejected {line!r} as out of range ({reply!r}).")
        return DeviceError(
            f"the board answered {reply!r} to {line!r} ({_ERR_TEXT.get(code, 'unknown error')}): firmware and "
            f"labkit disagree on the protocol; {FLASH_HINT}."
        )

    def _keepalive_loop(self) -> None:
        while not self._closing.wait(self.keepalive / 2):
            if self._error is not None:
                return
            if time.monotonic() - self._last_command < self.keepalive:
                continue
            try:
                self._command("PING")
            except DeviceTimeout as exc:
                if not self._closing.is_set():
                    self._fail(exc)
                return
            except DeviceError:
                return  # the reader has recorded why (port lost, reset)

    # ------------------------------------------------------------ public API
    @property
    def metadata(self) -> dict:
        """The device's facts for the CSV header."""
        from labkit import __version__

        return {
            "sample_time": self.sample_time,
            "counts_per_rev": self.counts_per_rev,
            "v_supply": self.v_supply,
            "source": self.source,
            "firmware": self.firmware,
            "driver": self.driver_chip,
            "watchdog": self.watchdog,
            "labkit": __version__,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }

    @property
    def device_t0(self) -> float:
        """The board's clock [s since its boot] at ``Sample.t == 0``."""
        return self._t0_ms / 1000.0

    @property
    def clock_ratio(self) -> float:
        """How fast the board's clock runs against this computer's (1 for a real board, ~10 for a fast simulation)."""
        s = self._last_sample
        wall = time.monotonic() - self._t0_wall
        if s is None or wall < 0.2:
            return 1.0
        return s.t / wall

    @property
    def error(self) -> DeviceError | None:
        """Why the connection failed (port lost, reset, timeout), or None."""
        return self._error

    def set_voltage(self, volts: float) -> float:
        """Open-loop: apply ``volts`` [V], clamped to +/- supply. Returns the applied voltage [V]."""
        self._check_open()
        v = check_number("volts", volts, "V")
        v = max(-self.v_supply, min(self.v_supply, v))
        reply = self._command(f"V {v:.3f}")
        self._pi_ready = False
        self._position = None
        try:
            return int(reply.split()[2]) / 1000.0
        except (IndexError, ValueError):
            raise DeviceError(f"the board answered {reply!r} to V; {FLASH_HINT}.") from None

    def stop(self) -> None:
        """0 V, open-loop mode."""
        self._check_open()
        self._command("STOP")
        self._pi_ready = False
        self._position = None

    def run_pi(self, kc: float, ti: float, setpoint: float, anti_windup: str = "conditional",
               tt: float | None = None) -> None:
        """Start the on-board PI (at Ts) on ``setpoint`` [rad/s] with ``kc`` [V/(rad/s)], ``ti`` [s].

        ``anti_windup``: ``none``, ``conditional`` (stop integrating while the output
        saturates, the paper's fix) or ``backcalc`` (tracking time ``tt`` [s], default ``ti``).
        The switch from open loop is bumpless (the firmware starts from the present voltage).
        """
        self._check_open()
        kc, ti, sp, mode, tt = check_pi(kc, ti, setpoint, anti_windup, tt)
        line = f"PI {format_number(kc)} {format_number(ti)} {mode}"
        if tt is not None:
            line += f" {format_number(tt)}"
        self._command(line)
        self._pi_ready = True
        self._position = None
        self._command(f"SP {format_number(sp)}")

    def set_setpoint(self, setpoint: float) -> None:
        """Change the on-board PI's setpoint [rad/s] (after :meth:`run_pi`)."""
        self._check_open()
        sp = check_number("setpoint", setpoint, "rad/s")
        if not self._pi_ready:
            raise ParameterError("set_setpoint needs the on-board PI running: call run_pi(kc, ti, setpoint) first.")
        self._command(f"SP {format_number(sp)}")

    def run_position(self, controller, target: int) -> None:
        """Start the on-board position loop on ``target`` [counts] (protocol 1.1: ``PP``/``PC``, ``POS``).

        ``controller`` is a :class:`labkit.control.position.PositionController`: ``"pid"`` sends
        ``PP kp ti td db`` (conditional integration on the board); ``"cascade"`` sends the speed PI
        (``PI kc ti mode``) and ``PC kp wmax db``. From another mode the loop starts with no integral;
        in position mode already the gains change and the integral is kept (the structure cannot change:
        ``stop()`` first).
        """
        self._check_open()
        controller = check_position_controller(controller)
        target = check_position(target)
        if self._position is not None and self._position != controller.structure:
            raise ParameterError(f"the position loop runs as {self._position!r}; call stop() before switching to "
                                 f"{controller.structure!r}.")
        c = controller
        if c.structure == "pid":
            self._command(f"PP {format_number(c.Kp)} {format_number(c.Ti or 0.0)} {format_number(c.Td)} "
                          f"{c.deadband}")
        else:
            from labkit.hardware.validate import anti_windup_mode

            self._command(f"PI {format_number(c.speed_Kc)} {format_number(c.speed_Ti or 0.0)} "
                          f"{anti_windup_mode(c.anti_windup)}")
            self._command(f"PC {format_number(c.Kp)} {format_number(c.w_max)} {c.deadband} "
                          f"{format_number(c.velocity_feedforward)}")
        self._pi_ready = False
        self._command(f"POS {target}")
        self._position = c.structure

    def set_position(self, target: int) -> None:
        """New setpoint [counts] for the running position loop (``POS``)."""
        self._check_open()
        target = check_position(target)
        if self._position is None:
            raise ParameterError("set_position needs the position loop running: call run_position(controller, target) first.")
        self._command(f"POS {target}")

    def run_sine(self, offset: float, amplitude: float, frequency: float, *, f_end: float | None = None,
                 duration: float | None = None) -> None:
        """Open loop: ``offset + amplitude sin(2 pi f t)`` [V] set by the board at every sample (``SINE``);
        a chirp from ``frequency`` to ``f_end`` [Hz] over ``duration`` [s] when both are given.
        The sample lines carry the frequency [Hz] as their setpoint."""
        self._check_open()
        off, amp, f0, f1, dur = check_sine(offset, amplitude, frequency, self.sample_time, self.v_supply,
                                           f_end, duration)
        line = f"SINE {format_number(off)} {format_number(amp)} {format_number(f0)}"
        if f1 is not None:
            line += f" {format_number(f1)} {format_number(dur)}"
        self._command(line)
        self._pi_ready = False
        self._position = None

    def clear_fault(self) -> None:
        """Clear a latched fault (the motor stays at 0 V until the next command)."""
        self._check_open()
        self._command("CLR")

    def ping(self) -> None:
        """One round trip (``PING``); raises if the board does not answer."""
        self._check_open()
        self._command("PING")

    def _wait_sample(self, timeout: float | None, take) -> Sample:
        self._check_open()
        timeout = self.read_timeout if timeout is None else check_number("timeout", timeout, "s", positive=True)
        deadline = time.monotonic() + timeout
        try:
            with self._cond:
                while not self._samples:
                    if self._error is not None:
                        raise self._error
                    if self._bad_sample is not None:
                        raise self._bad_sample
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise DeviceTimeout(
                            f"no sample from the board on {self.port} for {timeout:g} s (it should send one every "
                            f"{self.sample_time:g} s; last lines: {list(self.recent)[-3:]!r}). "
                            "Is it still connected? Open the motor again."
                        )
                    self._cond.wait(left)
                return take()
        except KeyboardInterrupt:
            self._stop_quietly()
            raise

    def read(self, timeout: float | None = None) -> Sample:
        """The next sample in order [waits up to ``timeout`` s]; samples received before a failure come first."""
        return self._wait_sample(timeout, self._samples.popleft)

    def latest(self, timeout: float | None = None) -> Sample:
        """The newest sample (waits only if none is queued); older queued ones are dropped (not from the CSV)."""

        def take():
            s = self._samples[-1]
            self._samples.clear()
            return s

        self._check_open()
        with self._cond:
            if not self._samples and self._last_sample is not None and self._error is None \
                    and self._bad_sample is None:
                return self._last_sample
        return self._wait_sample(timeout, take)

    def drain(self) -> int:
        """Drop the queued, unread samples (they stay in the recording); returns how many."""
        with self._cond:
            n = len(self._samples)
            self._samples.clear()
        return n

    def _stop_quietly(self) -> None:
        if self._closed or self._error is not None:
            return
        try:
            self._command("STOP", timeout=0.5)
        except (DeviceError, ParameterError):
            pass  # the watchdog stops the motor once this process goes quiet

    # ------------------------------------------------------------ closing
    def _shutdown_threads(self) -> None:
        self._closing.set()
        self._replies.put(_CLOSING)    # wakes a keep-alive PING waiting for its reply
        cancel = getattr(self._ser, "cancel_read", None)
        if cancel is not None:
            try:
                cancel()
            except (serial.SerialException, OSError, AttributeError):
                pass
        for th in (getattr(self, "_keeper", None), self._reader):
            if th is not None and th is not threading.current_thread():
                th.join(timeout=2.0)
        try:
            self._ser.close()
        except (serial.SerialException, OSError):
            pass

    def _close(self) -> None:
        stopped = False
        try:
            if self._error is None or not isinstance(self._error, PortLost):
                try:
                    self._write("STOP")          # first thing, before waiting for anything
                    with self._cmd_lock:
                        self._command("STOP", timeout=min(self.reply_timeout, 0.5))
                        stopped = True
                        self._command("STREAM 0", timeout=min(self.reply_timeout, 0.5))
                except (DeviceError, ParameterError):
                    pass
                if not stopped and self._error is None:
                    warnings.warn(
                        f"could not confirm 0 V on {self.port}; the board's watchdog sets 0 V within "
                        f"{self.watchdog:g} s.", RuntimeWarning, stacklevel=3,
                    )
        finally:
            self._shutdown_threads()
            with _OPEN_LOCK:
                if _OPEN.get(_port_key(self.port)) is self:
                    del _OPEN[_port_key(self.port)]


class _Failed:
    def __repr__(self) -> str:
        return "<connection failed>"


_FAILED = _Failed()
_CLOSING = _Failed()
