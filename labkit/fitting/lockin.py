"""Gain and phase of a measured run at one frequency (lock-in), and from a chirp (spectral estimate).

**Lock-in.** During a stepped-sine segment at frequency ``f`` both the input ``u_k`` and the output
``y_k`` (the encoder speed) are fitted by least squares with ``c0 + c1 t + a cos(2 pi f t) + b sin(2 pi f t)``
-- correlation with the reference sine and cosine, with the offset and a slow drift taken out. Each
signal's complex amplitude is ``a - j b``; the plant's response is ``H = Y / U``. Least squares needs
no whole number of periods in the window (at 50 ms a period is rarely a whole number of samples),
and anything not at ``f`` (the encoder's rounding, other harmonics) averages out.

**Confidence interval.** The segment is cut into blocks of whole periods and ``H`` is estimated in
each; the spread of the blocks around the whole-segment estimate gives the standard error
(``std / sqrt(n_blocks)``) and, with Student's t for ``n_blocks - 1`` degrees of freedom, a 95 %
interval on the gain [dB] and the phase [deg]. It covers what actually varies from period to
period: noise, encoder rounding, and a nonlinearity that makes the periods unequal.

**Chirp.** :func:`chirp_response` estimates ``H(f) = P_uy(f) / P_uu(f)`` from Welch's averaged
cross- and auto-spectra (``scipy.signal.csd``, ``welch``), with the coherence
``gamma^2 = |P_uy|^2 / (P_uu P_yy)``; the relative standard error of ``|H|`` and the phase
standard error [rad] are both ``sqrt((1 - gamma^2) / (2 n_d gamma^2))`` for ``n_d`` averages
(Bendat & Piersol, Random Data, 4th ed., Eq. 9.52 and 9.53).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from labkit.errors import ParameterError, SignalError


@dataclass(frozen=True)
class FrequencyPoint:
    """The response at one frequency.

    Attributes
    ----------
    frequency : float  [Hz]
    H : complex
        Output over input (e.g. [(rad/s)/V]).
    gain_db, phase_deg : float
        ``20 log10 |H|`` [dB] and ``angle H`` [deg] in (-180, 180].
    gain_ci_db, phase_ci_deg : float
        Half-widths of the 95 % confidence intervals [dB], [deg] (NaN: fewer than 2 blocks).
    input_amplitude, output_amplitude : float
        ``|U|``, ``|Y|`` (input and output units).
    blocks, periods : int, float
        Blocks used for the interval; periods in the segment.
    """

    frequency: float
    H: complex
    gain_db: float
    phase_deg: float
    gain_ci_db: float
    phase_ci_deg: float
    input_amplitude: float
    output_amplitude: float
    blocks: int
    periods: float

    def as_dict(self) -> dict:
        return {"frequency": self.frequency, "gain_db": self.gain_db, "phase_deg": self.phase_deg,
                "gain_ci_db": self.gain_ci_db, "phase_ci_deg": self.phase_ci_deg,
                "input_amplitude": self.input_amplitude, "output_amplitude": self.output_amplitude,
                "blocks": self.blocks, "periods": self.periods, "H_re": self.H.real, "H_im": self.H.imag}


def _arrays(t, u, y):
    arrs = []
    for name, x in (("t", t), ("u", u), ("y", y)):
        a = np.asarray(x, dtype=float)
        if a.ndim != 1:
            raise SignalError(f"{name} must be a 1-D array, got shape {a.shape!r}.")
        if not np.all(np.isfinite(a)):
            raise SignalError(f"{name} has a non-finite sample at index {int(np.flatnonzero(~np.isfinite(a))[0])}.")
        arrs.append(a)
    t, u, y = arrs
    if not (t.size == u.size == y.size):
        raise SignalError(f"t, u and y must have one length, got {t.size}, {u.size}, {y.size}.")
    return t, u, y


def amplitudes(t, signals, frequency: float) -> np.ndarray:
    """Complex amplitudes ``a - j b`` of each row of ``signals`` at ``frequency`` [Hz] by least squares
    on ``c0 + c1 (t - mean t) + a cos + b sin`` (module docstring)."""
    t = np.asarray(t, dtype=float)
    w = 2 * math.pi * frequency
    X = np.column_stack([np.ones_like(t), t - t.mean(), np.cos(w * t), np.sin(w * t)])
    coef, *_ = np.linalg.lstsq(X, np.asarray(signals, dtype=float).T, rcond=None)
    return coef[2] - 1j * coef[3]


def lockin(t, u, y, frequency: float, *, blocks: int | None = None, confidence: float = 0.95) -> FrequencyPoint:
    """The response ``y/u`` at ``frequency`` [Hz] from one stepped-sine segment (module docstring).

    Parameters
    ----------
    t, u, y : arrays
        Sample times [s], input and output of the segment (the transient after the frequency
        changed already cut off).
    frequency : float
        The excitation's frequency [Hz].
    blocks : int, optional
        Number of blocks for the confidence interval (default: one per whole period, at most 20).
    confidence : float
        Level of the interval (default 0.95).
    """
    from scipy import stats

    t, u, y = _arrays(t, u, y)
    if isinstance(frequency, bool) or not isinstance(frequency, (int, float)) or not frequency > 0:
        raise ParameterError(f"frequency must be a positive number of Hz, got {frequency!r}.")
    if t.size < 8:
        raise SignalError(f"a segment of {t.size} samples is too short for a lock-in estimate; record longer.")
    span = float(t[-1] - t[0]) + float(np.median(np.diff(t)))
    periods = span * frequency
    if periods < 1.0:
        raise SignalError(f"the segment covers {periods:.2f} periods of {frequency:g} Hz; it needs at least one "
                          f"(record at least {1 / frequency:.3g} s).")
    U, Y = amplitudes(t, np.vstack([u, y]), frequency)
    if abs(U) == 0:
        raise SignalError(f"the input has no component at {frequency:g} Hz: is this the right segment?")
    H = Y / U
    nb = min(int(periods), 20, t.size // 8) if blocks is None else int(blocks)
    gain_ci = phase_ci = math.nan
    used = 0
    if nb >= 2:
        edges = t[0] + span * np.arange(nb + 1) / nb
        Hb = []
        for k in range(nb):
            m = (t >= edges[k] - 1e-12) & (t < edges[k + 1] - 1e-12)
            if np.count_nonzero(m) >= 4:
                Ub, Yb = amplitudes(t[m], np.vstack([u[m], y[m]]), frequency)
                if abs(Ub) > 0:
                    Hb.append(Yb / Ub)
        used = len(Hb)
        if used >= 2:
            rel = np.asarray(Hb) / H                     # each block relative to the whole estimate
            q = stats.t.ppf(0.5 + confidence / 2, used - 1)
            se_log = np.std(np.log(np.abs(rel)), ddof=1) / math.sqrt(used)
            se_ph = np.std(np.angle(rel), ddof=1) / math.sqrt(used)
            gain_ci = float(20 / math.log(10) * q * se_log)
            phase_ci = float(math.degrees(q * se_ph))
    return FrequencyPoint(float(frequency), complex(H), float(20 * math.log10(abs(H))),
                          float(math.degrees(math.atan2(H.imag, H.real))), gain_ci, phase_ci,
                          float(abs(U)), float(abs(Y)), used, float(periods))


def sweep_response(df, *, settle: float = 0.5, column: str = "omega") -> list[FrequencyPoint]:
    """Lock-in estimates of every segment of a stepped-sine recording.

    ``df`` has columns ``t`` [s], ``u`` [V], ``column`` (default the encoder speed ``omega``) and
    ``f`` [Hz] (the excitation frequency of each sample, as :func:`labkit.hardware.axis.run_sweep`
    records it). The first ``settle`` seconds of each segment (the transient) are dropped.
    """
    for c in ("t", "u", "f", column):
        if c not in df:
            raise SignalError(f"the sweep recording has no column {c!r} (it has {list(df.columns)!r}).")
    t = np.asarray(df["t"], dtype=float)
    f = np.asarray(df["f"], dtype=float)
    u = np.asarray(df["u"], dtype=float)
    y = np.asarray(df[column], dtype=float)
    starts = np.flatnonzero(np.r_[True, np.diff(f) != 0])
    ends = np.r_[starts[1:], f.size]
    out = []
    for a, b in zip(starts, ends):
        if not f[a] > 0:
            continue
        m = np.arange(a, b)
        m = m[t[m] >= t[a] + settle]
        if m.size >= 8:
            out.append(lockin(t[m], u[m], y[m], float(f[a])))
    if not out:
        raise SignalError("no stepped-sine segment long enough in the recording (column f > 0, >= 8 samples).")
    return out


def delay_from_phase(f, H, tau: float, *, f_max: float | None = None) -> float:
    """The delay ``D`` [s] in a measured response ``H`` at ``f`` [Hz] beyond a first-order lag ``tau`` [s].

    The phase left after adding back the lag's ``arctan(2 pi f tau)`` is a pure delay's
    ``-360 f D`` degrees; ``D`` is its least-squares slope through the origin over ``f <= f_max``
    (default all points).
    """
    f = np.asarray(f, dtype=float)
    if isinstance(tau, bool) or not isinstance(tau, (int, float)) or not tau >= 0:
        raise ParameterError(f"tau must be a time constant >= 0 [s], got {tau!r}.")
    ph = np.degrees(np.unwrap(np.angle(np.asarray(H, dtype=complex))))     # along f, from the first point
    ph -= 360.0 * np.round(ph[0] / 360.0)                                   # a low-pass plant starts near 0
    excess = ph + np.degrees(np.arctan(2 * math.pi * f * tau))
    use = f <= (f_max if f_max is not None else np.inf)
    if np.count_nonzero(use) < 2:
        raise SignalError(f"fewer than two frequencies at or below f_max = {f_max!r} Hz.")
    slope = float(np.sum(f[use] * excess[use]) / np.sum(f[use] ** 2))     # [deg/Hz]
    return -slope / 360.0


def sweep_file_response(path, *, settle: float = 0.6) -> list[FrequencyPoint]:
    """:func:`sweep_response` of a recorded sweep CSV (``labkit.hardware.axis.run_sweep``: the
    frequency in its ``setpoint`` column)."""
    from labkit.measurement.files import load_measurement

    df = load_measurement(path)
    if "setpoint" not in df:
        raise SignalError(f"{str(path)!r} has no setpoint column: it is not a recorded sweep (labkit sweep).")
    df = df.assign(f=df["setpoint"])
    return sweep_response(df, settle=settle)


@dataclass(frozen=True)
class SpectralEstimate:
    """A frequency response from a broadband run (chirp): arrays over ``frequency`` [Hz]."""

    frequency: np.ndarray
    H: np.ndarray
    coherence: np.ndarray
    gain_ci_db: np.ndarray
    phase_ci_deg: np.ndarray
    averages: int

    @property
    def gain_db(self) -> np.ndarray:
        return 20 * np.log10(np.abs(self.H))

    @property
    def phase_deg(self) -> np.ndarray:
        return np.degrees(np.unwrap(np.angle(self.H)))


def chirp_response(t, u, y, *, f_min: float, f_max: float, segment: float | None = None,
                   confidence: float = 0.95) -> SpectralEstimate:
    """``H = P_uy / P_uu`` between ``f_min`` and ``f_max`` [Hz] by Welch averaging (module docstring).

    ``segment`` [s]: length of the averaged windows (default: a quarter of the run, so about 7
    half-overlapping Hann windows), which sets the frequency resolution ``1 / segment``.
    """
    from scipy import signal, stats

    t, u, y = _arrays(t, u, y)
    dt = float(np.median(np.diff(t)))
    fs = 1.0 / dt
    nper = int(round((segment if segment else (t[-1] - t[0]) / 4) * fs))
    if nper < 16 or nper > t.size:
        raise SignalError(f"segment of {nper} samples: the run is too short for a spectral estimate (>= 16).")
    u0, y0 = u - u.mean(), y - y.mean()
    f, Puu = signal.welch(u0, fs, nperseg=nper)
    _, Pyy = signal.welch(y0, fs, nperseg=nper)
    _, Puy = signal.csd(u0, y0, fs, nperseg=nper)
    keep = (f >= f_min) & (f <= f_max) & (Puu > 0)
    f, Puu, Pyy, Puy = f[keep], Puu[keep], Pyy[keep], Puy[keep]
    H = Puy / Puu
    coh = np.clip(np.abs(Puy) ** 2 / (Puu * Pyy), 1e-12, 1.0)
    n_d = max(1, int((t.size - nper) // (nper // 2)) + 1)
    rel = np.sqrt((1 - coh) / (2 * n_d * coh))
    z = stats.norm.ppf(0.5 + confidence / 2)
    return SpectralEstimate(f, H, coh, 20 * np.log10(1 + z * rel), np.degrees(z * rel), n_d)
