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
    #: parameters set from the data, not fitted (see labkit.fitting.output_error)
    fixed = ("counts_per_rev",)
    #: fitted on the encoder counts rather than the speed, in two stages (see :meth:`fit_residual`);
    #: ``max_nfev`` None: the caller's budget. Stage 2 takes small steps: the angle is very sensitive.
    fit_stages = (
        ("counts", dict(diff_step=1e-3, ftol=1e-5, xtol=1e-5, gtol=1e-8, max_nfev=None)),
        ("interval", dict(diff_step=1e-5, ftol=1e-8, xtol=1e-8, gtol=1e-10, max_nfev=12)),
    )
    #: starting values tried by the fit (the count fit finds the phase from any start)
    start_grid = {"count_phase": (0.25, 0.75), "latch_offset": (0.0,)}

    @classmethod
    def fixed_from_data(cls, data) -> dict:
        # the resolution the data show: coarser than the declared one when the counts move in steps
        return {"counts_per_rev": float(getattr(data, "effective_counts_per_rev", None) or data.counts_per_rev)}

    def fit_residual(self, stage: str, pre: dict, data) -> np.ndarray:
        """Counter residuals. ``"counts"``: the model's count position against the centre ``c + 1/2`` of
        each measured count (x sqrt(12), the count's uniform spread). ``"interval"``: the distance outside
        the measured count's interval ``[c, c + 1)`` (zero when the model's counter reads the same) x 10,
        plus a weak pull (x 0.1) to the centre. Where the count stays put the shaft rests wherever friction
        stopped it and the centre is a biased target: those samples weigh 0.05."""
        counts = data.encoder_counts()
        moving = np.zeros(counts.size, dtype=bool)
        moving[1:] |= np.diff(counts) != 0
        moving[:-1] |= np.diff(counts) != 0
        weight = np.where(moving, 1.0, 0.05)
        pos = self.count_position(pre["theta"], pre["omega"])
        centre = counts + 0.5
        if stage == "counts":
            return (pos - centre) * (math.sqrt(12.0) * weight)
        if stage == "interval":
            out_of = np.maximum(0.0, counts + 0.02 - pos) + np.maximum(0.0, pos - (counts + 0.98))
            return np.concatenate([out_of * 10.0, (pos - centre) * (0.1 * weight)])
        raise ValueError(f"unknown fit stage {stage!r}; stages: {[s for s, _ in self.fit_stages]!r}")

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
