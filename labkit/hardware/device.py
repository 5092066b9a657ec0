"""One motor interface for the simulator and the real board.

A notebook switches between them with one line, as with TCLab, but without
global flags or a hidden clock speed-up::

    from labkit.hardware.device import open_motor
    with open_motor(PORT) as motor:          # PORT = "sim", "auto" or "/dev/ttyACM0"
        motor.record_to("runs/step.csv")
        motor.set_voltage(2.0)
        for s in motor.samples(3.0):        # one Sample per sample period Ts
            if s.t > 1.0:
                motor.set_voltage(10.0)
    # leaving the block (normally, by an exception or Ctrl-C) sets 0 V

Both implementations -- :class:`labkit.hardware.simdevice.SimulatedMotor` (the model
in-process) and :class:`labkit.hardware.serial_motor.SerialMotor` (the Arduino running
``firmware/labkit_motor``, or the simulated Arduino's pty) -- follow the
:class:`Motor` protocol below and share :class:`MotorBase`.

Speed is measured as the firmware measures it, from encoder counts per sample
period (``PROTOCOL_SPEC``/``firmware/PROTOCOL.md``)::

    omega_k = (counts_k - counts_{k-1}) 2 pi / (cpr Ts)        [rad/s]
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Protocol, runtime_checkable

from labkit.errors import DeviceError, ParameterError

#: Default sample period [s]: the paper's 50 ms (Sect. 3, long against tau ~ 150 ms but
#: needed for enough encoder transitions at low speed, Fig. 5); also the firmware default.
DEFAULT_SAMPLE_TIME = 0.05

#: Anti-windup modes of the on-board PI, as the firmware names them (PROTOCOL_SPEC).
ANTI_WINDUP_MODES = ("none", "conditional", "backcalc")
_ALIASES = {
    "none": "none", "off": "none",
    "conditional": "conditional", "clamping": "conditional", "conditional-integration": "conditional",
    "backcalc": "backcalc", "back-calculation": "backcalc", "back_calculation": "backcalc",
    "backcalculation": "backcalc", "tracking": "backcalc",
}


@dataclass(frozen=True)
class Sample:
    """One sample period's measurement, as the board streams it.

    Attributes
    ----------
    t : float
        Time of the sample [s] on the device's clock, from the start of the stream.
    seq : int
        Sequence number of the sample line (consecutive; a gap means lost lines).
    counts : int
        Cumulative encoder count (360 per output revolution on the EMG30).
    omega : float
        Output-shaft speed [rad/s] from the counts over the last sample period.
    u : float
        Voltage applied to the motor from this sample on [V].
    i : float
        Measured motor current [A] (signed by direction).
    setpoint : float
        Speed setpoint of the on-board PI [rad/s]; 0 in open-loop mode.
    fault : int
        0 none, 1 watchdog (host went silent), 2 motor-driver fault.
    """

    t: float
    seq: int
    counts: int
    omega: float
    u: float
    i: float
    setpoint: float
    fault: int = 0


FAULTS = {
    0: "none",
    1: "watchdog: the board heard no command from the host for longer than its watchdog time and set 0 V",
    2: "motor-driver fault: the MC33926 pulled nSF low (over-temperature, short circuit or under-voltage) and the board set 0 V",
}


def omega_from_counts(delta_counts: int, periods: int, sample_time: float, counts_per_rev: int) -> float:
    """Speed [rad/s] from an encoder-count difference over ``periods`` sample periods of ``sample_time`` [s].

    ``omega = delta_counts 2 pi / (cpr periods Ts)``, the firmware's formula.
    """
    return delta_counts * 2.0 * math.pi / (counts_per_rev * periods * sample_time)


@runtime_checkable
class Motor(Protocol):
    """What every labkit motor offers (simulated or real). Units: V, A, rad/s, s."""

    sample_time: float       #: sample period Ts [s]
    counts_per_rev: int      #: encoder counts per output revolution
    v_supply: float          #: supply voltage [V], the largest |u|
    source: str              #: where the data comes from (for the CSV metadata)
    lost_samples: int        #: sample lines lost so far (sequence gaps)

    def set_voltage(self, volts: float) -> float:
        """Open-loop: apply ``volts`` [V] (clamped to the supply); returns the applied voltage."""

    def stop(self) -> None:
        """0 V, open-loop mode."""

    def run_pi(self, kc: float, ti: float, setpoint: float, anti_windup: str = "conditional",
               tt: float | None = None) -> None:
        """Closed loop on the board: PI with gain ``kc`` [V/(rad/s)], integral time ``ti`` [s]."""

    def set_setpoint(self, setpoint: float) -> None:
        """New speed setpoint [rad/s] for the running on-board PI."""

    def read(self, timeout: float | None = None) -> Sample:
        """The next sample in order (none is skipped)."""

    def latest(self, timeout: float | None = None) -> Sample:
        """The newest sample (older unread ones are dropped from the queue, not from the recording)."""

    def samples(self, duration: float) -> Iterator[Sample]:
        """The next ``duration`` seconds of samples."""

    def drain(self) -> int:
        """Drop the queued, unread samples (they stay in the recording); returns how many."""

    def record_to(self, path, **metadata): ...

    def stop_recording(self) -> None: ...

    @property
    def metadata(self) -> dict: ...

    def close(self) -> None:
        """0 V and release the device."""

    def __enter__(self): ...

    def __exit__(self, *exc) -> None: ...


# ---------------------------------------------------------------- validation helpers
def check_number(name: str, value, unit: str, *, positive: bool = False, non_negative: bool = False) -> float:
    """``value`` as a finite float, or a :class:`ParameterError` that names it."""
    if isinstance(value, bool) or value is Ellipsis:
        raise ParameterError(f"{name} must be a number in [{unit}], got {value!r}.")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in [{unit}], got {value!r}.") from None
    if not math.isfinite(x):
        raise ParameterError(f"{name} must be a finite number in [{unit}], got {value!r}.")
    if positive and x <= 0:
        raise ParameterError(f"{name} must be > 0 [{unit}], got {value!r}.")
    if non_negative and x < 0:
        raise ParameterError(f"{name} must be >= 0 [{unit}], got {value!r}.")
    return x


def check_sample_time(sample_time) -> float:
    """A sample period the firmware accepts: whole milliseconds from 1 ms to 1 s (``TS`` command)."""
    ts = check_number("sample_time", sample_time, "s", positive=True)
    ms = round(ts * 1000)
    if not (1 <= ms <= 1000) or abs(ts * 1000 - ms) > 1e-6:
        raise ParameterError(
            f"sample_time must be a whole number of milliseconds between 0.001 and 1 s, got {sample_time!r}; "
            "the paper uses 0.05 s."
        )
    return ms / 1000.0


def anti_windup_mode(mode) -> str:
    """The firmware's name for an anti-windup mode (accepts ``back-calculation`` etc.)."""
    key = str(mode).strip().lower() if isinstance(mode, str) else None
    if key not in _ALIASES:
        raise ParameterError(
            f"anti_windup must be one of {list(ANTI_WINDUP_MODES)!r} (or 'back-calculation'), got {mode!r}."
        )
    return _ALIASES[key]


def check_pi(kc, ti, setpoint, anti_windup, tt) -> tuple[float, float, float, str, float | None]:
    """Validated on-board PI settings ``(kc [V/(rad/s)], ti [s], setpoint [rad/s], mode, tt [s])``."""
    kc = check_number("kc", kc, "V/(rad/s)", positive=True)
    ti = check_number("ti", ti, "s (0 = no integral action)", non_negative=True)
    sp = check_number("setpoint", setpoint, "rad/s")
    mode = anti_windup_mode(anti_windup)
    if tt is not None:
        tt = check_number("tt", tt, "s", positive=True)
    return kc, ti, sp, mode, tt


# ---------------------------------------------------------------- shared behaviour
class MotorBase:
    """Behaviour both motors share: iteration, recording, safe closing.

    Subclasses implement ``read``, ``latest``, ``set_voltage``, ``stop``,
    ``run_pi``, ``set_setpoint``, ``_close`` and ``metadata``.
    """

    sample_time: float = DEFAULT_SAMPLE_TIME
    counts_per_rev: int = 360
    v_supply: float = 12.0
    source: str = "?"
    lost_samples: int = 0

    def __init__(self) -> None:
        self._recorder = None
        self.last_recorder = None   #: the most recently closed Recorder (its ``rows``, ``path``)
        self._closed = False
        self._owned: list = []     # things to close after the motor (e.g. the simulated Arduino)

    def attach(self, resource) -> None:
        """Close ``resource`` (anything with ``close()``) when this motor closes, after setting 0 V."""
        self._owned.append(resource)

    # --- recording -------------------------------------------------
    def record_to(self, path, **metadata):
        """Write every following sample to the CSV file ``path`` as it arrives (flushed per line).

        Extra keyword arguments become ``# key: value`` metadata lines (after the
        device's own: sample time, counts per rev, supply, source, firmware).
        Returns the :class:`labkit.hardware.recorder.Recorder`. A previous recording is closed.
        """
        from labkit.hardware.recorder import Recorder

        self._check_open()
        rec = Recorder(path, {**self.metadata, **metadata})
        old, self._recorder = self._recorder, rec
        if old is not None:
            old.close()
        return rec

    def stop_recording(self, complete: bool = False) -> None:
        """Close the CSV file (samples keep coming, but are no longer written).

        ``complete``: the run ended normally; the file gets its ``# status: complete`` line.
        """
        rec, self._recorder = self._recorder, None
        if rec is not None:
            rec.finish() if complete else rec.close()
            self.last_recorder = rec

    @property
    def recorder(self):
        """The active :class:`~labkit.hardware.recorder.Recorder`, or ``None``."""
        return self._recorder

    def _record(self, sample: Sample) -> None:
        rec = self._recorder
        if rec is not None:
            rec.write(sample)

    # --- iteration -------------------------------------------------
    def samples(self, duration: float, *, timeout: float | None = None) -> Iterator[Sample]:
        """Yield the samples of the next ``duration`` seconds [s] (``round(duration / Ts)`` samples).

        The count follows the device clock, so a lost line does not lengthen the run.
        """
        duration = check_number("duration", duration, "s", positive=True)
        n = max(1, round(duration / self.sample_time))
        first = self.read(timeout)
        yield first
        t_last = first.t + (n - 1) * self.sample_time - 0.5 * self.sample_time
        if n == 1:
            return
        while True:
            s = self.read(timeout)
            yield s
            if s.t >= t_last:
                return

    # --- lifetime --------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceError(
                f"this motor ({self.source}) is closed; open it again with labkit.hardware.device.open_motor(...)."
            )

    def close(self) -> None:
        """Set 0 V, stop the stream and release the device. Safe to call twice."""
        if self._closed:
            return
        try:
            self._close()
        finally:
            self._closed = True
            self.stop_recording()
            while self._owned:
                self._owned.pop().close()

    def _close(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None and self._recorder is not None:
            self.stop_recording(complete=True)  # the with block ended normally: a complete recording
        self.close()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.source} Ts={self.sample_time:g} s {state}>"


def open_motor(port=None, *, sample_time: float = DEFAULT_SAMPLE_TIME, record=None, **options) -> MotorBase:
    """Open the simulated motor or the real board, with the same interface.

    Parameters
    ----------
    port : None, "sim", "auto" or str
        ``None`` or ``"sim"``: the in-process simulated motor
        (:class:`labkit.hardware.simdevice.SimulatedMotor`). ``"auto"``: the one Arduino
        found by USB vendor/product id (:func:`labkit.hardware.ports.find_board`). Anything
        else: a serial device path (``"/dev/ttyACM0"``, ``"COM3"``, the simulated
        Arduino's pty) for :class:`labkit.hardware.serial_motor.SerialMotor`.
    sample_time : float
        Sample (and on-board controller) period Ts [s]; default 0.05 (the paper's).
    record : path, optional
        Start recording to this CSV file at once (see :meth:`MotorBase.record_to`).
    **options
        Passed on: ``model``, ``realtime``, ``dt`` for the simulator; ``watchdog``,
        ``keepalive``, ``reply_timeout``, ``connect_timeout`` for the board.
    """
    if port is None or (isinstance(port, str) and port.strip().lower() == "sim"):
        from labkit.hardware.simdevice import SimulatedMotor

        motor = SimulatedMotor(sample_time=sample_time, **options)
    else:
        if not isinstance(port, (str, os.PathLike)):
            raise ParameterError(
                f"port must be None/'sim' (simulator), 'auto' or a serial device path such as '/dev/ttyACM0', got {port!r}."
            )
        from labkit.hardware.ports import find_board
        from labkit.hardware.serial_motor import SerialMotor

        device = find_board(str(port) if isinstance(port, Path) else os.fspath(port))
        motor = SerialMotor(device, sample_time=sample_time, **options)
    if record is not None:
        try:
            motor.record_to(record)
        except BaseException:
            motor.close()
            raise
    return motor


def open_kit(port=None, *, sample_time: float = DEFAULT_SAMPLE_TIME, record=None, realtime: bool = True,
             params=None, truth_log=None) -> MotorBase:
    """The course's kit: the simulated Arduino by default, the real board when ``port`` is given.

    Parameters
    ----------
    port : None, "auto" or str
        ``None``: start a simulated Arduino (:class:`labkit.hardware.hil.SimulatedArduino`,
        the real firmware on a simulated ATmega328P and EMG30) and connect to it
        through the serial driver, exactly as to a board. If the firmware is not
        built (``make firmware``), the in-process simulator is used instead and a
        warning says so. ``"sim"``: the in-process simulator. ``"auto"`` or a
        device path: the real board (:func:`open_motor`).
    sample_time : float
        Ts [s] (default 0.05).
    record : path, optional
        CSV file to record to from the start.
    realtime : bool
        Simulated Arduino only: real-time pacing (default) or as fast as it computes
        (then the watchdog is set to 5 s of board time, its maximum).
    params : MotorParams, optional
        The simulated motor (default :func:`labkit.motor.params.lab_motor`).
    truth_log : path, optional
        Simulated Arduino only: CSV of the true motor state (see ``labkit.hardware.hil``).

    Returns
    -------
    MotorBase
        The motor; closing it sets 0 V and stops the simulated Arduino.
    """
    if port is not None:
        options = {"model": params} if params is not None and str(port).strip().lower() == "sim" else {}
        return open_motor(port, sample_time=sample_time, record=record, **options)
    import warnings

    from labkit.errors import LabkitError

    try:
        from labkit.hardware.hil import SimulatedArduino

        board = SimulatedArduino(params, realtime=realtime, truth_log=truth_log).start()
    except (ImportError, LabkitError) as exc:
        warnings.warn(f"the simulated Arduino is not available ({exc}); using the in-process simulator instead.",
                      RuntimeWarning, stacklevel=2)
        return open_motor("sim", sample_time=sample_time, record=record, model=params, realtime=realtime)
    try:
        motor = open_motor(board.port, sample_time=sample_time, watchdog=0.5 if realtime else 5.0)
    except BaseException:
        board.close()
        raise
    motor.source = f"simulated Arduino {board.port} (labkit.hardware.hil, {'real time' if realtime else 'fast'})"
    motor.attach(board)
    if record is not None:
        try:
            motor.record_to(record)
        except BaseException:
            motor.close()
            raise
    return motor


def run_step(motor, v_from: float = 2.0, v_to: float = 10.0, *, at: float = 1.0, duration: float = 3.0,
             record=None, on_sample=None, **metadata) -> list:
    """The open-loop step test: ``v_from`` [V], then ``v_to`` [V] from ``at`` [s], for ``duration`` [s].

    ``record``: a CSV file that gets exactly the run's samples, starting with
    ``v_from`` already applied (extra keywords become metadata lines). The motor
    is left at 0 V. ``on_sample(sample)`` is called for every sample (e.g. a live
    plot). Returns the samples. A latched board fault stops the run with
    :class:`~labkit.errors.DeviceFault`.
    """
    v_from = check_number("v_from", v_from, "V")
    v_to = check_number("v_to", v_to, "V")
    duration = check_number("duration", duration, "s", positive=True)
    at = check_number("at", at, "s", non_negative=True)
    if at >= duration:
        raise ParameterError(f"the step time ({at!r} s) must come before the end of the run ({duration!r} s).")
    for v in (v_from, v_to):
        if abs(v) > motor.v_supply:
            raise ParameterError(f"{v!r} V is beyond the {motor.v_supply:g} V supply; the board would clamp it.")
    try:
        motor.set_voltage(v_from)
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment=f"step {v_from:g} V -> {v_to:g} V at {at:g} s", **metadata)
        out = _run_schedule(motor, duration, [(at, lambda: motor.set_voltage(v_to))], on_sample)
    except BaseException:
        _stop_quietly(motor)
        raise
    if record is not None:
        motor.stop_recording(complete=True)  # the file holds exactly the run: not the 0 V sample after it
    motor.stop()
    return out


def run_pi_steps(motor, kc: float, ti: float, setpoints, *, duration: float, anti_windup: str = "conditional",
                 tt: float | None = None, record=None, on_sample=None, **metadata) -> list:
    """A closed-loop run of the on-board PI through setpoint steps, then 0 V.

    Parameters
    ----------
    setpoints : float or list of (time [s], setpoint [rad/s])
        A constant setpoint from the start, or steps at the given times after the
        first sample. The PI is started at the first setpoint (bumpless: its
        integral starts at ``u_now - P``); a run that starts at rest with a first
        setpoint of 0 starts with a zero integral, as a simulation does.
    duration : float
        Length [s].
    record : path, optional
        CSV file for exactly the run's samples (extra keywords become metadata lines).
    """
    kc, ti, _, mode, tt = check_pi(kc, ti, 0.0, anti_windup, tt)
    if isinstance(setpoints, (int, float)) and not isinstance(setpoints, bool):
        setpoints = [(0.0, float(setpoints))]
    try:
        plan = sorted((check_number("setpoint time", t, "s", non_negative=True),
                       check_number("setpoint", w, "rad/s")) for t, w in setpoints)
    except (TypeError, ValueError):
        raise ParameterError(
            f"setpoints must be a speed [rad/s] or a list of (time [s], speed [rad/s]) pairs, got {setpoints!r}."
        ) from None
    if not plan:
        raise ParameterError("setpoints is empty; give at least one (time, speed) pair.")
    duration = check_number("duration", duration, "s", positive=True)
    try:
        motor.drain()
        if record is not None:
            motor.record_to(record, experiment="on-board PI", kc=kc, ti=ti, anti_windup=mode,
                            tt=tt if tt else ti, setpoints=" ".join(f"{t:g}s:{w:g}" for t, w in plan), **metadata)
        motor.run_pi(kc, ti, plan[0][1], anti_windup=mode, tt=tt)
        events = [(t, lambda w=w: motor.set_setpoint(w)) for t, w in plan[1:]]
        out = _run_schedule(motor, duration, events, on_sample)
    except BaseException:
        _stop_quietly(motor)
        raise
    if record is not None:
        motor.stop_recording(complete=True)  # the file holds exactly the run: not the 0 V sample after it
    motor.stop()
    return out


def _run_schedule(motor, duration: float, events, on_sample) -> list:
    """Read ``duration`` [s] of samples; run each ``(time [s], action)`` at the first sample at
    least ``time`` after the first one (half a period early counts). Returns the samples."""
    out: list = []
    nxt = 0
    t0 = None
    for s in motor.samples(duration):
        _check_fault(s)
        t0 = s.t if t0 is None else t0
        while nxt < len(events) and s.t - t0 >= events[nxt][0] - 0.5 * motor.sample_time:
            events[nxt][1]()
            nxt += 1
        out.append(s)
        if on_sample is not None:
            on_sample(s)
    return out


def _stop_quietly(motor) -> None:
    """0 V while another error is on its way (which says more than a failing STOP would)."""
    from labkit.errors import LabkitError

    if motor.closed:
        return
    try:
        motor.stop()
    except LabkitError:
        pass  # the link is gone; the board's watchdog sets 0 V


def _check_fault(sample) -> None:
    if sample.fault:
        from labkit.errors import DeviceFault

        raise DeviceFault(
            f"the board latched fault {sample.fault} at t = {sample.t:.2f} s ({FAULTS.get(sample.fault, '?')}); "
            "the motor is at 0 V. The samples so far are in the recording."
        )


def samples_frame(samples):
    """Samples as a DataFrame: ``t`` [s] from the first, ``seq``, ``u`` [V], ``omega`` [rad/s], ``counts``, ``i`` [A],
    ``setpoint`` [rad/s], ``fault``."""
    import pandas as pd

    rows = [(s.t, s.seq, s.u, s.omega, s.counts, s.i, s.setpoint, s.fault) for s in samples]
    df = pd.DataFrame(rows, columns=["t", "seq", "u", "omega", "counts", "i", "setpoint", "fault"])
    if len(df):
        df["t"] = df["t"] - df["t"].iloc[0]
    return df
