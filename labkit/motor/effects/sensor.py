"""The measurement chain: what the encoder and the firmware's speed estimate report."""

from __future__ import annotations

import math

import numpy as np

from labkit.motor.effects.base import Effect, Param, register


@register
class EncoderQuantization(Effect):
    """Speed computed from few encoder counts per sample (the paper's Fig. 5 staircase).

    Physics
    -------
    The EMG30's encoder gives 360 counts per output-shaft turn. A firmware that
    reports speed as the counts gained in each sample period ``T_s`` can only
    report multiples of the resolution ``q``::

        c_k      = floor(theta(t_k + t_latch) cpr / 2 pi + phase)     (encoder counter)
        omega_k  = (c_k - c_(k-1)) 2 pi / (cpr T_s)                     (firmware speed)
        q        = 2 pi / (cpr T_s)    e.g. 1.75 rad/s at 360 counts and 10 ms

    The reported speed is also the *average* over the last period, so it lags
    the true speed by about ``T_s / 2``.

    Parameters
    ----------
    counts_per_rev : float
        Encoder counts per output-shaft revolution  [counts/rev]; 360 for the EMG30
        (depends on edge decoding). Fixed from the file's metadata, not fitted.
    count_phase : float
        Fractional count at the start of the run  [counts], in [0, 1): where the
        shaft sits between two encoder edges. Fitted.
    latch_offset : float
        Time from the logged sample instant to the moment the counter is read  [s]
        (interrupt latency; also absorbs a small lag of the model, e.g. an
        electrical time constant ``L_a / R_a`` that differs from the datasheet's).
        Typical +/-0.5 ms. Fitted.

    Residual signature
    ------------------
    The measured speed takes only the values ``n q``: a staircase at low speed,
    alternating between neighbouring levels at constant speed. The base
    model's residuals look like white noise of about ``q / sqrt(6)`` with a
    strongly negative lag-1 autocorrelation (about -0.5: each count that
    arrives late in one sample arrives early in the next) and the same size at
    every speed.

    How the comparison is made
    --------------------------
    The quantity the sensor really reports is the count. When this effect is
    fitted, the model's angle is fitted to the measured counts (the centre of
    each count interval, ``c_k + 1/2``), so that the model's own counter ticks
    when the real one does; the reported RMSE is then that of the speed *as the
    firmware computes it from the counts* (counts per sample times
    ``2 pi / (cpr T_s)``), for the model and the data alike.

    Confirm on the bench
    --------------------
    Divide the logged speeds by ``q``: they are whole numbers. Log the raw count
    at a higher rate, or time the encoder edges, and the staircase disappears.
    """

    name = "encoder_quantization"
    summary = "speed from few encoder counts per sample"
    parameters = (
        Param("counts_per_rev", "counts/rev", 360.0, (1.0, 1e6), (360.0, 360.0),
              "encoder counts per output-shaft turn (from the file's metadata)"),
        Param("count_phase", "counts", 0.5, (0.0, 1.0), (0.0, 1.0),
              "fractional encoder count at the start of the run"),
        Param("latch_offset", "s", 0.0, (-0.01, 0.01), (-5e-4, 5e-4),
              "time from the logged sample instant to the counter read"),
    )
    #: parameters set from the data, not fitted (see labkit.identification.fit)
    fixed = ("counts_per_rev",)
    #: fitted on the encoder counts rather than the speed (see labkit.identification.fit)
    fit_output = "counts"
    #: starting values tried by the fit (the count fit finds the phase from any start)
    start_grid = {"count_phase": (0.25, 0.75), "latch_offset": (0.0,)}

    def count_position(self, theta: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """Continuous counter position [counts] at the latch instants, from angle [rad] and speed [rad/s]."""
        cpr = self.values["counts_per_rev"]
        latched = np.asarray(theta) + self.values["latch_offset"] * np.asarray(omega)
        return latched * (cpr / (2 * math.pi)) + self.values["count_phase"]

    def sense(self, out: dict, *, counts_per_rev: int, dt: float) -> None:
        cpr = self.values["counts_per_rev"]
        c = np.floor(self.count_position(out["theta"], out["omega"]) + 1e-9)
        w = np.zeros_like(out["theta"], dtype=float)
        steps = np.diff(out["t"])
        w[1:] = np.diff(c) * (2 * math.pi / cpr) / steps
        out["omega"] = w
        out["counts"] = c.astype(np.int64)
