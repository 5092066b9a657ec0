"""The simulated Arduino: the real firmware on a simulated ATmega328P, wired to labkit's motor.

``firmware/build/labkit-hil`` (built by ``make firmware``) runs
``firmware/build/labkit_motor.elf`` on simavr and closes the loop through the
paper's motor model, Eqs. (1)-(5) (exact zero-order hold, sticking Coulomb
friction, the same physics as :mod:`labkit.motor.kernel`): the firmware's PWM duty
and direction pin set the voltage, the simulated shaft drives the encoder pins
(4x quadrature) and the current-sense input (A0, 525 mV/A). The serial port is
a pseudo-terminal, so :class:`labkit.hardware.serial_motor.SerialMotor`, ``labkit step``
and the notebooks talk to it exactly as to a real board.

No byte is lost on that link: when the host reads slower than the firmware
writes (a loaded machine, a paused notebook), the simulation stops and waits
for it, so the board's clock stands still meanwhile (in real-time mode the
pause is taken out of the pacing: the device clock then runs on at 1x, behind
the wall clock by the pause). The host's input reaches the UART only as fast
as its receive buffer takes it. What the board sends while no program has the
port open is discarded, as on a real board.

The motor parameters come from :mod:`labkit.motor.params` and are passed on the
harness's command line, so there is one source of truth.

Examples
--------
>>> from labkit.hardware.hil import SimulatedArduino
>>> with SimulatedArduino(realtime=False, truth_log="truth.csv") as board:   # doctest: +SKIP
...     print(board.port)                      # e.g. /dev/pts/4
...     # open board.port with labkit.hardware.serial_motor.SerialMotor or pyserial
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import threading
import weakref
from pathlib import Path

from labkit.errors import ParameterError, SimulatorError
from labkit.motor.params import MotorParams, lab_motor

#: Where ``make firmware`` puts the harness and the firmware (override with
#: the environment variable ``LABKIT_FIRMWARE_BUILD``).
DEFAULT_BUILD_DIR = Path(__file__).resolve().parents[2] / "firmware" / "build"

DRIVERS = {"mc33926": "labkit_motor.elf", "l6207": "labkit_motor_l6207.elf"}


def build_dir() -> Path:
    """The firmware build directory (``firmware/build``, or ``$LABKIT_FIRMWARE_BUILD``)."""
    env = os.environ.get("LABKIT_FIRMWARE_BUILD")
    return Path(env) if env else DEFAULT_BUILD_DIR


def harness_params(params: MotorParams) -> list[str]:
    """The harness options for ``params`` (output-shaft values, SI units, full precision)."""
    return [
        "--Ra", repr(float(params.Ra)),          # [ohm], Eq. (1)
        "--La", repr(float(params.La)),          # [H], Eq. (1)
        "--Ks", repr(float(params.Ks)),          # [V s/rad = N m/A], Eqs. (3)-(4)
        "--J", repr(float(params.J)),            # [kg m^2], Eq. (5)
        "--B", repr(float(params.B)),            # [N m s/rad], Eq. (2)
        "--Tc", repr(float(params.Tc)),          # [N m], Eq. (2)
        "--vsup", repr(float(params.v_supply)),  # [V]
        "--cpr", str(int(params.counts_per_rev)),
    ]


#: What the firmware is built for (labkit_motor.ino: LK_VSUP_MV, cfg.cpr).
FIRMWARE_V_SUPPLY = 12.0
FIRMWARE_CPR = 360


def _check_firmware_match(p: MotorParams) -> MotorParams:
    if p.v_supply != FIRMWARE_V_SUPPLY:
        raise ParameterError(
            f"v_supply = {p.v_supply!r} V, but the firmware converts duty cycles for a "
            f"{FIRMWARE_V_SUPPLY:g} V supply (LK_VSUP_MV in labkit_motor.ino), so its voltages would be "
            f"wrong. Use params.replace(v_supply={FIRMWARE_V_SUPPLY:g}), or rebuild the firmware for your supply."
        )
    if p.counts_per_rev != FIRMWARE_CPR:
        raise ParameterError(
            f"counts_per_rev = {p.counts_per_rev!r}, but the firmware assumes the EMG30's "
            f"{FIRMWARE_CPR} counts per revolution. Use params.replace(counts_per_rev={FIRMWARE_CPR})."
        )
    return p


#: The effects the harness's motor (firmware/hil/motor.c) reproduces beside the base model.
HARNESS_EFFECTS = ("backlash",)


def backlash_params(model) -> list[str]:
    """The harness options for a model's ``backlash`` effect (none without it)."""
    e = model.effect("backlash") if hasattr(model, "effect") else None
    if e is None:
        return []
    return ["--backlash", repr(float(e.gap)), "--load-share", repr(float(e.load_share))]   # [rad], [1]


def _as_params(params) -> MotorParams:
    if params is None:
        return lab_motor()
    if isinstance(params, MotorParams):
        return _check_firmware_match(params)
    from labkit.motor.model import MotorModel

    if isinstance(params, MotorModel):
        other = [e.name for e in params.effects if e.name not in HARNESS_EFFECTS]
        if other:
            raise ParameterError(
                f"the simulated Arduino simulates the base motor (paper Eqs. 1-5) and {list(HARNESS_EFFECTS)!r} "
                f"only; the model has effects {other!r} it cannot reproduce. Pass model.params, or use "
                "labkit.hardware.simdevice for a simulated motor with effects."
            )
        return _check_firmware_match(params.params)
    raise ParameterError(
        f"params must be a labkit MotorParams (e.g. labkit.motor.params.lab_motor()), got {params!r}."
    )


def _kill(proc: subprocess.Popen) -> None:
    """Stop the harness: SIGTERM, then SIGKILL if it does not exit within 2 s."""
    if proc.poll() is None:
        try:
            proc.terminate()
            proc.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=2.0)
        except ProcessLookupError:  # already gone
            pass
    for stream in (proc.stdout,):
        if stream is not None:
            try:
                stream.close()
            except OSError:
                pass


class SimulatedArduino:
    """A simulated Uno + motor-driver shield + EMG30 running the real firmware.

    Use it as a context manager; the harness process is always stopped on exit
    (also on an exception, at interpreter exit, and when this process dies:
    the harness watches its parent).

    Parameters
    ----------
    params : MotorParams or MotorModel, optional
        The motor at the output shaft (default :func:`labkit.motor.params.lab_motor`,
        the EMG30 with the lab's record-and-plates load, tau ~ 157 ms); a MotorModel may carry
        the ``backlash`` effect (the harness's motor has it, :data:`HARNESS_EFFECTS`).
    realtime : bool
        True (default): simulated time follows the wall clock, as a real board.
        False: as fast as the host allows (measured 6x real time streaming
        at Ts = 10 ms, 20x idle); use it where timing is judged by the device
        clock or the truth log, not the wall clock.
    truth_log : str or Path, optional
        CSV written by the harness with the simulated motor's true state every
        ``truth_period`` s: ``t`` [s], ``v`` applied [V], ``i`` [A], ``omega``
        [rad/s], ``theta`` [rad], ``counts``, ``nsf`` (1 ok, 0 driver fault).
        Read it with :meth:`read_truth`.
    link : str or Path, optional
        Also make this path a symlink to the pty (removed on exit).
    fault_at : float, optional
        Pull the driver's fault flag (nSF) low at this simulated time [s] for
        ``fault_for`` s (a driver fault); :meth:`inject_driver_fault` does it now.
    fault_for : float
        Duration of an injected driver fault [s] (default 0.05).
    driver : {"mc33926", "l6207"}
        Which firmware build and bridge to simulate (default the lab's MC33926 shield).
    truth_period : float
        Truth-log interval [s] (default 1 ms).
    step : float
        Physics step [s] (default 50 us; the voltage is held over it, the step is exact).
    startup_timeout : float
        Seconds to wait for the harness to report its pty.
    encoder : {"motor", "load"}
        Where the simulated encoder is: on the motor shaft (the EMG30's, default) or on the load,
        beyond the gearbox's backlash (``params`` a MotorModel with the ``backlash`` effect).

    Attributes
    ----------
    port : str
        The pty the firmware's UART is on (``/dev/pts/N``); None until started.
    truth_log : Path or None
    params : MotorParams
    """

    def __init__(
        self,
        params: MotorParams | None = None,
        *,
        realtime: bool = True,
        truth_log: str | os.PathLike | None = None,
        link: str | os.PathLike | None = None,
        fault_at: float | None = None,
        fault_for: float = 0.05,
        driver: str = "mc33926",
        truth_period: float = 1e-3,
        step: float = 50e-6,
        startup_timeout: float = 10.0,
        encoder: str = "motor",
    ) -> None:
        self.params = _as_params(params)
        self.model = params if hasattr(params, "effects") else None
        if encoder not in ("motor", "load"):
            raise ParameterError(f"encoder must be 'motor' (the EMG30's, on the motor shaft) or 'load', got {encoder!r}.")
        self.encoder = encoder
        if driver not in DRIVERS:
            raise ParameterError(f"driver must be one of {sorted(DRIVERS)!r}, got {driver!r}.")
        for name, value, lo, hi, unit in (
            ("fault_for", fault_for, 0.0, 3600.0, "s"),
            ("truth_period", truth_period, 0.0, 10.0, "s"),
            ("step", step, 0.0, 1e-3, "s"),
            ("startup_timeout", startup_timeout, 0.0, 600.0, "s"),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not lo < value <= hi:
                raise ParameterError(f"{name} must be a number of {unit} in ({lo:g}, {hi:g}], got {value!r}.")
        if fault_at is not None and (not isinstance(fault_at, (int, float)) or fault_at < 0):
            raise ParameterError(f"fault_at must be a simulated time >= 0 s or None, got {fault_at!r}.")
        self.realtime = bool(realtime)
        self.truth_log = Path(truth_log) if truth_log is not None else None
        self.link = Path(link) if link is not None else None
        self.fault_at = fault_at
        self.fault_for = float(fault_for)
        self.driver = driver
        self.truth_period = float(truth_period)
        self.step = float(step)
        self.startup_timeout = float(startup_timeout)
        self.port: str | None = None
        self._proc: subprocess.Popen | None = None
        self._stderr = None
        self._stdout_lines: list[str] = []
        self._finalizer = None

    # --- paths ------------------------------------------------------------------
    @property
    def harness(self) -> Path:
        """The harness executable (``firmware/build/labkit-hil``)."""
        return build_dir() / "labkit-hil"

    @property
    def firmware(self) -> Path:
        """The firmware the simulated board runs (``firmware/build/labkit_motor.elf``)."""
        return build_dir() / DRIVERS[self.driver]

    def command(self) -> list[str]:
        """The harness command line this object runs."""
        cmd = [str(self.harness), "--firmware", str(self.firmware), *harness_params(self.params)]
        if self.model is not None:
            cmd += backlash_params(self.model)
        if self.encoder != "motor":
            cmd += ["--encoder", self.encoder]
        cmd += ["--realtime" if self.realtime else "--fast", "--driver", self.driver]
        cmd += ["--step", repr(self.step), "--fault-for", repr(self.fault_for)]
        cmd += ["--parent", str(os.getpid())]
        if self.driver == "l6207":
            cmd += ["--isense", "0"]
        if self.truth_log is not None:
            cmd += ["--truth-log", str(self.truth_log), "--truth-period", repr(self.truth_period)]
        if self.link is not None:
            cmd += ["--link", str(self.link)]
        if self.fault_at is not None:
            cmd += ["--fault-at", repr(float(self.fault_at))]
        return cmd

    # --- life cycle -------------------------------------------------------------------
    def start(self) -> "SimulatedArduino":
        """Start the harness and wait until it reports its pty; returns self."""
        if self._proc is not None:
            raise SimulatorError("this SimulatedArduino is already running; use a new one or close() it first.")
        for path, what in ((self.harness, "the simulated-Arduino harness"), (self.firmware, "the firmware")):
            if not path.is_file():
                raise SimulatorError(
                    f"{what} {str(path)!r} does not exist: run `make firmware` in the labkit folder "
                    "(it builds the firmware and the simulator; needs the packages of scripts/system-deps.sh)."
                )
        self._stderr = tempfile.TemporaryFile(mode="w+", prefix="labkit-hil-", suffix=".log")
        try:
            self._proc = subprocess.Popen(
                self.command(), stdout=subprocess.PIPE, stderr=self._stderr, stdin=subprocess.DEVNULL,
                text=True, bufsize=1, start_new_session=False,
            )
        except OSError as exc:
            self._stderr.close()
            raise SimulatorError(f"cannot start {str(self.harness)!r}: {exc}. Run `make firmware` again.") from None
        self._finalizer = weakref.finalize(self, _kill, self._proc)
        ready = threading.Event()
        threading.Thread(target=self._read_stdout, args=(ready,), daemon=True, name="labkit-hil-stdout").start()
        if not ready.wait(self.startup_timeout) or self.port is None:
            self.close()
            raise SimulatorError(
                f"the simulated Arduino did not start within {self.startup_timeout:g} s "
                f"({self._why()}). Try `make firmware`; if it persists, run {self.command()[0]!r} by hand."
            )
        return self

    def _read_stdout(self, ready: threading.Event) -> None:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        try:
            for line in proc.stdout:      # keeps draining after READY, so the pipe never fills
                line = line.rstrip("\n")
                if len(self._stdout_lines) < 200:
                    self._stdout_lines.append(line)
                if line.startswith("PTY "):
                    self.port = line[4:].strip()
                elif line.startswith("READY"):
                    ready.set()
        except (OSError, ValueError):  # pipe closed by close()
            pass
        ready.set()

    def _why(self) -> str:
        if self._proc is not None and self._proc.poll() is not None:
            return f"it exited with status {self._proc.returncode}: {self.log_tail() or 'no message'}"
        return f"no 'PTY' line; it printed {self._stdout_lines[-5:]!r}"

    def log_tail(self, n: int = 5) -> str:
        """The harness's last ``n`` stderr lines (warnings, its exit statistics)."""
        if self._stderr is None or self._stderr.closed:
            return ""
        self._stderr.flush()
        self._stderr.seek(0)
        lines = [ln.strip() for ln in self._stderr.read().splitlines() if ln.strip()]
        return " | ".join(lines[-n:])

    @property
    def alive(self) -> bool:
        """True while the harness runs."""
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def wait(self, timeout: float | None = None) -> int | None:
        """Wait up to ``timeout`` s for the harness to exit; its exit status, or None if it still runs."""
        if self._proc is None:
            return None
        try:
            return self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def _signal(self, sig: int, what: str) -> None:
        if not self.alive:
            raise SimulatorError(f"cannot {what}: the simulated Arduino is not running ({self._why()}).")
        os.kill(self._proc.pid, sig)

    def inject_driver_fault(self) -> None:
        """Pull the driver's nSF line low for ``fault_for`` s now (the firmware latches fault 2)."""
        self._signal(signal.SIGUSR1, "inject a driver fault")

    def reset_board(self) -> None:
        """Reset the simulated ATmega328P (as the reset button or a DTR pulse on a real Uno)."""
        self._signal(signal.SIGUSR2, "reset the board")

    def close(self) -> str:
        """Stop the harness (idempotent); returns its final statistics line."""
        stats = ""
        if self._proc is not None:
            _kill(self._proc)
            if self._finalizer is not None:
                self._finalizer.detach()
            stats = self.log_tail(1)
        if self._stderr is not None and not self._stderr.closed:
            self._stderr.close()
        self.port = None
        return stats

    def __enter__(self) -> "SimulatedArduino":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- results ------------------------------------------------------------------------
    def read_truth(self):
        """The truth log as a DataFrame (``t, v, i, omega, theta, counts, nsf``); see ``truth_log``."""
        if self.truth_log is None:
            raise SimulatorError("no truth log: create the SimulatedArduino with truth_log='FILE.csv'.")
        return read_truth_log(self.truth_log)

    def __repr__(self) -> str:
        state = f"on {self.port}" if self.alive else "stopped"
        return f"SimulatedArduino({self.driver}, {'realtime' if self.realtime else 'fast'}, {state})"


def read_truth_log(path: str | os.PathLike):
    """Read a harness truth log (CSV, ``#`` comment line) into a DataFrame.

    Columns: ``t`` [s], ``v`` applied voltage [V], ``i`` current [A], ``omega``
    [rad/s], ``theta`` [rad] (motor side), ``counts`` (encoder), ``nsf`` (1 ok, 0 fault),
    ``theta_load`` [rad] (the load, beyond the backlash; ``theta`` without it).
    """
    import pandas as pd

    import io

    from labkit import safefiles
    from labkit.errors import DataFileError

    path = Path(path)
    if not path.is_file():
        raise SimulatorError(f"truth log {str(path)!r} does not exist (was the simulator started with it?).")
    try:   # the harness flushes every 50 ms of simulated time and at exit
        data = safefiles.read_regular(path, max_bytes=1 << 30, what="truth log")
    except DataFileError as exc:
        raise SimulatorError(str(exc)) from None
    return pd.read_csv(io.BytesIO(data), comment="#")
