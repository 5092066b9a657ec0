"""Measurement files: load a recorded (or generated) run as a checked DataFrame.

Format (CSV, comma separated)::

    # labkit measurement
    # sample_time: 0.01
    # counts_per_rev: 360
    # v_supply: 12
    t,u,omega,counts
    0.00,0.0,0.0,0
    0.01,2.0,0.0,0
    ...

* Leading ``# key: value`` lines are metadata (other ``#`` lines are comments).
  Known keys: ``sample_time`` [s], ``counts_per_rev`` [counts/rev], ``v_supply`` [V];
  any other key is kept as text (or a number when it parses as one).
* Then one header row and one row per sample. Columns:

  ========== ============ =====================================================
  ``t``       [s]          time, strictly increasing (required)
  ``u``       [V]          commanded voltage (voltage drive), or
  ``torque``  [N m]        commanded motor torque (current-controlled drive)
  ``omega``   [rad/s]      output-shaft speed, and/or
  ``theta``   [rad]        output-shaft angle (``counts`` also works)
  ``i``       [A]          armature current (optional)
  ``counts``  [counts]     encoder count (optional)
  ``setpoint`` [rad/s]     controller setpoint (optional)
  ========== ============ =====================================================

  A header may carry its unit in brackets, ``omega [rad/s]``; a different unit
  (``omega [rpm]``) is rejected with the conversion to apply.
* When ``omega`` is missing it is derived from ``theta`` (or ``counts``) with a
  zero-phase Savitzky-Golay differentiator (2nd-order polynomial, window about
  50 ms), recorded in ``df.attrs["omega_source"]``. When ``theta`` is missing but
  ``counts`` is there, ``theta = 2 pi counts / counts_per_rev``; with a speed only,
  ``theta`` is its integral (``theta_source``).
* What the speed column is, ``df.attrs["speed_sensor"]`` (see
  :mod:`labkit.measurement.sensors`): ``"counts per sample"`` when its values lie
  on the lattice ``2 pi / (cpr T_s)``, ``"derived"`` (from the angle) or ``"measured"``.
  The encoder resolution is the ``# counts_per_rev:`` line, else inferred from the
  lattice of the speed (or of the angle's change per sample), else absent;
  ``counts_per_rev_source`` says which, and a lattice coarser than the declared one
  gives ``effective_counts_per_rev``.
* Motor: ``# Ra:``, ``# La:`` and optionally ``# Ks:``, ``# J:``, ``# B:``, ``# Tc:``,
  ``# gear_ratio:`` declare it (:mod:`labkit.measurement.motorfile`); the unit checks
  compare with it (the EMG30's limits only when nothing is declared; a torque input only
  against a declared motor).
* ``# axis: linear`` (or columns ``force`` [N], ``x`` [m], ``v`` [m/s]): a linear axis; the
  columns are stored under ``torque``, ``theta``, ``omega`` with those units. It needs the force
  column: ``# axis: linear`` over a voltage input is refused.
* Declared values are checked against what a bench can give
  (:data:`labkit.measurement.motorfile.BENCH_RANGES`: refused outside with the range, a warning
  outside the usual one); a time step of over 1,000 sample periods and 60 s is refused (a broken
  clock, two runs in one file), gaps of over 10 periods are accepted with a warning. What labkit
  works out from the data itself (``omega_source``, ``effective_counts_per_rev``, ...) is never
  taken from a header.

:func:`load_measurement` returns a :class:`pandas.DataFrame` with the columns in
the order above and the metadata in ``df.attrs`` (``sample_time``,
``counts_per_rev``, ``v_supply``, ``input``, ``omega_source``, ``source`` and
every other header key). Each problem with a file raises one
:class:`~labkit.errors.DataFileError` that says what is wrong, where, and how to
fix it.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd

from labkit.errors import DataFileError
from labkit.safefiles import DATA_MAX_BYTES, decode_text, read_regular
from labkit.measurement import sensors
from labkit.measurement.sensors import _savgol_window, derive_speed  # noqa: F401  (derive_speed: public here too)

#: Units labkit expects per column.
COLUMN_UNITS = {
    "t": "s",
    "u": "V",
    "torque": "N m",
    "omega": "rad/s",
    "theta": "rad",
    "i": "A",
    "counts": "counts",
    "setpoint": "rad/s",
    # linear axis (``# axis: linear``): force in, position out
    "force": "N",
    "x": "m",
    "v": "m/s",
}

#: Linear-axis column names and the rotary name the fitters use (with ``# axis: linear``
#: every unit switches: N for N m, m for rad, kg for kg m^2).
LINEAR_ALIASES = {"force": "torque", "x": "theta", "v": "omega"}
_LINEAR_UNITS = {"torque": "N", "theta": "m", "omega": "m/s"}

#: Column order of the returned DataFrame (extra columns follow).
ORDER = ["t", "u", "torque", "omega", "theta", "i", "counts", "setpoint"]

#: Spellings of units accepted as the expected one.
_UNIT_ALIASES = {
    "s": {"s", "sec", "second", "seconds"},
    "V": {"v", "volt", "volts"},
    "N m": {"n m", "nm", "n.m", "n*m", "newton metre", "newton meter"},
    "rad/s": {"rad/s", "rad s^-1", "rad/sec", "rad s-1"},
    "rad": {"rad", "radian", "radians"},
    "A": {"a", "amp", "amps", "ampere", "amperes"},
    "counts": {"counts", "count", "-", "cnt", ""},
    "N": {"n", "newton", "newtons"},
    "m": {"m", "metre", "meter", "metres", "meters"},
    "m/s": {"m/s", "m s^-1", "m s-1"},
}

#: Conversions suggested for common wrong units (column, unit) -> advice.
_CONVERSIONS = {
    "ms": "divide by 1000 to get seconds",
    "us": "divide by 1e6 to get seconds",
    "rpm": "multiply by 2*pi/60 = 0.10472 to get rad/s",
    "deg/s": "multiply by pi/180 = 0.017453 to get rad/s",
    "deg": "multiply by pi/180 = 0.017453 to get rad",
    "rev": "multiply by 2*pi to get rad",
    "ma": "divide by 1000 to get A",
    "mv": "divide by 1000 to get V",
    "pwm": "convert the duty value to volts: u = duty / 255 * v_supply",
    "%": "convert percent of full scale to volts: u = percent / 100 * v_supply",
    "mn m": "divide by 1000 to get N m",
    "n mm": "divide by 1000 to get N m",
    "kg cm": "multiply by 0.0980665 to get N m",
}

#: Largest plausible magnitudes for an EMG30 bench (output shaft), used to guess wrong units.
#: No-load speed 216 rpm = 22.6 rad/s and stall current 2.5 A (EMG30 datasheet, REFERENCE.md).
_SPEED_LIMIT = 60.0   # rad/s, about 2.5 x the no-load speed
_CURRENT_LIMIT = 10.0  # A, 4 x the stall current
_TORQUE_LIMIT = 5.0   # N m, far above the ~1.3 N m stall torque

_META_RE = re.compile(r"^#\s*([A-Za-z_][\w .-]*?)\s*[:=]\s*(.*?)\s*$")
_HEADER_RE = re.compile(r"^\s*([A-Za-z_][\w]*)\s*(?:[\[(]\s*([^\])]*?)\s*[\])])?\s*$")


def _fail(source: str, msg: str) -> DataFileError:
    return DataFileError(f"{source}: {msg}")


def _parse_value(text: str):
    try:
        v = float(text)
    except ValueError:
        return text
    if v.is_integer() and re.fullmatch(r"[+-]?\d+", text.strip()):
        return int(v)
    return v


def _normalise_key(key: str) -> str:
    return re.sub(r"[\s.-]+", "_", key.strip().lower())


def _check_meta(meta: dict, source: str) -> None:
    for key, kind in (("sample_time", float), ("v_supply", float), ("counts_per_rev", int)):
        if key not in meta:
            continue
        v = meta[key]
        if isinstance(v, str) or not math.isfinite(float(v)) or float(v) <= 0:
            raise _fail(source, f"metadata {key!r} must be a positive number, got {v!r}. "
                                f"Write e.g. '# {key}: {dict(sample_time=0.01, v_supply=12, counts_per_rev=360)[key]}'.")
        if kind is int and float(v) != int(v):
            raise _fail(source, f"metadata 'counts_per_rev' must be a whole number of counts, got {v!r}.")
        meta[key] = kind(v)
    from labkit.measurement.motorfile import check_bench_values

    check_bench_values(meta, ("sample_time", "v_supply", "counts_per_rev"), source)


def _parse_header(cells: list[str], source: str, lineno: int, linear: bool = False) -> tuple[list[str], dict]:
    names: list[str] = []
    units: dict[str, str] = {}
    for cell in cells:
        m = _HEADER_RE.match(cell)
        if not m:
            raise _fail(source, f"line {lineno}: header cell {cell!r} is not a column name. "
                                "Use names like t, u, omega, theta, i, counts (optionally 'omega [rad/s]').")
        name, unit = m.group(1), m.group(2)
        if name in names:
            raise _fail(source, f"line {lineno}: column {name!r} appears twice in the header; keep one.")
        names.append(name)
        if unit is not None:
            units[name] = unit
    for name, unit in units.items():
        want = COLUMN_UNITS.get(name)
        if linear and name in _LINEAR_UNITS:
            want = _LINEAR_UNITS[name]
        if want is None:
            continue
        if unit.strip().lower() in _UNIT_ALIASES.get(want, {want.lower()}):
            continue
        advice = _CONVERSIONS.get(unit.strip().lower(), f"convert it to {want}")
        raise _fail(source, f"column {name!r} is in [{unit}] but labkit expects [{want}]: "
                            f"{advice}, and write the header as '{name} [{want}]'.")
    return names, units


def _read_text(path) -> tuple[str, str]:
    data, source = _read_data(path)
    return (data if isinstance(data, str) else decode_text(data, source, "measurement file")), source


def _read_data(path) -> tuple[str | bytes, str]:
    """The file's bytes (a large ASCII file stays bytes: it is parsed without a copy as text), or its text."""
    if isinstance(path, io.StringIO):
        return path.getvalue(), "<text>"
    p = Path(os.fspath(path))
    source = str(p)
    if not os.path.lexists(p):
        raise DataFileError(f"measurement file {source!r} does not exist; check the path "
                            f"(current folder: {os.getcwd()!r}).")
    if p.is_dir():
        raise DataFileError(f"{source!r} is a folder, not a measurement file; pass the .csv file inside it.")
    # a regular file only, at most DATA_MAX_BYTES: a FIFO, a device or a link to one is refused unread
    data = read_regular(p, max_bytes=DATA_MAX_BYTES, what="measurement file", shown=source)
    if len(data) > _LARGE_FILE and data.isascii():
        return data, source
    return decode_text(data, source, "measurement file"), source


#: Files larger than this [bytes] are parsed from their bytes in one pass (pandas' C reader, no list of
#: lines): memory then stays about the file plus its columns (issue 20: a 10^6-row run in < 300 MB).
_LARGE_FILE = 2 * 1024 * 1024
#: Characters read for the metadata and header lines of a large file.
_HEAD_CHARS = 256 * 1024


def _head_lines(data: bytes) -> list[str] | None:
    """The complete lines at the start of a large file (metadata and header), or None when they do not fit."""
    head = data[:_HEAD_CHARS].decode("ascii")
    if "\r" in head and "\n" not in head:
        return None                         # old Mac line ends: the general reader handles them
    cut = head.rfind("\n")
    return head[:cut].splitlines() if cut >= 0 else None


def _last_line(text) -> str:
    """The last non-blank line, stripped (of text or ASCII bytes), without splitting the whole file."""
    ws, nl, cr = (b" \t\r\n\f\v", b"\n", b"\r") if isinstance(text, bytes) else (" \t\r\n\f\v", "\n", "\r")
    end = len(text)
    while end and text[end - 1] in ws:
        end -= 1
    line = text[max(text.rfind(nl, 0, end), text.rfind(cr, 0, end)) + 1:end]
    return (line.decode("ascii") if isinstance(line, bytes) else line).strip()


def _large_body(data: bytes, k: int, names: list[str]):
    """(DataFrame, row line numbers) of a large file's rows after its header line ``k`` (0-based), parsed
    from the bytes by pandas' C reader; None when a row is not clean numbers (the row-by-row reader then
    names it)."""
    try:
        df = pd.read_csv(io.BytesIO(data), header=None, skiprows=k + 1, comment="#", skip_blank_lines=True,
                         dtype=float, engine="c", on_bad_lines="error", index_col=False)
    except (ValueError, pd.errors.ParserError):
        return None
    if len(df) < 10 or df.shape[1] != len(names) or not np.isfinite(df.to_numpy()).all():
        return None
    df.columns = names
    start = _offset_after(data, k)
    n_lines = data.count(b"\n", start) + (0 if data.endswith(b"\n") else 1)
    if n_lines == len(df):                # one row per line after the header: line j + k + 2
        return df, range(k + 2, k + 2 + len(df))
    row_lines = _row_line_numbers(data, k)  # comment or blank lines among the rows
    return (df, row_lines) if row_lines.size == len(df) else None


def _offset_after(data: bytes, k: int) -> int:
    pos = 0
    for _ in range(k + 1):
        pos = data.index(b"\n", pos) + 1
    return pos


def _row_line_numbers(data: bytes, k: int) -> np.ndarray:
    """1-based line numbers of the data rows (not blank, not '#') after the header line ``k``."""
    b = np.frombuffer(data, dtype=np.uint8)
    starts = np.concatenate([[0], np.flatnonzero(b == 10) + 1])
    starts = starts[starts < b.size]
    first = b[starts]
    nums = np.arange(1, starts.size + 1)
    keep = (nums > k + 1) & (first != ord("#")) & (first != 10) & (first != 13)
    return nums[keep]


def read_metadata(lines: list[str]) -> tuple[dict, int]:
    """The leading ``# key: value`` lines of a measurement file (blank and other comment lines
    skipped): returns the metadata dict and the index of the first line after them (the header)."""
    meta: dict = {}
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith("#")):
        m = _META_RE.match(lines[k].strip())
        if m:
            meta[_normalise_key(m.group(1))] = _parse_value(m.group(2))
        k += 1
    return meta, k


def final_status(meta: dict, text) -> bool:
    """Put a recording's final status into ``meta``; False for one that was cut short.

    A recording (:mod:`labkit.hardware.recorder`) says ``# status: running`` in its header and,
    when the run ended normally, ``# status: complete`` as its last line: then ``meta["status"]``
    becomes ``"complete"`` (what the file says at its end, not what it said when it started).
    """
    if meta.get("status") != "running":
        return True
    if _last_line(text) == "# status: complete":
        meta["status"] = "complete"
        return True
    return False


def load_measurement(path, *, motor=None, motor_file: str = "--motor file") -> pd.DataFrame:
    """Read and check a measurement CSV file (format in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike (or io.StringIO with the file's text)
        The CSV file.
    motor : MotorParams, optional
        The motor the run was made on (``--motor FILE.json``): the values the file's own header
        does not declare, and what its magnitudes are judged against (:func:`attach_motor`'s
        ``df.attrs['motor']``); ``motor_file`` names it in ``motor_source``.

    Returns
    -------
    pandas.DataFrame
        Columns ``t`` [s], ``u`` [V] or ``torque`` [N m], ``omega`` [rad/s] and,
        when available, ``theta`` [rad], ``i`` [A], ``counts``, ``setpoint``;
        ``df.attrs`` holds the metadata (``sample_time`` [s], ``counts_per_rev``,
        ``v_supply`` [V], ``input`` = ``"u"`` or ``"torque"``, ``omega_source``,
        ``source``, plus every ``# key: value`` of the file).

    Raises
    ------
    labkit.errors.DataFileError
        Empty file, missing column, non-numeric or missing cell (with its line
        number), time not strictly increasing, or values whose size shows the
        wrong unit (milliseconds, rpm, PWM counts, mA, ...).
    """
    text, source = _read_data(path)
    large = isinstance(text, bytes)
    lines = (_head_lines(text) if large else None) or []
    if large and not lines:          # no line end in the head: the general reader says what is wrong
        text, large = decode_text(text, source, "measurement file"), False
    if not large:
        lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise DataFileError(f"{source}: the file is empty. Record a run (or export one) and try again.")
    meta, k = read_metadata(lines)
    if large and k >= len(lines) - 1:    # the header is not among the head's lines: read it all
        text, large = decode_text(text, source, "measurement file"), False
        lines = text.splitlines()
        meta, k = read_metadata(lines)
    if k >= len(lines):
        raise _fail(source, "the file has only comment lines and no header row; the first line after the "
                            "'#' lines must name the columns, e.g. 't,u,omega'.")
    _ignore_own_keys(meta, source)
    if motor is not None:
        meta["motor"], meta["motor_file"] = motor, motor_file
    _check_meta(meta, source)
    if not final_status(meta, text):  # a recording (labkit.hardware.recorder) that did not end normally
        import warnings

        warnings.warn(f"{source}: this recording has no final '# status: complete' line: the run was cut "
                      "short (interrupted, unplugged or crashed), so its samples may end early.", stacklevel=2)
    header_line = lines[k]
    if "," not in header_line and (";" in header_line or "\t" in header_line):
        sep = "semicolons" if ";" in header_line else "tabs"
        raise _fail(source, f"line {k + 1}: the columns are separated by {sep}; labkit reads comma-separated "
                            "files. Re-export with commas (and a '.' as decimal point).")
    header_cells = _cells(header_line, source, k + 1)
    linear = str(meta.get("axis", "rotary")).strip().lower() == "linear"
    names, _units = _parse_header(header_cells, source, k + 1, linear=linear)
    names = _rotary_names(names, meta)
    _check_columns(names, source)
    _check_axis_columns(names, meta, source)
    if large:
        got = _large_body(text, k, names)
        if got is not None:
            text = None                      # the bytes are parsed: not kept while the columns are checked
            return _finish(got[0], meta, source, got[1])
        text = decode_text(text, source, "measurement file")   # a bad row: the row-by-row reader names it
        lines = text.splitlines()
    body = lines[k + 1:]
    df = _fast_rows(body, names)
    if df is not None:
        row_lines = [j for j, line in enumerate(body, start=k + 2) if line.strip() and not line.lstrip().startswith("#")]
        return _finish(df, meta, source, np.asarray(row_lines))

    rows: list[list[float]] = []
    row_lines = []
    for lineno, line in enumerate(body, start=k + 2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        cells = _cells(line, source, lineno)
        if len(cells) != len(names):
            raise _fail(source, f"line {lineno} has {len(cells)} cells but the header names {len(names)} "
                                f"columns {names!r}; every row needs one value per column.")
        row = []
        for name, cell in zip(names, cells):
            c = cell.strip()
            if c == "":
                raise _fail(source, f"line {lineno}, column {name!r} is empty; every sample needs a value "
                                    "(drop the row or fill the gap).")
            try:
                v = float(c)
            except ValueError:
                hint = " Use '.' as the decimal point." if re.fullmatch(r"[+-]?\d+,\d+", c) else ""
                raise _fail(source, f"line {lineno}, column {name!r}: {cell!r} is not a number.{hint}") from None
            if not math.isfinite(v):
                raise _fail(source, f"line {lineno}, column {name!r} is {cell!r}; every value must be a finite "
                                    "number (a NaN usually marks a lost sample: drop the row).")
            row.append(v)
        rows.append(row)
        row_lines.append(lineno)
    if not rows:
        raise _fail(source, "the file has a header but no data rows.")
    if len(rows) < 10:
        raise _fail(source, f"only {len(rows)} samples; a measurement needs at least 10 (record a longer run).")
    df = pd.DataFrame(rows, columns=names)
    return _finish(df, meta, source, np.asarray(row_lines))


def _cells(line: str, source: str, lineno: int) -> list[str]:
    """The cells of one CSV line; a cell over :data:`labkit.safefiles.CSV_FIELD_MAX` characters (or a
    broken quote) is a DataFileError naming the line, not a ``_csv.Error``."""
    from labkit.safefiles import CSV_FIELD_MAX

    if len(line) > CSV_FIELD_MAX:
        raise _fail(source, f"line {lineno} is {len(line):,} characters long: not a row of numbers (limit "
                            f"{CSV_FIELD_MAX:,}); is this a measurement file?")
    try:
        return next(csv.reader([line]))
    except (csv.Error, StopIteration) as exc:
        raise _fail(source, f"line {lineno} is not valid CSV ({exc}).") from None


def _fast_rows(body: list[str], names: list[str]) -> pd.DataFrame | None:
    """All data rows parsed at once (pandas' C reader), or None when any row is not clean numbers:
    the row-by-row reader then finds the first bad cell and says where it is."""
    if len(body) < 2000:
        return None
    try:   # no names: a row with one cell more than the header must not become an index column
        df = pd.read_csv(io.StringIO("\n".join(body)), header=None, comment="#", index_col=False,
                         skip_blank_lines=True, dtype=float, engine="c", on_bad_lines="error")
    except (ValueError, pd.errors.ParserError):
        return None
    if len(df) < 10 or df.shape[1] != len(names) or not np.isfinite(df.to_numpy()).all():
        return None
    df.columns = names
    return df


def _rotary_names(names: list[str], meta: dict) -> list[str]:
    """Linear-axis columns (``force``, ``x``, ``v``) under the rotary names the fitters use; the
    axis is recorded in ``meta['axis']``."""
    if any(n in LINEAR_ALIASES for n in names):
        meta["axis"] = "linear"
    meta.setdefault("axis", "rotary")
    return [LINEAR_ALIASES.get(n, n) for n in names]


def check_measurement(df: pd.DataFrame, meta: dict | None = None, source: str = "data") -> pd.DataFrame:
    """Check an in-memory measurement (same rules as :func:`load_measurement`).

    ``meta`` defaults to ``df.attrs``. Returns a new, checked DataFrame.
    """
    if not isinstance(df, pd.DataFrame):
        raise DataFileError(f"expected a pandas DataFrame of samples, got {type(df).__name__} {df!r:.60}.")
    m = dict(df.attrs if meta is None else meta)
    names = _rotary_names([str(c) for c in df.columns], m)
    _check_columns(names, source)
    try:
        data = df.set_axis(names, axis=1).astype(float)
    except (TypeError, ValueError):
        raise DataFileError(f"{source}: every column must be numeric; check {names!r}.") from None
    for name in names:
        bad = np.flatnonzero(~np.isfinite(data[name].to_numpy()))
        if bad.size:
            raise _fail(source, f"row {bad[0]}, column {name!r} is {float(data[name].iloc[bad[0]])!r}; every value "
                                "must be a finite number (drop lost samples).")
    if len(data) < 10:
        raise _fail(source, f"only {len(data)} samples; a measurement needs at least 10.")
    for key in _DERIVED_KEYS:
        if key not in ("omega_source", "savgol_window"):   # a derived omega stays derived
            m.pop(key, None)
    _check_meta(m, source)
    return _finish(data.reset_index(drop=True), m, source, np.arange(len(data)), row_word="row")


def _check_columns(names: list[str], source: str) -> None:
    if "t" not in names:
        raise _fail(source, f"no time column 't' [s] among {names!r}; the first column should be 't'.")
    if "u" not in names and "torque" not in names:
        raise _fail(source, f"no input column among {names!r}: add 'u' [V] (voltage drive) or "
                            "'torque' [N m] (current-controlled drive).")
    if "u" in names and "torque" in names:
        raise _fail(source, "both 'u' and 'torque' are given; a run has one input. Keep 'u' for a voltage "
                            "drive or 'torque' for a current-controlled drive.")
    if not ({"omega", "theta", "counts"} & set(names)):
        raise _fail(source, f"no output column among {names!r}: add 'omega' [rad/s] and/or 'theta' [rad] "
                            "(or the encoder 'counts').")


#: metadata keys :func:`_finish` derives (dropped and derived again when a frame is re-checked)
_DERIVED_KEYS = ("omega_source", "theta_source", "speed_sensor", "counts_per_rev_source", "lattice_q",
                 "counts_source", "savgol_window", "motor_source", "effective_counts_per_rev",
                 "effective_counts_note")


def _ignore_own_keys(meta: dict, source: str) -> None:
    """What labkit works out from the data itself (how the speed was sensed, the encoder's effective
    resolution, ...) is never taken from a file's header: a file cannot tell labkit what labkit
    inferred (``# effective_counts_per_rev: -3``, ``# omega_source: foo``). Such lines are dropped
    and the values worked out again (older labkit versions wrote ``# speed_sensor:``; it never
    counted)."""
    for k in _DERIVED_KEYS:
        meta.pop(k, None)


def _check_axis_columns(names: list[str], meta: dict, source: str) -> None:
    """``# axis: linear`` needs the linear axis's input, a force column (a linear axis is force driven)."""
    if str(meta.get("axis", "rotary")).strip().lower() == "linear" and "torque" not in names:
        raise _fail(source, "'# axis: linear' says this is a linear axis (force in, position out), but there is no "
                            "'force' column [N] (the input is 'u' [V]); add the force column, or remove the "
                            "'# axis: linear' line for a voltage-driven motor.")


#: A step of the time column larger than this many median sample periods and than _TIME_JUMP_S [s] is
#: not a gap in a recording (lost samples: a few periods) but a broken clock or two runs in one file.
_TIME_JUMP_PERIODS = 1000
_TIME_JUMP_S = 60.0
#: Steps above this many periods are accepted with a warning (samples lost on the way).
_TIME_GAP_PERIODS = 10


def _check_time_jumps(steps: np.ndarray, dt: float, source: str, row_lines, row_word: str) -> None:
    j = int(np.argmax(steps))
    big = float(steps[j])
    if big > _TIME_JUMP_PERIODS * dt and big > _TIME_JUMP_S:
        raise _fail(source, f"t jumps by {big:.6g} s between {row_word}s {row_lines[j]} and {row_lines[j + 1]}, "
                            f"{big / dt:.3g} times the median step {dt:.6g} s: the clock jumped or the file joins two "
                            f"runs. A recording's gaps (lost samples) are accepted up to {_TIME_JUMP_PERIODS} sample "
                            "times; split the file into its runs.")
    n = int(np.count_nonzero(steps > _TIME_GAP_PERIODS * dt))
    if n:
        import warnings

        warnings.warn(f"{source}: the time column has {n} gap(s) longer than {_TIME_GAP_PERIODS} sample times "
                      f"(the largest {big:.4g} s, after {row_word} {row_lines[j]}): samples were lost there.",
                      stacklevel=3)


def _finish(df: pd.DataFrame, meta: dict, source: str, row_lines: np.ndarray, row_word: str = "line") -> pd.DataFrame:
    from labkit.measurement.motorfile import declared_motor

    t = df["t"].to_numpy()
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        j = bad[0]
        what = "is repeated" if steps[j] == 0 else "goes backwards"
        raise _fail(source, f"time {what} at {row_word}s {row_lines[j]} and {row_lines[j + 1]} "
                            f"(t = {float(t[j])!r} then {float(t[j + 1])!r} s); t must increase strictly. Sort by time and "
                            "drop duplicated samples.")
    dt = float(np.median(steps))
    span = float(t[-1] - t[0])
    if dt >= 1.0 and span > 100.0:
        raise _fail(source, f"t advances by {dt:g} per sample over {span:g} in total: it looks like "
                            "milliseconds. labkit wants seconds: divide t by 1000.")
    _check_time_jumps(steps, dt, source, row_lines, row_word)
    if "sample_time" in meta:
        ts = meta["sample_time"]
        if abs(dt - ts) > 0.05 * ts:
            raise _fail(source, f"the header says sample_time {ts!r} s but the time column advances by "
                                f"{dt:.6g} s per sample; fix the header or the time column.")
    else:
        meta["sample_time"] = dt
    v_supply = float(meta.get("v_supply", 12.0))
    meta["v_supply"] = v_supply
    axis = str(meta.get("axis", "rotary")).strip().lower()
    if axis not in ("rotary", "linear"):
        raise _fail(source, f"metadata 'axis' must be 'rotary' or 'linear', got {meta['axis']!r}.")
    meta["axis"] = axis
    motor, motor_source, declared = declared_motor(meta, source=source)
    meta["motor_source"] = motor_source
    _check_magnitudes(df, source, v_supply, motor if declared else None, axis, declared)

    _speed_sensor(df, meta, source, dt)
    if "counts" in df:
        df["counts"] = np.round(df["counts"].to_numpy()).astype(np.int64)
    meta["input"] = "u" if "u" in df else "torque"
    meta["source"] = source
    cols = [c for c in ORDER if c in df] + [c for c in df.columns if c not in ORDER]
    out = df if list(df.columns) == cols else df[cols]   # (a copy only to reorder: a 10^6-row run is 8 MB a column)
    out.attrs.update(meta)
    return out


def _check_magnitudes(df: pd.DataFrame, source: str, v_supply: float, motor, axis: str,
                      declared: tuple = ("Ks", "Ra")) -> None:
    """Values whose size shows a wrong unit, judged against the declared motor (else the EMG30).

    A bound is the declared motor's only where the file declares what it rests on: the speed's on
    ``Ks``, the current's on ``Ra`` (a file that declares ``Ra`` and ``La`` but not ``Ks`` is not judged by
    the EMG30's ``Ks`` at its own supply: a 6 V gear motor with a small ``Ks`` runs faster)."""
    def peak(col):
        return float(np.max(np.abs(df[col].to_numpy())))

    ks_motor = motor if motor is not None and "Ks" in declared else None
    ra_motor = motor if motor is not None and "Ra" in declared else None

    if "u" in df and peak("u") > 1.5 * v_supply:
        raise _fail(source, f"u reaches {peak('u'):g} but the supply is {v_supply:g} V: it looks like a PWM "
                            "duty (0-255) or percent, not volts. Convert: u = duty / 255 * v_supply.")
    if axis == "linear":
        return
    name = "the EMG30's" if ks_motor is None else "the declared motor's"
    no_load = 22.6 if ks_motor is None else v_supply / ks_motor.Ks
    speed_limit = _SPEED_LIMIT if ks_motor is None else 2.5 * no_load
    if "omega" in df and "u" in df and peak("omega") > speed_limit:
        w = peak("omega")
        guess = ("rpm (multiply by 2*pi/60)" if w < 400 else
                 "deg/s (multiply by pi/180) or the motor-side speed before the gearbox (divide by the ratio)")
        raise _fail(source, f"omega reaches {w:g}, far above {name} no-load {no_load:.3g} rad/s at the output "
                            f"shaft: it looks like {guess}. labkit wants rad/s at the output shaft.")
    i_limit = _CURRENT_LIMIT if ra_motor is None else 4 * v_supply / ra_motor.Ra
    if "i" in df and peak("i") > i_limit:
        stall = ("the EMG30 stalls at 2.5 A" if ra_motor is None else
                 f"the declared motor stalls at {v_supply / ra_motor.Ra:.3g} A")
        raise _fail(source, f"i reaches {peak('i'):g} but {stall}: it looks like mA. Divide by 1000 to get A.")
    # a torque-input drive is not the EMG30: its torque is judged only against a declared motor
    if "torque" in df and ks_motor is not None and ra_motor is not None \
            and peak("torque") > 4 * motor.Ks * v_supply / motor.Ra:
        raise _fail(source, f"torque reaches {peak('torque'):g}, far above the declared motor's "
                            f"{motor.Ks * v_supply / motor.Ra:.3g} N m stall torque: it looks like N mm or mN m. "
                            "Divide by 1000 to get N m.")


def _speed_sensor(df: pd.DataFrame, meta: dict, source: str, dt: float) -> None:
    """Decide what the speed column is (:mod:`labkit.measurement.sensors`), derive what is missing."""

    declared = "counts_per_rev" in meta
    lattice = None
    speed_given = "omega" in df and meta.get("omega_source", "measured") == "measured"
    if speed_given:
        w = df["omega"].to_numpy()
    else:
        # an angle (or counts) only: its change per sample is on the lattice 2 pi / cpr when it comes
        # from an encoder
        pos = df["theta"].to_numpy() if "theta" in df else df["counts"].to_numpy() * (2 * math.pi / meta.get(
            "counts_per_rev", 360))
        w = sensors.per_sample_speed(df["t"].to_numpy(), pos)
    if declared and np.any(w != 0) and \
            sensors.lattice_fraction(w, 2 * math.pi / (meta["counts_per_rev"] * dt)) >= sensors.LATTICE_FRACTION:
        q = 2 * math.pi / (meta["counts_per_rev"] * dt)
        lattice = sensors.Lattice(q, int(meta["counts_per_rev"]), int(np.unique(np.round(w / q)).size), 1.0)
        coarse = sensors.infer_lattice(w, dt)
        if coarse is not None and coarse.counts_per_rev < lattice.counts_per_rev:
            ratio = lattice.counts_per_rev / coarse.counts_per_rev
            if abs(ratio - round(ratio)) < 0.02:
                meta["effective_counts_per_rev"] = coarse.counts_per_rev
                meta["effective_counts_note"] = (
                    f"the data move in steps of {round(ratio)} counts: {coarse.counts_per_rev} effective counts/rev, "
                    f"coarser than the declared {lattice.counts_per_rev}")
    elif not declared and (speed_given or "theta" in df):
        # (counts alone cannot tell their own resolution)
        lattice = sensors.infer_lattice(w, dt)
    if declared:
        meta["counts_per_rev_source"] = "declared"
    elif lattice is not None:
        meta["counts_per_rev"] = lattice.counts_per_rev
        meta["counts_per_rev_source"] = "inferred: " + lattice.describe(dt)
    else:
        meta["counts_per_rev"] = 360
        meta["counts_per_rev_source"] = "absent (360, the EMG30's, assumed where an encoder is needed)"
    cpr = int(meta["counts_per_rev"])
    if "theta" not in df and "counts" in df:
        df["theta"] = df["counts"].to_numpy() * (2 * math.pi / cpr)
        meta["theta_source"] = f"2 pi counts / {cpr}"
    if "omega" in df and "theta" in df and len(df) > 20:
        _check_theta_units(df, source, cpr)
    if "omega" not in df:
        df["omega"] = derive_speed(df["t"].to_numpy(), df["theta"].to_numpy())
        w = _savgol_window(dt)
        meta["omega_source"] = (f"derived from theta: zero-phase Savitzky-Golay differentiator, polynomial "
                                f"order 2, {w} samples ({w * dt * 1e3:.0f} ms)")
        meta["speed_sensor"] = "derived"
        meta["savgol_window"] = w
    elif str(meta.get("omega_source", "measured")).startswith("derived"):
        meta["speed_sensor"] = "derived"
        meta.setdefault("savgol_window", _savgol_window(dt))
    else:
        meta.setdefault("omega_source", "measured")
        meta["speed_sensor"] = "counts per sample" if lattice is not None else "measured"
    if lattice is not None and speed_given:
        meta["lattice_q"] = lattice.q
        if "counts" not in df and "theta" not in df:
            df["counts"] = sensors.counts_from_lattice_speed(df["omega"].to_numpy(), lattice.q)
            meta["counts_source"] = f"implied by the speed lattice (q = {lattice.q:.6g} rad/s)"
    if "theta" not in df:
        if "counts" in df:
            df["theta"] = df["counts"].to_numpy() * (2 * math.pi / cpr)
            meta["theta_source"] = f"2 pi counts / {cpr} (counts implied by the speed lattice)"
        else:
            df["theta"] = sensors.integrate_speed(df["t"].to_numpy(), df["omega"].to_numpy())
            meta["theta_source"] = "integrated from omega (trapezoidal rule, starting at 0)"


def _check_theta_units(df: pd.DataFrame, source: str, cpr: int) -> None:
    t = df["t"].to_numpy()
    th = df["theta"].to_numpy()
    w = df["omega"].to_numpy()
    dth = np.gradient(th, t)
    den = float(np.dot(w, w))
    if den <= 1e-9 * len(w):
        return
    ratio = float(np.dot(dth, w) / den)
    for factor, label in ((180 / math.pi, "degrees (multiply by pi/180)"),
                          (cpr / (2 * math.pi), "encoder counts (put them in a 'counts' column)"),
                          (1 / (2 * math.pi), "revolutions (multiply by 2*pi)")):
        if abs(ratio / factor - 1) < 0.15:
            raise _fail(source, f"theta changes {ratio:.3g} times faster than omega integrates: it looks like "
                                f"{label}. labkit wants theta in rad.")


def write_measurement(df: pd.DataFrame, path, meta: dict | None = None, *, comment: str | None = None,
                      float_format: str = "%.6g") -> Path:
    """Write a measurement CSV with ``# key: value`` metadata lines (readable by :func:`load_measurement`).

    Parameters
    ----------
    df : DataFrame with at least ``t``, an input and an output column.
    path : output file.
    meta : metadata to write (default ``df.attrs``; internal keys such as
        ``source`` are skipped).
    comment : optional first comment line (e.g. how the file was generated).
    """
    from labkit.safefiles import atomic_write

    p = Path(os.fspath(path))
    m = dict(df.attrs if meta is None else meta)
    skip = {"source", "input", "motor", *_DERIVED_KEYS}
    with atomic_write(p, force=True, what="measurement file") as fh:   # replaced whole, never written through
        if comment:
            for line in comment.splitlines():
                fh.write(f"# {line}\n")
        for key, value in m.items():
            if key in skip or isinstance(value, (dict, list, tuple)):
                continue
            fh.write(f"# {key}: {value}\n")
        df.to_csv(fh, index=False, float_format=float_format, lineterminator="\n")
    return p
