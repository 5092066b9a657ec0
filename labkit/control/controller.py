"""The discrete PI(D) controller of the control lab, with anti-windup.

The same algorithm runs in simulation (:mod:`labkit.control.closedloop`), inside the
simulated device (as the "on-board" PI) and, in C, in the firmware, which is
tested against this module. Each controller period ``Ts`` [s]::

    e = sp - y
    P = Kc e
    D = -Kc Td (y - y_prev) / Ts            (derivative on measurement; Td = 0 for PI)
    u_unsat = P + I + D
    u = clamp(u_unsat, umin, umax)          (the supply: +/-12 V)

then the integral term is updated for the next period, with ``Ki = Kc Ts / Ti``
(``Ti`` = 0 or None: no integral action)::

    none:              I += Ki e
    conditional:       I += Ki e, unless (u_unsat > umax and e > 0)
                                      or (u_unsat < umin and e < 0)   (the paper's fix, Fig. 6b)
    back-calculation:  I += Ki e + (Ts / Tt) (u - u_unsat)           (Tt default Ti)

Gains are those of the IMC rule (Eq. 7, :mod:`labkit.control.tuning`): ``Kc``
[V/(rad/s)], ``Ti`` [s], ``Td`` [s]. The call style follows simple-pid:
``u = pid(measurement, dt=None)``.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from labkit.errors import ParameterError, SignalError

#: The anti-windup modes and their accepted spellings.
ANTI_WINDUP_MODES = ("none", "conditional", "back-calculation")
_MODE_ALIASES = {
    "none": "none", "off": "none",
    "conditional": "conditional", "conditional-integration": "conditional", "clamping": "conditional",
    "back-calculation": "back-calculation", "back_calculation": "back-calculation",
    "backcalculation": "back-calculation", "tracking": "back-calculation",
}


def _number(name: str, value, unit: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{name} must be a number [{unit}], got {value!r}.")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite [{unit}], got {value!r}.")
    return value


def _check_kc(Kc) -> float:
    Kc = _number("Kc", Kc, "V/(rad/s)")
    if Kc <= 0:
        raise ParameterError(
            f"Kc must be > 0 [V/(rad/s)], got {Kc!r}. The motor speeds up with voltage, so the "
            "controller gain is positive; IMC (Eq. 7) gives Kc = tau / (K (tau_cl + td))."
        )
    return Kc


def _check_ti(Ti) -> float | None:
    if Ti is None:
        return None
    Ti = _number("Ti", Ti, "s")
    if Ti < 0:
        raise ParameterError(
            f"Ti must be > 0 [s] (or 0/None for no integral action), got {Ti!r}. "
            "IMC sets Ti = tau, the plant's time constant (about 0.15 s)."
        )
    return None if Ti == 0 else Ti


def _check_td(Td) -> float:
    Td = _number("Td", Td, "s")
    if Td < 0:
        raise ParameterError(f"Td must be >= 0 [s] (0 for a PI controller), got {Td!r}.")
    return Td


def _check_limits(limits) -> tuple[float, float]:
    try:
        lo, hi = limits
    except (TypeError, ValueError):
        raise ParameterError(
            f"output_limits must be a pair (umin, umax) in volts, got {limits!r}; e.g. (-12, 12)."
        ) from None
    lo = -math.inf if lo is None else lo
    hi = math.inf if hi is None else hi
    for name, v in (("umin", lo), ("umax", hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise ParameterError(f"output_limits {name} must be a number of volts or None, got {v!r}.")
    if not lo < hi:
        raise ParameterError(
            f"output_limits must have umin < umax, got {limits!r}; e.g. (-12, 12) for a 12 V supply."
        )
    return float(lo), float(hi)


def _check_mode(mode) -> str:
    key = str(mode).strip().lower().replace(" ", "-") if isinstance(mode, str) else None
    if key not in _MODE_ALIASES:
        raise ParameterError(
            f"anti_windup must be one of {ANTI_WINDUP_MODES!r}, got {mode!r}."
        )
    return _MODE_ALIASES[key]


def _check_period(name: str, value, allow_none: bool) -> float | None:
    if value is None and allow_none:
        return None
    value = _number(name, value, "s")
    if value <= 0:
        raise ParameterError(f"{name} must be a positive number of seconds, got {value!r}; e.g. 0.05 (the paper's 50 ms).")
    return value


class PID:
    """Discrete PI(D) controller with derivative on measurement and anti-windup.

    Parameters
    ----------
    Kc : float
        Controller gain  [V/(rad/s)] (> 0).
    Ti : float or None
        Integral time  [s]; 0 or None: no integral action. IMC: ``Ti = tau``.
    Td : float
        Derivative time  [s] (default 0: a PI controller, as the paper's IMC rule).
    setpoint : float
        Speed setpoint  [rad/s].
    sample_time : float or None
        Controller period ``Ts``  [s]; default 0.05 s (the paper's 50 ms). When the
        period comes from the clock, calls less than ``sample_time`` after the last
        update return the last output unchanged (as simple-pid). None: update at
        every call.
    output_limits : (float, float)
        ``(umin, umax)``  [V]; default (-12, 12), the EMG30's supply. None in either
        place: unbounded on that side.
    anti_windup : {"none", "conditional", "back-calculation"}
        How the integral behaves while the output saturates (module docstring).
        Default ``"conditional"``, the paper's fix (Fig. 6b).
    Tt : float, optional
        Tracking time of back-calculation  [s]; default ``Ti``.
    time_fn : callable() -> float
        Clock in seconds used when ``dt`` is not passed (default ``time.monotonic``);
        inject a fake clock in tests.
    auto_mode : bool
        Start in automatic (True, default) or manual mode.

    Examples
    --------
    >>> pid = PID(Kc=0.9, Ti=0.15, setpoint=10.0)
    >>> u = pid(0.0, dt=0.05)     # at rest, 10 rad/s wanted
    >>> round(u, 3), pid.components
    (9.0, (9.0, 0.0, 0.0))
    >>> round(pid.integral, 3)    # Ki e = 0.9 * 0.05 / 0.15 * 10
    3.0
    """

    def __init__(
        self,
        Kc: float,
        Ti: float | None,
        Td: float = 0.0,
        setpoint: float = 0.0,
        sample_time: float | None = 0.05,
        output_limits: tuple = (-12.0, 12.0),
        anti_windup: str = "conditional",
        Tt: float | None = None,
        time_fn: Callable[[], float] = time.monotonic,
        auto_mode: bool = True,
    ) -> None:
        self._Kc = _check_kc(Kc)
        self._Ti = _check_ti(Ti)
        self._Td = _check_td(Td)
        self.setpoint = setpoint
        self._sample_time = _check_period("sample_time", sample_time, allow_none=True)
        self._lo, self._hi = _check_limits(output_limits)
        self._mode = _check_mode(anti_windup)
        self._Tt = _check_period("Tt", Tt, allow_none=True)
        if not callable(time_fn):
            raise ParameterError(f"time_fn must be a function returning seconds, got {time_fn!r}.")
        self.time_fn = time_fn
        self._auto = bool(auto_mode)
        self.reset()

    # --- settings -----------------------------------------------------------------
    @property
    def setpoint(self) -> float:
        """Speed setpoint  [rad/s]."""
        return self._setpoint

    @setpoint.setter
    def setpoint(self, value: float) -> None:
        self._setpoint = _number("setpoint", value, "rad/s")

    @property
    def Kc(self) -> float:
        """Controller gain  [V/(rad/s)]."""
        return self._Kc

    @property
    def Ti(self) -> float | None:
        """Integral time  [s] (None: no integral action)."""
        return self._Ti

    @property
    def Td(self) -> float:
        """Derivative time  [s]."""
        return self._Td

    @property
    def tunings(self) -> tuple:
        """``(Kc, Ti, Td)``; assign a triple to retune (the integral state is kept)."""
        return self._Kc, self._Ti, self._Td

    @tunings.setter
    def tunings(self, values) -> None:
        try:
            Kc, Ti, Td = values
        except (TypeError, ValueError):
            raise ParameterError(f"tunings must be (Kc, Ti, Td), got {values!r}.") from None
        self._Kc, self._Ti, self._Td = _check_kc(Kc), _check_ti(Ti), _check_td(Td)

    @property
    def sample_time(self) -> float | None:
        """Controller period ``Ts``  [s]."""
        return self._sample_time

    @sample_time.setter
    def sample_time(self, value) -> None:
        self._sample_time = _check_period("sample_time", value, allow_none=True)

    @property
    def output_limits(self) -> tuple[float, float]:
        """``(umin, umax)``  [V]."""
        return self._lo, self._hi

    @output_limits.setter
    def output_limits(self, limits) -> None:
        self._lo, self._hi = _check_limits(limits)

    @property
    def anti_windup(self) -> str:
        """``"none"``, ``"conditional"`` or ``"back-calculation"``."""
        return self._mode

    @anti_windup.setter
    def anti_windup(self, mode: str) -> None:
        self._mode = _check_mode(mode)

    @property
    def Tt(self) -> float | None:
        """Tracking time of back-calculation  [s] (None: equal to Ti)."""
        return self._Tt

    @Tt.setter
    def Tt(self, value) -> None:
        self._Tt = _check_period("Tt", value, allow_none=True)

    # --- state ----------------------------------------------------------------------
    @property
    def components(self) -> tuple[float, float, float]:
        """``(P, I, D)``  [V] that summed to the last output (before clamping)."""
        return self._P, self._I_used, self._D

    @property
    def integral(self) -> float:
        """The integral term  [V] that the next update will use."""
        return self._I

    @property
    def last_output(self) -> float | None:
        """The last output  [V] (None before the first update)."""
        return self._last_output

    @property
    def u_unsat(self) -> float | None:
        """The last output before clamping, ``P + I + D``  [V]."""
        return self._u_unsat

    @property
    def saturated(self) -> bool:
        """Whether the last output was clamped at a limit."""
        return self._u_unsat is not None and self._u_unsat != self._last_output

    def clear_integral(self) -> None:
        """Set the integral term to 0, keeping everything else (as the firmware's ``PI`` with ``ti = 0``)."""
        self._I = 0.0

    def reset(self) -> None:
        """Clear the integral, the derivative's memory and the last output."""
        self._I = 0.0
        self._I_used = 0.0
        self._P = 0.0
        self._D = 0.0
        self._y_prev: float | None = None
        self._last_output: float | None = None
        self._u_unsat: float | None = None
        self._last_time = self.time_fn()

    @property
    def auto_mode(self) -> bool:
        """True while the controller computes the output (automatic mode)."""
        return self._auto

    @auto_mode.setter
    def auto_mode(self, enabled: bool) -> None:
        self.set_auto_mode(enabled)

    def set_auto_mode(self, enabled: bool, last_output: float | None = None) -> None:
        """Switch between manual (False) and automatic (True), bumplessly.

        Parameters
        ----------
        enabled : bool
            True: automatic mode.
        last_output : float, optional
            The voltage [V] applied in manual mode just before switching to
            automatic. The integral is set to ``clamp(last_output) - P`` for the
            last measurement seen in manual mode (call ``pid(y)`` while in manual so
            it knows one), so the first automatic output equals it if the speed has
            not changed (no jump). Without it, the integral is cleared. Without
            integral action (``Ti`` None) a P controller cannot start bumplessly.
        """
        enabled = bool(enabled)
        if enabled and not self._auto:
            self._I = 0.0
            if last_output is not None:
                u0 = min(max(_number("last_output", last_output, "V"), self._lo), self._hi)
                P = 0.0 if self._y_prev is None else self._Kc * (self._setpoint - self._y_prev)
                self._I = u0 - P if self._Ti is not None else 0.0
                self._last_output = u0
            self._last_time = self.time_fn()
        self._auto = enabled

    # --- the algorithm ---------------------------------------------------------------
    def __call__(self, measurement: float, dt: float | None = None) -> float | None:
        """One controller update.

        Parameters
        ----------
        measurement : float
            Measured speed ``y``  [rad/s].
        dt : float, optional
            Period since the last update  [s]. Given: used as ``Ts``. Not given:
            taken from ``time_fn``; if less than ``sample_time`` has passed, the last
            output is returned unchanged.

        Returns
        -------
        float or None
            The output ``u``  [V], inside ``output_limits``. In manual mode: None
            (the measurement is remembered for a bumpless switch to automatic).
        """
        if isinstance(measurement, bool) or not isinstance(measurement, (int, float)) or not math.isfinite(measurement):
            raise SignalError(f"measurement must be a finite speed in rad/s, got {measurement!r}.")
        y = float(measurement)
        if not self._auto:
            self._y_prev = y
            return None
        if dt is None:
            now = self.time_fn()
            dt = now - self._last_time
            if self._sample_time is not None and dt < self._sample_time and self._last_output is not None:
                return self._last_output
            if dt <= 0:
                dt = self._sample_time if self._sample_time is not None else 1e-16
            self._last_time = now
        else:
            if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
                raise ParameterError(f"dt must be a positive number of seconds, got {dt!r}; e.g. dt=0.05.")
            dt = float(dt)
            self._last_time = self.time_fn()
        return self._update(y, dt)

    def _update(self, y: float, Ts: float) -> float:
        Kc = self._Kc
        e = self._setpoint - y
        P = Kc * e
        if self._Td > 0.0 and self._y_prev is not None:
            D = -Kc * self._Td * (y - self._y_prev) / Ts
        else:
            D = 0.0
        i_term = self._I
        u_unsat = P + i_term + D
        u = u_unsat
        if u > self._hi:
            u = self._hi
        elif u < self._lo:
            u = self._lo
        # integral update for the next period
        if self._Ti is not None:
            Ki = Kc * Ts / self._Ti
            mode = self._mode
            if mode == "none":
                self._I = i_term + Ki * e
            elif mode == "conditional":
                if not ((u_unsat > self._hi and e > 0) or (u_unsat < self._lo and e < 0)):
                    self._I = i_term + Ki * e
            else:  # back-calculation
                Tt = self._Tt if self._Tt is not None else self._Ti
                self._I = i_term + Ki * e + (Ts / Tt) * (u - u_unsat)
        self._P, self._I_used, self._D = P, i_term, D
        self._y_prev = y
        self._u_unsat = u_unsat
        self._last_output = u
        return u

    def __repr__(self) -> str:
        return (
            f"PID(Kc={self._Kc!r}, Ti={self._Ti!r}, Td={self._Td!r}, setpoint={self._setpoint!r}, "
            f"sample_time={self._sample_time!r}, output_limits={(self._lo, self._hi)!r}, "
            f"anti_windup={self._mode!r}, Tt={self._Tt!r})"
        )
