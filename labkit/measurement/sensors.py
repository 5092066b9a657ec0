"""The measurement path: what the file's speed column really is, and the same path for the model.

A model is compared with what was *measured*, so its simulated outputs go
through the same sensor path as the data before a residual is formed
(:func:`sense_like`). Three speed sensors occur (``Data.speed_sensor``):

``"measured"``
    The file's ``omega`` is a speed estimate with white noise (a tachometer, an
    edge-timing firmware). The model's speed is compared as it is.
``"counts per sample"``
    The file's ``omega`` is the count gained in each sample times
    ``q = 2 pi / (cpr T_s)`` (the paper's firmware, Fig. 5): it takes only values
    on that lattice, and it is the *average* speed over the last sample, so it
    lags the true speed by ``T_s / 2``. The model's speed is formed the same way,
    ``(theta_k - theta_(k-1)) / T_s`` from its angle; the rounding to whole counts
    is left as noise (its phase is unknown until ``encoder_quantization`` fits it).
    The resolution is the file's ``# counts_per_rev:`` when its lattice matches, else
    inferred from the lattice (:func:`infer_lattice`), which also gives the counts.
``"derived"``
    The file has only an angle (``theta`` or ``counts``); its speed is the
    zero-phase Savitzky-Golay derivative of the angle
    (:func:`derive_speed`). The model's angle goes
    through the very same differentiator, so the filter's smoothing (a 250 ms
    window at 50 ms sampling) is on both sides of the comparison.

A speed-only file gets its angle by integrating the speed
(``theta_source = "integrated"``): exact for a counts-per-sample speed, within
the noise's random walk otherwise; the angle-dependent ``position_ripple`` needs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: a speed is on a lattice when this fraction of its samples is within LATTICE_TOL q of a multiple of q
LATTICE_FRACTION = 0.98
#: tolerance [fraction of q]: covers a file written with 5-6 significant digits
LATTICE_TOL = 0.02
#: encoder resolutions considered plausible when inferring one [counts/rev]
CPR_RANGE = (4, 200_000)


@dataclass(frozen=True)
class Lattice:
    """Speed values on a regular lattice ``n q``: the trace of a counts-per-sample speed."""

    q: float                 # lattice step [rad/s] (= 2 pi / (cpr T_s))
    counts_per_rev: int      # implied resolution [counts/rev]
    levels: int              # distinct lattice levels used
    fraction: float          # share of samples on the lattice

    def describe(self, sample_time: float) -> str:
        return (f"speed on a lattice of q = {self.q:.6g} rad/s ({self.levels} levels): "
                f"{self.counts_per_rev} counts/rev at T_s = {sample_time:g} s")


def lattice_fraction(omega: np.ndarray, q: float) -> float:
    """Share of the samples within :data:`LATTICE_TOL` q of a whole multiple of ``q`` [rad/s]."""
    k = omega / q
    return float(np.mean(np.abs(k - np.round(k)) < LATTICE_TOL))


def infer_lattice(omega, sample_time: float) -> Lattice | None:
    """Infer a counts-per-sample lattice from the speed values alone, or ``None``.

    The smallest gap between distinct speed values is a candidate step ``q0``; the
    step is ``q0 / m`` for the smallest ``m`` (1-4) on which at least
    :data:`LATTICE_FRACTION` of the samples fall, refined by least squares on the
    levels. A noisy or smooth speed has about as many distinct values as samples
    and is never a lattice; nor is a lattice finer than 1e-4 of the largest speed
    or implying a resolution outside :data:`CPR_RANGE`. (The smallest gap of a noisy speed is
    no step its other values are multiples of: only about 2 x LATTICE_TOL of them fall on it.)
    """
    w = np.asarray(omega, dtype=float)
    peak = float(np.max(np.abs(w))) if w.size else 0.0
    if w.size < 20 or peak <= 0:
        return None
    vals = np.unique(np.abs(w[w != 0]))
    if vals.size < 1:
        return None
    # values that differ only by the file's rounding are one level
    vals = vals[np.concatenate([[True], np.diff(vals) > 1e-5 * peak])]
    gaps = np.diff(np.concatenate([[0.0], vals]))
    q0 = float(np.min(gaps[gaps > 1e-4 * peak])) if np.any(gaps > 1e-4 * peak) else 0.0
    if q0 <= 0:
        return None
    for m in (1, 2, 3, 4):
        q = q0 / m
        # refine the step on the low levels first (a gap of rounded values is off by the rounding,
        # which grows with the level), then on all
        for limit in (50.0, np.inf):
            sel = np.abs(w) <= limit * q
            k = np.round(w[sel] / q)
            if np.dot(k, k) > 0:
                q = float(np.dot(k, w[sel]) / np.dot(k, k))
        if lattice_fraction(w, q) < LATTICE_FRACTION:
            continue
        k = np.round(w / q)
        cpr = int(round(2 * math.pi / (q * sample_time)))
        if not CPR_RANGE[0] <= cpr <= CPR_RANGE[1]:
            return None
        return Lattice(q=q, counts_per_rev=cpr, levels=int(np.unique(k).size),
                       fraction=lattice_fraction(w, q))
    return None


def counts_from_lattice_speed(omega: np.ndarray, q: float) -> np.ndarray:
    """Encoder counts implied by a counts-per-sample speed: the running sum of ``round(omega / q)``."""
    c = np.round(np.asarray(omega, dtype=float) / q).astype(np.int64)
    c[0] = 0
    return np.cumsum(c)


def integrate_speed(t, omega) -> np.ndarray:
    """Angle [rad] from speed samples [rad/s] by the trapezoidal rule, starting at 0."""
    t = np.asarray(t, dtype=float)
    w = np.asarray(omega, dtype=float)
    th = np.zeros_like(w)
    th[1:] = np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))
    return th


def per_sample_speed(t, theta) -> np.ndarray:
    """Average speed over the last sample, ``(theta_k - theta_(k-1)) / (t_k - t_(k-1))`` [rad/s] (0 at k = 0)."""
    t = np.asarray(t, dtype=float)
    th = np.asarray(theta, dtype=float)
    w = np.zeros_like(th)
    w[1:] = np.diff(th) / np.diff(t)
    return w


def sense_like(data, out: dict, *, counts_effect: bool = False) -> None:
    """Pass simulated outputs ``out`` (at the sample times) through ``data``'s speed sensor, in place.

    ``data`` is a :class:`labkit.measurement.data.Data`; ``counts_effect`` says a
    fitted effect already reproduces the encoder counter (``encoder_quantization``),
    whose speed is then already a counts-per-sample speed.
    """
    kind = getattr(data, "speed_sensor", "measured")
    if kind == "counts per sample" and not counts_effect:
        out["omega"] = per_sample_speed(out["t"], out["theta"])
    elif kind == "derived":
        out["omega"] = derive_speed(out["t"], out["theta"])


def independent_stride(data) -> int:
    """Samples between nearly independent speed errors [samples]: the differentiator's window for a derived
    speed (each derived sample shares all but one angle sample with its neighbour, so the lag-1
    correlation of its noise is near 1 whatever the angle noise is), else 1. The effective sample
    size of a residual (:func:`labkit.fitting.residuals.effective_samples`) is taken on every
    ``stride``-th sample."""
    if getattr(data, "speed_sensor", "measured") != "derived":
        return 1
    return _savgol_window(float(np.median(np.diff(data.t)))) if data.t.size > 1 else 1


def _savgol_window(dt: float) -> int:
    w = int(round(0.05 / dt))
    w = max(5, w)
    return w if w % 2 else w + 1


def derive_speed(t: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Speed [rad/s] from angle samples [rad] by a zero-phase Savitzky-Golay differentiator.

    Fits a 2nd-order polynomial to a centred window of about 50 ms (at least 5
    samples) and takes its slope; being symmetric, the filter adds no delay.
    Assumes near-uniform sampling (the median step is used).
    """
    from scipy.signal import savgol_filter

    t = np.asarray(t, dtype=float)
    theta = np.asarray(theta, dtype=float)
    dt = float(np.median(np.diff(t)))
    w = _savgol_window(dt)
    if theta.size < w:
        return np.gradient(theta, t)
    return savgol_filter(theta, w, 2, deriv=1, delta=dt, mode="interp")
