"""A fixed-period loop on the host, for controllers the students write in Python.

The loop runs period ``k`` at the absolute time ``t0 + k Ts`` of a monotonic
clock. Sleeping ``Ts`` after each period's work (the naive loop) makes every
period ``Ts + work`` long, so the loop drifts by the work time each period;
absolute deadlines do not drift, whatever the work takes (as long as it fits).

When a period starts late it is **reported**, never hidden:

* late by more than ``tolerance`` (default 2 ms) but less than a period: it runs
  at once and is counted in :attr:`RealTimeLoop.missed`;
* late by a whole period or more (the work overran): ``on_overrun="skip"``
  (default) drops the periods whose time is already over and resumes on the
  original grid -- the skipped periods are listed, the clock is never shifted
  or sped up; ``"run"`` runs them late, back to back; ``"raise"`` stops with
  :class:`~labkit.errors.DeadlineMissed`.

Each :class:`Tick` tells the body its period number ``k``, its scheduled time
and the time since the previous tick that ran (``dt``, a multiple of Ts after a
skip), so a controller integrates over the true interval.

The clock and the sleep function are injectable: unit tests use a fake clock
and never sleep.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from labkit.errors import DeadlineMissed, LabkitError, ParameterError, SignalError


@dataclass(frozen=True)
class Tick:
    """One period of a :class:`RealTimeLoop`.

    Attributes
    ----------
    k : int
        Period number (scheduled at ``t = k Ts``).
    t : float
        Scheduled start [s] from the loop's start.
    now : float
        Actual start [s] from the loop's start.
    late : float
        ``now - t`` [s] (>= 0).
    dt : float
        Scheduled time since the previous tick that ran [s] (``Ts``, or a multiple after skipped periods).
    """

    k: int
    t: float
    now: float
    late: float
    dt: float


@dataclass(frozen=True)
class Missed:
    """A period that started late (``skipped=False``) or never ran (``skipped=True``)."""

    k: int
    late: float
    skipped: bool


@dataclass
class LoopStats:
    """Timing of a finished (or running) loop. Times in seconds."""

    period: float
    starts: list = field(default_factory=list)     #: actual start of each tick that ran [s from t0]
    ks: list = field(default_factory=list)         #: period number of each tick that ran
    missed: list = field(default_factory=list)     #: :class:`Missed`, in order

    @property
    def ticks(self) -> int:
        return len(self.starts)

    @property
    def n_missed(self) -> int:
        """Periods that started late or were skipped."""
        return len(self.missed)

    @property
    def n_skipped(self) -> int:
        return sum(1 for m in self.missed if m.skipped)

    def lateness(self) -> np.ndarray:
        """Start time minus scheduled time of each tick [s]."""
        return np.asarray(self.starts) - self.period * np.asarray(self.ks, dtype=float)

    def period_errors(self) -> np.ndarray:
        """Measured minus scheduled time between consecutive ticks [s]."""
        s = np.asarray(self.starts)
        k = np.asarray(self.ks, dtype=float)
        return np.diff(s) - self.period * np.diff(k)

    def summary(self) -> dict:
        """p50/p99/max of ``|period error|`` and of lateness [s], counts of late and skipped periods."""
        pe = np.abs(self.period_errors())
        late = self.lateness()

        def q(a, p):
            return float(np.percentile(a, p)) if a.size else math.nan

        return {
            "ticks": self.ticks,
            "period": self.period,
            "period_error_p50": q(pe, 50),
            "period_error_p99": q(pe, 99),
            "period_error_max": float(pe.max()) if pe.size else math.nan,
            "late_p99": q(late, 99),
            "late_max": float(late.max()) if late.size else math.nan,
            "drift": float(late[-1]) if late.size else math.nan,
            "missed": self.n_missed,
            "skipped": self.n_skipped,
        }


class RealTimeLoop:
    """Iterate at a fixed period on absolute deadlines ``t0 + k Ts``.

    Parameters
    ----------
    period : float
        The period Ts [s] (e.g. 0.05, the paper's sample time).
    duration : float, optional
        Run the periods with ``k Ts < duration`` [s]. Give this or ``n``.
    n : int, optional
        Run periods ``k = 0 .. n-1``.
    tolerance : float
        A tick starting more than this late [s] counts as missed (default
        ``min(2 ms, Ts / 10)``).
    on_overrun : {"skip", "run", "raise"}
        What to do with periods whose whole slot is over (see the module docstring).
    clock : callable() -> float
        Monotonic clock [s] (default :func:`time.monotonic`).
    sleep : callable(seconds)
        Sleep function (default :func:`time.sleep`).

    Examples
    --------
    A controller at 50 ms for 5 s (``pid`` a :class:`labkit.control.controller.PID`)::

        loop = RealTimeLoop(0.05, duration=5.0)
        for tick in loop:
            motor.set_voltage(pid(motor.latest().omega, dt=tick.dt))
        print(loop.stats.summary())      # missed deadlines, period error p99, drift
    """

    def __init__(self, period: float, duration: float | None = None, *, n: int | None = None,
                 tolerance: float | None = None, on_overrun: str = "skip",
                 clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] | None = time.sleep) -> None:
        if isinstance(period, bool) or not isinstance(period, (int, float)) or not math.isfinite(period) or period <= 0:
            raise ParameterError(f"period must be a positive number of seconds, got {period!r}; e.g. 0.05.")
        self.period = float(period)
        if (duration is None) == (n is None):
            raise ParameterError("give exactly one of duration=... [s] or n=... (number of periods).")
        if duration is not None:
            if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not duration > 0:
                raise ParameterError(f"duration must be a positive number of seconds, got {duration!r}.")
            self.n = max(1, math.ceil(duration / self.period - 1e-9))
        else:
            if isinstance(n, bool) or not isinstance(n, int) or n < 1:
                raise ParameterError(f"n must be a whole number of periods >= 1, got {n!r}.")
            self.n = n
        self.tolerance = min(2e-3, self.period / 10) if tolerance is None else float(tolerance)
        if not self.tolerance >= 0:
            raise ParameterError(f"tolerance must be >= 0 s, got {tolerance!r}.")
        if on_overrun not in ("skip", "run", "raise"):
            raise ParameterError(f"on_overrun must be 'skip', 'run' or 'raise', got {on_overrun!r}.")
        self.on_overrun = on_overrun
        self.clock = clock
        self.sleep = sleep if sleep is not None else (lambda s: None)
        self.stats = LoopStats(self.period)
        self.t0: float | None = None

    def _wait_until(self, deadline: float) -> float:
        now = self.clock()
        while now < deadline:
            self.sleep(deadline - now)
            now = self.clock()
        return now

    def __iter__(self) -> Iterator[Tick]:
        T = self.period
        self.t0 = t0 = self.clock()
        self.stats = stats = LoopStats(T)
        k = 0
        k_prev = None
        while k < self.n:
            now = self._wait_until(t0 + k * T) - t0
            late = now - k * T
            if late >= T and self.on_overrun != "run":
                if self.on_overrun == "raise":
                    stats.missed.append(Missed(k, late, True))
                    raise DeadlineMissed(
                        f"period {k} of the {T:g} s loop started {late * 1e3:.1f} ms late (more than a whole "
                        "period): the loop body takes too long. Make it faster or use a longer period."
                    )
                k_now = math.floor(now / T + 1e-12)
                for j in range(k, min(k_now, self.n)):
                    stats.missed.append(Missed(j, now - j * T, True))
                k = k_now
                if k >= self.n:
                    break
                late = now - k * T
            if late > self.tolerance:
                stats.missed.append(Missed(k, late, False))
            dt = T if k_prev is None else (k - k_prev) * T
            stats.starts.append(now)
            stats.ks.append(k)
            yield Tick(k=k, t=k * T, now=now, late=late, dt=dt)
            k_prev = k
            k += 1


@dataclass
class HostRun:
    """A host-side control run: the samples the controller saw, what it commanded, and the loop timing."""

    samples: list
    commands: list
    stats: LoopStats

    def to_frame(self):
        """One row per tick: ``t`` (scheduled) [s], ``seq``, ``omega`` [rad/s], ``u_cmd`` [V], ``late`` [s]."""
        import pandas as pd

        return pd.DataFrame(self.commands, columns=["t", "seq", "omega", "u_cmd", "late"])


def run_host_loop(motor, control: Callable, duration: float, *, period: float | None = None,
                  clock: Callable[[], float] = time.monotonic, sleep: Callable[[float], None] | None = time.sleep,
                  on_overrun: str = "skip") -> HostRun:
    """Run a student's controller on the host at a fixed period, then set 0 V.

    Parameters
    ----------
    motor : labkit.hardware.interface.Motor
        The simulated motor (use ``realtime=True``) or the board.
    control : callable(sample, tick) -> float
        Returns the voltage [V] to apply, from the newest
        :class:`~labkit.hardware.interface.Sample` and the :class:`Tick` (``tick.dt`` [s] is
        the time since the previous call).
    duration : float
        Length of the run [s].
    period : float, optional
        Loop period [s]; default the motor's sample time.

    Returns
    -------
    HostRun
        Every tick's sample and command, and the loop's timing (missed deadlines).
        The motor is stopped (0 V) however the run ends.
    """
    loop = RealTimeLoop(period or motor.sample_time, duration, clock=clock, sleep=sleep, on_overrun=on_overrun)
    seen, commands = [], []
    try:
        motor.latest()            # wait for the stream to start, so the first tick has data
        for tick in loop:
            s = motor.latest()
            u = control(s, tick)
            if isinstance(u, bool) or not isinstance(u, (int, float, np.floating)) or not math.isfinite(u):
                raise SignalError(
                    f"the controller returned {u!r} at t = {tick.t:.3f} s; it must return a finite voltage [V]."
                )
            motor.set_voltage(float(u))
            seen.append(s)
            commands.append((tick.t, s.seq, s.omega, float(u), tick.late))
    except BaseException:
        try:
            motor.stop()
        except LabkitError:
            pass  # the original error says more; the board's watchdog covers a dead link
        raise
    motor.stop()
    return HostRun(seen, commands, loop.stats)
