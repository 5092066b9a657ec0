"""Checks of the values a user gives a motor: numbers with units, the sample period, PI settings.

Each returns the cleaned value or raises a :class:`~labkit.errors.ParameterError` that names it.
"""

from __future__ import annotations

import math

from labkit.errors import ParameterError

#: Anti-windup modes of the on-board PI, as the firmware names them (PROTOCOL_SPEC).
ANTI_WINDUP_MODES = ("none", "conditional", "backcalc")
_ALIASES = {
    "none": "none", "off": "none",
    "conditional": "conditional", "clamping": "conditional", "conditional-integration": "conditional",
    "backcalc": "backcalc", "back-calculation": "backcalc", "back_calculation": "backcalc",
    "backcalculation": "backcalc", "tracking": "backcalc",
}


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


#: Largest position setpoint the board takes [counts] (``POS``, firmware/PROTOCOL.md): 2778 turns.
MAX_POSITION_COUNTS = 1_000_000


def check_position(target) -> int:
    """A position setpoint [counts]: a whole number within +/- :data:`MAX_POSITION_COUNTS`."""
    if isinstance(target, bool) or target is Ellipsis:
        raise ParameterError(f"the position setpoint must be a whole number of encoder counts, got {target!r}.")
    x = check_number("position setpoint", target, "counts")
    if x != round(x):
        raise ParameterError(
            f"the position setpoint must be a whole number of encoder counts, got {target!r} "
            "(360 counts = one output revolution on the EMG30: round it)."
        )
    if abs(x) > MAX_POSITION_COUNTS:
        raise ParameterError(f"the position setpoint {target!r} counts is beyond +/-{MAX_POSITION_COUNTS} counts.")
    return int(round(x))


def check_position_controller(controller):
    """A :class:`labkit.control.position.PositionController` whose gains the board accepts (PP, PC, PI)."""
    from labkit.control.position import PositionController

    if not isinstance(controller, PositionController):
        raise ParameterError(
            "controller must be a labkit.control.position.PositionController "
            f"(e.g. imc_position_tuning(K, tau, tau_cl=0.2).controller()), got {controller!r}."
        )
    limits = [("Kp", controller.Kp, 1000.0), ("w_max", controller.w_max, 1000.0)]
    if controller.structure == "pid":
        limits += [("Ti", controller.Ti or 0.0, 1000.0), ("Td", controller.Td, 1000.0)]
    else:
        limits += [("speed_Kc", controller.speed_Kc, 1000.0), ("speed_Ti", controller.speed_Ti or 0.0, 1000.0)]
    for name, v, hi in limits:
        if v > hi:
            raise ParameterError(f"{name} = {v!r} is above the board's limit {hi:g} (PROTOCOL.md).")
    if controller.deadband > 1000:
        raise ParameterError(f"deadband = {controller.deadband!r} counts is above the board's limit of 1000.")
    return controller


def check_sine(offset, amplitude, frequency, sample_time: float, v_supply: float, f_end=None, duration=None):
    """Validated sine/chirp excitation ``(offset [V], amplitude [V], f [Hz], f_end [Hz] or None, duration [s] or None)``.

    The voltage must stay within the supply (``|offset| + amplitude <= v_supply``: a clipped sine is
    not a sine) and every frequency within the Nyquist limit ``1 / (2 Ts)``.
    """
    offset = check_number("offset", offset, "V")
    amplitude = check_number("amplitude", amplitude, "V", non_negative=True)
    if abs(offset) + amplitude > v_supply + 1e-9:
        raise ParameterError(
            f"offset {offset:g} V +/- amplitude {amplitude:g} V leaves the {v_supply:g} V supply; the driver would "
            "clip the sine. Lower one of them."
        )
    nyquist = 0.5 / sample_time
    freqs = [("frequency", frequency)] + ([("f_end", f_end)] if f_end is not None else [])
    out = []
    for name, f in freqs:
        f = check_number(name, f, "Hz", positive=True)
        if f > nyquist + 1e-9:
            raise ParameterError(
                f"{name} = {f:g} Hz is above the Nyquist limit 1/(2 Ts) = {nyquist:g} Hz of the {sample_time:g} s "
                "sample time: the board could not tell it from a lower one."
            )
        out.append(f)
    if (f_end is None) != (duration is None):
        raise ParameterError("a chirp needs both f_end [Hz] and duration [s]; a plain sine neither.")
    if duration is not None:
        duration = check_number("duration", duration, "s", positive=True)
        if duration > 1000:
            raise ParameterError(f"duration = {duration:g} s is above the board's limit of 1000 s.")
    return offset, amplitude, out[0], (out[1] if f_end is not None else None), duration
