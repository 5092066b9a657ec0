"""Design the run that decides between two explanations (``labkit diagnose --separate A,B``).

Two fitted models that explain a measurement equally well are simulated on each
input of a small family (steps, reversals, staircases, slow sweeps through zero;
every level within the supply limit) on the measurement's sample time. The input
under which their predicted speeds differ most, relative to the measurement noise,
is the run to record next: its RMS difference divided by the noise says how clearly
the new run will decide (above ~3: clearly; below 1: no input of the family can).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from labkit.errors import ParameterError
from labkit.identification.fit import Data, FitResult, Simulator

#: amplitudes of the family, as fractions of the input limit
LEVELS = (0.15, 0.3, 0.5, 0.75, 1.0)


@dataclass
class Plan:
    """A designed input and what the two models predict for it."""

    t: np.ndarray                 # [s]
    u: np.ndarray                 # [V] (torque input: [N m])
    a: str
    b: str
    omega_a: np.ndarray           # predicted speed with effect a [rad/s]
    omega_b: np.ndarray           # predicted speed with effect b [rad/s]
    difference_rms: float         # RMS of omega_a - omega_b [rad/s]
    noise_std: float              # measurement noise [rad/s]
    description: str              # which input of the family

    @property
    def ratio(self) -> float:
        """Predicted difference in units of the noise (> 3: the run decides clearly)."""
        return self.difference_rms / self.noise_std if self.noise_std > 0 else float("inf")

    def to_frame(self) -> pd.DataFrame:
        """The input as a ``t, u`` table (to write with ``--out``)."""
        return pd.DataFrame({"t": self.t, "u": self.u})

    def summary(self) -> str:
        verdict = ("decides clearly" if self.ratio >= 3 else "may decide" if self.ratio >= 1 else
                   "cannot decide: no input of the family separates the two fitted models; change the "
                   "setup instead (another load, a current measurement)")
        return (f"designed run ({self.description}, {self.t[-1] - self.t[0]:.3g} s): {self.a} and {self.b} "
                f"predict speeds {self.difference_rms:.3g} rad/s RMS apart, {self.ratio:.2g} x the noise "
                f"({self.noise_std:.2g} rad/s): it {verdict}.")


def family(duration_s: float, dt: float, limit: float) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The candidate inputs ``(description, t, u)``: steps, reversals, staircases and slow sweeps."""
    n = max(20, int(round(duration_s / dt)) + 1)
    t = dt * np.arange(n)
    x = t / max(t[-1], dt)                        # 0..1 along the run
    out = []
    for f in LEVELS:
        A = f * limit
        seg = np.minimum((x * 4).astype(int), 3)
        out.append((f"steps 0/+{A:.3g}/0/-{A:.3g}", t, np.array([0.0, A, 0.0, -A])[seg]))
        for periods in (2, 6):
            sq = np.where(np.floor(x * 2 * periods) % 2 == 0, A, -A)
            out.append((f"reversals +/-{A:.3g} x{periods}", t, sq))
        stairs = np.minimum((x * 8).astype(int), 7)
        out.append((f"staircase to +/-{A:.3g}", t, A * np.array([0.25, 0.5, 0.75, 1.0, -0.25, -0.5, -0.75, -1.0])[stairs]))
        out.append((f"step +{A:.3g} then hold 0", t, np.where(x < 0.5, A, 0.0)))
        out.append((f"slow sweep +/-{A:.3g}", t, A * np.sin(2 * math.pi * x)))
    return out


def _predict(fit: FitResult, data: Data, t: np.ndarray, u: np.ndarray) -> np.ndarray:
    run = Data(t=t, u=u, omega=np.zeros_like(t), sample_time=data.sample_time,
               counts_per_rev=data.counts_per_rev, v_supply=data.v_supply, source="designed run")
    return Simulator(run).run(fit.model)["omega"]


def design(data: Data, fit_a: FitResult, fit_b: FitResult, a: str, b: str, *, duration_s: float | None = None,
           limit: float | None = None, torque: bool = False) -> Plan:
    """The input of :func:`family` that makes ``fit_a`` and ``fit_b`` differ most relative to the noise."""
    span = float(data.t[-1] - data.t[0])
    duration = min(max(span, 2.0), 10.0) if duration_s is None else float(duration_s)
    if not (math.isfinite(duration) and 0.1 <= duration <= 600):
        raise ParameterError(f"duration {duration_s!r} s: use a finite length between 0.1 and 600 s.")
    if limit is None:
        limit = float(np.max(np.abs(data.u))) if torque else float(data.v_supply)
    if not (math.isfinite(limit) and limit > 0):
        raise ParameterError(f"input limit {limit!r}: use a positive finite value (the supply voltage [V]).")
    noise = float(data.noise_std())
    best = None
    for desc, t, u in family(duration, data.sample_time, limit):
        wa, wb = _predict(fit_a, data, t, u), _predict(fit_b, data, t, u)
        d = float(np.sqrt(np.mean((wa - wb) ** 2)))
        if best is None or d > best.difference_rms:
            best = Plan(t, u, a, b, wa, wb, d, noise, desc)
    return best
