"""Checked command-line arguments shared by the subcommands: numbers in range, outputs with ``--force``.

Every check raises a :class:`~labkit.errors.ParameterError` whose one line names the option,
the value given and the allowed range, so ``labkit`` prints it and exits 2.
"""

from __future__ import annotations

import argparse
import math

from labkit.errors import ParameterError

#: Longest run a command simulates or records [s]: 10 minutes (a lesson's runs last seconds).
MAX_DURATION_S = 600.0
#: Most samples one command writes (memory bound: ~100 MB of floats in the worst case).
MAX_SAMPLES = 2_000_000
#: Supply of the EMG30 bench [V] (EMG30 datasheet, rated 12 V); voltages beyond it are refused.
SUPPLY_V = 12.0


def add_force(p: argparse.ArgumentParser, what: str = "output file(s)") -> None:
    """``--force``: replace an existing output instead of refusing."""
    p.add_argument("--force", action="store_true", help=f"replace existing {what} (default: refuse)")


def number(option: str, value, unit: str, lo: float, hi: float, *, lo_open: bool = False,
           hi_open: bool = False) -> float:
    """``value`` as a finite float in the range ``lo``..``hi`` (ends open when asked)."""
    left, right = "(" if lo_open else "[", ")" if hi_open else "]"
    allowed = f"{left}{lo:g}, {hi:g}{right} {unit}".rstrip()
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{option} must be a number in {allowed}, got {value!r}.") from None
    ok = math.isfinite(x) and (x > lo if lo_open else x >= lo) and (x < hi if hi_open else x <= hi)
    if not ok:
        raise ParameterError(f"{option} must be in {allowed}, got {value!r}.")
    return x


def count(option: str, value, lo: int, hi: int) -> int:
    """``value`` as a whole number in ``lo``..``hi``."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParameterError(f"{option} must be a whole number in {lo}..{hi}, got {value!r}.")
    return value


def voltage(option: str, value, supply: float = SUPPLY_V) -> float:
    """A motor voltage [V] within the supply."""
    return number(option, value, "V (the supply)", -supply, supply)


def duration(option: str, value) -> float:
    """A run length [s] in (0, MAX_DURATION_S]."""
    return number(option, value, "s", 0.0, MAX_DURATION_S, lo_open=True)


def step_time(option: str, value, run_length: float) -> float:
    """A step time [s] within the run: [0, run_length)."""
    return number(option, value, f"s (within the {run_length:g} s run)", 0.0, run_length, hi_open=True)


def samples_bound(run_length: float, sample_time: float, option: str = "--sample-time") -> None:
    """Refuse a sample time that would make more than :data:`MAX_SAMPLES` samples (the bound itself
    is allowed: 600 s at 0.0003 s is 2 million samples, whatever the floating-point rounding)."""
    n = run_length / sample_time
    if n > MAX_SAMPLES * (1 + 1e-9):
        raise ParameterError(f"{option} {sample_time!r} s over {run_length:g} s makes {n:,.0f} samples, over "
                             f"the limit of {MAX_SAMPLES:,}; allowed: >= {run_length / MAX_SAMPLES:.6g} s.")


def add_motor(p: argparse.ArgumentParser) -> None:
    """``--motor FILE.json``: the motor as a JSON object of ``MotorParams`` fields."""
    p.add_argument("--motor", metavar="FILE.json", default=None,
                   help="the motor: one JSON object of MotorParams fields (Ra [ohm], La [H], Ks [V s/rad], "
                        "J [kg m^2], B [N m s/rad], Tc [N m], gear_ratio, counts_per_rev, v_supply [V]); missing "
                        "keys keep the EMG30's; each value checked against what a bench can give")


def motor_arg(args: argparse.Namespace):
    """The ``--motor`` file's :class:`~labkit.motor.params.MotorParams`, or ``None`` without one."""
    if getattr(args, "motor", None) is None:
        return None
    from labkit.measurement.motorfile import motor_from_json
    from labkit.safefiles import STATE_MAX_BYTES

    return motor_from_json(input_file("--motor", args.motor, STATE_MAX_BYTES))


def names_once(option: str, names: list[str]) -> list[str]:
    """``names`` if none repeats, else a ParameterError naming the repeated one."""
    seen = set()
    for n in names:
        if n in seen:
            raise ParameterError(f"{option} names {n!r} twice; give each effect once.")
        seen.add(n)
    return names


def input_file(option: str, path, max_bytes: int | None = None) -> str:
    """A file to read: it exists, is a regular file (not a folder, FIFO or device, so reading
    never blocks) and at most ``max_bytes`` (default the 50 MB data-file limit)."""
    import os
    import stat

    from labkit.errors import DataFileError
    from labkit.safefiles import DATA_MAX_BYTES, MB, kind

    limit = DATA_MAX_BYTES if max_bytes is None else max_bytes
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise DataFileError(f"{option} {str(path)!r} does not exist; check the path "
                            f"(current folder: {os.getcwd()!r}).") from None
    except OSError as exc:
        raise DataFileError(f"{option} {str(path)!r} cannot be read ({exc.strerror or exc}).") from None
    if stat.S_ISDIR(st.st_mode):
        raise DataFileError(f"{option} {str(path)!r} is a folder; pass the .csv file inside it.")
    if not stat.S_ISREG(st.st_mode):
        raise DataFileError(f"{option} {str(path)!r} is {kind(st.st_mode)}, not a regular file; it is not read.")
    if st.st_size > limit:
        raise DataFileError(f"{option} {str(path)!r} is {st.st_size / MB:.1f} MB, over the {limit / MB:g} MB "
                            "limit; is this the right file? (a lesson's runs are well under 1 MB)")
    return str(path)
