"""The output-error (grey-box) fit of the motor model to a measurement: :func:`fit_model`, :class:`FitResult`.

Two methods, as used for drives and industrial robots, the first in
:mod:`labkit.fitting.inverse_dynamics`, the second here:

* :func:`~labkit.fitting.inverse_dynamics.fit_inverse_dynamics` -- linear least squares on the torque balance of
  Eqs. (2)-(5), ``T_d = J domega/dt + B omega + T_c sgn(omega)``, with the
  acceleration from a zero-phase differentiator. Fast, needs no start, but
  sensitive to noise in the acceleration; used as the starting point.
* :func:`fit_model` -- output-error (simulation-error) fit: the model is
  *simulated* from the input alone, its outputs go through the same sensor path
  as the data's speed (:mod:`labkit.measurement.sensors`: counts per sample,
  a derived speed, or a measured one), and that speed is compared with the
  file's (as MATLAB ``compare``), minimised with
  :func:`scipy.optimize.least_squares` from several starts (the inverse-dynamics
  estimate, the declared motor ``data.motor``, and the estimate with its inertia
  doubled; all searched, the best by one simulation first). Standard errors come
  from the Jacobian at the optimum, ``cov = (J^T J / s^2)^-1``, with the data's
  information divided by ``N / N_eff`` for correlated residuals.
* :func:`~labkit.fitting.add_effect.fit_with_effect` -- the same with one more effect
  (:mod:`labkit.fitting.add_effect`): a coarse grid over the effect's realistic range
  on this motor picks the start; everything is then refitted.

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
integrated, one every 0.5 s, :class:`~labkit.fitting.simulator.Simulator`).

What the data can tell (identifiability)
----------------------------------------
Without a current measurement, and with ``L_a / R_a`` (0.5 ms) far below the
sample time, speed data fix only three combinations of the four base
parameters: the gain ``K_s / (K_s^2 + B R_a)``, the time constant
``J R_a / (K_s^2 + B R_a)`` and the friction voltage ``T_c R_a / K_s``. Scaling
``K_s, J, T_c`` together (with a matching ``B``) gives the same speed. So ``R_a``
and ``L_a`` are fixed from the declared motor (the file's ``# Ra:``, ``# La:`` lines or
``--motor FILE.json``, :mod:`labkit.measurement.motorfile`; the EMG30 datasheet when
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

from labkit.errors import ParameterError
from labkit.motor.model import MotorModel
from labkit.motor.params import UNITS
from labkit.measurement.data import Data, as_data
from labkit.measurement.sensors import independent_stride
from labkit.fitting.inverse_dynamics import fit_inverse_dynamics
from labkit.fitting.residuals import effective_samples, fit_percent, rmse
from labkit.fitting.simulator import Simulator
from labkit.fitting.threads import one_blas_thread

#: Bounds of the base parameters during fits (physically possible, wide).
BASE_BOUNDS = {"Ks": (0.05, 5.0), "J": (1e-6, 1.0), "B": (0.0, 0.1), "Tc": (0.0, 1.0), "Ra": (0.3, 100.0)}
#: Typical magnitudes, used to scale the search variables.
BASE_SCALE = {"Ks": 0.5, "J": 5e-3, "B": 1e-3, "Tc": 0.04, "Ra": 7.0}
#: Relative standard deviation of the datasheet prior on Ks when no current is measured.
KS_PRIOR_REL = 0.10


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
    #: what the speed was compared as (labkit.measurement.sensors)
    speed_sensor: str = "measured"
    #: centre of the Ks prior [V s/rad] (None: no prior, the current was measured)
    ks_prior: float | None = None
    #: parameters held at their value, not fitted (a load's equivalent friction has ``dB = 0``; the file's
    #: ``# fixed:`` keys)
    held: tuple = ()
    #: RMS of the current residual [A] when the current is logged (the fit weighs it against its own noise)
    current_rmse: float | None = None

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
        with one_blas_thread():            # a small SVD per iteration: faster on one thread (fitting/threads.py)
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
    free_names = {f.name for f in problem.free}
    for f, v, si in zip(problem.free, values, se):
        params[f.name] = float(v)
        stderr[f.name] = float(si)
        units[f.name] = f.unit
    for key in data.fixed:
        if key not in params:       # held at the declared value ('# fixed:'), not fitted
            params[key], stderr[key], units[key] = float(getattr(model.params, key)), 0.0, UNITS[key]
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
                     ks_prior=problem.ks_prior, held=tuple(k for k in data.fixed if k not in free_names),
                     current_rmse=rmse(data.i, out["i"]) if data.i is not None else None)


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
        is measured). Keys the data hold (``data.fixed``, the file's ``# fixed:`` line) are never
        fitted: they keep their declared values in every start, and the result lists them in
        ``params`` (standard error 0) and ``held``.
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
    if data.fixed:
        # '# fixed: J, Ra': the declared values, held in every fit (labkit.measurement.motorfile.fixed_keys)
        base_free = tuple(k for k in base_free if k not in data.fixed)
        held = {k: float(getattr(data.motor, k)) for k in data.fixed}
        model = MotorModel(model.params.replace(**held), model.effects)
        starts = [MotorModel(s.params.replace(**held), s.effects) for s in starts]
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


