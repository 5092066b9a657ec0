"""What the model still cannot explain: is the final residual the data's own noise, and if not, where is it?

After the search (:func:`labkit.discovery.search.diagnose`) the final model's residual is judged
by :func:`check_residual` on two questions (the decision is
:func:`labkit.discovery.rule.residual_is_noise`):

**The level: is the error above what the sensors alone leave?** Each channel's noise floor, per
sample (:func:`speed_floor`, :func:`current_floor`):

* a counts-per-sample speed: the rounding of two counts, ``q / sqrt(6)`` with
  ``q = 2 pi / (cpr T_s)`` (the difference of two independent uniform roundings), where the data or
  the model move (a resting shaft is read exactly), at the resolution the model assumes;
* a speed derived from an angle: the angle's rounding, ``(2 pi / cpr) / sqrt(12)``, through the same
  Savitzky-Golay differentiator (``||h||`` of its coefficients), or the angle's own noise if larger;
* a measured speed and a logged current: their noise, from the sample-to-sample roughness
  (:meth:`labkit.measurement.data.Data.noise_std`).

``ratio = sqrt( sum_c sum_k e_ck^2 / sigma_c^2 / sum_c N_c )``: the error over the floor, both
channels together when the current is logged, each against its own noise, as the fit weighs them.

**The whiteness: does the residual follow the input?** A correct model's residual is not white on
a real bench: a disturbance torque, the gear's irregularity, a sensor's smoothing colour it, and it
can sit well above the sensor floor (on the reference corpus up to 27x with the right model). What
it cannot do is follow the input: the disturbance does not know what the input was. So the test is
the other half of the residual test of system identification (Ljung 1999, Sect. 16.6: residuals
uncorrelated with past inputs), made nonlinear: :func:`input_dependence` asks, family by family,
whether functions of the input through the fitted model (:func:`model_features`: its simulated speed,
direction, acceleration, current, angle, the input voltage, windows of time, reversals) predict the
residual beyond what the residual's own past predicts (a partial F-test, Bonferroni over the
families). Missing physics leaves a residual that is a function of the input; a disturbance does not.

**Where.** Each family the residual follows (the strongest first) becomes a ``where`` entry, with the
share of the **excess squared error** ``x_k = sum_c (e_ck^2 - sigma_ck^2) / mean(sigma_c^2)`` it holds:

* ``time`` [s], ``speed`` (``|omega|`` [rad/s]), ``voltage`` (``|u|`` [V]), ``current`` (``|i|`` [A]),
  ``acceleration`` (``|domega/dt|`` [rad/s^2]): the range ``from``-``to`` of the variable (the model's)
  that holds the most excess beyond its share of the samples (the largest-sum interval of
  ``x_k - mean(x)``, samples ordered by the variable); ``share`` is the fraction of the excess inside
  it, ``samples`` the fraction of the run's samples it covers;
* ``reversal``: the samples within ``within`` [s] of a change of the direction of motion (``share``
  and ``samples`` as above);
* ``direction``, ``speed_squared`` (``omega |omega|`` with ``omega``), ``angle`` (``sin, cos k theta``):
  ``share`` is the fraction of the excess a least-squares fit of the speed residual on the family
  explains (less one noise variance per column); ``direction`` also gives the mean error each way,
  ``angle`` the periods per turn.

Torque-input runs (:mod:`labkit.fitting.torque_input`) have one channel, the torque residual of the
inverse-dynamics fit on the moving samples, whose floor comes from the residual itself
(:func:`torque_floor`).

All functions are pure: arrays (or a measurement and its fit) in, numbers out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from labkit.discovery import rule

__all__ = ["UNEXPLAINED", "Channel", "Dependence", "ResidualCheck", "speed_floor", "current_floor",
           "torque_floor", "channels_of", "model_features", "input_dependence", "where", "level", "check",
           "check_residual"]

#: the verdict when no effect passes but the residual is not the noise
UNEXPLAINED = "unexplained"
#: past residuals the whiteness test predicts from (they absorb a correct model's coloured residual)
AR_LAGS = 4
#: units of the ranges of the region patterns (a rotary axis; a linear one: m/s, m/s^2)
UNITS = {"time": "s", "speed": "rad/s", "voltage": "V", "current": "A", "acceleration": "rad/s^2"}
#: half-width of the window around a reversal of the direction [s] (at least 3 samples)
REVERSAL_S = 0.1
#: at most this many patterns are reported
WHERE_MAX = 4
#: the families of :func:`model_features` and the pattern each one is reported as
PATTERNS = ("direction", "speed_squared", "speed", "voltage", "current", "acceleration", "angle", "time",
            "reversal")


@dataclass(frozen=True)
class Channel:
    """One compared output: its residual ``e`` (data minus model) and its noise floor ``sigma`` per
    sample, in ``unit``; ``stride`` samples between nearly independent residuals (a derived speed's
    differentiator window, else 1)."""

    name: str                 # "speed", "current" or "torque"
    unit: str
    e: np.ndarray
    sigma: np.ndarray
    stride: int = 1

    @property
    def ratio(self) -> float:
        """RMS error over the RMS noise floor (1 = the noise, nothing more)."""
        den = float(np.sum(self.sigma ** 2))
        return math.sqrt(float(np.sum(self.e ** 2)) / den) if den > 0 else math.inf

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.e ** 2)))

    @property
    def floor(self) -> float:
        """RMS noise floor [unit]."""
        return float(np.sqrt(np.mean(self.sigma ** 2)))


# ----------------------------------------------------------------------------- noise floors

def speed_floor(data, omega_model: np.ndarray, counts_per_rev: float | None = None) -> np.ndarray:
    """Noise floor of the speed channel, per sample [rad/s] (module docstring).

    Parameters
    ----------
    data : Data
        The measurement (``speed_sensor``, ``sample_time``, ``counts_per_rev``, ``omega``, ``theta``).
    omega_model : array
        The model's speed as compared [rad/s] (a counts-per-sample floor counts the samples where the
        data or the model move).
    counts_per_rev : float, optional
        The resolution the model assumes [counts/rev] (default: the declared ``data.counts_per_rev``;
        an encoder coarser than declared is a finding of the search, not of the floor).
    """
    omega = np.asarray(data.omega, dtype=float)
    ts = float(data.sample_time)
    cpr = float(counts_per_rev or data.counts_per_rev)
    sensor = getattr(data, "speed_sensor", "measured")
    if sensor == "counts per sample":
        q = 2 * math.pi / (cpr * ts)
        moving = (omega != 0) | (np.abs(np.asarray(omega_model, dtype=float)) > 0.5 * q)
        return np.where(moving, q / math.sqrt(6.0), 0.0)
    if sensor == "derived":
        from scipy.signal import savgol_coeffs

        from labkit.measurement.sensors import independent_stride

        w = independent_stride(data)
        gain = float(np.linalg.norm(savgol_coeffs(w, 2, deriv=1, delta=ts))) if omega.size >= w \
            else math.sqrt(0.5) / ts
        sigma_theta = (2 * math.pi / cpr) / math.sqrt(12.0)
        if data.theta is not None and getattr(data, "theta_source", "measured") == "measured":
            sigma_theta = max(sigma_theta, _roughness(np.asarray(data.theta, dtype=float)))
        return np.full(omega.size, sigma_theta * gain)
    return np.full(omega.size, float(data.noise_std()))


def _roughness(y: np.ndarray) -> float:
    """Noise std from the second difference (MAD; 0 for a staircase of whole steps)."""
    if y.size < 5:
        return 0.0
    d = y[2:] - 2 * y[1:-1] + y[:-2]
    return 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(6.0)


def current_floor(data) -> np.ndarray | None:
    """Noise floor of a logged current, per sample [A] (``Data.current_noise_std``); None without one."""
    if getattr(data, "i", None) is None:
        return None
    return np.full(np.asarray(data.i).size, float(data.current_noise_std()))


def torque_floor(e: np.ndarray, sample_time: float, cutoff_hz: float) -> float:
    """Noise floor [N m | N] of an inverse-dynamics torque residual ``e``, from the residual itself.

    The residual is low-passed at ``cutoff_hz`` (:mod:`labkit.fitting.torque_input`), so its noise is
    correlated over about ``L = 1 / (2 f_c T_s)`` samples; differences at lag ``L`` are nearly
    independent, and their robust spread estimates the noise, ``1.4826 MAD(e_k - e_(k+L)) / sqrt 2``.
    A systematic error that changes more slowly than that adds to the RMS but little to these differences.
    """
    e = np.asarray(e, dtype=float)
    lag = max(1, int(round(1.0 / (2.0 * cutoff_hz * sample_time))))
    if e.size <= lag + 10:
        return float(np.std(e))
    d = e[lag:] - e[:-lag]
    s = 1.4826 * float(np.median(np.abs(d - np.median(d)))) / math.sqrt(2.0)
    return s if s > 0 else float(np.std(d)) / math.sqrt(2.0)


def channels_of(data, fit, counts_per_rev: float | None = None) -> list[Channel]:
    """The compared channels of a voltage-input fit: the speed (the fit's ``residuals``, data minus
    model), and the current when logged."""
    from labkit.measurement.sensors import independent_stride

    pred = fit.prediction
    e = getattr(fit, "residuals", None)
    e = np.asarray(data.omega, dtype=float) - np.asarray(pred["omega"], dtype=float) if e is None else \
        np.asarray(e, dtype=float)
    # a derived speed's neighbours share all but one angle sample: the test takes every (window / 2)-th,
    # whose remaining overlap its autoregression absorbs
    out = [Channel("speed", "rad/s", e, speed_floor(data, pred["omega"], counts_per_rev),
                   max(1, independent_stride(data) // 2))]
    sig_i = current_floor(data)
    if sig_i is not None and "i" in pred:
        out.append(Channel("current", "A", np.asarray(data.i, dtype=float) - np.asarray(pred["i"], dtype=float),
                           sig_i))
    return out


def level(chans: list[Channel]) -> float:
    """The error over the noise floor, all channels together, each in units of its own RMS floor."""
    num, n = 0.0, 0
    for c in chans:
        s2 = float(np.mean(c.sigma ** 2))
        if s2 > 0:
            num += float(np.sum(c.e ** 2)) / s2
            n += c.e.size
    return math.sqrt(num / n) if n else math.nan


# ----------------------------------------------------------------------------- does the residual follow the input?

def _bins(x: np.ndarray, k: int, keep_first: bool = False) -> np.ndarray:
    """Indicator columns of ``k`` quantile bins of ``x`` (the first left out unless ``keep_first``:
    the constant is in the base of the test)."""
    edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, k + 1)))
    if edges.size < 3:
        return np.zeros((x.size, 0))
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    return np.eye(edges.size - 1)[idx][:, 0 if keep_first else 1:]


def _reversals(t: np.ndarray, w: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Indices where the direction of motion changes (the first moving sample of the new direction)."""
    sgn = np.sign(w) * moving
    idx = np.flatnonzero(sgn != 0)
    if idx.size < 2:
        return np.array([], dtype=int)
    return idx[1:][sgn[idx[1:]] != sgn[idx[:-1]]]


def _moving(w: np.ndarray) -> np.ndarray:
    return np.abs(w) > 0.02 * max(float(np.max(np.abs(w))) if w.size else 0.0, 1e-12)


def model_features(t, u, omega, theta=None, current=None) -> dict[str, np.ndarray]:
    """Functions of the input through the fitted model, by family (:data:`PATTERNS`).

    All come from the model's *simulation* (a function of the input alone, never of the measured
    outputs), so a correct model's residual (noise, disturbances) is independent of them. Columns:
    ``direction`` (moving forwards, moving backwards), ``speed_squared`` (``omega``, ``omega |omega|``),
    ``speed`` (8 quantile bins of ``omega``), ``voltage`` (8 bins of ``u``), ``current`` (8 bins of the
    model's current), ``acceleration`` (``domega/dt`` and 6 bins of it), ``angle`` (``sin, cos k theta``,
    ``k`` = 1-4), ``time`` (8 windows of the run, each with an offset, a torque against the motion
    ``sgn(omega)`` and a gain ``omega``), ``reversal`` (within :data:`REVERSAL_S` of a change of
    direction, one column per new direction).

    Parameters
    ----------
    t, u, omega : arrays
        Sample times [s], input [V] (None to leave it out: a torque-input run) and the model's speed [rad/s].
    theta, current : arrays, optional
        The model's angle [rad] and current [A].
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(omega, dtype=float)
    moving = _moving(w)
    fam = {"direction": np.column_stack([(w > 0) & moving, (w < 0) & moving]).astype(float),
           "speed_squared": np.column_stack([w, w * np.abs(w)]),
           "speed": _bins(w, 8)}
    if u is not None:
        fam["voltage"] = _bins(np.asarray(u, dtype=float), 8)
    if current is not None:
        fam["current"] = _bins(np.asarray(current, dtype=float), 8)
    a = np.gradient(w, t) if t.size > 2 else np.zeros_like(w)
    fam["acceleration"] = np.column_stack([a, _bins(a, 6)])
    if theta is not None and np.ptp(theta) > 2 * math.pi:
        th = np.asarray(theta, dtype=float)
        fam["angle"] = np.column_stack([f(k * th) for k in (1, 2, 3, 4) for f in (np.sin, np.cos)])
    windows = _bins(t, 8, keep_first=True)
    push = (np.sign(w) * moving)[:, None]
    # in each window: an offset, a torque against the motion (a brake), a gain (a winding that heats)
    fam["time"] = np.column_stack([windows[:, 1:], push * windows, w[:, None] * windows])
    fam["reversal"] = _since_change(t, w, moving)
    return {k: v for k, v in fam.items() if v.shape[1] > 0}


#: bins of the time since the model's motion last changed (a start, a stop, a reversal) [s]
SINCE_BINS = (0.0, 0.05, 0.15, 0.4, 1.0)


def _since_change(t: np.ndarray, w: np.ndarray, moving: np.ndarray) -> np.ndarray:
    """Indicators of the time since the model's state of motion (forwards, backwards, at rest) last changed,
    in :data:`SINCE_BINS`, one set per state: breakaway, stopping and reversing leave their error there."""
    state = np.where(moving, np.sign(w), 0.0)
    change = np.flatnonzero(np.diff(state) != 0) + 1
    last = np.full(t.size, -np.inf)
    if change.size:
        idx = np.searchsorted(change, np.arange(t.size), side="right") - 1
        ok = idx >= 0
        last[ok] = t[change[idx[ok]]]
    since = t - last
    cols = []
    for s in (1.0, -1.0, 0.0):
        here = state == s
        for lo, hi in zip(SINCE_BINS[:-1], SINCE_BINS[1:]):
            cols.append(here & (since >= lo) & (since < hi))
    out = np.column_stack(cols).astype(float)
    return out[:, out.any(axis=0)]


def _lagged(e: np.ndarray, lags: int) -> np.ndarray:
    return np.column_stack([np.concatenate([np.zeros(j), e[:-j]]) for j in range(1, lags + 1)])


class _Gram:
    """Least squares of ``y`` on subsets of the columns of ``X`` from one Gram matrix ``X^T X`` (columns
    scaled to unit norm; rank-deficient subsets solved by the pseudo-inverse of the small system)."""

    def __init__(self, X: np.ndarray, y: np.ndarray) -> None:
        norms = np.sqrt(np.sum(X * X, axis=0))
        norms[norms == 0] = 1.0
        Xs = X / norms
        self.G = Xs.T @ Xs
        self.b = Xs.T @ y
        self.yy = float(y @ y)

    def sse(self, cols: np.ndarray) -> float:
        G, b = self.G[np.ix_(cols, cols)], self.b[cols]
        coef, *_ = np.linalg.lstsq(G, b, rcond=1e-10)
        return max(self.yy - float(b @ coef), 0.0)


@dataclass(frozen=True)
class Dependence:
    """How much a residual follows one family of functions of the input beyond what its own past
    predicts (:func:`input_dependence`)."""

    family: str
    F: float                    # partial F statistic
    log10_p: float              # log10 of its p-value times the number of families (Bonferroni), <= 0
    r2: float                   # adjusted partial R^2: the share of the unpredicted residual it explains
    columns: int


def input_dependence(e, features: dict[str, np.ndarray], lags: int = AR_LAGS) -> list[Dependence]:
    """Does the residual ``e`` follow functions of the input (``features``, :func:`model_features`)?

    For each family, two least-squares fits of ``e``: on a constant and its own ``lags`` previous
    values (a correct model's residual is coloured by disturbances and by the sensor, but the input
    adds nothing to what its own past predicts), and on those plus the family's ``p`` columns. The
    partial F statistic ``F = ((SSE_0 - SSE_1) / p) / (SSE_1 / (N - q - p))`` (``q = lags + 1``) is
    F(p, N - q - p) distributed for a residual independent of the input (Granger's test of whether
    the input helps predict the residual). Its p-value is multiplied by the number of families
    (Bonferroni). The adjusted partial ``R^2 = 1 - (SSE_1 / SSE_0) (N - q) / (N - q - p)`` is how much
    of the unpredicted residual the family explains (0 on average for an independent family).

    Returns the families, the strongest evidence first.
    """
    from scipy import stats

    e = np.asarray(e, dtype=float)
    n = e.size
    fams = {k: v for k, v in features.items() if v.shape[1]}
    if n < 3 * lags + 10 or not fams:
        return []
    base = np.column_stack([np.ones(n), _lagged(e, lags)])
    q = base.shape[1]
    gram = _Gram(np.column_stack([base] + list(fams.values())), e)
    s0 = gram.sse(np.arange(q))
    out = []
    if not s0 > 1e-12 * max(gram.yy, 1e-300):
        return out
    start = q
    for k, B in fams.items():
        p = B.shape[1]
        cols = np.concatenate([np.arange(q), np.arange(start, start + p)])
        start += p
        dof = n - q - p
        if dof < 10:
            continue
        s1 = gram.sse(cols)
        F = ((s0 - s1) / p) / max(s1 / dof, 1e-300)
        log10_p = min(0.0, float(stats.f.logsf(F, p, dof)) / math.log(10.0) + math.log10(len(fams)))
        r2 = 1.0 - (s1 / s0) * (n - q) / dof
        out.append(Dependence(k, float(F), log10_p, float(r2), p))
    out.sort(key=lambda d: (d.log10_p, -d.F))
    return out


# ----------------------------------------------------------------------------- episodes

def episodes(e: np.ndarray, sample_time: float, moving: np.ndarray, window_s: float = None) -> tuple[float, int]:
    """``(ratio, start)``: the largest local RMS of ``e`` over :data:`~labkit.discovery.rule.EPISODE_S`
    seconds, over the typical
    local RMS (the median over the windows where the shaft moves), and the index where that window starts.

    A correct model's residual is stationary where the shaft moves: noise and disturbances are as large
    in one stretch of the run as in another, so the ratio stays near 1 (about 2.5 at most for a
    disturbance correlated over a tenth of the window). Missing physics that acts only now and then (a
    shaft that sticks, a brake, a supply that sags) leaves episodes many times the typical level.
    """
    e = np.asarray(e, dtype=float)
    m = max(5, int(round((rule.EPISODE_S if window_s is None else window_s) / sample_time)))
    if e.size < 3 * m:
        return 1.0, 0
    k = np.ones(m) / m
    ms = np.convolve(e * e, k, mode="valid")
    mov = np.convolve(np.asarray(moving, dtype=float), k, mode="valid") > 0.5
    typical = float(np.median(ms[mov])) if mov.sum() >= 3 else float(np.median(ms))
    j = int(np.argmax(ms))
    if not typical > 0:
        return (math.inf if ms[j] > 0 else 1.0), j
    return math.sqrt(float(ms[j]) / typical), j


# ----------------------------------------------------------------------------- where

def _best_interval(x: np.ndarray) -> tuple[int, int]:
    """``(start, stop)`` of the contiguous slice ``x[start:stop]`` with the largest sum: the largest
    ``c[j] - min_(i <= j) c[i]`` of the cumulative sums ``c`` (Kadane's maximum subarray)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    mins = np.minimum.accumulate(c)
    j = int(np.argmax(c - mins))
    i = int(np.flatnonzero(c[: j + 1] == mins[j])[-1])
    return i, j


def _region(x: np.ndarray, total: float, values: np.ndarray, ordered: bool = False) -> dict:
    """The range of ``values`` holding the most excess ``x`` beyond its share of the samples."""
    values = np.asarray(values, dtype=float)
    order = np.arange(values.size) if ordered else np.argsort(values, kind="stable")
    i, j = _best_interval(x[order] - total / x.size)
    if j <= i:
        return {"share": 0.0, "samples": 0.0, "from": float(values[order[0]]), "to": float(values[order[0]])}
    v = values[order]
    return {"share": float(np.sum(x[order[i:j]]) / total), "samples": (j - i) / x.size,
            "from": float(v[i]), "to": float(v[j - 1])}


def _explained(e: np.ndarray, s2: float, B: np.ndarray, total: float) -> float:
    """Fraction of the excess ``total`` [noise units] a least-squares fit of ``e`` on ``B`` explains, less
    one noise variance ``s2`` per column."""
    coef, *_ = np.linalg.lstsq(B, e, rcond=None)
    f = B @ coef
    return (float(f @ f) / s2 - B.shape[1]) / total


def where(found: list[str], t, u, omega, e, sigma, *, excess=None, theta=None, current=None,
          units: dict | None = None) -> list[dict]:
    """The ``where`` entries of the patterns in ``found`` (in that order; module docstring).

    Parameters
    ----------
    found : list of str
        Patterns (:data:`PATTERNS`) the residual follows. The entries come back ranked by how telling
        they are (``share - samples`` for a region, ``share`` for a structured pattern), at most
        :data:`WHERE_MAX`.
    t, u, omega : arrays
        Times [s], input [V] (or None) and the model's speed [rad/s].
    e, sigma : arrays
        The speed (or torque) residual and its noise floor per sample.
    excess : array, optional
        Excess squared error per sample [noise units] over all channels (default: that of ``e``).
    theta, current : arrays, optional
        The model's angle [rad] and current [A].
    units : dict, optional
        Units of the ranges by pattern (default :data:`UNITS`).
    """
    t = np.asarray(t, dtype=float)
    w = np.asarray(omega, dtype=float)
    e = np.asarray(e, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    s2 = float(np.mean(sigma ** 2)) or float(np.mean(e ** 2)) or 1.0
    x = (e ** 2 - sigma ** 2) / s2 if excess is None else np.asarray(excess, dtype=float)
    total = float(np.sum(x))
    if not total > 0 or t.size < 10:
        return []
    unit = dict(UNITS, **(units or {}))
    moving = _moving(w)
    out = []
    for p in found:
        entry: dict = {"pattern": p}
        if p == "time":
            entry.update(_region(x, total, t, ordered=True))
        elif p in ("speed", "voltage", "current", "acceleration"):
            v = {"speed": lambda: w, "voltage": lambda: u, "current": lambda: current,
                 "acceleration": lambda: np.gradient(w, t)}[p]()
            if v is None:
                continue
            entry.update(_region(x, total, np.abs(np.asarray(v, dtype=float))))
        elif p == "reversal":
            flips = _reversals(t, w, moving)
            half = max(REVERSAL_S, 3 * float(np.median(np.diff(t))))
            near = np.zeros(t.size, dtype=bool)
            for k in flips:
                near |= np.abs(t - t[k]) <= half
            entry.update(share=float(np.sum(x[near]) / total), samples=float(np.mean(near)), within=half,
                         reversals=int(flips.size))
        elif p == "direction":
            fwd, back = (w > 0) & moving, (w < 0) & moving
            entry.update(share=_explained(e, s2, np.column_stack([fwd, back]).astype(float), total),
                         forward_mean=float(np.mean(e[fwd])) if fwd.any() else 0.0,
                         backward_mean=float(np.mean(e[back])) if back.any() else 0.0)
        elif p == "speed_squared":
            entry["share"] = _explained(e, s2, np.column_stack([w, w * np.abs(w)]), total)
        elif p == "angle" and theta is not None:
            th = np.asarray(theta, dtype=float)
            share, k = max((_explained(e, s2, np.column_stack([np.sin(k * th), np.cos(k * th)]), total), k)
                           for k in (1, 2, 3, 4))
            entry.update(share=share, periods_per_rev=k)
        else:
            continue
        entry["share"] = min(1.0, max(0.0, entry["share"]))
        if p in unit:
            entry["unit"] = unit[p]
        elif p in ("direction",):
            entry["unit"] = unit["speed"]
        out.append({k: (float(f"{v:.4g}") if isinstance(v, float) else v) for k, v in entry.items()})
    # the most telling first: a region by how much more of the excess it holds than of the samples, a
    # structured pattern by the share it explains
    out.sort(key=lambda d: -(d["share"] - d.get("samples", 0.0)))
    return out[:WHERE_MAX]


# ----------------------------------------------------------------------------- the verdict on the residual

@dataclass
class ResidualCheck:
    """A final residual against the noise: how far above the floor, whether it follows the input, where.

    ``ratio`` is the error over the noise floor (:func:`level`); ``channels`` each channel's;
    ``dependence`` each channel's strongest families (:func:`input_dependence`); ``consistent`` the
    decision (:func:`labkit.discovery.rule.residual_is_noise`, per channel); ``where`` the patterns
    the residual follows (:func:`where`; empty when consistent); ``rmse``, ``floor`` [unit] and
    ``units`` per channel.
    """

    ratio: float
    consistent: bool
    where: list[dict] = field(default_factory=list)
    channels: dict[str, float] = field(default_factory=dict)
    dependence: dict[str, list] = field(default_factory=dict)
    rmse: dict[str, float] = field(default_factory=dict)
    floor: dict[str, float] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    #: per channel, the largest local RMS over the typical one (:func:`episodes`)
    episode: dict[str, float] = field(default_factory=dict)

    def strongest(self, channel: str) -> Dependence | None:
        deps = self.dependence.get(channel) or []
        return deps[0] if deps else None

    def summary(self) -> dict:
        """``{"ratio", "consistent", "channels": {name: {"ratio", "rmse", "floor", "unit", "follows",
        "log10_p", "r2"}}}``: the numbers of the test, whatever its outcome (``diagnose --json``'s
        ``residual``)."""
        chans = {}
        for name, r in self.channels.items():
            d = self.strongest(name)
            chans[name] = {"ratio": _num(r), "rmse": _num(self.rmse[name]), "floor": _num(self.floor[name]),
                           "unit": self.units[name], "follows": d.family if d else None,
                           "log10_p": _num(d.log10_p) if d else None, "r2": _num(d.r2) if d else None,
                           "episode": _num(self.episode.get(name))}
        return {"ratio": _num(self.ratio), "consistent": self.consistent, "channels": chans}

    def to_json(self) -> dict:
        """``{"ratio", "where", "channels"}``: ``diagnose --json``'s ``unexplained`` object."""
        return {"ratio": _num(self.ratio), "where": [dict(w) for w in self.where],
                "channels": {k: _num(v) for k, v in self.channels.items()}}

    def levels(self) -> str:
        """Each channel's RMS error against its own noise floor, in words."""
        return ", ".join(f"{k} {self.rmse[k]:.3g} {self.units[k]} against a noise floor of {self.floor[k]:.2g} "
                         f"{self.units[k]} ({v:.3g}x)" for k, v in self.channels.items())

    def words(self) -> str:
        """"the model still fails: the error is 13x the noise, 80 % of it between 9.0 s and 15.0 s; ..." or,
        when consistent, why the residual counts as noise."""
        if self.consistent:
            above = [k for k, v in self.channels.items() if v > rule.NOISE_RATIO]
            if not above:
                return f"the residual is at the noise floor ({self.levels()})"
            return (f"the residual is above the sensor's floor ({self.levels()}) but follows no function of the "
                    "input (direction, speed, voltage, current, acceleration, angle, time, reversals): a "
                    "disturbance or noise the floor does not count, not missing physics")
        text = f"the model still fails: the error is {self.ratio:.3g}x the noise"
        if len(self.channels) > 1:
            text += f" ({self.levels()})"
        if self.where:
            text += ", " + "; ".join(_where_words(w) for w in self.where)
        return text


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _fmt(v: float) -> str:
    return f"{v:.2g}" if abs(v) < 10 else f"{v:.0f}"


def _where_words(w: dict) -> str:
    pct = f"{100 * w['share']:.0f} %"
    p = w["pattern"]
    unit = w.get("unit", "")
    if p == "time":
        return f"{pct} of it between {w['from']:.1f} s and {w['to']:.1f} s"
    if p in ("speed", "voltage", "current", "acceleration"):
        what = {"speed": "|speed|", "voltage": "|u|", "current": "|current|", "acceleration": "|acceleration|"}[p]
        return (f"{pct} of it at {what} from {_fmt(w['from'])} to {_fmt(w['to'])} {unit} "
                f"({100 * w['samples']:.0f} % of the samples)")
    if p == "reversal":
        return (f"{pct} of it within {w['within']:.2g} s of the {w['reversals']} reversals of the direction "
                f"({100 * w['samples']:.0f} % of the samples)")
    if p == "direction":
        return (f"{pct} of it a mean error that differs with the direction ({w['forward_mean']:+.3g} {unit} "
                f"forwards, {w['backward_mean']:+.3g} backwards)")
    if p == "speed_squared":
        return f"{pct} of it growing with omega |omega| (the square of the speed)"
    if p == "angle":
        return f"{pct} of it repeating {w['periods_per_rev']} time(s) per turn of the shaft"
    if p == "resolution":
        return (f"{pct} of it the rounding of an encoder of {w['seen']:g} counts/rev, coarser than the declared "
                f"{w['declared']:g} (every count change is a multiple of {w['declared'] / w['seen']:g}; "
                f"dBIC {w['delta_bic']:+.0f})")
    return f"{pct} of it in pattern {p}"


def _excess(chans: list[Channel]) -> np.ndarray:
    """Excess squared error per sample over all channels, each in units of its mean noise variance."""
    x = np.zeros(chans[0].e.size)
    for c in chans:
        s2 = float(np.mean(c.sigma ** 2))
        if s2 > 0:
            x += (c.e ** 2 - c.sigma ** 2) / s2
    return x


def check(chans: list[Channel], features: dict[str, np.ndarray], *, t, u, omega, theta=None, current=None,
          units: dict | None = None, resolution: dict | None = None) -> ResidualCheck:
    """Judge the residuals ``chans`` against their floors and ``features`` (:func:`model_features`), and
    find where they fail (the other arguments as for :func:`where`). ``resolution`` is a ``where`` entry
    for an encoder coarser than the model assumes (:func:`check_residual`): the residual is then not the
    noise whatever the test says, and the entry comes first."""
    deps, eps, failing = {}, {}, []
    t = np.asarray(t, dtype=float)
    ts = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    moving = _moving(np.asarray(omega, dtype=float))
    for c in chans:
        st = max(1, int(c.stride))
        deps[c.name] = input_dependence(c.e[::st], {k: v[::st] for k, v in features.items()})
        strong = [d for d in deps[c.name] if rule.follows_input(d.log10_p, d.r2)]
        eps[c.name] = episodes(c.e, ts, moving)
        top = strong[0] if strong else None
        if not rule.residual_is_noise(c.ratio, top.log10_p if top else 0.0, top.r2 if top else 0.0,
                                      eps[c.name][0]):
            failing.append((c, strong))
    found = [resolution] if resolution is not None else []
    if failing:
        # the patterns of the failing channels, the strongest evidence first, each once; an episode is a time
        ranked = sorted((d for _, strong in failing for d in strong), key=lambda d: (d.log10_p, -d.F))
        names = list(dict.fromkeys(d.family for d in ranked))
        if any(rule.is_episode(eps[c.name][0]) for c, _ in failing) and "time" not in names:
            names.insert(0, "time")
        first = chans[0]
        found += where(names, t, u, omega, first.e, first.sigma, excess=_excess(chans), theta=theta,
                       current=current, units=units)
    return ResidualCheck(level(chans), not failing and resolution is None, found, {c.name: c.ratio for c in chans},
                         deps, {c.name: c.rmse for c in chans}, {c.name: c.floor for c in chans},
                         {c.name: c.unit for c in chans}, {k: v[0] for k, v in eps.items()})


def check_residual(data, fit, counts_per_rev: float | None = None,
                   coarser: tuple[float, float] | None = None) -> ResidualCheck:
    """The final residual of ``fit`` against the noise of ``data`` (the measurement it was fitted on:
    a :class:`~labkit.measurement.data.Data`, or a ``TorqueData`` with an inverse-dynamics fit).

    ``counts_per_rev`` is the resolution the model assumes (:func:`speed_floor`; default the declared).
    ``coarser`` = ``(counts/rev the data show, dBIC of their lattice)`` when the data's counts move in
    steps of several declared counts and no part of the model accounts for it
    (:func:`labkit.discovery.search.diagnose` reads it from the lattice,
    :func:`labkit.discovery.rule.lattice_delta_bic`): the declared sensor cannot leave such a residual,
    so it is not the noise, and the first ``where`` entry is ``{"pattern": "resolution", "declared",
    "seen", "share"}`` (the share of the excess the coarser rounding accounts for)."""
    if hasattr(data, "tau"):
        return _torque_check(data, fit)
    pred = fit.prediction
    chans = channels_of(data, fit, counts_per_rev)
    current = pred.get("i")
    theta = pred.get("theta")
    feats = model_features(data.t, data.u, pred["omega"], theta, current)
    resolution = None
    if coarser is not None:
        seen, dbic = coarser
        speed = chans[0]
        coarse = speed_floor(data, pred["omega"], seen)
        excess = float(np.mean(speed.e ** 2 - speed.sigma ** 2))
        share = float(np.mean(coarse ** 2 - speed.sigma ** 2)) / excess if excess > 0 else 1.0
        resolution = {"pattern": "resolution", "share": float(f"{min(1.0, max(0.0, share)):.4g}"),
                      "declared": float(counts_per_rev or data.counts_per_rev), "seen": float(seen),
                      "delta_bic": float(f"{dbic:.4g}"), "unit": "counts/rev"}
    return check(chans, feats, t=data.t, u=data.u, omega=pred["omega"], theta=theta, current=current,
                 resolution=resolution)


def _torque_check(data, fit) -> ResidualCheck:
    """The same test on a torque-input fit: the torque residual on the moving samples, its floor from
    the residual itself (:func:`torque_floor`), the filtered speed and angle as the model's states."""
    from labkit.fitting import torque_input as idim

    p = idim.prepared(data)
    m = p.moving
    e = np.asarray(fit.residuals, dtype=float)[: int(m.sum())]
    chan = Channel("torque", data.units["tau"], e, np.full(e.size, torque_floor(e, data.sample_time, p.fc)))
    units = {"speed": "m/s", "acceleration": "m/s^2"} if data.axis == "linear" else {}
    theta = p.th[m] if data.axis == "rotary" else None
    t, w = data.t[m], p.w[m]
    return check([chan], model_features(t, None, w, theta), t=t, u=None, omega=w, theta=theta, units=units)
