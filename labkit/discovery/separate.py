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
from labkit.measurement.data import Data, as_data, is_torque_input
from labkit.motor.effects import CATALOGUE, REGISTRY
from labkit.fitting.add_effect import fit_with_effect
from labkit.fitting.output_error import FitResult, fit_model
from labkit.fitting.simulator import Simulator
from labkit.discovery.diagnosis import Diagnosis
from labkit.discovery.fitters import check_excitation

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


# ----------------------------------------------------------------------------- separating two explanations

def separating_input(source, a: str, b: str, *, duration_s: float | None = None, limit: float | None = None,
                     sim=None):
    """Design an input ``(t, u)`` under which the fitted models "with ``a``" and "with ``b``" differ most.

    Parameters
    ----------
    source : Diagnosis, or data (path, DataFrame, Data)
        A diagnosis (the two models are taken from the step of its search where both were tried), or a
        measurement (the base model is fitted and each effect added to it).
    a, b : str
        The two effect names.
    duration_s : float, optional
        Length of the designed run [s] (default: that of the measurement, within 2-10 s).
    limit : float, optional
        Largest input magnitude [V] (torque input: [N m]); default the supply voltage (torque input:
        the largest torque of the run).

    Returns
    -------
    labkit.discovery.separate.Plan
        ``t`` [s], ``u``, the predicted speeds of both models, their RMS difference [rad/s], the
        noise [rad/s], the ratio of the two, and which input of the family won.
    """
    for name in (a, b):
        if name not in REGISTRY:
            raise ParameterError(f"--separate: unknown effect {name!r}; use names from {list(CATALOGUE)!r}.")
    if a == b:
        raise ParameterError(f"--separate needs two different effects, got {a!r} twice.")
    if isinstance(source, Diagnosis):
        data = source.data
        if is_torque_input(data):
            raise ParameterError("--separate designs a voltage input by simulating the two models; this run is "
                                 "torque-input (fitted by inverse dynamics, no simulation): not supported.")
        fa, fb = _pair_fits(source, a, b)
    else:
        data = as_data(source)
        check_excitation(data)
        sim = sim or Simulator(data)
        base = fit_model(data, sim=sim)
        fa, fb = (fit_with_effect(data, base, n, sim=sim) for n in (a, b))
    return design(data, fa, fb, a, b, duration_s=duration_s, limit=limit,
                  torque=is_torque_input(data))


def _pair_fits(d: Diagnosis, a: str, b: str) -> tuple[FitResult, FitResult]:
    """The fits of the models "with ``a``" and "with ``b``": the best chain and its swap when one of them
    is in the chain, else the two round-1 candidates."""
    for x, y, flip in ((a, b, False), (b, a, True)):
        swaps = d.alternatives.get(x, {})
        if y in swaps:
            pair = (d.chain[-1].fit, swaps[y])
            return pair[::-1] if flip else pair
    fits = {c.effect: c.fit for c in d.candidates}
    if a in fits and b in fits:
        return fits[a], fits[b]
    raise ParameterError(f"{a!r} and {b!r} were not both tried in this diagnosis; tried: {list(fits)!r}.")
