"""Simulating the motor: whole runs (:func:`simulate`) and step by step (:class:`Plant`).

The integrator (:mod:`labkit.motor.kernel`) advances the paper's Eqs. (1)-(5) plus
any effects in fixed internal steps ``dt`` (default 1 ms, 1 kHz), exactly for a
voltage held over each step. The voltage is a zero-order hold of the samples you
give (as a controller's output is), or a function of time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from labkit.motor import kernel
from labkit.errors import ParameterError, SignalError
from labkit.motor.model import MotorModel, as_model
from labkit.motor.signals import finite_array  # noqa: F401  (its home before; imported from here too)

COLUMNS = ["t", "u", "omega", "theta", "i", "counts"]


@dataclass(frozen=True)
class State:
    """Plant state: current ``i`` [A], speed ``omega`` [rad/s], angle ``theta`` [rad]."""

    i: float = 0.0
    omega: float = 0.0
    theta: float = 0.0


def _check_dt(dt: float) -> float:
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
        raise ParameterError(f"dt (internal step) must be a positive number of seconds, got {dt!r}; e.g. dt=1e-3.")
    if dt > 5e-3:
        raise ParameterError(
            f"dt = {dt!r} s is too coarse to resolve the encoder and friction sticking; use dt <= 5e-3 s (default 1e-3)."
        )
    return float(dt)


def _as_time(t, name: str = "t") -> np.ndarray:
    try:
        arr = np.asarray(t, dtype=float)
    except (TypeError, ValueError):
        raise SignalError(f"{name} must be numbers (seconds), got {t!r:.80}.") from None
    if arr.ndim != 1 or arr.size < 2:
        raise SignalError(f"{name} must be a 1-D array of at least 2 times [s], got shape {arr.shape!r}.")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise SignalError(f"{name}[{bad[0]}] is {float(arr[bad[0]])!r}; every time must be a finite number of seconds.")
    steps = np.diff(arr)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = bad[0]
        raise SignalError(
            f"{name} must increase strictly, but {name}[{k}] = {float(arr[k])!r} s is followed by "
            f"{name}[{k + 1}] = {float(arr[k + 1])!r} s. Sort the samples by time and drop duplicates."
        )
    return arr


def _as_signal(u, n: int, name: str = "u") -> np.ndarray:
    arr = finite_array(name, u, "V")
    if arr.size != n:
        raise SignalError(f"{name} must have one value per time sample ({n}), got {arr.size}.")
    return arr


def _eval_callable(u: Callable, tau: np.ndarray) -> np.ndarray:
    try:
        r = np.asarray(u(tau), dtype=float)
        if r.shape == tau.shape:
            vals = r
        elif r.ndim == 0:
            vals = np.full(tau.shape, float(r))
        else:
            raise ValueError
    except (TypeError, ValueError):
        vals = np.array([float(u(x)) for x in tau])
    bad = np.flatnonzero(~np.isfinite(vals))
    if bad.size:
        raise SignalError(f"u(t) returned {float(vals[bad[0]])!r} at t = {float(tau[bad[0]])!r} s; it must be a finite voltage.")
    return vals


def _initial_state(x0) -> np.ndarray:
    x0 = State() if x0 is None else x0
    if isinstance(x0, dict):
        x0 = State(**x0)
    s = np.zeros(kernel.N_STATE)
    s[kernel.S_I] = x0.i
    s[kernel.S_OMEGA] = x0.omega
    s[kernel.S_THETA] = x0.theta
    s[kernel.S_STUCK] = 1.0 if x0.omega == 0.0 else 0.0
    # with backlash a turning shaft drives its load (in contact on that side); at rest the load
    # is in the middle of the gap
    s[kernel.S_LOAD_OMEGA] = x0.omega
    s[kernel.S_CONTACT] = s[kernel.S_GAP] = math.copysign(1.0, x0.omega) if x0.omega != 0.0 else 0.0
    return s


def counts_from_angle(theta, counts_per_rev: int) -> np.ndarray:
    """Encoder count for a shaft angle [rad]: ``floor(theta cpr / 2 pi)`` (the counter's value)."""
    return np.floor(np.asarray(theta) * (counts_per_rev / (2 * math.pi)) + 1e-9).astype(np.int64)


def encoder_speed(counts, sample_time: float, counts_per_rev: int) -> np.ndarray:
    """Speed from encoder counts read every ``sample_time``, as the firmware computes it.

    ``y[k] = (counts[k] - counts[k-1]) 2 pi / (cpr Ts)``  [rad/s]; ``y[0] = 0``
    (no earlier reading).

    Parameters
    ----------
    counts : array of int
        Counter values at each sample.
    sample_time : float
        Sampling period ``Ts``  [s].
    counts_per_rev : int
        Encoder counts per output-shaft revolution  [counts/rev] (EMG30: 360).
    """
    c = np.asarray(counts)
    if not (isinstance(sample_time, (int, float)) and sample_time > 0):
        raise ParameterError(f"sample_time must be a positive number of seconds, got {sample_time!r}.")
    if not (isinstance(counts_per_rev, (int, float)) and counts_per_rev > 0):
        raise ParameterError(f"counts_per_rev must be a positive count, got {counts_per_rev!r}.")
    y = np.zeros(c.shape, dtype=float)
    y[1:] = np.diff(c).astype(float) * (2.0 * math.pi / (counts_per_rev * sample_time))
    return y


def simulate_arrays(model, u, t=None, *, duration=None, sample_time=None, dt=1e-3, x0=None) -> dict:
    """Like :func:`simulate`, returning a dict of numpy arrays (no DataFrame; for fitting loops).

    The dict also holds ``v``: the voltage the driver actually applied [V] (after
    delay, deadzone and saturation effects).
    """
    model = as_model(model)
    dt = _check_dt(dt)
    if callable(u):
        t0, t_out, n = _time_grid(t, duration, dt)
        tau = t0 + dt * np.arange(n)
        v_cmd = _eval_callable(u, tau)
    elif np.ndim(u) == 0:
        try:
            level = float(u)
        except (TypeError, ValueError):
            raise SignalError(f"u must be a voltage, an array of voltages or a function of t, got {u!r}.") from None
        if not math.isfinite(level):
            raise SignalError(f"u = {level!r}; the voltage must be a finite number.")
        t0, t_out, n = _time_grid(t, duration, dt)
        v_cmd = np.full(n, level)
    else:
        if t is None:
            if sample_time is None:
                raise SignalError(
                    "an array u needs its sample times: pass t=[...] (seconds) or sample_time=0.05 (ZOH at that rate)."
                )
            if not (isinstance(sample_time, (int, float)) and sample_time > 0):
                raise ParameterError(f"sample_time must be a positive number of seconds, got {sample_time!r}.")
            m = np.size(u)
            t_samples = sample_time * np.arange(m)
            u_arr = _as_signal(u, m)
            t0, t_end, t_out = 0.0, sample_time * m, None
        else:
            t_samples = _as_time(t)
            u_arr = _as_signal(u, t_samples.size)
            t0, t_end, t_out = t_samples[0], t_samples[-1], t_samples
        n = max(1, math.ceil((t_end - t0) / dt - 1e-9))
        tau = t0 + dt * np.arange(n)
        idx = np.searchsorted(t_samples, tau + 1e-9 * dt, side="right") - 1
        v_cmd = u_arr[np.clip(idx, 0, u_arr.size - 1)]

    pc = model.coefficients()
    coef = pc.to_array(dt)
    hooks = pc.hooks()
    state = _initial_state(x0)
    state[kernel.S_TIME] = t0
    buf = kernel.delay_buffer(coef)
    grid_v = np.empty(n)
    grid_i = np.empty(n + 1)
    grid_w = np.empty(n + 1)
    grid_th = np.empty(n + 1)
    grid_i[0], grid_w[0], grid_th[0] = state[kernel.S_I], state[kernel.S_OMEGA], state[kernel.S_THETA]
    kernel.advance(coef, hooks, state, buf, v_cmd, dt, grid_v, grid_i[1:], grid_w[1:], grid_th[1:])
    if hooks is not None:
        from labkit.motor.effects.user import check_outputs

        check_outputs(model, t0, dt, v_cmd, grid_w, grid_th, grid_i)

    cpr = model.params.counts_per_rev
    if t_out is None:
        t_grid = t0 + dt * np.arange(n + 1)
        u_out = np.append(v_cmd, v_cmd[-1])
        out = {"t": t_grid, "u": u_out, "omega": grid_w, "theta": grid_th, "i": grid_i,
               "v": np.append(grid_v, grid_v[-1])}
    else:
        pos = (t_out - t0) / dt
        k = np.clip(np.floor(pos + 1e-9).astype(np.int64), 0, n)
        frac = np.clip(pos - k, 0.0, 1.0)
        k1 = np.minimum(k + 1, n)

        def at(g):
            return g[k] + frac * (g[k1] - g[k])

        u_out = v_cmd[np.minimum(k, n - 1)]
        out = {"t": t_out.copy(), "u": u_out, "omega": at(grid_w), "theta": at(grid_th),
               "i": at(grid_i), "v": grid_v[np.minimum(k, n - 1)]}
    out["counts"] = counts_from_angle(out["theta"], cpr)
    dt_out = float(np.median(np.diff(out["t"]))) if out["t"].size > 1 else dt
    for e in model.effects:
        e.sense(out, counts_per_rev=cpr, dt=dt_out)
    return out


def _duration(duration) -> float:
    if duration is None:
        raise SignalError("pass duration=... (seconds) or a time vector t=... to say how long to simulate.")
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not math.isfinite(duration) or duration <= 0:
        raise SignalError(f"duration must be a positive number of seconds, got {duration!r}.")
    return float(duration)


def _time_grid(t, duration, dt: float):
    """Start time [s], output times (``None``: every step) and number of steps of ``dt`` [s] for a run
    given by its output times ``t`` or, when ``t`` is ``None``, by its ``duration`` [s]."""
    if t is not None:
        t_out = _as_time(t)
        t0, t_end = t_out[0], t_out[-1]
    else:
        t_end = _duration(duration)
        t0, t_out = 0.0, None
    return t0, t_out, max(1, math.ceil((t_end - t0) / dt - 1e-9))


def simulate(model=None, u=12.0, t=None, *, duration=None, sample_time=None, dt=1e-3, x0=None) -> pd.DataFrame:
    """Simulate the motor model for a voltage input.

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant; default the EMG30 (:data:`labkit.motor.params.EMG30`).
    u : float, array or callable
        Commanded voltage [V]: a constant; samples held between the times ``t``
        (zero-order hold, as a controller output); samples every ``sample_time``
        seconds; or a function ``u(t)`` evaluated at each internal step.
    t : array, optional
        Sample times [s] of ``u`` and the times of the output rows. Must increase
        strictly. Default: every internal step from 0 to ``duration``.
    duration : float, optional
        Length of the run [s] when ``t`` is not given.
    sample_time : float, optional
        Sampling period [s] of an array ``u`` given without ``t``.
    dt : float
        Internal integration step [s] (default 1e-3: 1 kHz).
    x0 : State or dict, optional
        Initial ``i`` [A], ``omega`` [rad/s], ``theta`` [rad]; default at rest.

    Returns
    -------
    pandas.DataFrame
        Columns ``t`` [s], ``u`` [V] (commanded), ``omega`` [rad/s], ``theta`` [rad],
        ``i`` [A], ``counts`` (encoder).

    Examples
    --------
    >>> df = simulate(u=12.0, duration=0.5)
    >>> round(df.omega.iloc[-1], 1)   # close to the EMG30's no-load speed
    21.9
    """
    out = simulate_arrays(model, u, t, duration=duration, sample_time=sample_time, dt=dt, x0=x0)
    return pd.DataFrame({c: out[c] for c in COLUMNS})


class Plant:
    """The motor advanced step by step, for closed loops and the simulated device.

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant (default EMG30).
    dt : float
        Internal step [s] (default 1e-3).
    x0 : State, optional
        Initial state (default at rest).

    Examples
    --------
    >>> p = Plant()
    >>> for _ in range(20):          # 20 controller periods of 50 ms at 6 V
    ...     p.hold(6.0, 0.05)
    >>> round(p.t, 3), p.omega > 0
    (1.0, True)
    """

    def __init__(self, model=None, dt: float = 1e-3, x0: State | None = None) -> None:
        self.model: MotorModel = as_model(model)
        self.dt = _check_dt(dt)
        pc = self.model.coefficients()
        self._coef = pc.to_array(self.dt)
        self._hooks = pc.hooks()
        self._state = _initial_state(x0)
        self._buf = kernel.delay_buffer(self._coef)
        self.t = 0.0
        self.v_applied = 0.0
        self._scratch = {}

    def set_torque_disturbance(self, torque: float) -> None:
        """Add an external torque [N m] on the shaft from now on (a disturbance step)."""
        base = self.model.coefficients().T_ext
        self._coef[kernel.T_EXT] = base + float(torque)

    def _check(self, before, v, ow, oth, oi) -> None:
        """With user effects: one clear error when the run went non-finite (labkit.motor.effects.user)."""
        if self._hooks is not None and v.size:
            from labkit.motor.effects.user import check_outputs

            def grid(k, out):
                return np.concatenate([[before[k]], out])

            check_outputs(self.model, before[kernel.S_TIME], self.dt, v, grid(kernel.S_OMEGA, ow),
                          grid(kernel.S_THETA, oth), grid(kernel.S_I, oi))

    def _arrays(self, n: int):
        a = self._scratch.get(n)
        if a is None:
            a = tuple(np.empty(n) for _ in range(4))
            self._scratch[n] = a
        return a

    def hold(self, voltage: float, duration: float) -> None:
        """Apply ``voltage`` [V] for ``duration`` [s] (rounded to whole internal steps)."""
        n = int(round(duration / self.dt))
        if n <= 0:
            return
        if not math.isfinite(voltage):
            raise SignalError(f"voltage must be a finite number of volts, got {voltage!r}.")
        v = np.full(n, float(voltage))
        ov, oi, ow, oth = self._arrays(n)
        before = self._state.copy() if self._hooks is not None else None
        kernel.advance(self._coef, self._hooks, self._state, self._buf, v, self.dt, ov, oi, ow, oth)
        self._check(before, v, ow, oth, oi)
        self.v_applied = float(ov[-1])
        self.t += n * self.dt

    def run(self, v_cmd: np.ndarray) -> dict:
        """Apply one command per internal step; returns the trajectory (``t, v, i, omega, theta``)."""
        v_cmd = np.ascontiguousarray(v_cmd, dtype=float)
        n = v_cmd.size
        ov, oi, ow, oth = (np.empty(n) for _ in range(4))
        before = self._state.copy() if self._hooks is not None else None
        kernel.advance(self._coef, self._hooks, self._state, self._buf, v_cmd, self.dt, ov, oi, ow, oth)
        t = self.t + self.dt * np.arange(1, n + 1)
        self._check(before, v_cmd, ow, oth, oi)
        self.t += n * self.dt
        if n:
            self.v_applied = float(ov[-1])
        return {"t": t, "v": ov, "i": oi, "omega": ow, "theta": oth}

    @property
    def i(self) -> float:
        """Armature current [A]."""
        return float(self._state[kernel.S_I])

    @property
    def omega(self) -> float:
        """Output-shaft speed [rad/s]."""
        return float(self._state[kernel.S_OMEGA])

    @property
    def theta(self) -> float:
        """Output-shaft angle [rad] (with backlash: of the motor side, where the encoder is)."""
        return float(self._state[kernel.S_THETA])

    @property
    def theta_load(self) -> float:
        """Angle of the load [rad]: ``theta`` less the load's place in the backlash gap
        (``theta`` itself without backlash)."""
        half_gap = 0.5 * self._coef[kernel.GAP]
        return float(self._state[kernel.S_THETA] - self._state[kernel.S_GAP] * half_gap)

    @property
    def omega_load(self) -> float:
        """Speed of the load [rad/s] (``omega`` without backlash)."""
        if self._coef[kernel.GAP] > 0.0:
            return float(self._state[kernel.S_LOAD_OMEGA])
        return self.omega

    @property
    def counts(self) -> int:
        """Encoder count (``floor(theta cpr / 2 pi)``)."""
        return int(counts_from_angle(self.theta, self.model.params.counts_per_rev))
