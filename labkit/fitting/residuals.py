"""Model against measurement: error measures, residual analysis and how to read it.

Conventions follow the MATLAB System Identification Toolbox (REFERENCE.md):

* :func:`fit_percent` is ``compare``'s fit, ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``
  (NRMSE), of a *simulation* (the model is run from the input alone, never
  corrected with measured outputs).
* :func:`autocorrelation` and :func:`cross_correlation` are ``resid``'s tests:
  a good model leaves residuals that are white (no autocorrelation beyond
  lag 0) and uncorrelated with past inputs; both are drawn with the 99 %
  confidence band ``+/- 2.576 / sqrt(N)`` of white noise.

:func:`residual_table` groups the residuals by speed, sign of speed, shaft
angle, input voltage, acceleration and time, and :func:`read_patterns` turns
the table into sentences about what each pattern usually means.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

#: two-sided 99 % quantile of the standard normal distribution
Z99 = 2.5758293035489


def rmse(y, yhat) -> float:
    """Root-mean-square error ``sqrt(mean((y - yhat)^2))`` (same unit as ``y``)."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    return float(np.sqrt(np.mean((y - yhat) ** 2)))


def fit_percent(y, yhat) -> float:
    """NRMSE fit [%], as MATLAB ``compare``: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    100 % is a perfect fit, 0 % is no better than the mean of the data, and it
    is negative for a model worse than the mean.
    """
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


def autocorrelation(e, max_lag: int = 25) -> tuple[np.ndarray, np.ndarray, float]:
    """Normalised autocorrelation of residuals ``e`` at lags 0..max_lag, and the 99 % bound.

    Returns ``(lags, r, bound)`` with ``r[0] = 1`` and ``bound = 2.576 / sqrt(N)``:
    for white residuals 99 % of the ``r[k]``, k >= 1, fall inside ``+/- bound``.
    """
    e = np.asarray(e, dtype=float) - np.mean(e)
    n = e.size
    max_lag = int(min(max_lag, n - 1))
    c0 = float(np.dot(e, e))
    if c0 == 0.0:
        r = np.zeros(max_lag + 1)
        r[0] = 1.0
    else:
        r = np.array([np.dot(e[: n - k], e[k:]) / c0 for k in range(max_lag + 1)])
    return np.arange(max_lag + 1), r, Z99 / math.sqrt(n)


def cross_correlation(e, u, max_lag: int = 25) -> tuple[np.ndarray, np.ndarray, float]:
    """Normalised cross-correlation of residuals with the input, ``r_eu(k) ~ E[e(t) u(t-k)]``.

    Lags -max_lag..max_lag; positive lags mean the input *before* the residual,
    which is what a wrong model of the dynamics leaves. The 99 % bound
    ``2.576 / sqrt(N)`` holds for white residuals (MATLAB ``resid`` uses the same
    form for its default test).
    """
    e = np.asarray(e, dtype=float) - np.mean(e)
    u = np.asarray(u, dtype=float) - np.mean(u)
    n = e.size
    max_lag = int(min(max_lag, n - 1))
    den = math.sqrt(float(np.dot(e, e)) * float(np.dot(u, u)))
    lags = np.arange(-max_lag, max_lag + 1)
    if den == 0.0:
        return lags, np.zeros(lags.size), Z99 / math.sqrt(n)
    r = np.empty(lags.size)
    for j, k in enumerate(lags):
        if k >= 0:
            r[j] = np.dot(e[k:], u[: n - k]) / den
        else:
            r[j] = np.dot(e[: n + k], u[-k:]) / den
    return lags, r, Z99 / math.sqrt(n)


def effective_samples(e, max_lag: int = 1) -> float:
    """Effective number of independent residuals, ``N / (1 + 2 sum_k rho_k)``.

    The autocorrelations ``rho_1 .. rho_L`` (``L = max_lag``, each taken as >= 0:
    negative correlation is not counted as extra information) are summed, and the
    tail beyond ``L`` is continued geometrically with ratio ``rho_1``
    (``2 rho_L rho_1 / (1 - rho_1)``). For ``max_lag = 1`` this is exactly the AR(1)
    correction ``N (1 - rho1) / (1 + rho1)`` used for the information criterion of
    :mod:`labkit.discovery.search`; a larger ``max_lag`` also counts
    correlation an AR(1) model misses (e.g. the smoothing window of a derived speed).
    """
    e = np.asarray(e, dtype=float)
    n = e.size
    if int(max_lag) < 1:
        raise ValueError(f"max_lag must be at least 1, got {max_lag!r}.")
    _, r, _ = autocorrelation(e, int(max_lag))
    rho = np.clip(r[1:], 0.0, 0.999)
    r1 = float(rho[0])
    factor = 1.0 + 2.0 * float(np.sum(rho)) + 2.0 * float(rho[-1]) * r1 / (1.0 - r1)
    return max(2.0, n / factor)


# ----------------------------------------------------------------------------- residual table

@dataclass
class Comparison:
    """A measurement and a model's simulation of it, with the residual ``e = y - yhat``."""

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray          # measured speed [rad/s]
    yhat: np.ndarray       # simulated speed [rad/s]
    theta: np.ndarray | None = None   # measured angle [rad]
    name: str = "model"

    @property
    def e(self) -> np.ndarray:
        return self.y - self.yhat

    @property
    def rmse(self) -> float:
        return rmse(self.y, self.yhat)

    @property
    def fit_percent(self) -> float:
        return fit_percent(self.y, self.yhat)

    @property
    def acceleration(self) -> np.ndarray:
        """Measured acceleration [rad/s^2] (zero-phase Savitzky-Golay, ~100 ms)."""
        return smooth_derivative(self.t, self.y)


def smooth_derivative(t, y, window_s: float = 0.1) -> np.ndarray:
    """Zero-phase Savitzky-Golay derivative of ``y`` (2nd order, window ``window_s`` [s])."""
    from scipy.signal import savgol_filter

    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t)))
    w = max(5, int(round(window_s / dt)) | 1)
    if w > t.size:
        return np.gradient(np.asarray(y, dtype=float), t)
    return savgol_filter(np.asarray(y, dtype=float), w, 2, deriv=1, delta=dt, mode="interp")


def residual_table(c: Comparison, bins: int = 8) -> dict[str, pd.DataFrame]:
    """Mean and RMS residual against each explanatory variable.

    Returns a dict ``variable -> DataFrame[center, mean, rms, n]`` for ``speed``
    [rad/s], ``sign`` (of speed: -1, 0, +1), ``angle`` [rad, mod 2 pi], ``voltage``
    [V], ``acceleration`` [rad/s^2] and ``time`` [s].
    """
    e = c.e
    yabs = max(float(np.max(np.abs(c.y))), 1e-9)
    still = np.abs(c.yhat) < 0.02 * yabs
    sign = np.where(still, 0.0, np.sign(c.yhat))
    variables = {
        "speed": c.y,
        "voltage": c.u,
        "acceleration": c.acceleration,
        "time": c.t,
    }
    out: dict[str, pd.DataFrame] = {}
    for name, x in variables.items():
        edges = np.quantile(x, np.linspace(0, 1, bins + 1)) if name != "time" else np.linspace(x[0], x[-1], bins + 1)
        out[name] = _binned(x, e, np.unique(edges))
    rows = []
    for s in (-1.0, 0.0, 1.0):
        m = sign == s
        if m.any():
            rows.append({"center": s, "mean": float(e[m].mean()), "rms": float(np.sqrt(np.mean(e[m] ** 2))),
                         "n": int(m.sum())})
    out["sign"] = pd.DataFrame(rows)
    if c.theta is not None:
        ang = np.mod(c.theta, 2 * math.pi)
        out["angle"] = _binned(ang, e, np.linspace(0, 2 * math.pi, 13))
    return out


def _binned(x, e, edges) -> pd.DataFrame:
    rows = []
    if edges.size < 2:
        return pd.DataFrame({"center": [float(x.mean())], "mean": [float(e.mean())],
                             "rms": [float(np.sqrt(np.mean(e ** 2)))], "n": [e.size]})
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
    for b in range(edges.size - 1):
        m = idx == b
        if m.sum() == 0:
            continue
        rows.append({"center": float(0.5 * (edges[b] + edges[b + 1])), "mean": float(e[m].mean()),
                     "rms": float(np.sqrt(np.mean(e[m] ** 2))), "n": int(m.sum())})
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- reading the patterns

#: What each residual pattern typically means (shown in notebook 07 and by ``labkit diagnose``).
PATTERN_MEANINGS = {
    "white": "Residuals inside the 99 % band at every lag: the model explains everything but the noise.",
    "autocorrelated": "Residuals correlated over many samples: a slow, systematic error; some physics is missing "
                      "(the lag at which the correlation dies is the time scale of the missing effect).",
    "quantised": "The measured speed takes only whole multiples of one step: it is computed from encoder counts "
                 "per sample (encoder_quantization); the model's smooth speed cannot follow the staircase.",
    "negative_lag1": "A strong negative lag-1 autocorrelation (about -0.5): the data jump between neighbouring "
                     "levels, as a speed computed from encoder counts per sample does (encoder_quantization).",
    "input_correlated": "Residuals correlated with past inputs: the dynamics (gain, time constant, delay) are "
                        "wrong; a peak at a small positive lag points to a delay.",
    "by_sign": "The same sign of mean residual whichever way the shaft turns (the model is too slow one way "
               "and too fast the other): a constant torque pushes one way (load_torque) or the Coulomb friction "
               "differs between the directions (asymmetric_friction).",
    "direction_slope": "Residuals that grow with |speed| differently in the two directions: the viscous friction "
                       "differs with the direction of motion (asymmetric_friction).",
    "near_zero_speed": "Large residuals only near zero speed: stiction (breakaway torque above Coulomb) or a "
                       "driver deadband.",
    "high_voltage": "Residuals that grow at high |u| (the data fall short of the model): the driver saturates "
                    "(voltage_saturation).",
    "acceleration": "Residuals proportional to the acceleration: a delay (model moves first) or a current limit "
                    "(the data accelerate at a capped rate in big transients).",
    "angle": "Residuals that repeat with the shaft angle: a position-dependent torque (position_ripple: "
             "unbalanced load, cogging).",
    "time": "Residuals that drift along the run: something changes with time, e.g. the winding heating up "
            "(thermal_drift).",
}


def lattice_step(y, tol: float = 1e-3) -> float | None:
    """The step ``q`` if (nearly) every value of ``y`` is a whole multiple of it, else ``None``.

    A speed computed from encoder counts per sample takes only the values
    ``n q`` with ``q = 2 pi / (cpr T_s)``; a measured speed with noise does not.
    """
    y = np.asarray(y, dtype=float)
    vals = np.unique(np.round(y, 9))
    if vals.size < 3 or vals.size > y.size / 5:
        return None
    d = np.diff(vals)
    q = float(np.min(d[d > 1e-9])) if np.any(d > 1e-9) else 0.0
    if q <= 0:
        return None
    k = y / q
    return q if float(np.mean(np.abs(k - np.round(k)) < tol * max(1.0, float(np.max(np.abs(k)))))) > 0.99 else None


def read_patterns(c: Comparison) -> list[tuple[str, str]]:
    """Look at the residuals of ``c`` and say which patterns show, most telling first.

    Returns a list of ``(pattern, sentence)``; the sentences come from
    :data:`PATTERN_MEANINGS` with the measured numbers added.
    """
    e = c.e
    n = e.size
    total = float(np.sqrt(np.mean(e ** 2))) or 1e-12
    found: list[tuple[float, str, str]] = []
    step = lattice_step(c.y)
    if step is not None:
        found.append((20.0, "quantised", f"every measured speed is a multiple of {step:.4g} rad/s. "
                      + PATTERN_MEANINGS["quantised"]))
    lags, r, bound = autocorrelation(e, 25)
    outside = int(np.sum(np.abs(r[1:]) > bound))
    if r[1] < -0.3:
        # nothing but a quantised measurement does this: it goes first
        found.append((10.0, "negative_lag1",
                      f"lag-1 autocorrelation {r[1]:.2f}. " + PATTERN_MEANINGS["negative_lag1"]))
    elif outside > 2:
        found.append((1.0 + outside / 25, "autocorrelated",
                      f"{outside} of 25 lags outside the 99 % band (lag 1: {r[1]:.2f}). "
                      + PATTERN_MEANINGS["autocorrelated"]))
    else:
        found.append((0.5, "white", PATTERN_MEANINGS["white"]))
    xl, xr, xb = cross_correlation(e, c.u, 25)
    pos = xl > 0
    peak = int(xl[pos][np.argmax(np.abs(xr[pos]))])
    if np.max(np.abs(xr[pos])) > xb:
        found.append((min(3.0, 1.0 + float(np.max(np.abs(xr[pos]))) / xb / 10), "input_correlated",
                      f"largest input cross-correlation {float(np.max(np.abs(xr[pos]))):.2f} at lag {peak} "
                      f"(band {xb:.2f}). " + PATTERN_MEANINGS["input_correlated"]))
    tab = residual_table(c)
    sg = tab["sign"].set_index("center")
    if {-1.0, 1.0} <= set(sg.index):
        mf, mb = float(sg.loc[1.0, "mean"]), float(sg.loc[-1.0, "mean"])
        if np.sign(mf) == np.sign(mb) and min(abs(mf), abs(mb)) > 0.3 * total:
            found.append((min(abs(mf), abs(mb)) / total, "by_sign",
                          f"mean residual {mf:+.3g} rad/s turning forwards, {mb:+.3g} backwards. "
                          + PATTERN_MEANINGS["by_sign"]))
        slopes = []
        for sgn in (1.0, -1.0):
            m = np.sign(c.yhat) == sgn
            if m.sum() > 10 and np.ptp(np.abs(c.y[m])) > 0:
                slopes.append(np.polyfit(np.abs(c.y[m]), sgn * e[m], 1)[0])
        if len(slopes) == 2:
            diff = abs(slopes[0] - slopes[1]) * float(np.max(np.abs(c.y)))
            if diff > 0.5 * total:
                found.append((diff / total / 2, "direction_slope",
                              f"residual per rad/s of |speed|: {slopes[0]:+.3g} forwards, {slopes[1]:+.3g} "
                              "backwards. " + PATTERN_MEANINGS["direction_slope"]))
    sp = tab["speed"]
    yabs = np.abs(c.y)
    slow = yabs < 0.1 * max(float(yabs.max()), 1e-9)
    if slow.any() and (~slow).any():
        rs, rf = float(np.sqrt(np.mean(e[slow] ** 2))), float(np.sqrt(np.mean(e[~slow] ** 2)))
        if rs > 1.5 * rf:
            found.append((rs / rf / 2, "near_zero_speed",
                          f"RMS residual {rs:.3g} rad/s below 10 % of full speed vs {rf:.3g} above. "
                          + PATTERN_MEANINGS["near_zero_speed"]))
    del sp
    ua = np.abs(c.u)
    hi = ua > 0.75 * max(float(ua.max()), 1e-9)
    if hi.any() and (~hi).any():
        rh = float(np.mean(e[hi] * np.sign(c.u[hi])))
        if abs(rh) > 0.5 * total and rh < 0:
            found.append((abs(rh) / total, "high_voltage",
                          f"at |u| > {0.75 * ua.max():.1f} V the data are {abs(rh):.3g} rad/s slower than the "
                          "model. " + PATTERN_MEANINGS["high_voltage"]))
    acc = c.acceleration
    if np.std(acc) > 0:
        ca = float(np.corrcoef(acc, e)[0, 1])
        if abs(ca) > 0.3:
            found.append((abs(ca) * 2, "acceleration", f"correlation with acceleration {ca:+.2f}. "
                          + PATTERN_MEANINGS["acceleration"]))
    if "angle" in tab and len(tab["angle"]) > 3:
        amp = float(tab["angle"]["mean"].max() - tab["angle"]["mean"].min())
        if amp > 0.8 * total:
            found.append((amp / total, "angle", f"mean residual varies by {amp:.3g} rad/s with the angle. "
                          + PATTERN_MEANINGS["angle"]))
    tt = tab["time"]
    if len(tt) > 3:
        first, last = float(tt["rms"].iloc[: len(tt) // 2].mean()), float(tt["rms"].iloc[len(tt) // 2:].mean())
        if last > 1.5 * first:
            found.append((last / first / 2, "time", f"RMS residual {first:.3g} rad/s in the first half, "
                          f"{last:.3g} in the second. " + PATTERN_MEANINGS["time"]))
    del n
    found.sort(key=lambda x: -x[0])
    return [(k, s) for _, k, s in found]


# ----------------------------------------------------------------------------- plots

def plot_overlay(ax, c: Comparison, others: dict | None = None) -> dict:
    """Measured and simulated speed against time; returns the line artists by label."""
    lines = {"measured": ax.plot(c.t, c.y, lw=0.6, color="0.5", label="measured")[0],
             c.name: ax.plot(c.t, c.yhat, lw=1.0, label=f"{c.name} (fit {c.fit_percent:.1f} %)")[0]}
    for label, yhat in (others or {}).items():
        lines[label] = ax.plot(c.t, yhat, lw=1.0, label=label)[0]
    ax.set_xlabel("t [s]")
    ax.set_ylabel("omega [rad/s]")
    _legend_above(ax)
    return lines


def _legend_above(ax) -> None:
    """The axes' legend above its top edge (9 pt): at 9 pt, inside, it lay on the measured curve."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=9, frameon=False, borderaxespad=0.2)


def plot_residuals(axes, c: Comparison, where: list[dict] | None = None) -> dict:
    """Residual panels: time, speed, sign of speed, angle, voltage, acceleration,
    autocorrelation and input cross-correlation (at least 8 axes). Returns artists by panel.

    ``where`` (the ``where`` entries of :class:`labkit.discovery.unexplained.ResidualCheck`: where the
    residual is not the noise) shades those regions on their panels (:func:`mark_where`); the shaded
    artists are returned under ``"where"``.
    """
    axes = list(np.ravel(axes))
    e = c.e
    art = {}
    panels = [("time", c.t, "t [s]"), ("speed", c.y, "omega [rad/s]"), ("voltage", c.u, "u [V]"),
              ("acceleration", c.acceleration, "domega/dt [rad/s^2]")]
    for ax, (name, x, label) in zip(axes[:4], panels):
        art[name] = ax.plot(x, e, ".", ms=1.5, alpha=0.5)[0]
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel(label)
        ax.set_ylabel("residual [rad/s]")
    tab = residual_table(c)
    ax = axes[4]
    sg = tab["sign"]
    art["sign"] = ax.bar(sg["center"], sg["mean"], width=0.6, yerr=sg["rms"] / np.sqrt(sg["n"]), capsize=3)
    ax.set_xticks([-1, 0, 1], ["backwards", "still", "forwards"])
    ax.set_ylabel("mean residual [rad/s]")
    ax.axhline(0, color="k", lw=0.5)
    ax = axes[5]
    if c.theta is not None:
        art["angle"] = ax.plot(np.mod(c.theta, 2 * math.pi), e, ".", ms=1.5, alpha=0.5)[0]
        ax.set_xlabel("shaft angle mod 2 pi [rad]")
    else:
        ax.text(0.5, 0.5, "no angle recorded", ha="center", transform=ax.transAxes)
    ax.axhline(0, color="k", lw=0.5)
    ax.set_ylabel("residual [rad/s]")
    lags, r, b = autocorrelation(e, 25)
    ax = axes[6]
    art["autocorrelation"] = ax.stem(lags, r)
    ax.axhspan(-b, b, color="C1", alpha=0.2, label="99 % band")
    ax.set_xlabel("lag [samples]")
    ax.set_ylabel("residual autocorrelation")
    xl, xr, xb = cross_correlation(e, c.u, 25)
    ax = axes[7]
    art["cross_correlation"] = ax.stem(xl, xr)
    ax.axhspan(-xb, xb, color="C1", alpha=0.2)
    ax.set_xlabel("lag [samples]\n(input before residual > 0)")   # two lines: one was cut at the figure's edge
    ax.set_ylabel("cross-corr. with u")
    if where:
        art["where"] = mark_where(axes, c, where)
    return art


#: the panel of :func:`plot_residuals` each ``where`` pattern is drawn on
WHERE_PANELS = {"time": 0, "reversal": 0, "speed": 1, "speed_squared": 1, "voltage": 2, "current": 2,
                "acceleration": 3, "direction": 4, "angle": 5}


def mark_where(axes, c: Comparison, where: list[dict]) -> list:
    """Shade on the residual panels of :func:`plot_residuals` the regions where the residual is not the
    noise: a ``time`` range, the windows after each start, stop or ``reversal``, a ``speed``, ``voltage`` or
    ``acceleration``
    range (both signs: the ranges are of magnitudes), and a note on the panel of a pattern without a
    range (``direction``, ``speed_squared``, ``angle``, ``current``); each labelled with its share of the
    excess squared error. Returns the artists."""
    axes = list(np.ravel(axes))
    out = []
    for w in where:
        p = w.get("pattern")
        if p not in WHERE_PANELS:
            continue
        ax = axes[WHERE_PANELS[p]]
        label = f"{p}: {100 * float(w.get('share', 0.0)):.0f} % of the excess"
        if p == "time":
            out.append(ax.axvspan(w["from"], w["to"], color="C3", alpha=0.15, label=label))
        elif p == "reversal":
            # the windows after each start, stop or reversal of the model's motion
            moving = np.abs(c.yhat) > 0.02 * max(float(np.max(np.abs(c.yhat))), 1e-12)
            state = np.where(moving, np.sign(c.yhat), 0.0)
            for j, k in enumerate(np.flatnonzero(np.diff(state) != 0) + 1):
                out.append(ax.axvspan(c.t[k], c.t[k] + w["within"], color="C4", alpha=0.2,
                                      label=label if j == 0 else None))
        elif p in ("speed", "voltage", "acceleration") and "from" in w:
            for sign in (1.0, -1.0):
                lo, hi = sorted((sign * w["from"], sign * w["to"]))
                out.append(ax.axvspan(lo, hi, color="C3", alpha=0.15, label=label if sign > 0 else None))
        else:
            out.append(ax.text(0.02, 0.95, label, transform=ax.transAxes, va="top", fontsize=9,
                               color="C3"))
            continue
        _legend_above(ax)
    return out
