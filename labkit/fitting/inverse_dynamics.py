"""Inverse-dynamics fit of a voltage-input run: linear least squares on the torque balance of Eqs. (2)-(5).

``T_d = J domega/dt + B omega + T_c sgn(omega)``, with the acceleration from a zero-phase
differentiator. Fast, needs no start, but sensitive to noise in the acceleration; the
output-error fit (:mod:`labkit.fitting.output_error`) starts from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labkit.errors import DataFileError
from labkit.motor.params import MotorParams
from labkit.measurement.data import Data, as_data
from labkit.fitting.residuals import smooth_derivative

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


