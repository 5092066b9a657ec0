"""The paper's two identification tests, run on a model (Sect. 2, Fig. 2).

* :func:`step_test`: the transient response to a voltage step (Fig. 2a: 12 V from rest;
  Sect. 3: 2 V -> 10 V in the control lab).
* :func:`steady_state_test`: the steady-state speed for several voltages (Fig. 2b).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from labkit.errors import ParameterError
from labkit.motor.model import as_model
from labkit.motor.sim import simulate, simulate_arrays


def step_test(model=None, v_from: float = 0.0, v_to: float = 12.0, *, t_step: float = 0.0,
              duration: float = 1.0, sample_time: float = 1e-3) -> pd.DataFrame:
    """Simulate a voltage step ``v_from -> v_to`` [V] at ``t_step`` [s], sampled every ``sample_time`` [s].

    Returns the :func:`labkit.motor.sim.simulate` columns ``t, u, omega, theta, i, counts``.
    """
    if duration <= t_step or duration <= 0:
        raise ParameterError(f"duration ({duration!r} s) must be positive and after t_step ({t_step!r} s).")
    if sample_time <= 0:
        raise ParameterError(f"sample_time must be positive, got {sample_time!r} s.")
    t = np.round(np.arange(0.0, duration + 1e-12, sample_time), 9)
    u = np.where(t < t_step, float(v_from), float(v_to))
    return simulate(model, u, t)


def steady_state_test(model=None, voltages=None, *, settle: float | None = None) -> pd.DataFrame:
    """Steady-state speed [rad/s] at each constant voltage [V], each run from rest.

    Parameters
    ----------
    voltages : array of V, default 0, 0.5, ..., 12
    settle : run length [s] for each voltage; default 8 mechanical time constants
        (at least 0.5 s), after which the speed is averaged over the last 10 %.

    Returns
    -------
    DataFrame with columns ``u`` [V], ``omega`` [rad/s].
    """
    m = as_model(model)
    volts = np.arange(0.0, 12.0 + 1e-9, 0.5) if voltages is None else np.asarray(voltages, dtype=float)
    if settle is None:
        settle = max(0.5, 8 * m.params.tau_mechanical)
    speeds = []
    for v in volts:
        out = simulate_arrays(m, float(v), duration=settle)
        tail = out["omega"][int(0.9 * out["omega"].size):]
        speeds.append(float(np.mean(tail)))
    return pd.DataFrame({"u": volts, "omega": speeds})


def tau_63(t, omega, t_step: float = 0.0) -> float:
    """Time [s] after ``t_step`` for the speed to cover 63.2 % of its change (first-order time constant)."""
    t = np.asarray(t, dtype=float)
    w = np.asarray(omega, dtype=float)
    before = w[t < t_step]
    w0 = before[-1] if before.size else w[0]
    w_end = np.mean(w[-max(1, w.size // 20):])
    target = w0 + 0.632 * (w_end - w0)
    after = (t >= t_step) & ((w - target) * np.sign(w_end - w0) >= 0)
    if not after.any() or w_end == w0:
        raise ParameterError("the speed does not change after the step; no time constant to read.")
    k = np.argmax(after)
    if k == 0:
        return 0.0
    # interpolate between the samples on either side of the 63.2 % level
    t0, t1, y0, y1 = t[k - 1], t[k], w[k - 1], w[k]
    tk = t1 if y1 == y0 else t0 + (target - y0) * (t1 - t0) / (y1 - y0)
    return float(tk - t_step)
