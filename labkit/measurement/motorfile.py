"""Which motor a measurement was made on: metadata keys or a ``MotorParams`` JSON file.

A measurement file may declare its motor in its header (units as on
:class:`labkit.motor.params.MotorParams`)::

    # Ra: 2.4          [ohm]      armature resistance
    # La: 1.1e-3       [H]        armature inductance
    # Ks: 0.95         [V s/rad]  torque / back-EMF constant at the output shaft (optional)
    # J: 8e-4          [kg m^2]   inertia at the output shaft (optional)
    # B: 1e-3          [N m s/rad] (optional)
    # Tc: 0.05         [N m]      (optional)
    # gear_ratio: 60   [-]        (optional)

A line ``# fixed: J, Ra`` (any declared keys, comma- or space-separated) holds those values in
every fit (:func:`fixed_keys`): the fit treats them as known, and a run the model then cannot
follow shows where it fails instead of moving the value quietly.

Or the user passes ``--motor FILE.json`` (a JSON object with any of the
``MotorParams`` fields, e.g. written by ``json.dump(params.as_dict(), f)``).
Declared values fix ``Ra`` and ``La`` and start (and centre the prior of) the
others. When nothing is declared the EMG30 values of
:data:`labkit.motor.params.EMG30` are used, and :func:`declared_motor` says so in
its source string, which the fit result carries as ``motor_source``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from labkit.errors import DataFileError, ParameterError
from labkit.motor.params import EMG30, UNITS, MotorParams

#: Metadata keys that describe the motor (MotorParams fields), as written in a file header.
MOTOR_KEYS = ("Ra", "La", "Ks", "J", "B", "Tc", "gear_ratio")
#: Source string when nothing is declared.
DEFAULT_SOURCE = "EMG30 datasheet values (no motor declared: add '# Ra:' and '# La:' lines or pass --motor FILE.json)"


#: The values a bench can give, per declared key: (lowest, highest) accepted [unit], and the narrower
#: (lowest, highest) of small DC-motor benches like the EMG30's; outside the first a value is refused
#: (naming the range), between the two it is accepted with a warning. The outer ranges are wide on
#: purpose (from a 1 us logger to a 10 s one, a 1-count to a 10^7-count encoder, milliohm to kilohm
#: windings, a linear axis of 100 kg such as the EMPS benchmark's 95 kg, REFERENCE.md); the inner ones
#: span the EMG30 (7.1 ohm, 3.4 mH, 0.51 V s/rad, 12 V, 360 counts, 30:1; REFERENCE.md) by two or three
#: orders of magnitude. Nothing a real bench records falls outside the outer range: 1e12 counts per
#: revolution or 1e300 ohm is a typing or export mistake.
BENCH_RANGES = {
    "sample_time": ((1e-6, 10.0), (1e-4, 1.0), "s"),
    "counts_per_rev": ((1, 1e7), (4, 1e6), "counts/rev"),
    "v_supply": ((0.1, 100.0), (1.0, 48.0), "V"),
    "Ra": ((1e-3, 1e3), (0.05, 200.0), "ohm"),
    "La": ((1e-7, 1.0), (1e-5, 0.1), "H"),
    "Ks": ((1e-4, 100.0), (1e-3, 20.0), "V s/rad"),
    "J": ((1e-10, 1e3), (1e-7, 1.0), "kg m^2"),
    "B": ((0.0, 1e3), (0.0, 1.0), "N m s/rad"),
    "Tc": ((0.0, 1e3), (0.0, 10.0), "N m"),
    "gear_ratio": ((1e-3, 1e5), (1.0, 1e4), "-"),
}


def check_bench_value(key: str, value: float, source: str) -> float:
    """``value`` of the declared ``key`` if a bench can give it (:data:`BENCH_RANGES`): refused outside the
    outer range with the range named, accepted with a warning outside the usual one."""
    (lo, hi), (ulo, uhi), unit = BENCH_RANGES[key]
    if not lo <= value <= hi:
        raise DataFileError(f"{source}: {key} = {value!r} {unit} is not a value a bench gives; accepted: "
                            f"{lo:g} to {hi:g} {unit} (the EMG30's is {getattr(EMG30, key, 0.01)!r}). Check the "
                            "number and its unit.")
    if not ulo <= value <= uhi:
        import warnings

        warnings.warn(f"{source}: {key} = {value:g} {unit} is unusual for a small DC-motor bench (usually "
                      f"{ulo:g} to {uhi:g} {unit}); check it if the fit looks wrong.", stacklevel=3)
    return value


def check_bench_values(meta: dict, keys, source: str) -> None:
    """:func:`check_bench_value` of each of ``keys`` present in ``meta`` (numbers already checked)."""
    for key in keys:
        v = _lookup(meta, key)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            check_bench_value(key, float(v), source)


def _lookup(meta: dict, key: str):
    """Metadata are stored with lower-case keys (``read_metadata``); accept both spellings."""
    for k in (key, key.lower()):
        if k in meta:
            return meta[k]
    return None


def declared_motor(meta: dict, base: MotorParams | None = None, source: str = "data") -> tuple[MotorParams, str, tuple]:
    """The motor a file's metadata declares.

    Parameters
    ----------
    meta : dict
        Metadata (``df.attrs`` or the header's ``# key: value`` lines).
    base : MotorParams, optional
        Values for the keys the file does not give (default: the EMG30, or the
        ``motor`` entry of ``meta`` when a JSON motor was attached).
    source : str
        Name of the file, for error messages.

    Returns
    -------
    (MotorParams, str, tuple of str)
        The parameters, where they come from (``motor_source``) and the declared keys.

    Raises
    ------
    labkit.errors.DataFileError
        A declared value that is not a positive number (or is physically impossible).
    """
    attached = meta.get("motor")
    if base is None:
        base = attached if isinstance(attached, MotorParams) else EMG30
    given = {}
    for key in MOTOR_KEYS + ("v_supply",):
        v = _lookup(meta, key)
        if v is None:
            continue
        if isinstance(v, str) or isinstance(v, bool) or not math.isfinite(float(v)):
            raise DataFileError(f"{source}: metadata {key!r} must be a number in [{UNITS[key]}], got {v!r}; "
                                f"write e.g. '# {key}: {getattr(EMG30, key)!r}'.")
        given[key] = check_bench_value(key, float(v), source)
    motor_keys = tuple(k for k in given if k in MOTOR_KEYS)
    all_keys = tuple(dict.fromkeys(motor_keys + (MOTOR_KEYS if isinstance(attached, MotorParams) else ())))
    try:
        params = base.replace(**given)
    except ParameterError as exc:
        raise DataFileError(f"{source}: the declared motor is not possible: {exc}") from None
    if motor_keys:
        where = ", ".join(f"{k} = {given[k]:g} {UNITS[k]}" for k in motor_keys)
        rest = "JSON motor file" if isinstance(attached, MotorParams) else "EMG30 datasheet"
        src = f"declared in the file ({where}); other values from the {rest}"
    elif isinstance(attached, MotorParams):
        src = str(meta.get("motor_file", "motor JSON file"))
    else:
        src = DEFAULT_SOURCE
    return params, src, all_keys


def motor_from_json(path) -> MotorParams:
    """Read a :class:`~labkit.motor.params.MotorParams` from a JSON file (``--motor FILE.json``).

    The file holds one JSON object whose keys are ``MotorParams`` fields
    (``Ra`` [ohm], ``La`` [H], ``Ks`` [V s/rad], ``J`` [kg m^2], ``B`` [N m s/rad],
    ``Tc`` [N m], ``gear_ratio``, ``counts_per_rev``, ``v_supply`` [V]); missing
    keys keep their EMG30 values.

    Raises
    ------
    labkit.errors.DataFileError
        Missing file, not JSON, not an object, unknown key or impossible value.
    """
    from labkit.safefiles import STATE_MAX_BYTES, check_schema, load_json

    p = Path(os.fspath(path))
    if not os.path.lexists(p):
        raise DataFileError(f"motor file {str(p)!r} does not exist; pass a JSON file such as "
                            "{\"Ra\": 2.4, \"La\": 0.0011, \"Ks\": 0.95}.")
    hint = 'write one object of MotorParams fields such as {"Ra": 2.4, "La": 0.0011}'
    obj = load_json(p, max_bytes=STATE_MAX_BYTES, what="motor file", hint=hint)
    if not isinstance(obj, dict):
        raise DataFileError(f"motor file {str(p)!r} must hold one JSON object of MotorParams fields, "
                            f"got {type(obj).__name__}.")
    unknown = sorted(set(obj) - set(UNITS))
    if unknown:
        raise DataFileError(f"motor file {str(p)!r}: unknown key(s) {unknown!r:.200}; known: {sorted(UNITS)!r}.")
    check_schema(obj, {...: (int, float)}, str(p), hint=hint)
    for key, value in obj.items():
        if not math.isfinite(value):
            raise DataFileError(f"motor file {str(p)!r}: {key} = {value!r} is not a finite number.")
        check_bench_value(key, float(value), f"motor file {str(p)!r}")
    if "counts_per_rev" in obj and isinstance(obj["counts_per_rev"], float) and obj["counts_per_rev"].is_integer():
        obj["counts_per_rev"] = int(obj["counts_per_rev"])
    try:
        return EMG30.replace(**obj)
    except ParameterError as exc:
        raise DataFileError(f"motor file {str(p)!r}: {exc}") from None


def attach_motor(df, motor: MotorParams, name: str = "motor JSON file"):
    """Return ``df`` with ``motor`` attached (``df.attrs['motor']``), as ``--motor FILE.json`` does.

    Values declared in the file's own header still take precedence over the JSON's.
    """
    out = df.copy()
    out.attrs.update(df.attrs)
    out.attrs["motor"] = motor
    out.attrs["motor_file"] = name
    return out


def fixed_keys(meta: dict, declared: tuple, source: str = "data") -> tuple[str, ...]:
    """The motor keys a file's ``# fixed: J, Ra`` line holds at their declared values (``()`` without one).

    Parameters
    ----------
    meta : dict
        Metadata (``df.attrs`` or the header's ``# key: value`` lines; keys lower-case).
    declared : tuple of str
        The keys the file (or a JSON motor) declares (the third item of :func:`declared_motor`).
    source : str
        Name of the file, for error messages.

    Returns
    -------
    tuple of str
        The keys in :data:`MOTOR_KEYS` spelling, in the order written, each once.

    Raises
    ------
    labkit.errors.DataFileError
        A key that is not a motor key, or one the file does not declare (a held value must be given).
    """
    raw = _lookup(meta, "fixed")
    if raw is None:
        return ()
    if isinstance(raw, (tuple, list)):
        words = [str(w) for w in raw]
    else:
        words = [w for w in str(raw).replace(",", " ").split() if w]
    spelling = {k.lower(): k for k in MOTOR_KEYS}
    out = []
    for w in words:
        key = spelling.get(w.strip().lower())
        if key is None:
            raise DataFileError(f"{source}: '# fixed:' names {w!r}, which is not a motor parameter; "
                                f"hold any of {list(MOTOR_KEYS)!r}, e.g. '# fixed: J, Ra'.")
        if key not in declared:
            raise DataFileError(f"{source}: '# fixed:' holds {key!r}, but the file declares no value for it; "
                                f"add a line '# {key}: <value in {UNITS[key]}>' (e.g. '# {key}: "
                                f"{getattr(EMG30, key)!r}') or remove {key!r} from '# fixed:'.")
        if key not in out:
            out.append(key)
    return tuple(out)
