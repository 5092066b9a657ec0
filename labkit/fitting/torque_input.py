"""Torque- or force-input drives: the mechanical model fitted by inverse dynamics (IDIM-LS).

A current-controlled servo drive logs the commanded torque (or force, for a
linear axis) and the position. Its model is the mechanical part of the paper's
Eq. (5)::

    J domega/dt = tau - B omega - Tc sgn(omega) + (effects)

fitted as is standard for such drives by the inverse dynamic identification
model with least squares (IDIM-LS; Janot, Gautier & Brunot on the EMPS
benchmark, 2019): the position is low-pass filtered forwards and backwards
(zero phase, 4th-order Butterworth) and differentiated for speed and
acceleration; the torque and every column of the regressor go through the
same low-pass ("parallel filtering"), so the balance stays linear and the
filter's own dynamics cancel; then ``tau = W theta`` is solved by least squares.
The error reported is theirs, the relative error ``||tau - tau_hat|| / ||tau||``.

``# axis: linear`` switches the units: force [N], position [m], mass ``M`` [kg]
instead of ``J`` [kg m^2], ``B`` [N s/m], ``Tc`` [N].

Mechanical effects as regressor columns (same names as :mod:`labkit.motor.effects`):

=====================  ======================================================================
``asymmetric_friction``  ``dTc``, ``dB``: reverse minus forward Coulomb and viscous friction
``load_torque``          ``T_load``: constant external torque/force (offset), + in + direction
``position_ripple``      ``T_sin``, ``T_cos`` at ``ripple_n`` in 1-4 periods per turn (rotary only)
``delay``                ``t_delay`` [s]: the drive applies the command late, ``tau(t - t_delay)``
``stiction``             ``dT_break``: breakaway above Coulomb friction, judged on the samples
                         where the axis is stuck (see below)
=====================  ======================================================================

Where the axis is stuck the balance above does not hold (friction holds whatever
torque is applied below the breakaway level); those samples (filtered
``|omega|`` below 2 % of its peak) are not regressed. Instead each stuck sample
adds the residual ``sgn(tau) max(0, |tau| - T_hold)``, the torque a model with
holding capacity ``T_hold`` (``Tc``, or ``Tc + dT_break`` with stiction) cannot
hold, and each breakaway (the last stuck sample) adds ``min(0, |tau| - T_hold)``,
by how much a model would not have let it go. Every model of one file is compared
on the same samples, so their ``sse`` and ``k`` give a fair BIC.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from labkit.errors import DataFileError, ParameterError
from labkit.measurement.data import TorqueData, as_torque_data, is_torque_input  # noqa: F401
from labkit.fitting.residuals import effective_samples

#: Effects this fitter can add (mechanical ones).
TORQUE_EFFECTS = ("asymmetric_friction", "load_torque", "stiction", "position_ripple", "delay")
#: share of the peak filtered speed below which the axis counts as stuck
STUCK_FRACTION = 0.02
#: largest delay tried [s]
MAX_DELAY = 0.1


@dataclass
class TorqueFitResult:
    """An IDIM-LS fit: the same fields a diagnosis reads from :class:`labkit.fitting.output_error.FitResult`.

    ``rmse`` [N m | N] is the RMS of the torque residual over the ``n`` compared samples, ``sse``
    its sum of squares, ``k`` the fitted parameters, ``n_eff`` the effective samples
    (:func:`labkit.fitting.residuals.effective_samples`), ``relative_error``
    ``||tau - tau_hat|| / ||tau||`` (Janot et al. 2019).
    """

    params: dict
    stderr: dict
    units: dict
    rmse: float
    fit_percent: float
    relative_error: float
    sse: float
    n: int
    k: int
    n_eff: float
    residuals: np.ndarray
    prediction: dict
    effects: tuple = ()
    axis: str = "rotary"
    method: str = "inverse dynamics (IDIM-LS)"
    notes: list = field(default_factory=list)
    seconds: float = 0.0
    motor_source: str = "fitted from the torque balance (no motor values needed)"
    #: parameters held at their value, not fitted (a load's equivalent friction has ``dB = 0``)
    held: tuple = ()
    model = None

    def __repr__(self) -> str:
        ps = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return (f"TorqueFitResult(effects={list(self.effects)}, rmse={self.rmse:.4g} {self.units['rmse']}, "
                f"relative error={self.relative_error:.4f}, {ps})")


def _lowpass(y: np.ndarray, fs: float, fc: float) -> np.ndarray:
    from scipy.signal import butter, sosfiltfilt

    sos = butter(4, fc / (0.5 * fs), output="sos")
    return sosfiltfilt(sos, y, axis=0)


@dataclass
class _Prepared:
    """Filtered signals of one file, shared by every model fitted to it."""

    data: TorqueData
    fs: float
    fc: float
    w: np.ndarray          # filtered speed
    a: np.ndarray          # filtered acceleration
    th: np.ndarray         # filtered position
    moving: np.ndarray     # samples regressed
    stuck: np.ndarray      # samples where the axis is held
    breakaway: np.ndarray  # last stuck sample before each motion
    tau_raw_stuck: np.ndarray


_CACHE: dict = {}


def _prepare(d: TorqueData, cutoff_hz: float | None) -> _Prepared:
    key = (id(d), cutoff_hz)
    if key in _CACHE and _CACHE[key].data is d:
        return _CACHE[key]
    fs = 1.0 / d.sample_time
    fc = min(25.0, fs / 8) if cutoff_hz is None else float(cutoff_hz)
    if not 0 < fc < 0.5 * fs:
        raise ParameterError(f"cutoff_hz must be between 0 and half the sampling rate {0.5 * fs:g} Hz, got {fc!r}.")
    th = _lowpass(d.theta, fs, fc)
    w = np.gradient(th, d.t)
    a = np.gradient(w, d.t)
    peak = float(np.max(np.abs(w)))
    if peak <= 0:
        raise DataFileError(f"{d.source}: the axis never moves; record a run whose torque exceeds the friction.")
    from scipy.ndimage import binary_erosion

    low = np.abs(w) < STUCK_FRACTION * peak
    edge = max(3, int(round(fs / fc)))
    # at rest: slow for a sustained while (a reversal passes zero speed in an instant, at full torque)
    stuck = binary_erosion(low, structure=np.ones(2 * edge + 1, dtype=bool), border_value=0)
    moving = ~low
    moving[:edge] = moving[-edge:] = False
    nxt = np.zeros_like(stuck)
    nxt[:-1] = stuck[:-1] & ~stuck[1:]
    if moving.sum() < 20:
        raise DataFileError(f"{d.source}: the axis moves in only {int(moving.sum())} samples; record a longer "
                            "or stronger run.")
    p = _Prepared(d, fs, fc, w, a, th, moving, stuck, nxt, d.tau[stuck])
    _CACHE.clear()
    _CACHE[key] = p
    return p


def prepared(data, cutoff_hz: float | None = None) -> _Prepared:
    """The filtered signals of a torque-input run, as every fit of it uses them: speed ``w``,
    acceleration ``a``, position ``th``, the ``moving`` samples regressed, the cut-off ``fc`` [Hz]."""
    return _prepare(as_torque_data(data), cutoff_hz)


def _columns(p: _Prepared, effects: tuple, ripple_n: float) -> tuple[list[str], list[np.ndarray]]:
    """Regressor columns ``tau = sum_j theta_j W_j`` (before the parallel filter)."""
    w, a = p.w, p.a
    sg = np.sign(w)
    neg = (w < 0).astype(float)
    names = ["M" if p.data.axis == "linear" else "J", "B", "Tc"]
    cols = [a, w, sg]
    if "asymmetric_friction" in effects:
        # reverse friction = forward + (dTc, dB): tau gains -dTc - dB |omega| ... on the reverse side
        names += ["dTc", "dB"]
        cols += [-neg, neg * w]
    if "load_torque" in effects:
        names.append("T_load")
        cols.append(-np.ones_like(w))
    if "position_ripple" in effects:
        names += ["T_sin", "T_cos"]
        cols += [-np.sin(ripple_n * p.th), -np.cos(ripple_n * p.th)]
    return names, cols


def _shift(t: np.ndarray, y: np.ndarray, delay: float) -> np.ndarray:
    """``y(t - delay)``, held at the first value before the start."""
    return np.interp(t - delay, t, y) if delay > 0 else y


def _solve_once(p: _Prepared, W: np.ndarray, tau_f: np.ndarray, names: list, delay: float,
                dT_break: float | None):
    """Least squares on the moving samples for one delay; the filtered torque is shifted (the
    filter is linear and time-invariant, so filtering and shifting commute)."""
    d = p.data
    lag = delay + 0.5 * d.sample_time     # + the zero-order hold's half sample (module docstring)
    tau = _shift(d.t, tau_f, lag)
    m = p.moving
    Wm, G = _normal(W, m)
    coef = np.linalg.lstsq(G, Wm.T @ tau[m], rcond=None)[0]   # normal equations: W^T W once per regressor
    e_move = tau[m] - Wm @ coef
    par = dict(zip(names, map(float, coef)))
    tau_s = _shift(d.t, d.tau, lag)
    e_hold, _ = _hold_residual(p, par, tau_s, dT_break)
    return coef, tau, e_move, e_hold, tau_s


_NORMAL: dict = {}


def _normal(W: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The moving rows of ``W`` and ``W_m^T W_m``, kept for the regressor last used (the delay search
    solves many right-hand sides against one regressor)."""
    key = (id(W), id(m))
    if _NORMAL.get("key") != key or _NORMAL.get("W") is not W:
        Wm = W[m]
        _NORMAL.clear()
        _NORMAL.update(key=key, W=W, Wm=Wm, G=Wm.T @ Wm)
    return _NORMAL["Wm"], _NORMAL["G"]


def _hold_residual(p: _Prepared, par: dict, tau: np.ndarray, dT_break: float | None):
    """Stuck-sample residuals: torque beyond the holding capacity, and breakaways the model would not allow."""
    tc = abs(par["Tc"])
    offset = -par.get("T_load", 0.0)
    asym = par.get("dTc", 0.0)
    ts = tau[p.stuck] - offset
    cap = np.where(ts >= 0, tc, tc + asym) + (dT_break or 0.0)
    cap = np.maximum(cap, 0.0)
    over = np.sign(ts) * np.maximum(0.0, np.abs(ts) - cap)
    tb = tau[p.breakaway] - offset
    capb = np.maximum(np.where(tb >= 0, tc, tc + asym) + (dT_break or 0.0), 0.0)
    short = np.minimum(0.0, np.abs(tb) - capb)
    return np.concatenate([over, short]), cap


def _best_break(p: _Prepared, par: dict, tau: np.ndarray) -> float:
    from scipy.optimize import minimize_scalar

    span = float(np.max(np.abs(tau))) + 1e-12

    def cost(x):
        e, _ = _hold_residual(p, par, tau, x)
        return float(np.sum(e ** 2))

    r = minimize_scalar(cost, bounds=(0.0, span), method="bounded", options={"xatol": 1e-6 * span})
    return float(r.x)


def fit_torque_model(data, effects=(), *, cutoff_hz: float | None = None, progress=None) -> TorqueFitResult:
    """IDIM-LS fit of ``J domega/dt = tau - B omega - Tc sgn(omega) + effects`` (module docstring).

    Parameters
    ----------
    data : path, DataFrame or TorqueData
        A torque- (or force-, ``# axis: linear``) input run with a position (or speed) column.
    effects : iterable of str
        Effects to include, among :data:`TORQUE_EFFECTS`.
    cutoff_hz : float, optional
        Cut-off of the zero-phase Butterworth low-pass [Hz] applied to the position and, in
        parallel, to the torque and the regressors. Default ``min(25 Hz, f_s / 8)``.
    progress : callable(done, total, label), optional
        Called during the delay search.

    Returns
    -------
    TorqueFitResult
        ``params`` holds ``J`` [kg m^2] (``M`` [kg] on a linear axis), ``B``, ``Tc`` and the
        effects' parameters.
    """
    t0 = time.perf_counter()
    d = as_torque_data(data)
    effects = tuple(effects)
    for e in effects:
        if e not in TORQUE_EFFECTS:
            raise ParameterError(f"effect {e!r} cannot be fitted on a torque-input run; the mechanical effects "
                                 f"are {list(TORQUE_EFFECTS)!r}.")
    if "position_ripple" in effects and d.axis == "linear":
        raise ParameterError("position_ripple needs a rotary axis (periods per turn); this run has "
                             "'# axis: linear'.")
    p = _prepare(d, cutoff_hz)
    ripple = (1.0, 2.0, 3.0, 4.0) if "position_ripple" in effects else (1.0,)
    tau_f = _lowpass(d.tau, p.fs, p.fc)
    best = None
    for j, rn in enumerate(ripple):
        names, cols = _columns(p, effects, rn)
        W = _lowpass(np.column_stack(cols), p.fs, p.fc)

        def trial(dl, names=names, W=W, rn=rn):
            sol = _solve_once(p, W, tau_f, names, dl, None)
            brk = None
            if "stiction" in effects:
                brk = _best_break(p, dict(zip(names, map(float, sol[0]))), sol[4])
                sol = _solve_once(p, W, tau_f, names, dl, brk)
            # (np.sum, not a BLAS dot: a 1-D dot may wait for BLAS threads on a busy machine)
            return (float(np.sum(sol[2] ** 2) + np.sum(sol[3] ** 2)), dl, rn, brk, names, W, sol)

        found = trial(0.0)
        if "delay" in effects:
            # coarse grid over [0, MAX_DELAY] (about 25 points), then every sample around the best
            step = d.sample_time
            coarse = max(1, int(round(MAX_DELAY / step / 25)))
            grid = [trial(k * step) for k in range(0, int(round(MAX_DELAY / step)) + 1, coarse)]
            found = min(grid, key=lambda r: r[0])
            k0 = int(round(found[1] / step))
            fine = [trial(k * step) for k in range(max(0, k0 - coarse + 1), k0 + coarse) if k != k0]
            found = min([found] + fine, key=lambda r: r[0])
        if best is None or found[0] < best[0]:
            best = found
        if progress is not None:
            progress(j + 1, len(ripple), "torque fit")
    sse, delay, rn, brk, names, W, (coef, tau_fs, e_move, e_hold, tau_s) = best
    m = p.moving
    e = np.concatenate([e_move, e_hold])
    n = e.size
    k = len(names) + (1 if "delay" in effects else 0) + (1 if "stiction" in effects else 0)
    # standard errors of the linear part: cov = s^2 (W^T W)^-1, s^2 with N/N_eff for correlated residuals
    n_eff = effective_samples(e_move)
    s2 = float(e_move @ e_move) / max(1, m.sum() - len(names)) * max(1.0, m.sum() / n_eff)
    cov = np.linalg.pinv(W[m].T @ W[m]) * s2
    se = np.sqrt(np.clip(np.diag(cov), 0, None))
    params = dict(zip(names, map(float, coef)))
    stderr = dict(zip(names, map(float, se)))
    if "delay" in effects:
        params["t_delay"], stderr["t_delay"] = float(delay), float("nan")
    if "stiction" in effects:
        params["dT_break"], stderr["dT_break"] = float(brk), float("nan")
    if "position_ripple" in effects:
        params["ripple_n"], stderr["ripple_n"] = float(rn), 0.0
    units = {key: d.units[key] for key in params}
    units["rmse"] = d.units["tau"]
    y = np.concatenate([tau_fs[m], tau_s[p.stuck], tau_s[p.breakaway]])
    den = float(np.linalg.norm(y - y.mean()))
    tau_hat = tau_fs.copy()
    tau_hat[m] = W[m] @ coef
    notes = [f"IDIM-LS: zero-phase 4th-order Butterworth at {p.fc:g} Hz on the position and, in parallel, on "
             f"the torque and regressors; {int(m.sum())} moving samples regressed, {int(p.stuck.sum())} stuck "
             "samples judged by the holding capacity.",
             f"units: {d.units['tau']}, position in {d.units['theta']} ({d.axis} axis)"]
    if d.theta_source != "measured":
        notes.append(f"position {d.theta_source}")
    return TorqueFitResult(params=params, stderr=stderr, units=units, rmse=math.sqrt(sse / n),
                           fit_percent=100.0 * (1.0 - math.sqrt(sse) / den) if den > 0 else float("nan"),
                           relative_error=math.sqrt(sse) / max(float(np.linalg.norm(y)), 1e-300),
                           sse=sse, n=n, k=k, n_eff=effective_samples(e), residuals=e,
                           prediction={"t": d.t, "tau": tau_fs, "tau_hat": tau_hat, "moving": m},
                           effects=effects, axis=d.axis, notes=notes, seconds=time.perf_counter() - t0)


def fit_torque_with_effect(data, base: TorqueFitResult, name: str, **kwargs) -> TorqueFitResult:
    """``base``'s effects plus ``name``, refitted (the torque-input counterpart of ``fit_with_effect``)."""
    if name in base.effects:
        raise ParameterError(f"{name!r} is already in the model {list(base.effects)!r}.")
    return fit_torque_model(data, base.effects + (name,), **kwargs)
