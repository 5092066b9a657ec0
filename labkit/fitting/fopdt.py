"""Step-test identification: a first-order-plus-dead-time model from an open-loop step.

The paper's control lab (Sect. 3) changes the controller output (CO) from 2 V to
10 V and reads the process variable (PV, the load speed) to fit Eq. (6)::

    C(s)/R(s) = K e^(-td s) / (tau s + 1)                                   (6)

whose step response, for a CO step of ``du`` at ``t_step`` from speed ``y0``, is::

    y(t) = y0 + K du (1 - exp(-(t - t_step - td) / tau))   for t > t_step + td   (6')

Three estimates of ``tau`` are offered:

* **63.2 %** (the paper's, dead time taken as zero): ``tau`` is the time from the
  step until the speed has covered 63.2 % (= 1 - 1/e) of its total change;
* **two-point** (28.3 % and 63.2 %, Smith's method): ``tau = 1.5 (t63 - t28)``,
  ``td = t63 - tau``, which also says how much dead time the data shows;
* **least squares**: ``K, tau, td, y0`` fitted to all samples of the step with
  :func:`scipy.optimize.least_squares`.

``K`` is reported in physical units [(rad/s)/V] and, as the paper defines it, as
the percent change of PV over the percent change of CO, ``K% = (dPV / PV span) /
(dCO / CO span)``, with the spans stated (default CO span 0-12 V, the supply;
PV span 0 to the EMG30's no-load speed at 12 V, 216 rpm = 22.6 rad/s, datasheet).

Speed measured by an encoder (counts per sample period, as the firmware does)
is the average over the last period, so it lags the true speed by about half a
period: the dead time the fit reports is mostly this lag (about 25 ms at 50 ms).
Files differ in when a ``u`` sample acted: from its time on (a simulation's
zero-order hold) or during the period ending at its time (the board's sample
lines in open loop); :func:`find_step` tells them apart from the data
(``u_timing="auto"``) or takes ``u_timing="start"``/``"end"``.

The steady-state test (the paper's second identification test, Sect. 2) is
:func:`labkit.measurement.experiments.steady_state_test` + :func:`fit_steady_state`: speed against voltage is a
straight line only above the friction threshold ``Ks |U| / Ra > Tc``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from labkit.errors import ParameterError, SignalError
from labkit.motor.signals import finite_array

#: 1 - 1/e: the fraction of a first-order step covered after one time constant.
F63 = 1.0 - math.exp(-1.0)
#: 1 - e^(-1/3): covered after tau/3 (Smith's two-point method).
F28 = 1.0 - math.exp(-1.0 / 3.0)

#: Default controller-output span [V]: 0 to the 12 V supply (EMG30 rated voltage, datasheet).
CO_SPAN = (0.0, 12.0)
#: Default process-variable span [rad/s]: 0 to the no-load speed at 12 V, 216 rpm (EMG30 datasheet).
PV_SPAN = (0.0, 216.0 * 2.0 * math.pi / 60.0)


# --- input checks -------------------------------------------------------------------
_array = finite_array


def _signals(t, u, omega):
    t = _array("t", t, "s")
    u = _array("u", u, "V")
    y = _array("omega", omega, "rad/s")
    if not (t.size == u.size == y.size):
        raise SignalError(f"t, u and omega must have the same length, got {t.size}, {u.size} and {y.size}.")
    if t.size < 8:
        raise SignalError(f"a step test needs at least 8 samples, got {t.size}; record longer.")
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = bad[0]
        raise SignalError(
            f"t must increase strictly, but t[{k}] = {float(t[k])!r} s is followed by t[{k + 1}] = "
            f"{float(t[k + 1])!r} s. Sort the samples by time and drop duplicates."
        )
    return t, u, y


def _span(name: str, span, unit: str) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in span)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a pair (low, high) in {unit}, got {span!r}.") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
        raise ParameterError(f"{name} must be finite with high > low [{unit}], got {span!r}.")
    return lo, hi


# --- locating the step --------------------------------------------------------------
@dataclass(frozen=True)
class StepWindow:
    """Where the CO step is in the record and the levels around it.

    Attributes
    ----------
    i_step : int
        Index of the first sample with the new CO.
    i_start, i_end : int
        The samples ``[i_start, i_end)`` belong to this step (CO constant before and after).
    t_step : float
        Time of the step  [s] (``t[i_step]``).
    u0, u1 : float
        CO before and after  [V].
    y0, y1 : float
        Settled PV before and after  [rad/s] (means over the last part of each segment).
    u_timing : str
        ``"start"``: each ``u`` sample applies from its time on, so the step is at
        ``t[i_step]``; ``"end"``: each ``u`` sample was applied during the period
        ending at its time, so the step is at ``t[i_step - 1]``.
    """

    i_step: int
    i_start: int
    i_end: int
    t_step: float
    u0: float
    u1: float
    y0: float
    y1: float
    u_timing: str = "start"

    @property
    def du(self) -> float:
        """CO change  [V]."""
        return self.u1 - self.u0

    @property
    def dy(self) -> float:
        """PV change  [rad/s]."""
        return self.y1 - self.y0


U_TIMINGS = ("auto", "start", "end")


def find_step(t, u, omega, *, settle_fraction: float = 0.25, u_timing: str = "auto") -> StepWindow:
    """Find the largest CO step and the settled speeds before and after it.

    Parameters
    ----------
    t, u, omega : arrays
        Time [s], controller output [V] and measured speed [rad/s].
    settle_fraction : float
        Fraction of each segment, at its end, averaged as the settled level.
    u_timing : {"auto", "start", "end"}
        When each ``u`` sample acted. ``"start"``: from its own time on (a
        simulation's zero-order hold, :func:`labkit.motor.sim.simulate`). ``"end"``:
        during the period that ends at its time (a sample line of the board or
        :mod:`labkit.hardware.simdevice` in open loop reports the voltage that produced its
        speed). ``"auto"`` (default) decides from the data: the speed cannot
        respond before the voltage changes, so a response that starts about a
        period before the first new ``u`` sample means ``"end"``.

    Raises
    ------
    SignalError
        No step in ``u``, too few samples before or after it, or a response that
        has not settled by the end of the record.
    """
    t, u, y = _signals(t, u, omega)
    if u_timing not in U_TIMINGS:
        raise ParameterError(f"u_timing must be one of {U_TIMINGS!r}, got {u_timing!r}.")
    du = np.diff(u)
    k = int(np.argmax(np.abs(du)))
    big = abs(du[k])
    if big <= 1e-9 * max(1.0, float(np.max(np.abs(u)))):
        raise SignalError(
            f"u never changes (it is {float(u[0])!r} V throughout), so this is not a step test. "
            "Record a step of the controller output, e.g. 2 V -> 10 V."
        )
    i_step = k + 1
    changes = np.flatnonzero(np.abs(du) > 1e-3 * big)
    before = changes[changes < k]
    after = changes[changes > k]
    i_start = int(before[-1] + 1) if before.size else 0
    i_end = int(after[0] + 1) if after.size else t.size
    n_pre, n_post = i_step - i_start, i_end - i_step
    if n_pre < 2:
        raise SignalError(
            f"only {n_pre} sample(s) before the step at t = {float(t[i_step])!r} s; record at least "
            "a few samples at the initial voltage so the starting speed is known."
        )
    if n_post < 6:
        raise SignalError(
            f"only {n_post} samples after the step at t = {float(t[i_step])!r} s; record until the speed has settled "
            "(at least 5 time constants, about 1 s for the lab load)."
        )
    m_pre = max(1, int(round(settle_fraction * n_pre)))
    m_post = max(2, int(round(settle_fraction * n_post)))
    y0 = float(np.mean(y[i_step - m_pre:i_step]))
    y1 = float(np.mean(y[i_end - m_post:i_end]))
    w = StepWindow(i_step, i_start, i_end, float(t[i_step]), float(u[i_step - 1]), float(u[i_step]), y0, y1)
    if u_timing == "auto":
        u_timing = _detect_timing(t, y, w)
    if u_timing == "end":
        w = replace(w, t_step=float(t[i_step - 1]), u_timing="end")
    return w


#: Samples a starting grid is evaluated on (:func:`_grid_fit`): a longer record is thinned for the grid
#: only (the first half of them kept as they are, from the step on, where the dead time and the time
#: constant show; every m-th of the rest), and the least-squares refinement uses every sample.
GRID_MAX_SAMPLES = 4000


def _grid_samples(ts, ys, t_step):
    n = ts.size
    if n <= GRID_MAX_SAMPLES:
        return ts, ys
    head = GRID_MAX_SAMPLES // 2
    first = max(0, int(np.searchsorted(ts, t_step)) - head // 8)
    dense = np.arange(first, min(n, first + head))
    rest = np.setdiff1d(np.linspace(0, n - 1, GRID_MAX_SAMPLES - head).round().astype(np.int64), dense)
    idx = np.union1d(dense, rest)
    return ts[idx], ys[idx]


#: Samples a least-squares fit uses: a longer record (a 1 kHz run of more than 50 s) is thinned to every
#: m-th sample for the fit (the estimate stays unbiased; its standard errors are those of the samples
#: used), so that the fit's memory (about 150 bytes per sample in scipy's solver) stays bounded.
FIT_MAX_SAMPLES = 50_000


def _thin(ts, ys):
    m = -(-ts.size // FIT_MAX_SAMPLES)
    return (ts, ys) if m <= 1 else (ts[::m], ys[::m])


def _grid_fit(ts, ys, t_step, du, tau_grid, td_grid):
    """Least-squares ``y0, K`` for every ``(tau, td)`` of a grid; returns (sse, K, y0) arrays.

    One ``tau`` at a time (arrays of ``td x samples``, on at most :data:`GRID_MAX_SAMPLES` samples):
    the memory does not grow with the record (all of it at once took 65 kB per sample, issue 20)."""
    ts, ys = _grid_samples(np.asarray(ts, dtype=float), np.asarray(ys, dtype=float), t_step)
    shape = (tau_grid.size, td_grid.size)
    sse, Kg, y0g = np.empty(shape), np.empty(shape), np.empty(shape)
    x = np.maximum(ts[None, :] - t_step - td_grid[:, None], 0.0)      # shape (td, samples)
    ym = ys.mean()
    for a, tau in enumerate(tau_grid):
        g = -np.expm1(-x / tau) * du
        gm = g.mean(axis=1, keepdims=True)
        gc = g - gm
        sgg = np.sum(gc * gc, axis=1)
        K = np.where(sgg > 0, np.sum(gc * (ys - ym), axis=1) / np.where(sgg > 0, sgg, 1.0), 0.0)
        y0 = ym - K * gm[:, 0]
        sse[a] = np.sum((y0[:, None] + K[:, None] * g - ys) ** 2, axis=1)
        Kg[a], y0g[a] = K, y0
    return sse, Kg, y0g


def _detect_timing(t, y, w: StepWindow) -> str:
    """``"end"`` when the best FOPDT fit, timed from ``t[i_step]``, needs a dead time below -Ts/4.

    The speed cannot answer before the voltage changes, so a negative dead time
    means the step acted a period earlier than the first new ``u`` row says. (A
    real dead time of about a period would hide this; the EMG30 has none.)
    """
    from scipy.optimize import least_squares

    Ts = float(np.median(np.diff(t[w.i_start:w.i_end])))
    sl = _fit_slice(w)
    ts, ys = _thin(t[sl], y[sl])
    post = float(t[w.i_end - 1] - w.t_step)
    tau_grid = np.geomspace(max(Ts / 20, post / 400), post / 2, 40)
    td_grid = np.linspace(-1.25 * Ts, 1.25 * Ts, 26)
    sse, Kg, y0g = _grid_fit(ts, ys, w.t_step, w.du, tau_grid, td_grid)
    a, b = np.unravel_index(int(np.argmin(sse)), sse.shape)

    def res(p):
        K, tau, td, y0 = p
        return fopdt_step(ts, K, tau, td, t_step=w.t_step, u1=w.du, y0=y0) - ys

    lo, hi = [-np.inf, 1e-6, -1.5 * Ts, -np.inf], [np.inf, 10.0 * post, 1.5 * Ts, np.inf]
    p0 = np.clip([Kg[a, b], tau_grid[a], td_grid[b], y0g[a, b]], np.array(lo) + 1e-12, np.array(hi) - 1e-12)
    td = least_squares(res, p0, bounds=(lo, hi), x_scale="jac").x[2]
    return "end" if td < -0.25 * Ts else "start"


def _crossing(t: np.ndarray, y: np.ndarray, level: float, y0: float, y1: float) -> float:
    """Time at which the step response ``y`` (from ``y0`` towards ``y1``) crosses ``level``.

    Robust to noise and quantisation: the crossing splits the samples into "not
    yet" and "already" with the fewest samples on the wrong side (on a clean,
    monotonic record: none); where several splits tie, their midpoint. Between
    two samples the crossing is interpolated on the remaining fraction's
    logarithm, ``ln((y1 - y) / (y1 - y0))``, a straight line in time for a
    first-order response (so a coarse sample time does not bias the reading);
    linearly where that is undefined.
    """
    d = y1 - y0
    r = (y1 - y) / d                  # remaining fraction: 1 at the start, 0 when settled
    r_level = (y1 - level) / d
    s = r_level - r                   # >= 0 once the level is reached
    above = s >= 0
    if not above.any():
        return math.nan
    n = s.size
    cum_above = np.concatenate([[0], np.cumsum(above)])          # 'already' samples before split j
    cum_below = np.concatenate([[0], np.cumsum(~above)])
    cost = cum_above + (cum_below[-1] - cum_below)               # wrong-side samples for split j
    best = np.flatnonzero(cost == cost.min())
    j_lo, j_hi = int(best[0]), int(best[-1])

    def interp(j: int) -> float:
        if j < 0:
            return float(t[0])
        if j >= n - 1:
            return float(t[-1])
        r0, r1 = r[j], r[j + 1]
        if r0 > 0 and r1 > 0 and r_level > 0 and r0 != r1:
            frac = (math.log(r0) - math.log(r_level)) / (math.log(r0) - math.log(r1))
        else:
            s0, s1 = s[j], s[j + 1]
            frac = -s0 / (s1 - s0) if s1 != s0 else 0.0
        return float(t[j] + min(max(frac, 0.0), 1.0) * (t[j + 1] - t[j]))

    return 0.5 * (interp(j_lo - 1) + interp(j_hi - 1))


# --- the FOPDT model --------------------------------------------------------------
def fopdt_step(t, K: float, tau: float, td: float, *, t_step: float = 0.0, u0: float = 0.0,
               u1: float = 1.0, y0: float = 0.0) -> np.ndarray:
    """Step response of Eq. (6), Eq. (6') in the module docstring  [rad/s].

    Parameters
    ----------
    t : array  [s]
    K : gain  [(rad/s)/V]
    tau : time constant  [s]
    td : dead time  [s]
    t_step : time of the CO step  [s]
    u0, u1 : CO before and after  [V]
    y0 : speed before the step  [rad/s]
    """
    t = np.asarray(t, dtype=float)
    x = np.maximum(t - t_step - td, 0.0)
    return y0 + K * (u1 - u0) * (-np.expm1(-x / tau))


@dataclass(frozen=True)
class FOPDT:
    """A first-order-plus-dead-time model, Eq. (6), identified from a step.

    Attributes
    ----------
    K : float
        Process gain  [(rad/s)/V].
    tau : float
        Time constant  [s].
    td : float
        Dead time  [s].
    method : str
        ``"63.2%"``, ``"two-point"`` or ``"least squares"``.
    window : StepWindow
        The step it was identified from (levels and times).
    co_span, pv_span : (float, float)
        Spans used for :attr:`K_percent`  [V], [rad/s].
    rmse : float
        Root-mean-square difference between the model's step response and the
        data over the step  [rad/s].
    fit_percent : float
        NRMSE fit ``100 (1 - ||y - yhat|| / ||y - mean(y)||)`` [%] (MATLAB ``compare``).
    stderr : dict
        Standard errors of the least-squares parameters (empty for the graphical methods).
    """

    K: float
    tau: float
    td: float
    method: str
    window: StepWindow
    co_span: tuple = CO_SPAN
    pv_span: tuple = PV_SPAN
    rmse: float = math.nan
    fit_percent: float = math.nan
    stderr: dict = field(default_factory=dict)

    @property
    def K_percent(self) -> float:
        """Gain as the paper defines it: ``(dPV / PV span) / (dCO / CO span)``  [%/%]."""
        return self.K * (self.co_span[1] - self.co_span[0]) / (self.pv_span[1] - self.pv_span[0])

    def response(self, t) -> np.ndarray:
        """The model's speed for this step at times ``t``  [rad/s] (the curve to draw over the data)."""
        w = self.window
        return fopdt_step(t, self.K, self.tau, self.td, t_step=w.t_step, u0=w.u0, u1=w.u1, y0=w.y0)

    def transfer_function(self):
        """Eq. (6) as a python-control transfer function, dead time by a 1st-order Pade approximant."""
        import control

        G = control.tf([self.K], [self.tau, 1.0])
        if self.td > 0:
            num, den = control.pade(self.td, 1)
            G = G * control.tf(num, den)
        return G

    def as_dict(self) -> dict:
        return {"method": self.method, "K": self.K, "K_percent": self.K_percent, "tau": self.tau,
                "td": self.td, "rmse": self.rmse, "fit_percent": self.fit_percent}


def _goodness(t, y, yhat) -> tuple[float, float]:
    r = y - yhat
    rmse = float(np.sqrt(np.mean(r**2)))
    den = float(np.linalg.norm(y - np.mean(y)))
    fit = 100.0 * (1.0 - float(np.linalg.norm(r)) / den) if den > 0 else math.nan
    return rmse, fit


def _prepare(t, u, omega, co_span, pv_span, u_timing):
    t, u, y = _signals(t, u, omega)
    co_span = _span("co_span", co_span, "V")
    pv_span = _span("pv_span", pv_span, "rad/s")
    w = find_step(t, u, y, u_timing=u_timing)
    if abs(w.dy) < 1e-9 * max(1.0, float(np.max(np.abs(y)))):
        raise SignalError(
            f"the speed changed by {w.dy:.3g} rad/s for a CO step of {w.du:.3g} V: the motor did not respond "
            "(stuck below the friction threshold, or unplugged?). Use a step above the deadband, e.g. 2 V -> 10 V."
        )
    if w.dy / w.du < 0:
        raise SignalError(
            f"the speed changed by {w.dy:.3g} rad/s for a CO step of {w.du:+.3g} V: the opposite way. The motor's "
            "or the encoder's wires are swapped (or u or omega has the wrong sign); swap them, or negate the "
            "omega column, and tune again."
        )
    return t, u, y, w, co_span, pv_span


def _fit_slice(w: StepWindow) -> slice:
    """Samples judged and fitted: from the middle of the pre-step segment (settled) to the end of the step."""
    return slice(w.i_start + (w.i_step - w.i_start) // 2, w.i_end)


def _check_settled(w: StepWindow, t, tau: float) -> None:
    post = float(t[w.i_end - 1] - w.t_step)
    if not math.isfinite(tau) or tau * 4.0 > post:
        raise SignalError(
            f"the response has not settled: tau ~ {tau!r} s but only {post!r} s were recorded after the step. "
            "Record at least 5 time constants after the step (for the lab load, about 1 s)."
        )


def step_632(t, u, omega, *, td: float = 0.0, co_span=CO_SPAN, pv_span=PV_SPAN, u_timing: str = "auto") -> FOPDT:
    """The paper's 63.2 % method: ``tau`` = time to cover 63.2 % of the change, minus ``td``.

    Parameters
    ----------
    t, u, omega : arrays
        Time [s], controller output [V], measured speed [rad/s].
    td : float
        Dead time assumed  [s]; the paper takes 0.
    co_span, pv_span : (float, float)
        Spans for ``K%``  [V], [rad/s].
    u_timing : {"auto", "start", "end"}
        When each ``u`` sample acted (:func:`find_step`).
    """
    t, u, y, w, co_span, pv_span = _prepare(t, u, omega, co_span, pv_span, u_timing)
    seg = slice(w.i_step - 1, w.i_end)
    t63 = _crossing(t[seg], y[seg], w.y0 + F63 * w.dy, w.y0, w.y1)
    tau = t63 - w.t_step - float(td)
    _check_settled(w, t, tau)
    if tau <= 0:
        raise SignalError(f"63.2 % of the change was reached {t63 - w.t_step!r} s after the step, "
                          f"not after the assumed dead time td = {td!r} s; use td = 0.")
    K = w.dy / w.du
    fit = FOPDT(K, tau, float(td), "63.2%", w, co_span, pv_span)
    sl = _fit_slice(w)
    rmse, pct = _goodness(t[sl], y[sl], fit.response(t[sl]))
    return FOPDT(K, tau, float(td), "63.2%", w, co_span, pv_span, rmse, pct)


def _two_point(t, y, w: StepWindow) -> tuple[float, float]:
    seg = slice(w.i_step - 1, w.i_end)
    t63 = _crossing(t[seg], y[seg], w.y0 + F63 * w.dy, w.y0, w.y1)
    t28 = _crossing(t[seg], y[seg], w.y0 + F28 * w.dy, w.y0, w.y1)
    tau = 1.5 * (t63 - t28)
    return tau, max(0.0, t63 - w.t_step - tau)


def step_two_point(t, u, omega, *, co_span=CO_SPAN, pv_span=PV_SPAN, u_timing: str = "auto") -> FOPDT:
    """Smith's two-point method: times to 28.3 % and 63.2 % give ``tau`` and ``td``.

    ``tau = 1.5 (t63 - t28)``, ``td = t63 - t_step - tau`` (clipped at 0).
    """
    t, u, y, w, co_span, pv_span = _prepare(t, u, omega, co_span, pv_span, u_timing)
    tau, td = _two_point(t, y, w)
    _check_settled(w, t, tau)
    K = w.dy / w.du
    fit = FOPDT(K, tau, td, "two-point", w, co_span, pv_span)
    sl = _fit_slice(w)
    rmse, pct = _goodness(t[sl], y[sl], fit.response(t[sl]))
    return FOPDT(K, tau, td, "two-point", w, co_span, pv_span, rmse, pct)


def fit_fopdt(t, u, omega, *, co_span=CO_SPAN, pv_span=PV_SPAN, fit_dead_time: bool = True,
              u_timing: str = "auto") -> FOPDT:
    """Least-squares fit of Eq. (6'): ``K, tau, td, y0`` to the samples around the step.

    Starts from the best point of a ``(tau, td)`` grid around the two-point
    estimate (``K`` and ``y0`` solved linearly at each point, so no local
    minimum traps the fit on coarse, noisy samples), then refines with
    :func:`scipy.optimize.least_squares` with ``tau > 0`` and ``0 <= td <=``
    half the time recorded after the step.
    ``stderr`` holds standard errors from the Jacobian (residual variance times
    ``(J^T J)^-1``), which ignore that quantisation noise is not white.

    Parameters
    ----------
    t, u, omega : arrays
        Time [s], controller output [V], measured speed [rad/s].
    fit_dead_time : bool
        False: ``td`` fixed at 0 (the paper's assumption).
    u_timing : {"auto", "start", "end"}
        When each ``u`` sample acted (:func:`find_step`).
    """
    from scipy.optimize import least_squares

    t, u, y, w, co_span, pv_span = _prepare(t, u, omega, co_span, pv_span, u_timing)
    tau0, _ = _two_point(t, y, w)
    sl = _fit_slice(w)
    ts, ys = _thin(t[sl], y[sl])
    post = float(t[w.i_end - 1] - w.t_step)
    du, t_step = w.du, w.t_step

    def model(p):
        K, tau, td, y0 = p
        return fopdt_step(ts, K, tau, td, t_step=t_step, u1=du, y0=y0)

    # start: the best point of a (tau, td) grid, with y0 and K solved linearly at each point
    # (the cost is not convex in td on coarse, noisy samples; the grid avoids local minima)
    if not (math.isfinite(tau0) and 0 < tau0 < post):
        tau0 = post / 5.0
    tau_grid = np.geomspace(max(1e-3, 0.2 * tau0), max(2e-3, min(5.0 * tau0, 2.0 * post)), 48)
    td_grid = np.linspace(0.0, 0.5 * post, 41) if fit_dead_time else np.zeros(1)
    sse, Kg, y0g = _grid_fit(ts, ys, t_step, du, tau_grid, td_grid)
    a, b = np.unravel_index(int(np.argmin(sse)), sse.shape)
    if fit_dead_time:
        p0 = [Kg[a, b], tau_grid[a], td_grid[b], y0g[a, b]]
        lo = [-np.inf, 1e-6, 0.0, -np.inf]
        hi = [np.inf, 10.0 * post, 0.5 * post, np.inf]
        names = ("K", "tau", "td", "y0")

        def res(p):
            return model(p) - ys
    else:
        p0 = [Kg[a, 0], tau_grid[a], y0g[a, 0]]
        lo = [-np.inf, 1e-6, -np.inf]
        hi = [np.inf, 10.0 * post, np.inf]
        names = ("K", "tau", "y0")

        def res(p):
            return model([p[0], p[1], 0.0, p[2]]) - ys

    p0 = np.clip(p0, np.array(lo) + 1e-12, np.array(hi) - 1e-12)
    sol = least_squares(res, p0, bounds=(lo, hi), x_scale="jac")
    p = sol.x
    if fit_dead_time:
        K, tau, td, y0 = (float(v) for v in p)
    else:
        K, tau, y0 = (float(v) for v in p)
        td = 0.0
    _check_settled(w, t, tau)
    dof = max(1, ts.size - p.size)
    s2 = float(np.sum(sol.fun**2)) / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * s2
        se = {n: float(math.sqrt(max(cov[i, i], 0.0))) for i, n in enumerate(names)}
    except np.linalg.LinAlgError:
        se = {n: math.nan for n in names}
    w_fit = replace(w, y0=y0, y1=y0 + K * du)
    fit = FOPDT(K, tau, td, "least squares", w_fit, co_span, pv_span)
    sl = _fit_slice(w)
    rmse, pct = _goodness(t[sl], y[sl], fit.response(t[sl]))
    return FOPDT(K, tau, td, "least squares", w_fit, co_span, pv_span, rmse, pct, se)


@dataclass(frozen=True)
class StepIdentification:
    """All step-test estimates side by side (the paper's Table 2, and more).

    Attributes
    ----------
    p632, two_point, lsq : FOPDT
        The 63.2 % (td = 0, the paper's), two-point and least-squares estimates.
    """

    p632: FOPDT
    two_point: FOPDT
    lsq: FOPDT

    @property
    def best(self) -> FOPDT:
        """The least-squares fit (uses every sample, reports the dead time)."""
        return self.lsq

    @property
    def methods(self) -> tuple[FOPDT, ...]:
        return (self.p632, self.two_point, self.lsq)

    def table(self) -> pd.DataFrame:
        """One row per method: K [(rad/s)/V], K% [%/%], tau [s], td [s], RMSE [rad/s], fit [%]."""
        rows = [m.as_dict() for m in self.methods]
        df = pd.DataFrame(rows).set_index("method")
        return df.rename(columns={"K": "K [(rad/s)/V]", "K_percent": "K [%/%]", "tau": "tau [s]",
                                  "td": "td [s]", "rmse": "RMSE [rad/s]", "fit_percent": "fit [%]"})


def identify_step(t, u=None, omega=None, *, co_span=CO_SPAN, pv_span=PV_SPAN,
                  u_timing: str = "auto") -> StepIdentification:
    """Identify Eq. (6) from a step test by the three methods.

    Parameters
    ----------
    t : array or DataFrame
        Time [s]; or a DataFrame with columns ``t, u, omega`` (a measurement file).
    u, omega : arrays
        Controller output [V] and measured speed [rad/s].
    co_span, pv_span : (float, float)
        Spans for the paper's percent gain: CO [V] (default 0-12 V, the supply),
        PV [rad/s] (default 0 to 22.6 rad/s, the EMG30's no-load speed at 12 V).
    u_timing : {"auto", "start", "end"}
        When each ``u`` sample acted (:func:`find_step`); ``"auto"`` decides from the data.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(0, 3, 0.01)
    >>> u = np.where(t < 1, 2.0, 10.0)
    >>> y = fopdt_step(t, 0.85, 0.15, 0.0, t_step=1.0, u0=2.0, u1=10.0, y0=0.85 * 2.0)
    >>> ident = identify_step(t, u, y)
    >>> round(ident.lsq.K, 3), round(ident.lsq.tau, 3)
    (0.85, 0.15)
    """
    if isinstance(t, pd.DataFrame):
        df = t
        missing = [c for c in ("t", "u", "omega") if c not in df.columns]
        if missing:
            raise SignalError(f"the step data has no column(s) {missing!r}; it needs t [s], u [V], omega [rad/s]. "
                              f"Columns found: {list(df.columns)!r}.")
        t, u, omega = df["t"].to_numpy(float), df["u"].to_numpy(float), df["omega"].to_numpy(float)
    if u is None or omega is None:
        raise SignalError("pass t, u and omega (arrays), or one DataFrame with those columns.")
    w = find_step(t, u, omega, u_timing=u_timing)       # decide the timing once for all methods
    kw = {"co_span": co_span, "pv_span": pv_span, "u_timing": w.u_timing}
    return StepIdentification(step_632(t, u, omega, **kw), step_two_point(t, u, omega, **kw),
                              fit_fopdt(t, u, omega, **kw))


# --- the steady-state test -------------------------------------------------------------
@dataclass(frozen=True)
class SteadyStateFit:
    """Straight-line fits of steady-state speed against voltage.

    Attributes
    ----------
    slope : float
        Slope of the line through the moving points  [(rad/s)/V]; the model's
        ``Ks / (Ks^2 + B Ra)`` (:attr:`MotorParams.static_gain`).
    intercept : float
        Its intercept  [rad/s]; negative because friction costs ``Tc Ra / Ks`` volts.
    u_threshold : float
        Voltage where the line reaches zero speed, ``-intercept / slope``  [V]; the
        model's friction threshold ``Tc Ra / Ks`` (Eq. 2 at steady state).
    K_origin : float
        Slope of the proportional line through the origin fitted to every point
        ``omega = K u``  [(rad/s)/V] (what a linear model without friction assumes).
    data : DataFrame
        ``u, omega, line, origin_line, line_error_percent, origin_error_percent, moving``.
    """

    slope: float
    intercept: float
    u_threshold: float
    K_origin: float
    data: pd.DataFrame

    @property
    def fails_below(self) -> float:
        """Largest voltage [V] where the proportional line is off by more than 10 % (or the shaft sticks)."""
        d = self.data
        bad = d[(d["origin_error_percent"].abs() > 10.0) | ~d["moving"]]
        return float(bad["u"].abs().max()) if len(bad) else 0.0

    def predict(self, u) -> np.ndarray:
        """Speed [rad/s] from the line with the threshold (0 below it)."""
        u = np.asarray(u, dtype=float)
        return np.sign(u) * np.maximum(self.slope * np.abs(u) + self.intercept, 0.0)


def fit_steady_state(u, omega, *, min_speed: float = 0.0) -> SteadyStateFit:
    """Fit the steady-state test: a line through the moving points and a line through the origin.

    Parameters
    ----------
    u : array
        Voltages [V] (one sign: positive, or their magnitudes are used).
    omega : array
        Steady speeds [rad/s].
    min_speed : float
        Points with ``|omega| <= min_speed`` count as stuck  [rad/s].
    """
    u = np.abs(_array("u", u, "V"))
    w = np.abs(_array("omega", omega, "rad/s"))
    if u.size != w.size:
        raise SignalError(f"u and omega must have the same length, got {u.size} and {w.size}.")
    moving = w > float(min_speed)
    if np.count_nonzero(moving) < 2 or np.unique(u[moving]).size < 2:
        raise SignalError(
            f"need at least two voltages at which the motor turns, got {int(np.count_nonzero(moving))}; "
            "add voltages above the friction threshold (about 0.6 V for the EMG30)."
        )
    A = np.column_stack([u[moving], np.ones(np.count_nonzero(moving))])
    (slope, intercept), *_ = np.linalg.lstsq(A, w[moving], rcond=None)
    K0 = float(np.dot(u, w) / np.dot(u, u))
    line = np.maximum(slope * u + intercept, 0.0)
    origin = K0 * u
    with np.errstate(divide="ignore", invalid="ignore"):
        le = np.where(w > 0, 100.0 * (line - w) / w, np.where(line > 0, np.inf, 0.0))
        oe = np.where(w > 0, 100.0 * (origin - w) / w, np.where(origin > 0, np.inf, 0.0))
    data = pd.DataFrame({"u": u, "omega": w, "line": line, "origin_line": origin,
                         "line_error_percent": le, "origin_error_percent": oe, "moving": moving})
    return SteadyStateFit(float(slope), float(intercept), float(-intercept / slope), K0, data)
