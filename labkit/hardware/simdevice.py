"""The motor board simulated in-process: the model behind the same interface as the real board.

:class:`SimulatedMotor` behaves like ``firmware/labkit_motor`` seen through
:class:`labkit.hardware.serial_motor.SerialMotor`: one :class:`~labkit.hardware.interface.Sample`
per sample period Ts, speed from encoder counts per period, an "on-board" PI
(:class:`labkit.control.controller.PID`, the algorithm the firmware runs in C) with a
bumpless switch from open loop, voltage clamped to the supply.

Time is **virtual** by default: each :meth:`~SimulatedMotor.read` advances the
plant (:class:`labkit.motor.sim.Plant`, the paper's Eqs. 1-5 at 1 kHz) by one period
without sleeping, so a 10 s run takes milliseconds. With ``realtime=True`` the
samples are paced by a monotonic clock (injectable, for tests), so host-side
real-time loops can be tried without hardware. There is no hidden speed-up
factor: virtual or real time, nothing in between.
"""

from __future__ import annotations

import collections
import math
import time
from typing import Callable

from labkit.hardware.base import MotorBase
from labkit.hardware.interface import DEFAULT_SAMPLE_TIME, Sample, omega_from_counts
from labkit.hardware.validate import (check_number, check_pi, check_position, check_position_controller,
                                     check_sample_time, check_sine)
from labkit.errors import ParameterError

_MODE_TO_PID = {"none": "none", "conditional": "conditional", "backcalc": "back-calculation"}


class SimulatedMotor(MotorBase):
    """The EMG30 model as a motor board (same interface as :class:`~labkit.hardware.serial_motor.SerialMotor`).

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant. Default :func:`labkit.motor.params.lab_motor` (EMG30 with the control
        lab's record-and-plates load, tau ~ 157 ms; paper Sect. 3).
    sample_time : float
        Sample and on-board controller period Ts [s] (whole ms); default 0.05 (the paper's).
    dt : float
        Internal integration step [s] (default 1e-3, 1 kHz: the firmware's control tick).
    realtime : bool
        Pace samples by ``clock`` (True) or advance virtual time per read (False, default).
    encoder : {"motor", "load"}
        Where the encoder is: on the motor shaft (the EMG30's, default) or on the load, beyond a
        ``backlash`` effect's dead angle (as the simulated Arduino's ``encoder``).
    clock, sleep : callables
        Monotonic clock [s] and sleep function used in real-time mode (inject fakes in tests).
    """

    def __init__(self, model=None, *, sample_time: float = DEFAULT_SAMPLE_TIME, dt: float = 1e-3,
                 realtime: bool = False, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, encoder: str = "motor") -> None:
        from labkit.motor.params import lab_motor
        from labkit.motor.sim import Plant

        super().__init__()
        self.sample_time = check_sample_time(sample_time)
        self.plant = Plant(lab_motor() if model is None else model, dt=dt)
        self._n_per = round(self.sample_time / self.plant.dt)
        if abs(self._n_per * self.plant.dt - self.sample_time) > 1e-9:
            raise ParameterError(
                f"sample_time = {sample_time!r} s must be a whole number of internal steps dt = {dt!r} s."
            )
        if encoder not in ("motor", "load"):
            raise ParameterError(f"encoder must be 'motor' (the EMG30's, on the motor shaft) or 'load', got {encoder!r}.")
        self.encoder = encoder
        p = self.plant.model.params
        self.counts_per_rev = int(p.counts_per_rev)
        self.v_supply = float(p.v_supply)
        self.realtime = bool(realtime)
        self.source = "simulated in-process (labkit.hardware.simdevice" + (", real time)" if self.realtime else ", virtual time)")
        self.firmware = "none (in-process simulation)"
        self._clock = clock
        self._sleep = sleep
        self._t0_wall = clock() if self.realtime else 0.0
        self._u = 0.0                 # voltage applied now [V]
        self._pid = None              # on-board PI (closed loop) or None (open loop)
        self._pos = None              # on-board position loop (PositionController) or None
        self._target = 0              # its setpoint [counts]
        self._sine = None             # the sine excitation (_Sine) or None
        self._seq = 0
        self._counts_prev = self._counts()
        self._omega = 0.0             # last measured speed [rad/s]
        self._queue: collections.deque[Sample] = collections.deque()
        self._last: Sample | None = None
        self.lost_samples = 0

    # --- the "firmware" ---------------------------------------------------------
    def _tick(self) -> Sample:
        """One sample period: hold the voltage for Ts, measure, run the PI, emit the sample."""
        self.plant.hold(self._u, self.sample_time)
        self._seq += 1
        counts = self._counts()
        omega = omega_from_counts(counts - self._counts_prev, 1, self.sample_time, self.counts_per_rev)
        self._counts_prev = counts
        self._omega = omega
        if self._pid is not None:
            self._u = float(self._pid(omega, dt=self.sample_time))
        elif self._pos is not None:
            self._u = self._clamp(float(self._pos(counts, self._target, self.sample_time)))
        elif self._sine is not None:
            self._u = self._clamp(self._sine.next())
        s = Sample(
            t=self._seq * self.sample_time,
            seq=self._seq,
            counts=counts,
            omega=omega,
            u=self._u,
            i=self.plant.i,
            setpoint=self._setpoint_now(),
            fault=0,
        )
        self._record(s)
        self._last = s
        return s

    def _counts(self) -> int:
        if self.encoder == "motor":
            return self.plant.counts
        return int(math.floor(self.plant.theta_load * self.counts_per_rev / (2 * math.pi) + 1e-9))

    def _setpoint_now(self) -> float:
        if self._pid is not None:
            return self._pid.setpoint
        if self._pos is not None:
            return float(self._target)
        if self._sine is not None:
            return self._sine.f
        return 0.0

    def _open_loop(self) -> None:
        self._pid = None
        self._pos = None
        self._sine = None

    def _due(self) -> int:
        """Sample number due now on the real-time clock."""
        return math.floor((self._clock() - self._t0_wall) / self.sample_time + 1e-9)

    def _catch_up(self) -> None:
        if self.realtime:
            due = self._due()
            while self._seq < due:
                self._queue.append(self._tick())

    def _clamp(self, v: float) -> float:
        return max(-self.v_supply, min(self.v_supply, v))

    # --- interface ---------------------------------------------------------------
    @property
    def metadata(self) -> dict:
        from labkit import __version__

        p = self.plant.model.params
        return {
            "sample_time": self.sample_time,
            "counts_per_rev": self.counts_per_rev,
            "v_supply": self.v_supply,
            "source": self.source,
            "firmware": self.firmware,
            "model": ", ".join(f"{k}={v:.6g}" for k, v in p.as_dict().items()),
            "effects": ", ".join(e.name for e in self.plant.model.effects) or "none",
            "labkit": __version__,
        }

    @property
    def voltage(self) -> float:
        """The voltage applied now [V]."""
        return self._u

    @property
    def closed_loop(self) -> bool:
        """True while the on-board PI runs."""
        return self._pid is not None

    def set_voltage(self, volts: float) -> float:
        """Open-loop: apply ``volts`` [V], clamped to +/- supply. Returns the applied voltage [V]."""
        self._check_open()
        v = self._clamp(check_number("volts", volts, "V"))
        self._catch_up()
        self._open_loop()
        self._u = v
        return v

    def stop(self) -> None:
        """0 V, open-loop mode."""
        self._check_open()
        self._catch_up()
        self._open_loop()
        self._u = 0.0

    def run_pi(self, kc: float, ti: float, setpoint: float, anti_windup: str = "conditional",
               tt: float | None = None) -> None:
        """Start the on-board PI on ``setpoint`` [rad/s]: gain ``kc`` [V/(rad/s)], integral time ``ti`` [s].

        Bumpless from open loop: the integral starts so that the output equals the
        present voltage (as the firmware's ``SP``). Called while the PI runs, it
        changes gains and setpoint and keeps the integral (as the firmware's ``PI``).
        """
        from labkit.control.controller import PID

        self._check_open()
        kc, ti, sp, mode, tt = check_pi(kc, ti, setpoint, anti_windup, tt)
        self._catch_up()
        if self._pid is not None:
            self._pid.tunings = (kc, ti, 0.0)
            self._pid.anti_windup = _MODE_TO_PID[mode]
            self._pid.Tt = tt
            self._pid.setpoint = sp
            return
        pid = PID(kc, ti, 0.0, setpoint=sp, sample_time=self.sample_time,
                  output_limits=(-self.v_supply, self.v_supply), anti_windup=_MODE_TO_PID[mode], Tt=tt,
                  auto_mode=False)
        pid(self._omega)                       # manual mode: remembers the last measurement
        pid.set_auto_mode(True, last_output=self._u)
        self._open_loop()
        self._pid = pid

    def set_setpoint(self, setpoint: float) -> None:
        """Change the on-board PI's setpoint [rad/s] (after :meth:`run_pi`)."""
        self._check_open()
        sp = check_number("setpoint", setpoint, "rad/s")
        if self._pid is None:
            raise ParameterError("set_setpoint needs the on-board PI running: call run_pi(kc, ti, setpoint) first.")
        self._catch_up()
        self._pid.setpoint = sp

    def run_position(self, controller, target: int) -> None:
        """Start the on-board position loop (as the firmware's ``PP``/``PC`` then ``POS``) on ``target`` [counts].

        From another mode it starts fresh (no integral, no history: the firmware's ``POS``). In
        position mode already, the new gains apply from the next period and the integral is kept
        (the firmware's ``PP``/``PC``/``PI``); the structure cannot change there (``stop()`` first).
        """
        self._check_open()
        controller = check_position_controller(controller)
        target = check_position(target)
        self._catch_up()
        if self._pos is not None:
            if controller.structure != self._pos.structure:
                raise ParameterError(
                    f"the position loop runs as {self._pos.structure!r}; call stop() before switching to "
                    f"{controller.structure!r}."
                )
            self._pos.retune(controller)
        else:
            pos = controller.copy(counts_per_rev=self.counts_per_rev,
                                  output_limits=(-self.v_supply, self.v_supply))
            self._open_loop()
            self._pos = pos
        self._target = target

    def set_position(self, target: int) -> None:
        """New setpoint [counts] for the running position loop (the firmware's ``POS``)."""
        self._check_open()
        target = check_position(target)
        if self._pos is None:
            raise ParameterError("set_position needs the position loop running: call run_position(controller, target) first.")
        self._catch_up()
        self._target = target

    def run_sine(self, offset: float, amplitude: float, frequency: float, *, f_end: float | None = None,
                 duration: float | None = None) -> None:
        """Open loop with ``offset + amplitude sin(2 pi f t)`` [V] set at every sample (the firmware's ``SINE``).

        A chirp when ``f_end`` [Hz] and ``duration`` [s] are given: the frequency rises linearly from
        ``frequency`` to ``f_end`` over ``duration``, then stays. The offset is applied at once.
        """
        self._check_open()
        off, amp, f0, f1, dur = check_sine(offset, amplitude, frequency, self.sample_time, self.v_supply,
                                           f_end, duration)
        self._catch_up()
        self._open_loop()
        self._sine = _Sine(off, amp, f0, f1, dur, self.sample_time)
        self._u = self._clamp(off)

    def read(self, timeout: float | None = None) -> Sample:
        """The next sample (virtual time: advances the plant by one period at once)."""
        self._check_open()
        if timeout is not None:
            check_number("timeout", timeout, "s", positive=True)
        try:
            self._catch_up()
            if self._queue:
                return self._queue.popleft()
            if self.realtime:
                due = self._t0_wall + (self._seq + 1) * self.sample_time
                while (left := due - self._clock()) > 0:
                    self._sleep(left)
            return self._tick()
        except KeyboardInterrupt:
            self._open_loop()
            self._u = 0.0
            raise

    def latest(self, timeout: float | None = None) -> Sample:
        """The newest sample; in real time, the one due now (waits only if none has come yet)."""
        self._check_open()
        if self.realtime:
            self._catch_up()
            if self._queue:
                s = self._queue[-1]
                self._queue.clear()
                return s
            if self._last is not None:
                return self._last
        return self.read(timeout)

    def drain(self) -> int:
        """Drop queued, unread samples (real-time mode); returns how many."""
        self._catch_up()
        n = len(self._queue)
        self._queue.clear()
        return n

    def _close(self) -> None:
        self._open_loop()
        self._u = 0.0


class _Sine:
    """The firmware's sine generator (``lk_dev.c``, mode SINE), in double precision.

    At the k-th sample after the command: ``f_k = f0 + (f1 - f0) min(k Ts / T, 1)``,
    ``phase += f_k Ts`` [cycles], ``u_k = offset + amplitude sin(2 pi phase)``.
    """

    def __init__(self, offset: float, amplitude: float, f0: float, f1: float | None, duration: float | None,
                 Ts: float) -> None:
        self.offset, self.amplitude, self.f0, self.Ts = offset, amplitude, f0, Ts
        self.f1 = f0 if f1 is None else f1
        self.duration = duration or 0.0
        self.f = f0
        self.phase = 0.0
        self.k = 0

    def next(self) -> float:
        self.k += 1
        frac = min(self.k * self.Ts / self.duration, 1.0) if self.duration > 0 else 0.0
        self.f = self.f0 + (self.f1 - self.f0) * frac
        self.phase += self.f * self.Ts
        if self.phase >= 1.0:
            self.phase -= 1.0
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * self.phase)
