"""Fitting the motor model to a measurement: output error (grey box) and inverse dynamics.

Two methods, as used for drives and industrial robots:

* :func:`fit_inverse_dynamics` -- linear least squares on the torque balance of
  Eqs. (2)-(5), ``T_d = J domega/dt + B omega + T_c sgn(omega)``, with the
  acceleration from a zero-phase differentiator. Fast, needs no start, but
  sensitive to noise in the acceleration; used as the starting point.
* :func:`fit_model` -- output-error (simulation-error) fit: the model is
  *simulated* from the input alone, its outputs go through the same sensor path
  as the data's speed (:mod:`labkit.identification.sensors`: counts per sample,
  a derived speed, or a measured one), and that speed is compared with the
  file's (as MATLAB ``compare``), minimised with
  :func:`scipy.optimize.least_squares` from several starts (the inverse-dynamics
  estimate, the declared motor ``data.motor``, and the estimate with its inertia
  doubled; all searched, the best by one simulation first). Standard errors come
  from the Jacobian at the optimum, ``cov = (J^T J / s^2)^-1``, with the data's
  information divided by ``N / N_eff`` for correlated residuals.
* :func:`fit_with_effect` -- the same with one more effect: a coarse grid over
  the effect's realistic range on this motor (``Effect.start_range``: ``Param.typical``
  scaled by :func:`motor_scales`), one simulation per point, picks the start;
  everything is then refitted.

How the search is set up
------------------------
The base parameters are searched in the coordinates the speed data see:
``ln alpha = ln(Ks / (Ra J))``, ``ln beta = ln((Ks^2/Ra + B) / J)``,
``ln gamma = ln(Tc / J)`` and ``Ks = (beta/alpha) sigmoid(z)`` (so ``B >= 0``
always holds without a bound the search could stick on); the weakly determined
direction is then one coordinate, ``z``. Models run on a fixed internal step
(:func:`fit_dt` of the finer of the sample time and the input's own step: 1 ms,
2 ms from 20 ms samples; 1 ms whenever encoder counts are reproduced).

The generic fitter knows no effect. Effects that need more than the speed
residual say so through hooks on their class (:class:`labkit.motor.effects.Effect`):
``fit_stages`` and ``fit_residual`` (``encoder_quantization`` is fitted on the
counts, in two stages, each a separate least-squares problem), ``fixed_from_data``
(its resolution, the one the data show), ``fit_starts`` (``position_ripple``'s
amplitudes regressed on the unexplained torque against the angle), ``start_range``
and ``uses_angle`` (the ripple's simulated angle is reset to the measured, or
integrated, one every 0.5 s, :class:`Simulator`).

What the data can tell (identifiability)
----------------------------------------
Without a current measurement, and with ``L_a / R_a`` (0.5 ms) far below the
sample time, speed data fix only three combinations of the four base
parameters: the gain ``K_s / (K_s^2 + B R_a)``, the time constant
``J R_a / (K_s^2 + B R_a)`` and the friction voltage ``T_c R_a / K_s``. Scaling
``K_s, J, T_c`` together (with a matching ``B``) gives the same speed. So ``R_a``
and ``L_a`` are fixed from the declared motor (the file's ``# Ra:``, ``# La:`` lines or
``--motor FILE.json``, :mod:`labkit.identification.motorfile`; the EMG30 datasheet when
nothing is declared, and ``FitResult.motor_source`` says which) and ``K_s`` is held near
the declared ``Ks`` (else the start model's) by a weak prior (+/- 10 %,
:data:`KS_PRIOR_REL`), which decides only the direction the data cannot; ``B`` is poorly determined because the electrical
damping ``K_s^2 / R_a`` (~0.037 N m s/rad) dwarfs it (~0.001), and its standard
error says so. With a measured current ``i`` the torque ``K_s i`` is known: ``K_s``
is identified without the prior and ``R_a`` is fitted too (``L_a`` stays fixed).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from scipy.optimize import least_squares

from labkit.motor import kernel
from labkit.motor.effects import REGISTRY
from labkit.errors import DataFileError, ParameterError
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30, UNITS, MotorParams
from labkit.identification.residuals import effective_samples, fit_percent, rmse, smooth_derivative
from labkit.identification.sensors import independent_stride, sense_like

#: Bounds of the base parameters during fits (physically possible, wide).
BASE_BOUNDS = {"Ks": (0.05, 5.0), "J": (1e-6, 1.0), "B": (0.0, 0.1), "Tc": (0.0, 1.0), "Ra": (0.3, 100.0)}
#: Typical magnitudes, used to scale the search variables.
BASE_SCALE = {"Ks": 0.5, "J": 5e-3, "B": 1e-3, "Tc": 0.04, "Ra": 7.0}
#: Relative standard deviation of the datasheet prior on Ks when no current is measured.
KS_PRIOR_REL = 0.10
#: Internal integration step of the fits [s] (at most; see :func:`fit_dt`).
FIT_DT = 1e-3


def fit_dt(sample_time: float) -> float:
    """Internal step for fitting data sampled every ``sample_time`` [s]: 1 ms, or 2 ms from 20 ms samples.

    The kernel is exact for the linear part at any step; the step only limits how
    finely stick/slip instants and the current limit are resolved, which 10 steps
    per sample do well enough, at half the cost for slowly sampled runs.
    """
    return 2e-3 if sample_time >= 0.02 - 1e-9 else FIT_DT


# ----------------------------------------------------------------------------- data

@dataclass
class Data:
    """A measurement as arrays (SI units), ready for fitting.

    Besides the samples it carries what the fit needs to compare like with like:
    ``speed_sensor`` (``"measured"``, ``"counts per sample"`` or ``"derived"``, see
    :mod:`labkit.identification.sensors`), how ``theta`` and ``counts_per_rev`` were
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
    notes: list = field(default_factory=list)
    input_t: np.ndarray | None = None
    input_u: np.ndarray | None = None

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
        from labkit.identification.measurement import check_measurement
        from labkit.identification.motorfile import declared_motor

        if "omega_source" not in df.attrs or "input" not in df.attrs or "speed_sensor" not in df.attrs:
            df = check_measurement(df)
        if df.attrs.get("input") != "u":
            raise DataFileError(
                f"{df.attrs.get('source', 'data')}: the fit simulates a voltage-driven motor, but this run's input "
                "is 'torque' (current-controlled drive). Use labkit.identification.idim.fit_torque_model, which "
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
        data = cls(t=col("t"), u=col("u"), omega=col("omega"), theta=col("theta"), counts=counts,
                   i=col("i"), sample_time=float(df.attrs.get("sample_time", np.median(np.diff(col("t"))))),
                   counts_per_rev=cpr, v_supply=v_supply, source=str(df.attrs.get("source", "data")),
                   speed_sensor=str(df.attrs.get("speed_sensor", "measured")),
                   theta_source=str(df.attrs.get("theta_source", "measured")),
                   counts_per_rev_source=str(df.attrs.get("counts_per_rev_source", "declared")),
                   effective_counts_per_rev=df.attrs.get("effective_counts_per_rev"),
                   motor=motor, motor_source=motor_source, motor_keys=motor_keys)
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
    from labkit.identification.measurement import load_measurement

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
    from labkit.identification import sensors
    from labkit.identification.sensors import derive_speed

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
               motor_source=data.motor_source, motor_keys=data.motor_keys, notes=list(data.notes) + [note],
               input_t=data.input_t, input_u=data.input_u)
    if progress is not None:
        progress(1, 1, note)
    return out


# ----------------------------------------------------------------------------- simulator

class Simulator:
    """Repeated simulations of one measurement's input (for fitting loops).

    The same computation as :func:`labkit.motor.sim.simulate_arrays` with ``t`` = the
    sample times, with the zero-order-hold grid prepared once. Models whose
    effects depend on the shaft angle (``uses_angle``) are re-anchored to the
    measured angle every ``anchor_s`` seconds: the angle the encoder reports
    (to 1/360 turn) feeds the angle-dependent torque, while speed and current
    are never reset (still a pure simulation of the dynamics).
    """

    def __init__(self, data: Data, dt: float | None = None, anchor_s: float = 0.5) -> None:
        self.data = data
        self.fixed_dt = dt
        self.anchor_s = anchor_s
        self.evaluations = 0
        self.theta0 = float(data.theta[0]) if data.theta is not None else 0.0
        self._grids: dict[float, tuple] = {}
        # the internal step also resolves the input: a decimated run keeps its full-rate command
        self.base_ts = min(data.sample_time, float(np.median(np.diff(data.input_t))))
        self._use(dt if dt is not None else fit_dt(self.base_ts))

    def dt_for(self, model: MotorModel) -> float:
        """Internal step for ``model``: :func:`fit_dt`, but 1 ms when the model reproduces encoder
        counts (the counter must tick within the same sample as the real one)."""
        if self.fixed_dt is not None:
            return self.fixed_dt
        if any(e.fit_stages for e in model.effects):
            return min(FIT_DT, fit_dt(self.base_ts))
        return fit_dt(self.base_ts)

    def _use(self, dt: float) -> None:
        if dt not in self._grids:
            t = self.data.t
            t0 = t[0]
            n = max(1, math.ceil((t[-1] - t0) / dt - 1e-9))
            tau = t0 + dt * np.arange(n)
            t_in, u_in = self.data.input_t, self.data.input_u
            idx = np.searchsorted(t_in, tau + 1e-9 * dt, side="right") - 1
            v_cmd = np.ascontiguousarray(u_in[np.clip(idx, 0, t_in.size - 1)])
            pos = (t - t0) / dt
            k = np.clip(np.floor(pos + 1e-9).astype(np.int64), 0, n)
            frac = np.clip(pos - k, 0.0, 1.0)
            grid = tuple(np.empty(m) for m in (n, n + 1, n + 1, n + 1))
            self._grids[dt] = (v_cmd, k, frac, np.minimum(k + 1, n), n, grid)
        self.dt = dt
        self.v_cmd, self.k, self.frac, self.k1, self.n, self.grid = self._grids[dt]

    def _at(self, g: np.ndarray) -> np.ndarray:
        return g[self.k] + self.frac * (g[self.k1] - g[self.k])

    def run(self, model: MotorModel, before_sense=None) -> dict:
        """Simulate ``model`` on the measurement's input; outputs at the sample times.

        ``before_sense(out)``, if given, sees the outputs before the effects' sensor stages.
        """
        self.evaluations += 1
        self._use(self.dt_for(model))
        coef = model.coefficients().to_array(self.dt)
        state = np.zeros(kernel.N_STATE)
        state[kernel.S_THETA] = self.theta0
        state[kernel.S_STUCK] = 1.0
        buf = kernel.delay_buffer(coef)
        gv, gi, gw, gth = self.grid
        gi[0], gw[0], gth[0] = 0.0, 0.0, self.theta0
        anchored = self.data.theta is not None and any(getattr(e, "uses_angle", False) for e in model.effects)
        if not anchored:
            kernel.run(coef, state, buf, self.v_cmd, self.dt, gv, gi[1:], gw[1:], gth[1:])
        else:
            step = max(1, int(round(self.anchor_s / self.data.sample_time)))
            starts = self.k[::step]
            theta_meas = self.data.theta[::step]
            for j, a in enumerate(starts):
                b = starts[j + 1] if j + 1 < starts.size else self.n
                if b <= a:
                    continue
                state[kernel.S_THETA] = theta_meas[j]
                kernel.run(coef, state, buf, self.v_cmd[a:b], self.dt, gv[a:b], gi[a + 1:b + 1],
                           gw[a + 1:b + 1], gth[a + 1:b + 1])
            # the output angle is the simulated one (speed integrated), not the anchored one
            gth[1:] = self.theta0 + np.cumsum(0.5 * (gw[1:] + gw[:-1]) * self.dt)
        cpr = model.params.counts_per_rev
        out = {"t": self.data.t, "u": self.data.u, "omega": self._at(gw), "theta": self._at(gth),
               "i": self._at(gi), "v": gv[np.minimum(self.k, self.n - 1)]}
        out["counts"] = np.floor(out["theta"] * (cpr / (2 * math.pi)) + 1e-9).astype(np.int64)
        if before_sense is not None:
            before_sense(out)
        for e in model.effects:
            e.sense(out, counts_per_rev=cpr, dt=self.data.sample_time)
        # the same sensor path as the data's speed (labkit.identification.sensors)
        sense_like(self.data, out, counts_effect=any(e.fit_stages for e in model.effects))
        return out


# ----------------------------------------------------------------------------- parameter vector

@dataclass
class FreeParam:
    name: str                 # flat name: "Ks" or the effect's parameter name
    owner: int                # -1: base params; else index into model.effects
    unit: str
    lo: float
    hi: float
    scale: float
    kind: str = "lin"         # search variable: "lin" v/scale, "log" ln(v/scale), or a base-block kind


#: The full base block is searched in coordinates the speed data see directly (see the module
#: docstring): ``alpha = Ks/(Ra J)`` [rad/s^2 per V], ``beta = (Ks^2/Ra + B)/J`` [1/s] (inverse
#: mechanical time constant) and ``gamma = Tc/J`` [rad/s^2], all on a log scale, plus
#: ``Ks = (beta/alpha) sigmoid(z)``, which keeps ``B = (Ks/Ra)(beta/alpha - Ks) >= 0`` and is the one
#: direction speed data alone do not determine (the Ks prior decides it). ``Ra`` (when the current
#: is measured) is searched as ln(Ra / 7 ohm).
_BLOCK = ("Ks", "J", "B", "Tc")
_BLOCK_KINDS = {"Ks": "z", "J": "alpha", "B": "beta", "Tc": "gamma"}
_SIGMA_MAX = 1.0 - 1e-4


def _free_params(model: MotorModel, base_free: tuple[str, ...], fit_effects: bool | tuple[str, ...]) -> list[FreeParam]:
    free = []
    block = all(name in base_free for name in _BLOCK)
    for name in base_free:
        lo, hi = BASE_BOUNDS[name]
        if block and name in _BLOCK:
            kind = _BLOCK_KINDS[name]
        elif name == "Ra" or name in ("Ks", "J"):
            kind = "log"
        else:
            kind = "lin"
        free.append(FreeParam(name, -1, UNITS[name], lo, hi, BASE_SCALE[name], kind))
    for j, e in enumerate(model.effects):
        if fit_effects is False or (isinstance(fit_effects, tuple) and e.name not in fit_effects):
            continue
        skip = set(getattr(e, "fixed", ())) | set(getattr(e, "choices", {}))
        for p in e.parameters:
            if p.name in skip:
                continue
            lo, hi = p.bounds
            scale = max(abs(p.typical[0]), abs(p.typical[1]), abs(p.default), 1e-6)
            free.append(FreeParam(p.name, j, p.unit, lo, hi, scale))
    return free


#: search-variable bounds of the base block (wide: time constants 1 ms - 100 s, ...)
_KIND_BOUNDS = {"alpha": (math.log(1e-2), math.log(1e5)), "beta": (math.log(1e-2), math.log(1e3)),
                "gamma": (math.log(1e-4), math.log(1e4)), "z": (-8.0, 9.2)}


def _x_bounds(free: list[FreeParam], model: MotorModel) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for f in free:
        if f.kind in _KIND_BOUNDS:
            a, b = _KIND_BOUNDS[f.kind]
        elif f.kind == "log":
            a, b = math.log(f.lo / f.scale), math.log(f.hi / f.scale)
        else:
            a, b = f.lo / f.scale, f.hi / f.scale
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def _vector(model: MotorModel, free: list[FreeParam]) -> np.ndarray:
    p = model.params
    ks, ra = p.Ks, p.Ra
    J = max(p.J, 1e-9)
    c = ks * ks / ra + p.B
    block = {"alpha": math.log(ks / (ra * J)), "beta": math.log(c / J), "gamma": math.log(max(p.Tc, 1e-7) / J)}
    sig = min(max(ks * ks / (ra * c), 1e-4), _SIGMA_MAX)
    block["z"] = math.log(sig / (1.0 - sig))
    vals = []
    for f in free:
        if f.kind in block:
            vals.append(block[f.kind])
            continue
        v = getattr(p, f.name) if f.owner < 0 else model.effects[f.owner].values[f.name]
        v = min(max(v, f.lo), f.hi)
        vals.append(math.log(v / f.scale) if f.kind == "log" else v / f.scale)
    return np.array(vals, dtype=float)


def _values(model: MotorModel, free: list[FreeParam], x: np.ndarray) -> tuple[dict, dict]:
    base: dict = {}
    eff: dict = {}
    block: dict = {}
    for f, xi in zip(free, x):
        if f.kind in _KIND_BOUNDS:
            block[f.kind] = float(xi)
        elif f.kind == "log":
            base[f.name] = float(min(max(math.exp(xi) * f.scale, f.lo), f.hi))
        elif f.owner < 0:
            base[f.name] = float(min(max(xi * f.scale, f.lo), f.hi))
        else:
            eff.setdefault(f.owner, {})[f.name] = float(min(max(xi * f.scale, f.lo), f.hi))
    if block:
        ra = base.get("Ra", model.params.Ra)
        alpha, beta, gamma = math.exp(block["alpha"]), math.exp(block["beta"]), math.exp(block["gamma"])
        sig = 1.0 / (1.0 + math.exp(-block["z"]))
        ks = (beta / alpha) * sig
        J = ks / (ra * alpha)
        base["Ks"] = ks
        base["J"] = J
        base["B"] = max(0.0, (ks / ra) * (beta / alpha - ks))
        base["Tc"] = gamma * J
    return base, eff


def _build(model: MotorModel, free: list[FreeParam], x: np.ndarray) -> MotorModel:
    base, eff = _values(model, free, x)
    params = model.params.replace(**base) if base else model.params
    effects = tuple(e.replace(**eff[j]) if j in eff else e for j, e in enumerate(model.effects))
    return MotorModel(params, effects)


def _flat(model: MotorModel, free: list[FreeParam], x: np.ndarray) -> np.ndarray:
    base, eff = _values(model, free, x)
    return np.array([base[f.name] if f.owner < 0 else eff[f.owner][f.name] for f in free])


# ----------------------------------------------------------------------------- results

@dataclass
class FitResult:
    """A fitted model and how well it explains the measurement.

    ``rmse`` [rad/s] and ``fit_percent`` compare the simulated speed with the
    measured one, in the quantity the speed sensor reports (see
    :class:`labkit.motor.effects.EncoderQuantization` for the encoder case).
    """

    model: MotorModel
    params: dict[str, float]
    stderr: dict[str, float]
    units: dict[str, str]
    rmse: float
    fit_percent: float
    sse: float
    n: int
    k: int
    n_eff: float
    residuals: np.ndarray
    prediction: dict
    method: str = "output error"
    notes: list[str] = field(default_factory=list)
    nfev: int = 0
    seconds: float = 0.0
    #: where the motor parameters come from (declared in the file, a JSON motor, or the EMG30 default)
    motor_source: str = ""
    #: what the speed was compared as (labkit.identification.sensors)
    speed_sensor: str = "measured"
    #: centre of the Ks prior [V s/rad] (None: no prior, the current was measured)
    ks_prior: float | None = None
    #: parameters held at their value, not fitted (a load's equivalent friction has ``dB = 0``)
    held: tuple = ()

    @property
    def effects(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.model.effects)

    def table(self) -> pd.DataFrame:
        """Parameters with standard errors and units."""
        return pd.DataFrame({"value": self.params, "stderr": self.stderr, "unit": self.units})

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return (f"FitResult(effects={list(self.effects)}, rmse={self.rmse:.4g} rad/s, "
                f"fit={self.fit_percent:.1f} %, {ps})")


def evaluate(data, model: MotorModel, *, sim: Simulator | None = None) -> dict:
    """Simulate ``model`` on the measurement and return ``rmse``, ``fit_percent``, residuals, prediction."""
    data = as_data(data)
    sim = sim or Simulator(data)
    out = sim.run(model)
    e = data.omega - out["omega"]
    return {"rmse": rmse(data.omega, out["omega"]), "fit_percent": fit_percent(data.omega, out["omega"]),
            "residuals": e, "prediction": out, "sse": float(np.dot(e, e))}


class _Problem:
    """Residual function of one output-error fit (one stage of it).

    ``stage`` None compares the speed (and the current, when measured); otherwise the residual
    rows come from the effect that declares that fit stage (:attr:`Effect.fit_stages`).
    ``ks_prior`` [V s/rad] adds the prior row ``(Ks - ks_prior) / (KS_PRIOR_REL ks_prior)``.
    """

    def __init__(self, data: Data, sim: Simulator, model: MotorModel, free: list[FreeParam],
                 ks_prior: float | None, stage: str | None = None) -> None:
        self.data, self.sim, self.model, self.free = data, sim, model, free
        self.sigma = data.noise_std()
        self.use_current = data.i is not None
        if self.use_current:
            self.sigma_i = data.current_noise_std()
        self.ks_prior = ks_prior
        self.ks_index = next((j for j, f in enumerate(free) if f.name == "Ks"), None)
        self.stage = stage
        self.stage_index = (next(j for j, e in enumerate(model.effects) if e.fit_stages)
                            if stage is not None else None)

    def _keep(self, out: dict) -> None:
        # the simulated angle and speed before the sensor stage replaces the speed
        self._pre = {"theta": out["theta"].copy(), "omega": out["omega"].copy()}

    def __call__(self, x: np.ndarray) -> np.ndarray:
        # _build cannot fail inside the bounds of _x_bounds: every value is clipped to its Param bounds
        m = _build(self.model, self.free, x)
        if self.stage is not None:
            out = self.sim.run(m, before_sense=self._keep)
            parts = [m.effects[self.stage_index].fit_residual(self.stage, self._pre, self.data)]
        else:
            out = self.sim.run(m)
            parts = [(out["omega"] - self.data.omega) / self.sigma]
        if self.use_current:
            parts.append((out["i"] - self.data.i) / self.sigma_i)
        if self.ks_prior is not None and self.ks_index is not None:
            parts.append(np.array([(m.params.Ks - self.ks_prior) / (KS_PRIOR_REL * self.ks_prior)]))
        r = np.concatenate(parts)
        if not np.all(np.isfinite(r)):
            raise ParameterError(f"the simulation of {m!r} on {self.data.source} gave non-finite outputs; "
                                 "the starting values are far from physical: check the declared motor.")
        return r


#: least-squares options of a speed fit. ftol 1e-5: the cost is known to 1e-5 relative, far finer
#: than any decision taken on it (a dBIC of N ln(SSE ratio) moves by N 1e-5 ~ 0.03).
_SPEED_STAGE = ((None, dict(diff_step=1e-3, ftol=1e-5, xtol=1e-5, gtol=1e-8, max_nfev=None)),)


def _stages(model: MotorModel) -> tuple:
    """The fit stages of ``model``: those of its effect that declares some, else the speed fit."""
    return next((e.fit_stages for e in model.effects if e.fit_stages), _SPEED_STAGE)


def _solve(data: Data, sim: Simulator, model: MotorModel, free: list[FreeParam], ks_prior: float | None,
           x0: np.ndarray, max_nfev: int) -> tuple[_Problem, np.ndarray, object]:
    """Run every fit stage of ``model`` in turn (each a fresh :class:`_Problem`, from the last stage's x)."""
    lo, hi = _x_bounds(free, model)
    x = np.clip(x0, lo + 1e-12 * np.maximum(1, np.abs(lo)), hi - 1e-12 * np.maximum(1, np.abs(hi)))
    nfev = 0
    problem = res = None
    for stage, options in _stages(model):
        problem = _Problem(data, sim, model, free, ks_prior, stage)
        opts = dict(options)
        budget = opts.pop("max_nfev")
        res = least_squares(problem, x, bounds=(lo, hi), method="trf", x_scale=1.0,
                            max_nfev=max_nfev if budget is None else min(max_nfev, budget), **opts)
        nfev += int(res.nfev)
        x = res.x
    res.nfev = nfev
    return problem, x, res


def _finish(data: Data, sim: Simulator, problem: _Problem, x: np.ndarray, res, method: str,
            nfev: int, seconds: float) -> FitResult:
    model = _build(problem.model, problem.free, x)
    out = sim.run(model)
    e = data.omega - out["omega"]
    n = data.n
    k = len(problem.free)
    stride = independent_stride(data)
    n_eff = effective_samples(e[::stride]) if stride > 1 else effective_samples(e)
    # covariance from the Jacobian of the normalised residuals: the data rows carry the information
    # J_d^T J_d / (s^2 N/N_eff) (s^2 their mean square, N/N_eff for correlated residuals), the Ks
    # prior row (last, when present) its fixed 1/sigma_prior^2
    Jm = np.asarray(res.jac)
    fun = np.asarray(res.fun)
    n_prior = 1 if (problem.ks_prior is not None and problem.ks_index is not None) else 0
    Jd, rd = (Jm[:-n_prior], fun[:-n_prior]) if n_prior else (Jm, fun)
    s2 = float(np.dot(rd, rd)) / max(1, rd.size - k)
    info = Jd.T @ Jd / (s2 * max(1.0, n / n_eff))
    if n_prior:
        info = info + np.outer(Jm[-1], Jm[-1])
    values = _flat(problem.model, problem.free, x)
    try:
        cov_x = np.linalg.pinv(info)
        # delta method: cov of the physical values = G cov_x G^T, G = d(values)/dx
        G = np.empty((k, k))
        for j in range(k):
            hx = 1e-6 * max(1.0, abs(x[j]))
            xp = x.copy()
            xp[j] += hx
            G[:, j] = (_flat(problem.model, problem.free, xp) - values) / hx
        cov = G @ cov_x @ G.T
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(k, np.nan)
    params, stderr, units = {}, {}, {}
    for f, v, si in zip(problem.free, values, se):
        params[f.name] = float(v)
        stderr[f.name] = float(si)
        units[f.name] = f.unit
    for e_ in model.effects:
        for p in e_.parameters:
            if p.name not in params:
                params[p.name] = float(e_.values[p.name])
                stderr[p.name] = 0.0
                units[p.name] = p.unit
    notes = [f"motor: {data.motor_source}", f"speed compared as {_sensor_words(data)}"] + list(data.notes)
    if data.coarser_encoder:
        notes.append(data.coarser_encoder)
    if data.i is None:
        ks = problem.ks_prior
        prior = f"held near {ks:.4g} V s/rad by a +/-10 % prior" if ks is not None else "not held by a prior"
        notes.append(f"Ra = {model.params.Ra:.4g} ohm, La = {model.params.La:.4g} H fixed ({data.motor_source}); "
                     f"Ks {prior} (speed data fix only K/(Ks^2+B Ra), J Ra/(Ks^2+B Ra) and Tc Ra/Ks).")
    else:
        notes.append("current measured: Ks and Ra identified from the torque and voltage balance; La fixed.")
    if "B" in stderr and params.get("B", 0) > 0 and stderr["B"] > 0.5 * params["B"]:
        notes.append(f"B is poorly determined ({params['B']:.3g} +/- {stderr['B']:.2g} N m s/rad): the electrical "
                     "damping Ks^2/Ra dominates it.")
    return FitResult(model=model, params=params, stderr=stderr, units=units, rmse=rmse(data.omega, out["omega"]),
                     fit_percent=fit_percent(data.omega, out["omega"]), sse=float(np.dot(e, e)), n=n, k=k,
                     n_eff=n_eff, residuals=e, prediction=out, method=method, notes=notes, nfev=nfev,
                     seconds=seconds, motor_source=data.motor_source, speed_sensor=data.speed_sensor,
                     ks_prior=problem.ks_prior)


def _sensor_words(data: Data) -> str:
    if data.speed_sensor == "counts per sample":
        return (f"counts per sample ({data.counts_per_rev} counts/rev, {data.counts_per_rev_source}): the model's "
                "speed is its angle's change per sample")
    if data.speed_sensor == "derived":
        return "derived from the angle: the model's angle goes through the same Savitzky-Golay differentiator"
    return "measured (the model's speed as it is)"


def fit_model(data, model: MotorModel | None = None, *, base_free: tuple[str, ...] | None = None,
              fit_effects: bool | tuple[str, ...] = True, starts: list[MotorModel] | None = None,
              max_nfev: int = 30, sim: Simulator | None = None, ks_prior: float | None = None,
              progress=None) -> FitResult:
    """Output-error fit of the model's free parameters to a measurement.

    Parameters
    ----------
    data : Data, DataFrame or path
        The measurement (voltage input).
    model : MotorModel, optional
        Structure (effects) and, unless ``starts`` is given, the starting values.
        Default: the base model of the paper on the data's declared motor
        (``data.motor``: the file's ``# Ra:``, ``# La:``, ... lines or a JSON motor, else
        the EMG30), started from the inverse-dynamics fit.
    base_free : tuple of str
        Base parameters to fit; default ``Ks, J, B, Tc`` (+ ``Ra`` when the current
        is measured).
    fit_effects : bool or tuple of names
        Fit the effects' parameters (all, none, or those of the named effects).
        Parameters an effect lists as ``fixed`` or ``choices`` are never fitted.
    starts : list of MotorModel, optional
        Starting points (same structure), all searched (best by one simulation first;
        the search stops early once the fit explains 90 % of the speed). Default
        without ``model``: the inverse-dynamics estimate, the declared motor, and the
        estimate with its inertia doubled; with ``model``: ``model`` alone.
    max_nfev : int
        Iteration budget per start (each iteration costs ``1 + k`` simulations).
    ks_prior : float, optional
        Centre of the +/-10 % prior on ``Ks`` [V s/rad] when no current is measured.
        Default: the declared motor's ``Ks`` when the data declare one, else the
        (first) start model's ``Ks``.
    progress : callable(done, total, label), optional
        Called after each start is searched.

    Returns
    -------
    FitResult
    """
    t_start = time.perf_counter()
    data = as_data(data, progress=progress)
    sim = sim or Simulator(data)
    if base_free is None:
        base_free = ("Ks", "J", "B", "Tc") + (("Ra",) if data.i is not None else ())
    if model is None:
        idf = fit_inverse_dynamics(data)
        model = MotorModel(idf.params_model)
        if starts is None:
            # multi-start: the inverse-dynamics estimate, the declared motor, and the estimate with the
            # inertia (the least certain from noisy accelerations) doubled
            p = idf.params_model
            starts = [model, MotorModel(data.motor), MotorModel(p.replace(J=p.J * 2))]
    if starts is None:
        starts = [model]
    free = _free_params(model, base_free, fit_effects)
    if data.i is not None:
        ks_prior = None
    elif ks_prior is None:
        ks_prior = data.motor.Ks if _declares(data, "Ks") else starts[0].params.Ks
    # rank the starts by their cost (one simulation each) and search them all, best first, stopping
    # once a fit explains 90 % of the speed
    if len(starts) > 1:
        first = _Problem(data, sim, model, free, ks_prior, _stages(model)[0][0])
        order = list(np.argsort([float(np.sum(first(_vector(s, free)) ** 2)) for s in starts]))
    else:
        order = [0]
    best = None
    nfev = 0
    for rank, j in enumerate(order):
        if best is not None and fit_percent(data.omega, data.omega - best[3]) > 90.0:
            break
        s = starts[j]
        problem, x, res = _solve(data, sim, s, free, ks_prior, _vector(s, free), max_nfev)
        nfev += int(res.nfev)
        if best is None or float(res.cost) < best[0]:
            out = sim.run(_build(s, free, x))
            best = (float(res.cost), problem, x, data.omega - out["omega"], res)
        if progress is not None:
            progress(rank + 1, len(order), "fit starts")
    _, problem, x, _, res = best
    return _finish(data, sim, problem, x, res, "output error", nfev, time.perf_counter() - t_start)


def _declares(data: Data, key: str) -> bool:
    """Whether the data declare motor parameter ``key`` (in the file or a JSON motor)."""
    return key in data.motor_keys


# ----------------------------------------------------------------------------- inverse dynamics

@dataclass
class InverseDynamicsResult:
    """Linear least-squares fit of the torque balance ``T_d = J a + B omega + Tc sgn(omega)``."""

    params: dict[str, float]
    stderr: dict[str, float]
    rmse_torque: float          # [N m]
    n_used: int
    params_model: MotorParams
    notes: list[str]


def fit_inverse_dynamics(data, *, Ra: float | None = None, Ks: float | None = None,
                         window_s: float = 0.06, min_speed: float | None = None) -> InverseDynamicsResult:
    """Inverse-dynamics fit (linear least squares), the second method and the fits' starting point.

    The torque balance of Eqs. (2)-(5) at every sample where the shaft turns::

        T_d(k) = J a(k) + B omega(k) + T_c sgn(omega(k))

    is regressed on ``[a, omega, sgn(omega)]``. Both sides are passed through the
    same zero-phase Savitzky-Golay filter (``window_s``, default 60 ms), whose
    derivative gives the acceleration ``a``; filtering both sides alike keeps the
    balance linear. The driving torque is ``T_d = K_s i`` when the current is
    measured (then ``K_s`` and ``R_a`` come first from the voltage balance
    ``u = R_a i + K_s omega``, Eqs. 1 and 4, with ``L_a di/dt`` neglected: ``L_a / R_a``
    is far below the sample time); otherwise ``T_d = K_s (u - K_s omega) / R_a``
    with ``K_s`` and ``R_a`` from the datasheet (Eqs. 1, 3, 4 with ``L_a`` neglected).
    The command is held between samples, so the voltage that produced the current
    sampled at ``t_k`` is ``u[k-1]``.

    Windows in which ``|omega|`` drops below ``min_speed`` (default 5 % of the
    largest speed) are left out: where the shaft sticks, the friction is not
    ``T_c sgn(omega)`` but whatever holds it.
    """
    from scipy.ndimage import minimum_filter1d

    d = as_data(data) if not isinstance(data, Data) else data
    w = d.omega
    dt = float(np.median(np.diff(d.t)))
    win = max(5, int(round(window_s / dt)) | 1)
    a = smooth_derivative(d.t, w, window_s)
    wf = _smooth(d.t, w, window_s)
    if min_speed is None:
        min_speed = 0.05 * float(np.max(np.abs(wf)))
    moving = minimum_filter1d(np.abs(w), win) > min_speed
    moving[: win // 2] = moving[-(win // 2):] = False
    notes = []
    ks0 = d.motor.Ks if Ks is None else Ks
    ra0 = d.motor.Ra if Ra is None else Ra
    u_prev = np.concatenate([[d.u[0]], d.u[:-1]])
    if d.i is not None:
        X = np.column_stack([d.i, w])
        coef, *_ = np.linalg.lstsq(X, u_prev, rcond=None)
        ra0, ks0 = float(coef[0]), float(coef[1])
        notes.append(f"voltage balance u = Ra i + Ks omega: Ra = {ra0:.3g} ohm, Ks = {ks0:.3g} V s/rad")
        torque = _smooth(d.t, ks0 * d.i, window_s)
    else:
        # current at t_k from the voltage held before it; at a command step the speed's smoothing
        # window straddles both voltages, as the smoothed torque does
        torque = _smooth(d.t, ks0 * (u_prev - ks0 * w) / ra0, window_s)
        notes.append(f"no current measured: Ks = {ks0:.3g} V s/rad and Ra = {ra0:.3g} ohm from {d.motor_source}")
    sg = _smooth(d.t, np.sign(w), window_s)
    m = moving
    if m.sum() < 10:
        raise DataFileError(f"{d.source}: the shaft hardly turns (|omega| > {min_speed:.3g} rad/s in only "
                            f"{int(m.sum())} samples); record a run with larger voltages.")
    X = np.column_stack([a[m], wf[m], sg[m]])
    y = torque[m]
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    dof = max(1, m.sum() - 3)
    s2 = float(res @ res) / dof
    cov = np.linalg.pinv(X.T @ X) * s2
    se = np.sqrt(np.diag(cov))
    names = ("J", "B", "Tc")
    params = {"Ks": ks0, "Ra": ra0, **{n: float(c) for n, c in zip(names, coef)}}
    stderr = {"Ks": float("nan"), "Ra": float("nan"), **{n: float(s) for n, s in zip(names, se)}}
    safe = {
        "Ks": min(max(ks0, 0.1), 2.0),
        "Ra": min(max(ra0, 0.5), 50.0),
        "J": min(max(params["J"], 2e-5), 0.5),
        "B": min(max(params["B"], 0.0), 0.05),
        "Tc": min(max(params["Tc"], 0.0), 0.5),
    }
    pm = d.motor.replace(**safe)
    return InverseDynamicsResult(params=params, stderr=stderr, rmse_torque=float(np.sqrt(np.mean(res ** 2))),
                                 n_used=int(m.sum()), params_model=pm, notes=notes)


def _smooth(t, y, window_s):
    from scipy.signal import savgol_filter

    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window_s / dt)) | 1)
    if w > len(y):
        return np.asarray(y, dtype=float)
    return savgol_filter(np.asarray(y, dtype=float), w, 2, mode="interp")


# ----------------------------------------------------------------------------- adding an effect

def effect_starts(name: str, base: FitResult, data: Data, sim: Simulator, n_grid: int | None = None,
                  budget: int = 9) -> list[MotorModel]:
    """Starting models for the fit of ``base.model`` + effect ``name``, best first.

    A coarse grid over each free effect parameter's realistic range
    (``Param.typical``; 4 points for one parameter, 3 x 3 for two), over each
    ``choices`` value, is evaluated with the base parameters kept at ``base``'s
    values (one simulation per point); at most ``budget`` points (a random
    subset beyond that) plus the effect's own starts from the inverse-dynamics
    residual. The best points come first.
    """
    cls = REGISTRY[name]
    fixed = cls.fixed_from_data(data)
    scales = motor_scales(base.model.params, data)
    if n_grid is None:
        free_cont = [p for p in cls.parameters if p.name not in fixed and p.name not in getattr(cls, "choices", {})
                     and p.name not in getattr(cls, "start_grid", {})]
        n_grid = 4 if len(free_cont) <= 1 else 3
    grid_axes = {}
    for p in cls.parameters:
        if p.name in fixed:
            continue
        if p.name in getattr(cls, "choices", {}):
            grid_axes[p.name] = list(cls.choices[p.name])
            continue
        if p.name in getattr(cls, "start_grid", {}):
            grid_axes[p.name] = list(cls.start_grid[p.name])
            continue
        lo, hi = cls.start_range(p, scales)
        if lo == hi:
            grid_axes[p.name] = [lo]
        elif lo < 0 < hi:
            grid_axes[p.name] = list(np.linspace(lo, hi, n_grid if n_grid % 2 else n_grid + 1))
        else:
            grid_axes[p.name] = list(np.linspace(lo, hi, n_grid))
    names = list(grid_axes)
    mesh = np.array(np.meshgrid(*[grid_axes[k] for k in names], indexing="ij")).reshape(len(names), -1).T \
        if names else np.zeros((1, 0))
    if len(mesh) > budget:
        rng = np.random.default_rng(0)
        mesh = mesh[rng.choice(len(mesh), budget, replace=False)]
    trials = [dict(zip(names, map(float, row))) for row in mesh]
    trials = cls.fit_starts(data, lambda: _torque_residual(base, data)) + trials
    stage = _stages(base.model.with_effects(cls(**fixed)))[0][0]
    scored = []
    for trial in trials:
        values = dict(fixed)
        values.update(trial)
        try:
            eff = cls(**values)
        except ParameterError:
            continue
        m = base.model.with_effects(eff)
        if stage is not None:
            # an effect fitted on its own output is started by the cost of its first fit stage
            keep = {}
            sim.run(m, before_sense=lambda o, keep=keep: keep.update(theta=o["theta"].copy(), omega=o["omega"].copy()))
            # the stage belongs to whichever effect declares it (already in the chain, or this one)
            owner = next(e for e in m.effects if e.fit_stages)
            cost = float(np.mean(owner.fit_residual(stage, keep, data) ** 2))
        else:
            out = sim.run(m)
            cost = float(np.mean((out["omega"] - data.omega) ** 2))
        scored.append((cost, m))
    scored.sort(key=lambda s: s[0])
    return [m for _, m in scored]


def motor_scales(params: MotorParams, data: Data) -> dict:
    """This motor's size relative to the EMG30's, per unit, for the effects' starting ranges.

    ``"N m"``: the stall torque ``Ks v_supply / Ra`` (fitted ``Ks``, declared ``Ra``) over the EMG30's;
    ``"V"``: supply over 12 V; ``"A"``: stall current ``v_supply / Ra`` over
    the EMG30's; ``"1/A^2"``: its inverse square; ``"N m s/rad"``: the total damping
    ``Ks^2/Ra + B`` over the EMG30's. Also ``sample_time`` and ``duration`` [s] of the run and the
    base fit's ``Tc`` [N m].
    """
    ref_stall_i = EMG30.v_supply / EMG30.Ra
    stall_i = data.v_supply / params.Ra
    # the stall torque, not the fitted friction: a hidden friction effect inflates the base fit's Tc
    torque = params.Ks * stall_i / (EMG30.Ks * ref_stall_i)
    return {"N m": torque, "V": data.v_supply / EMG30.v_supply, "A": stall_i / ref_stall_i,
            "1/A^2": (ref_stall_i / stall_i) ** 2,
            "N m s/rad": (params.Ks ** 2 / params.Ra + params.B) / (EMG30.Ks ** 2 / EMG30.Ra + EMG30.B),
            "sample_time": data.sample_time, "duration": float(data.t[-1] - data.t[0]), "Tc": params.Tc}


def _torque_residual(base: FitResult, data: Data) -> tuple[np.ndarray, np.ndarray]:
    """Inverse-dynamics torque the base model leaves unexplained [N m], and where the shaft turns.

    ``T_res = J a + B omega + T_c sgn(omega) - K_s (u - K_s omega) / R_a`` (Eqs. 1-5, ``L_a`` neglected)
    from the measured speed; an extra torque on the shaft shows up here directly.
    """
    p = base.model.params
    a = smooth_derivative(data.t, data.omega, 0.06)
    w = _smooth(data.t, data.omega, 0.06)
    i = data.i if data.i is not None else (data.u - p.Ks * w) / p.Ra
    res = p.J * a + p.B * w + p.Tc * np.sign(w) - p.Ks * i
    moving = np.abs(w) > 0.05 * float(np.max(np.abs(w)))
    return res, moving


def fit_with_effect(data, base: FitResult, name: str, *, sim: Simulator | None = None, n_starts: int = 1,
                    max_nfev: int = 60) -> FitResult:
    """Add effect ``name`` to ``base.model`` and refit everything (base parameters and the effect's).

    Starts from the best points of :func:`effect_starts`; for an effect with
    discrete ``choices`` (the ripple's ``n``) the best start of each choice is
    tried when ``n_starts`` > 1. ``max_nfev`` (60) bounds the solver's evaluations per start: 25
    stopped an asymmetric friction 5 % short of the load torque it equals (a tie read as a loss).
    """
    t0 = time.perf_counter()
    data = as_data(data)
    sim = sim or Simulator(data)
    starts = effect_starts(name, base, data, sim)
    if not starts:
        raise ParameterError(f"no valid starting point for effect {name!r}.")
    chosen = starts[:n_starts]
    best = None
    base_free = tuple(k for k in ("Ks", "J", "B", "Tc", "Ra") if k in base.params and
                      any(f == k for f in base.params))
    for s in chosen:
        r = fit_model(data, s, base_free=base_free, starts=[s], max_nfev=max_nfev, sim=sim, ks_prior=base.ks_prior)
        if best is None or r.sse < best.sse:
            best = r
    best.seconds = time.perf_counter() - t0
    return best
