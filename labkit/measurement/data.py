"""A measurement as arrays, ready for fitting: :class:`Data` (voltage input) and :class:`TorqueData`.

:class:`Data` carries, besides the samples, what a fit needs to compare like with like:
how the speed was sensed (:mod:`labkit.measurement.sensors`), how the angle and the
encoder resolution were obtained, the declared motor (:mod:`labkit.measurement.motorfile`)
and notes on anything done to the data (decimation). :func:`as_data` accepts a
:class:`Data`, a DataFrame or a path (:mod:`labkit.measurement.files`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from labkit.errors import DataFileError, ParameterError
from labkit.motor.params import EMG30, MotorParams

@dataclass
class Data:
    """A measurement as arrays (SI units), ready for fitting.

    Besides the samples it carries what the fit needs to compare like with like:
    ``speed_sensor`` (``"measured"``, ``"counts per sample"`` or ``"derived"``, see
    :mod:`labkit.measurement.sensors`), how ``theta`` and ``counts_per_rev`` were
    obtained, the declared motor (``motor``, ``motor_source``) and notes on anything
    done to the data (decimation). ``input_t``/``input_u`` are the full-rate input
    the simulation is driven with (equal to ``t``/``u`` unless the outputs were decimated).
    """

    t: np.ndarray
    u: np.ndarray
    omega: np.ndarray
    theta: np.ndarray | None = None
    counts: np.ndarray | None = None
    i: np.ndarray | None = None
    sample_time: float = 0.01
    counts_per_rev: int = 360
    v_supply: float = 12.0
    source: str = "data"
    speed_sensor: str = "measured"
    theta_source: str = "measured"
    counts_per_rev_source: str = "declared"
    #: resolution the data really show [counts/rev]: below ``counts_per_rev`` when the counts move in
    #: steps of several counts (an encoder decoded x1 while x4 is declared); None: as declared
    effective_counts_per_rev: int | None = None
    motor: MotorParams | None = None
    motor_source: str = "EMG30 datasheet values (no motor declared)"
    motor_keys: tuple = ()
    #: declared motor keys held at their values in every fit (the file's ``# fixed: J, Ra`` line)
    fixed: tuple = ()
    notes: list = field(default_factory=list)
    input_t: np.ndarray | None = None
    input_u: np.ndarray | None = None
    #: the source voltage the file declares (``# supply_voltage:``) [V], None: not declared
    supply_voltage: float | None = None

    def __post_init__(self) -> None:
        if self.motor is None:
            self.motor = EMG30.replace(counts_per_rev=int(self.counts_per_rev), v_supply=float(self.v_supply))
        if self.input_t is None:
            self.input_t, self.input_u = self.t, self.u

    @property
    def n(self) -> int:
        return self.t.size

    @property
    def coarser_encoder(self) -> str | None:
        """A sentence when the data move in steps of several declared counts (``effective_counts_per_rev``
        below ``counts_per_rev``: an encoder decoded x1 while x4 is declared), else None. This is seen
        in the data's lattice itself, not in a residual: a counter's phase cannot be reproduced when
        the shaft's true angle wanders by more than a count."""
        eff = self.effective_counts_per_rev
        if not eff or eff >= self.counts_per_rev:
            return None
        return (f"the data move in steps of {self.counts_per_rev / eff:g} counts: the encoder reports "
                f"{eff} counts/rev, coarser than the declared {self.counts_per_rev}")

    @classmethod
    def from_frame(cls, df: pd.DataFrame, *, max_samples: int | None = None, progress=None) -> "Data":
        """From a measurement DataFrame (checked first unless it comes from ``load_measurement``).

        ``max_samples`` (default :data:`MAX_SAMPLES`) bounds the samples fitted: longer runs are
        decimated (see :func:`decimate`), with a note in ``notes``.
        """
        from labkit.measurement.files import check_measurement
        from labkit.measurement.motorfile import declared_motor, fixed_keys
        from labkit.measurement.supply import supply_voltage

        if "omega_source" not in df.attrs or "input" not in df.attrs or "speed_sensor" not in df.attrs:
            df = check_measurement(df)
        if df.attrs.get("input") != "u":
            raise DataFileError(
                f"{df.attrs.get('source', 'data')}: the fit simulates a voltage-driven motor, but this run's input "
                "is 'torque' (current-controlled drive). Use labkit.fitting.torque_input.fit_torque_model, which "
                "fits J domega/dt = tau - B omega - Tc sgn(omega) by inverse dynamics."
            )

        def col(name):
            return df[name].to_numpy(dtype=float) if name in df else None

        counts = df["counts"].to_numpy(dtype=np.int64) if "counts" in df else None
        cpr = int(df.attrs.get("counts_per_rev", 360))
        v_supply = float(df.attrs.get("v_supply", 12.0))
        attrs = dict(df.attrs)
        attrs["counts_per_rev"], attrs["v_supply"] = cpr, v_supply
        motor, motor_source, motor_keys = declared_motor(attrs, source=str(df.attrs.get("source", "data")))
        fixed = fixed_keys(attrs, motor_keys, source=str(df.attrs.get("source", "data")))
        data = cls(t=col("t"), u=col("u"), omega=col("omega"), theta=col("theta"), counts=counts,
                   i=col("i"), sample_time=float(df.attrs.get("sample_time", np.median(np.diff(col("t"))))),
                   counts_per_rev=cpr, v_supply=v_supply, source=str(df.attrs.get("source", "data")),
                   speed_sensor=str(df.attrs.get("speed_sensor", "measured")),
                   theta_source=str(df.attrs.get("theta_source", "measured")),
                   counts_per_rev_source=str(df.attrs.get("counts_per_rev_source", "declared")),
                   effective_counts_per_rev=df.attrs.get("effective_counts_per_rev"),
                   motor=motor, motor_source=motor_source, motor_keys=motor_keys, fixed=fixed,
                   supply_voltage=supply_voltage(df.attrs, str(df.attrs.get("source", "data"))))
        return decimate(data, MAX_SAMPLES if max_samples is None else max_samples, progress=progress)

    def encoder_counts(self) -> np.ndarray:
        """Encoder counts at the resolution the data show (``effective_counts_per_rev`` when set):
        the column, else from theta, else the running sum of omega * T_s."""
        cpr = self.effective_counts_per_rev or self.counts_per_rev
        if self.counts is not None:
            if cpr != self.counts_per_rev:
                return np.floor(self.counts * (cpr / self.counts_per_rev) + 1e-9)
            return self.counts.astype(float)
        if self.theta is not None:
            return np.round(self.theta * cpr / (2 * math.pi))
        steps = np.diff(self.t, prepend=self.t[0])
        return np.round(np.cumsum(self.omega * steps) * cpr / (2 * math.pi))

    def noise_std(self) -> float:
        """Speed noise estimate [rad/s] from the sample-to-sample roughness (robust, MAD)."""
        return _noise(self.omega)

    def sensor_floor(self) -> float:
        """RMS speed error [rad/s] the sensor itself makes and no model can explain: for a counts-per-sample
        speed the rounding of two counts, ``q / sqrt(6)`` with ``q = 2 pi / (cpr T_s)`` (the difference of
        two independent uniform roundings), over the share of samples whose speed is not 0 (a resting
        shaft adds none); 0 for other sensors (their noise is estimated, not known)."""
        if self.speed_sensor != "counts per sample":
            return 0.0
        cpr = self.effective_counts_per_rev or self.counts_per_rev
        q = 2 * math.pi / (cpr * self.sample_time)
        return q / math.sqrt(6.0) * math.sqrt(float(np.mean(self.omega != 0)))

    def current_noise_std(self) -> float:
        return _noise(self.i) if self.i is not None else float("nan")


def _noise(y: np.ndarray) -> float:
    d = y[2:] - 2 * y[1:-1] + y[:-2]          # second difference: var = 6 sigma^2 for white noise
    mad = float(np.median(np.abs(d - np.median(d))))
    s = 1.4826 * mad / math.sqrt(6.0)
    if s <= 0:
        s = float(np.std(d)) / math.sqrt(6.0)
    return max(s, 1e-3 * float(np.max(np.abs(y))) + 1e-9)


def as_data(data, *, max_samples: int | None = None, progress=None) -> Data:
    """Accept a :class:`Data`, a measurement DataFrame or a path to a measurement file.

    ``max_samples`` and ``progress`` are passed to :meth:`Data.from_frame` (a :class:`Data`
    is returned as it is).
    """
    if isinstance(data, Data):
        return data
    if isinstance(data, pd.DataFrame):
        return Data.from_frame(data, max_samples=max_samples, progress=progress)
    from labkit.measurement.files import load_measurement

    return Data.from_frame(load_measurement(data), max_samples=max_samples, progress=progress)


#: Largest number of samples fitted; longer runs are decimated (:func:`decimate`). 20,000 samples
#: keep one simulation of a 1 ms run at a few ms and leave ample information for a dozen parameters.
MAX_SAMPLES = 20_000


def decimate(data: Data, max_samples: int = MAX_SAMPLES, progress=None) -> Data:
    """Keep every ``m``-th output sample when a run has more than ``max_samples`` samples.

    The output samples are picked, not averaged (an average would add a lag the model does
    not have); a counts-per-sample speed is recomputed over the longer period from the
    angle, so that it stays the firmware's speed for the new sample time; a derived speed is
    derived again. The input stays at full rate (``input_t``, ``input_u``) and drives the
    simulation, so no command change is lost. ``data.notes`` says what was done.
    """
    from labkit.measurement import sensors
    from labkit.measurement.sensors import derive_speed

    n = data.n
    if max_samples is None or n <= max_samples:
        return data
    if max_samples < 100:
        raise ParameterError(f"max_samples must be at least 100, got {max_samples!r}.")
    m = math.ceil(n / max_samples)
    if progress is not None:
        progress(0, 1, f"decimating {n} samples by {m}")
    keep = np.arange(0, n, m)

    def pick(a):
        return None if a is None else a[keep]

    t, theta = data.t[keep], pick(data.theta)
    if data.speed_sensor == "counts per sample" and theta is not None:
        omega = sensors.per_sample_speed(t, theta)
    elif data.speed_sensor == "derived" and theta is not None:
        omega = derive_speed(t, theta)
    else:
        omega = data.omega[keep]
    note = (f"decimated: {n} samples are more than max_samples = {max_samples}; every {m}th kept "
            f"(T_s {data.sample_time:g} s -> {m * data.sample_time:g} s); the input stays at full rate")
    out = Data(t=t, u=data.u[keep], omega=omega, theta=theta, counts=pick(data.counts), i=pick(data.i),
               sample_time=m * data.sample_time, counts_per_rev=data.counts_per_rev, v_supply=data.v_supply,
               source=data.source, speed_sensor=data.speed_sensor, theta_source=data.theta_source,
               counts_per_rev_source=data.counts_per_rev_source, motor=data.motor,
               effective_counts_per_rev=data.effective_counts_per_rev,
               motor_source=data.motor_source, motor_keys=data.motor_keys, fixed=data.fixed, notes=list(data.notes) + [note],
               input_t=np.array(data.input_t), input_u=np.array(data.input_u),  # copies: not views of the file's frame
               supply_voltage=data.supply_voltage)
    if progress is not None:
        progress(1, 1, note)
    return out


# ----------------------------------------------------------------------------- torque input

@dataclass
class TorqueData:
    """A torque- (or force-) input run as arrays: ``tau`` [N m | N], ``theta`` [rad | m]."""

    t: np.ndarray
    tau: np.ndarray
    theta: np.ndarray
    sample_time: float
    axis: str = "rotary"
    source: str = "data"
    theta_source: str = "measured"
    notes: list = field(default_factory=list)

    @property
    def n(self) -> int:
        return self.t.size

    @property
    def units(self) -> dict:
        return AXIS_UNITS[self.axis]


#: units of a torque-input run's quantities, by axis (rotary: [N m], [rad]; linear: [N], [m])
AXIS_UNITS = {
    "rotary": {"tau": "N m", "J": "kg m^2", "B": "N m s/rad", "Tc": "N m", "dTc": "N m", "dB": "N m s/rad",
               "T_load": "N m", "dT_break": "N m", "T_sin": "N m", "T_cos": "N m", "ripple_n": "1/rev",
               "t_delay": "s", "theta": "rad"},
    "linear": {"tau": "N", "M": "kg", "B": "N s/m", "Tc": "N", "dTc": "N", "dB": "N s/m", "T_load": "N",
               "dT_break": "N", "t_delay": "s", "theta": "m"},
}


def is_torque_input(data) -> bool:
    """Whether a measurement (path, DataFrame, :class:`Data`, :class:`TorqueData` or any object saying
    so) is driven by torque/force: a ``torque`` or ``force`` column, ``input = 'torque'``."""
    if isinstance(data, TorqueData):
        return True
    if isinstance(data, pd.DataFrame):
        return data.attrs.get("input") == "torque" or "torque" in data.columns or "force" in data.columns
    if isinstance(data, (str, os.PathLike)):
        from labkit.measurement.files import load_measurement

        return load_measurement(data).attrs["input"] == "torque"
    if getattr(data, "input", None) == "torque":
        return True
    if hasattr(data, "u") and hasattr(data, "omega"):
        return False
    if hasattr(data, "tau"):
        return True
    return getattr(data, "torque", None) is not None


def as_torque_data(data) -> TorqueData:
    """A :class:`TorqueData` from a path, a measurement DataFrame (input ``torque``) or itself."""
    if isinstance(data, TorqueData):
        return data
    from labkit.measurement.files import check_measurement, load_measurement

    df = data if isinstance(data, pd.DataFrame) else load_measurement(data)
    if "speed_sensor" not in df.attrs:
        df = check_measurement(df)
    src = str(df.attrs.get("source", "data"))
    if df.attrs.get("input") != "torque":
        raise DataFileError(f"{src}: the inverse-dynamics fit needs a torque- or force-input run (column "
                            "'torque' [N m] or, with '# axis: linear', 'force' [N]); this run's input is 'u' [V]: "
                            "use labkit.fitting.output_error.fit_model.")
    _refuse_fixed(df.attrs, src)
    t = df["t"].to_numpy(dtype=float)
    return TorqueData(t=t, tau=df["torque"].to_numpy(dtype=float), theta=df["theta"].to_numpy(dtype=float),
                      sample_time=float(df.attrs.get("sample_time", np.median(np.diff(t)))),
                      axis=str(df.attrs.get("axis", "rotary")), source=src,
                      theta_source=str(df.attrs.get("theta_source", "measured")))


def _refuse_fixed(attrs: dict, source: str) -> None:
    """A torque-input run cannot hold declared values (``# fixed:``): its inverse-dynamics fit takes every
    mechanical parameter from one linear torque balance. Say so rather than ignore the line."""
    from labkit.measurement.motorfile import declared_motor, fixed_keys

    _, _, declared = declared_motor(dict(attrs), source=source)
    held = fixed_keys(attrs, declared, source)
    if held:
        raise DataFileError(f"{source}: '# fixed: {', '.join(held)}' holds declared values in the fits of a "
                            "voltage-input run, but this run's input is a torque: its inverse-dynamics fit "
                            "(labkit.fitting.torque_input) solves J, B and Tc from the torque balance together; "
                            "remove the '# fixed:' line.")
