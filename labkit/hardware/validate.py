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
