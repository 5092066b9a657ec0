"""The paper's two identification tests, run on a model (Sect. 2, Fig. 2; Sect. 3).

* :func:`step_test`: the transient response to a voltage step ``v_from -> v_to`` at ``at``
  (Fig. 2a: 12 V from rest; Sect. 3: 2 V -> 10 V at 1 s in the control lab, the default).
* :func:`steady_state_test`: the steady-state speed for several voltages (Fig. 2b).
* :func:`tau_63`: the time constant read at 63.2 % of a step's change.

Both tests take the same arguments as the run on the kit
(:func:`labkit.hardware.runs.run_step`) and measure speed the way the firmware does,
from encoder counts (``speed="encoder"``), or report the simulated shaft speed
(``speed="shaft"``), what a model lesson plots.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from labkit.errors import ParameterError
from labkit.motor.model import as_model
from labkit.motor.params import lab_motor
from labkit.motor.sim import counts_from_angle, encoder_speed, finite_array, simulate_arrays

SPEEDS = ("encoder", "shaft")


def _seconds(name: str, v, *, zero_ok: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or \
            (v == 0 and not zero_ok):
        raise ParameterError(f"{name} must be a {'non-negative' if zero_ok else 'positive'} number of seconds, "
                             f"got {v!r}.")
    return float(v)


def _speed(speed) -> str:
    if speed not in SPEEDS:
        raise ParameterError(f"speed must be one of {SPEEDS!r} (encoder counts, or the simulated shaft), "
                             f"got {speed!r}.")
    return speed


def step_test(model=None, v_from: float = 2.0, v_to: float = 10.0, *, at: float = 1.0, duration: float = 3.0,
              sample_time: float = 0.05, dt: float = 1e-3, speed: str = "encoder", noise: float = 0.0,
              seed: int | None = None) -> pd.DataFrame:
    """Open-loop voltage step on the simulated motor, from rest.

    The motor is held at ``v_from`` until ``at`` (long enough to settle), then at ``v_to``.

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant (default :func:`labkit.motor.params.lab_motor`, the lab's load).
    v_from, v_to : float
        Voltage before and after the step  [V] (default 2 -> 10 V, the paper's Sect. 3).
    at : float
        Step time  [s]; 0 steps at once from rest (Fig. 2a).
    duration : float
        Record length  [s].
    sample_time : float
        Sampling period  [s] (default 0.05, the paper's 50 ms).
    dt : float
        Internal integration step  [s].
    speed : {"encoder", "shaft"}
        ``omega`` as the firmware measures it, ``(counts_k - counts_(k-1)) 2 pi / (cpr Ts)``
        (:func:`labkit.motor.sim.encoder_speed`), or the simulated shaft speed.
    noise : float
        Standard deviation of extra speed noise  [rad/s] (default 0: only the encoder's quantisation).
    seed : int, optional
        Seed of the noise generator.

    Returns
    -------
    pandas.DataFrame
        ``t`` [s], ``u`` [V] (applied from ``t`` on), ``omega`` [rad/s] (measured as ``speed`` says),
        ``omega_true`` [rad/s] (the shaft speed at ``t``), ``i`` [A], ``theta`` [rad], ``counts``.
    """
    model = as_model(lab_motor() if model is None else model)
    sample_time = _seconds("sample_time", sample_time)
    duration = _seconds("duration", duration)
    at = _seconds("at", at, zero_ok=True)
    if at >= duration:
        raise ParameterError(f"the step time at = {at!r} s must lie inside the record [0, {duration!r}) s.")
    speed = _speed(speed)
    n = int(round(duration / sample_time)) + 1
    t = sample_time * np.arange(n)
    u = np.where(t < at - 1e-9, float(v_from), float(v_to))
    out = simulate_arrays(model, u, t, dt=dt)
    cpr = model.params.counts_per_rev
    counts = counts_from_angle(out["theta"], cpr)
    omega = encoder_speed(counts, sample_time, cpr) if speed == "encoder" else out["omega"].copy()
    if noise:
        omega = omega + np.random.default_rng(seed).normal(0.0, float(noise), omega.size)
    return pd.DataFrame({"t": t, "u": u, "omega": omega, "omega_true": out["omega"], "i": out["i"],
                         "theta": out["theta"], "counts": counts})


def steady_state_test(model=None, voltages=None, *, settle: float | None = None, average: float = 1.0,
                      dt: float = 1e-3, speed: str = "encoder") -> pd.DataFrame:
    """Steady-state speed for several constant voltages (the paper's second test, Sect. 2, Fig. 2b).

    Each voltage is applied from rest for ``settle + average`` seconds; the speed is
    averaged over the last ``average`` seconds: as a bench measures it, the encoder's
    count change over that time (``speed="encoder"``, resolution ``2 pi / (cpr average)``),
    or the mean simulated shaft speed (``speed="shaft"``).

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        Default :func:`labkit.motor.params.lab_motor`.
    voltages : array, optional
        Voltages [V]; default 0.25 V to 12 V (12 values, denser below 2 V where friction matters).
    settle : float, optional
        Settling time  [s]; default 8 mechanical time constants, at least 0.5 s.
    average : float
        Averaging time  [s].
    dt : float
        Internal integration step  [s].
    speed : {"encoder", "shaft"}
        How the speed is measured (above).

    Returns
    -------
    pandas.DataFrame
        ``u`` [V], ``omega`` [rad/s] measured, ``omega_model`` [rad/s] from
        :meth:`MotorParams.steady_speed` (Eqs. 1-5 at steady state).
    """
    model = as_model(lab_motor() if model is None else model)
    if voltages is None:
        voltages = [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0]
    volts = finite_array("voltages", voltages, "V")
    settle = max(0.5, 8.0 * model.params.tau_mechanical) if settle is None else _seconds("settle", settle)
    average = _seconds("average", average)
    speed = _speed(speed)
    cpr = model.params.counts_per_rev
    n_avg = max(2, int(round(average / dt)))
    t = np.concatenate([[0.0], settle + average * np.arange(n_avg + 1) / n_avg])
    rows = []
    for v in volts:
        out = simulate_arrays(model, np.full(t.size, v), t, dt=dt)
        if speed == "encoder":
            c = counts_from_angle(out["theta"][[1, -1]], cpr)
            w = (c[1] - c[0]) * 2.0 * math.pi / cpr / average
        else:
            w = float(np.mean(out["omega"][1:]))
        rows.append((float(v), float(w), model.params.steady_speed(float(v))))
    return pd.DataFrame(rows, columns=["u", "omega", "omega_model"])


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
