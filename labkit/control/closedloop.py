"""Closed-loop speed control in simulation: the PI(D) at ``Ts`` on the motor at 1 kHz.

Each controller period ``Ts`` (default 50 ms, the paper's):

1. the speed is measured as the firmware measures it, from the encoder counts
   accumulated during the last period::

       y_k = (counts_k - counts_(k-1)) 2 pi / (cpr Ts)        [rad/s]

   so at low speed only a few counts arrive per period and the measurement is a
   staircase (the paper's Fig. 5: 360 counts/rev at 50 ms resolve 0.35 rad/s);
2. the controller (:class:`labkit.control.controller.PID`) computes ``u_k`` from the
   setpoint ``r(t_k)`` and ``y_k``;
3. ``u_k`` is held (zero-order hold) while the plant (:class:`labkit.motor.sim.Plant`,
   the paper's Eqs. 1-5 with friction, plus any effects) advances at its internal
   rate (default 1 kHz) until ``t_(k+1)``. Disturbance torques switch at their
   own time (to the internal step).

Metrics (:func:`step_metrics`): overshoot [%], rise time (10-90 %) [s], settling
time (within a band of the step size, default 2 %) [s], closed-loop time
constant (63.2 %) [s], IAE [rad], max |u| [V], time in saturation [s].
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd

from labkit.control.controller import PID
from labkit.errors import ParameterError, SignalError


# --- setpoint profiles ----------------------------------------------------------------
def steps(*points) -> Callable[[np.ndarray], np.ndarray]:
    """A setpoint made of steps: ``steps((0, 5), (1, 15))`` is 5 rad/s from t = 0, 15 from t = 1 s.

    Each point is ``(time [s], level [rad/s])``; before the first time the level is the first one.
    """
    pts = _points(points)
    ts, vs = pts[:, 0], pts[:, 1]

    def sp(t):
        i = np.searchsorted(ts, np.asarray(t, dtype=float) + 1e-12, side="right") - 1
        return vs[np.clip(i, 0, vs.size - 1)]

    sp.points = pts
    sp.kind = "steps"
    return sp


def ramps(*points) -> Callable[[np.ndarray], np.ndarray]:
    """A piecewise-linear setpoint through ``(time [s], level [rad/s])`` points.

    ``ramps((0, 0), (1, 0), (3, 20))`` is 0 until 1 s, then a ramp to 20 rad/s at 3 s, then 20.
    Repeat a time to make a step: ``ramps((0, 5), (1, 5), (1, 15))``.
    """
    pts = _points(points, strictly=False)

    ts, vs = pts[:, 0], pts[:, 1]

    def sp(t):
        t = np.asarray(t, dtype=float)
        # right-continuous: at a repeated time the later level applies
        i = np.searchsorted(ts, t, side="right") - 1
        j = np.clip(i, 0, ts.size - 1)
        j1 = np.minimum(j + 1, ts.size - 1)
        span = ts[j1] - ts[j]
        frac = np.where((i >= 0) & (i < ts.size - 1) & (span > 0), (t - ts[j]) / np.where(span > 0, span, 1.0), 0.0)
        return np.where(i < 0, vs[0], vs[j] + frac * (vs[j1] - vs[j]))

    sp.points = pts
    sp.kind = "ramps"
    return sp


def _points(points, strictly: bool = True) -> np.ndarray:
    if len(points) == 1 and not np.isscalar(points[0]) and np.ndim(points[0]) == 2:
        points = points[0]
    try:
        pts = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"setpoint points must be (time [s], level [rad/s]) pairs, got {points!r}.") from None
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ParameterError(f"setpoint points must be (time [s], level [rad/s]) pairs, got {points!r}.")
    if not np.all(np.isfinite(pts)):
        raise ParameterError(f"setpoint points must be finite numbers, got {points!r}.")
    d = np.diff(pts[:, 0])
    if np.any(d < 0) or (strictly and np.any(d == 0)):
        raise ParameterError(f"setpoint times must increase, got {pts[:, 0].tolist()!r}.")
    return pts


def _as_setpoint(setpoint) -> Callable:
    if callable(setpoint):
        return setpoint
    if isinstance(setpoint, (int, float)) and not isinstance(setpoint, bool) and math.isfinite(setpoint):
        return steps((0.0, float(setpoint)))
    raise ParameterError(
        f"setpoint must be a speed in rad/s, a profile (labkit.control.closedloop.steps/ramps) or a function of t, got {setpoint!r}."
    )


def _as_disturbances(disturbance) -> list[tuple[float, float]]:
    if disturbance is None:
        return []
    items = disturbance
    if isinstance(disturbance, tuple) and len(disturbance) == 2 and all(np.isscalar(v) for v in disturbance):
        items = [disturbance]
    out = []
    try:
        for t, T in items:
            t, T = float(t), float(T)
            if not (math.isfinite(t) and math.isfinite(T)):
                raise ValueError
            out.append((t, T))
    except (TypeError, ValueError):
        raise ParameterError(
            f"disturbance must be (time [s], torque [N m]) or a list of them, got {disturbance!r}; "
            "e.g. (2.0, 0.05) adds 0.05 N m from t = 2 s."
        ) from None
    return sorted(out)


# --- results ---------------------------------------------------------------------------
@dataclass
class ClosedLoopResult:
    """A closed-loop run.

    Controller-rate arrays (one per period ``Ts``): ``t`` [s], ``setpoint`` [rad/s],
    ``y`` [rad/s] (measured speed the controller saw), ``omega`` [rad/s] (true
    shaft speed at ``t``), ``u`` [V] (output held from ``t``), ``u_unsat`` [V],
    ``P, I, D`` [V]. Plant-rate arrays: ``t_fine`` [s], ``omega_fine`` [rad/s],
    ``v_fine`` [V] (applied), ``i_fine`` [A], ``setpoint_fine`` [rad/s] (as held
    by the controller).
    """

    t: np.ndarray
    setpoint: np.ndarray
    y: np.ndarray
    omega: np.ndarray
    u: np.ndarray
    u_unsat: np.ndarray
    P: np.ndarray
    I: np.ndarray  # noqa: E741 (the integral term, as in the paper's P, I, D)
    D: np.ndarray
    t_fine: np.ndarray
    omega_fine: np.ndarray
    v_fine: np.ndarray
    i_fine: np.ndarray
    setpoint_fine: np.ndarray
    sample_time: float
    output_limits: tuple
    anti_windup: str

    def metrics(self, *, signal: str = "true", band: float = 0.02, t_step: float | None = None) -> dict:
        """Step-response metrics (:func:`step_metrics`) of this run."""
        return step_metrics(self, signal=signal, band=band, t_step=t_step)

    def to_frame(self) -> pd.DataFrame:
        """Controller-rate samples as a DataFrame (``t, setpoint, y, omega, u, u_unsat, P, I, D``)."""
        return pd.DataFrame({"t": self.t, "setpoint": self.setpoint, "y": self.y, "omega": self.omega,
                             "u": self.u, "u_unsat": self.u_unsat, "P": self.P, "I": self.I, "D": self.D})

    @property
    def saturated(self) -> np.ndarray:
        """True where the output was clamped."""
        return self.u != self.u_unsat


def simulate_closed_loop(model=None, controller: PID | None = None, setpoint=10.0, duration: float = 5.0, *,
                         sample_time: float = 0.05, dt: float = 1e-3, disturbance=None,
                         measurement: str = "encoder", noise: float = 0.0, seed: int | None = None,
                         x0=None) -> ClosedLoopResult:
    """Simulate the speed loop: controller at ``Ts`` with ZOH, plant at ``dt``.

    Parameters
    ----------
    model : MotorModel or MotorParams, optional
        The plant (default :func:`labkit.motor.params.lab_motor`).
    controller : PID
        The controller; a copy is reset and run (the object you pass is untouched).
        Its ``setpoint`` is driven by ``setpoint``.
    setpoint : float, profile or callable
        Speed setpoint [rad/s]: a constant (a step at t = 0), :func:`steps`,
        :func:`ramps`, or any ``r(t)``; evaluated at each controller sample.
    duration : float
        Length of the run  [s].
    sample_time : float
        Controller period ``Ts``  [s] (default 0.05, the paper's). A whole number of ``dt``.
    dt : float
        Plant internal step  [s] (default 1e-3, 1 kHz).
    disturbance : (t, torque) or list of them
        Load-torque steps: from time ``t`` [s] an extra ``torque`` [N m] acts on the
        shaft (negative: a brake), :meth:`labkit.motor.sim.Plant.set_torque_disturbance`.
    measurement : {"encoder", "true"}
        How the controller sees the speed: encoder counts per period (the
        firmware's) or the exact shaft speed.
    noise : float
        Extra measurement noise, standard deviation  [rad/s].
    seed : int, optional
        Seed of the noise.
    x0 : State, optional
        Initial plant state (default at rest).
    """
    from labkit.motor import kernel
    from labkit.motor.model import as_model
    from labkit.motor.params import lab_motor
    from labkit.motor.sim import Plant

    if controller is None:
        raise ParameterError("pass controller=PID(Kc, Ti, ...); labkit.control.tuning.imc_tuning(...).pid() builds one.")
    if not isinstance(controller, PID):
        raise ParameterError(f"controller must be a labkit.control.controller.PID, got {type(controller).__name__}.")
    for name, v in (("duration", duration), ("sample_time", sample_time)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ParameterError(f"{name} must be a positive number of seconds, got {v!r}.")
    if measurement not in ("encoder", "true"):
        raise ParameterError(f"measurement must be 'encoder' or 'true', got {measurement!r}.")
    model = as_model(lab_motor() if model is None else model)
    plant = Plant(model, dt=dt, x0=x0)
    dt = plant.dt
    n_per = int(round(sample_time / dt))
    if n_per < 1 or abs(n_per * dt - sample_time) > 1e-9 * max(1.0, sample_time / dt) + 1e-12:
        raise ParameterError(
            f"sample_time = {sample_time!r} s must be a whole number of internal steps dt = {dt!r} s "
            f"(e.g. {max(1, n_per) * dt!r} s)."
        )
    Ts = n_per * dt
    n = int(math.floor(duration / Ts + 1e-9))
    if n < 2:
        raise ParameterError(f"duration = {duration!r} s is shorter than two controller periods of {Ts!r} s.")
    sp_fn = _as_setpoint(setpoint)
    t = Ts * np.arange(n)
    try:
        sp = np.asarray(sp_fn(t), dtype=float)
        if sp.shape != t.shape:
            sp = np.broadcast_to(sp, t.shape).astype(float)
    except (TypeError, ValueError):
        sp = np.array([float(sp_fn(x)) for x in t])
    if not np.all(np.isfinite(sp)):
        raise SignalError("the setpoint profile returned a non-finite value; it must give a speed [rad/s] at every t.")
    dist = _as_disturbances(disturbance)
    # disturbance switch points in internal steps
    dist_steps = [(int(round(td / dt)), T) for td, T in dist]
    base_T = float(plant._coef[kernel.T_EXT])  # the model's own constant external torque

    pid = copy.copy(controller)
    pid.reset()
    lo, hi = pid.output_limits
    cpr = model.params.counts_per_rev
    rng = np.random.default_rng(seed) if noise else None
    k_rad = 2.0 * math.pi / (cpr * Ts)

    N = n * n_per
    t_fine = dt * np.arange(N + 1)
    w_fine = np.empty(N + 1)
    v_fine = np.empty(N + 1)
    i_fine = np.empty(N + 1)
    w_fine[0], i_fine[0] = plant.omega, plant.i
    out = {name: np.empty(n) for name in ("y", "omega", "u", "uu", "P", "I", "D")}
    c_prev = plant.counts
    total_T = 0.0
    di = 0
    step = 0
    v_seg = np.empty(n_per)
    for k in range(n):
        w_true = plant.omega
        if measurement == "encoder":
            c = int(math.floor(plant.theta * (cpr / (2.0 * math.pi)) + 1e-9))
            y = w_true if k == 0 else (c - c_prev) * k_rad
            c_prev = c
        else:
            y = w_true
        if rng is not None:
            y += float(rng.normal(0.0, noise))
        pid.setpoint = float(sp[k])
        u = pid(y, dt=Ts)
        P, i_term, D = pid.components
        out["y"][k], out["omega"][k], out["u"][k], out["uu"][k] = y, w_true, u, pid.u_unsat
        out["P"][k], out["I"][k], out["D"][k] = P, i_term, D
        # hold u for one period, switching disturbance torques on their internal step
        end = step + n_per
        v_seg[:] = u
        pos = step
        while pos < end:
            while di < len(dist_steps) and dist_steps[di][0] <= pos:
                total_T += dist_steps[di][1]
                plant._coef[kernel.T_EXT] = base_T + total_T
                di += 1
            stop = end
            if di < len(dist_steps) and dist_steps[di][0] < end:
                stop = dist_steps[di][0]
            r = plant.run(v_seg[: stop - pos])
            a, b = pos + 1, stop + 1
            w_fine[a:b], v_fine[pos:stop], i_fine[a:b] = r["omega"], r["v"], r["i"]
            pos = stop
        step = end
    v_fine[N] = v_fine[N - 1]
    sp_fine = np.repeat(sp, n_per)
    sp_fine = np.append(sp_fine, sp_fine[-1])
    return ClosedLoopResult(
        t=t, setpoint=sp, y=out["y"], omega=out["omega"], u=out["u"], u_unsat=out["uu"],
        P=out["P"], I=out["I"], D=out["D"], t_fine=t_fine, omega_fine=w_fine, v_fine=v_fine,
        i_fine=i_fine, setpoint_fine=sp_fine, sample_time=Ts, output_limits=(lo, hi),
        anti_windup=pid.anti_windup,
    )


# --- metrics -----------------------------------------------------------------------------
def _first_crossing(t, y, level, rising) -> float:
    s = (y - level) if rising else (level - y)
    idx = np.flatnonzero(s >= 0)
    if idx.size == 0:
        return math.nan
    j = int(idx[0])
    if j == 0:
        return float(t[0])
    s0, s1 = s[j - 1], s[j]
    return float(t[j - 1] + (t[j] - t[j - 1]) * (-s0 / (s1 - s0)))


#: The unit of each :func:`step_metrics` value.
METRIC_UNITS = {"overshoot": "%", "rise_time": "s", "settling_time": "s", "time_constant": "s", "IAE": "rad",
                "max_abs_u": "V", "time_saturated": "s"}


def metric_label(name: str) -> str:
    """A :func:`step_metrics` name with its unit, for tables: ``"overshoot [%]"``."""
    unit = METRIC_UNITS.get(name)
    return f"{name} [{unit}]" if unit else name


def step_metrics(result: ClosedLoopResult, *, signal: str = "true", band: float = 0.02,
                 t_step: float | None = None) -> dict:
    """Overshoot, rise and settling time, IAE, max |u| and time in saturation of a run.

    The step analysed is the largest setpoint jump (or the one at ``t_step``); for
    a profile without jumps, from the first to the last setpoint value.

    Parameters
    ----------
    result : ClosedLoopResult
    signal : {"true", "measured"}
        Analyse the true shaft speed at the plant rate (default; free of the encoder's
        quantisation) or the speed the controller measured.
    band : float
        Settling band as a fraction of the step size (default 0.02: 2 %).
    t_step : float, optional
        Time of the step to analyse  [s].

    Returns
    -------
    dict
        ``overshoot`` [%], ``rise_time`` [s] (10-90 %), ``settling_time`` [s] (after
        the step; NaN if it never stays within the band), ``time_constant`` [s] (from
        the step to 63.2 % of the way to the new setpoint: the closed loop's
        time constant as measured), ``IAE`` [rad] (integral of
        |setpoint - true speed| over the run), ``max_abs_u`` [V], ``time_saturated`` [s].
    """
    if signal not in ("true", "measured"):
        raise ParameterError(f"signal must be 'true' or 'measured', got {signal!r}.")
    sp = result.setpoint
    jumps = np.abs(np.diff(sp))
    if t_step is not None:
        k = int(np.searchsorted(result.t, t_step - 1e-9))
        if not 0 <= k < sp.size:
            raise ParameterError(f"t_step = {t_step!r} s is outside the run (0 to {float(result.t[-1])!r} s).")
        r0 = sp[k - 1] if k > 0 else 0.0
        r1, ts = sp[k], float(result.t[k])
    elif jumps.size and jumps.max() > 0:
        k = int(np.argmax(jumps)) + 1
        r0, r1, ts = sp[k - 1], sp[k], float(result.t[k])
    else:
        r0, r1, ts = (0.0 if sp[0] != 0 else sp[0]), sp[-1], float(result.t[0])
    if signal == "true":
        tt, yy = result.t_fine, result.omega_fine
    else:
        tt, yy = result.t, result.y
    # the segment from the step to the next setpoint change
    later = np.flatnonzero((result.t > ts) & (np.abs(sp - r1) > 1e-12))
    t_end = float(result.t[later[0]]) if later.size else float(tt[-1])
    m = (tt >= ts) & (tt <= t_end)
    ts_, ys_ = tt[m], yy[m]
    d = r1 - r0
    rising = d >= 0
    if d != 0 and ys_.size:
        peak = (ys_.max() - r1) if rising else (r1 - ys_.min())
        overshoot = max(0.0, 100.0 * peak / abs(d))
        t10 = _first_crossing(ts_, ys_, r0 + 0.1 * d, rising)
        t90 = _first_crossing(ts_, ys_, r0 + 0.9 * d, rising)
        rise = t90 - t10
        y_start = float(ys_[0])
        t63 = _first_crossing(ts_, ys_, y_start + (1.0 - math.exp(-1.0)) * (r1 - y_start), rising) - ts
        outside = np.flatnonzero(np.abs(ys_ - r1) > band * abs(d))
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] == ys_.size - 1:
            settling = math.nan
        else:
            settling = float(ts_[outside[-1] + 1] - ts)
    else:
        overshoot = rise = settling = t63 = math.nan
    e = np.abs(result.setpoint_fine - result.omega_fine)
    iae = float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(result.t_fine)))
    return {
        "overshoot": float(overshoot),
        "rise_time": float(rise),
        "settling_time": float(settling),
        "time_constant": float(t63),
        "IAE": iae,
        "max_abs_u": float(np.max(np.abs(result.u))),
        "time_saturated": float(np.count_nonzero(result.saturated) * result.sample_time),
    }


def save_runs(path, runs: dict, **metadata) -> Path:
    """Write several runs of one scenario to a CSV (measurement-style ``# key: value`` header).

    Columns: ``t`` [s], ``setpoint`` [rad/s], then per run ``y_<name>`` (measured
    speed) [rad/s], ``omega_<name>`` (shaft speed) [rad/s] and ``u_<name>`` [V],
    at the controller samples. ``metadata`` (gains, scenario) goes into the header.
    """
    if not runs:
        raise ParameterError("runs must hold at least one name -> ClosedLoopResult.")
    first = next(iter(runs.values()))
    cols = {"t": first.t, "setpoint": first.setpoint}
    for name, r in runs.items():
        if r.t.shape != first.t.shape or not np.allclose(r.t, first.t):
            raise ParameterError(f"run {name!r} has other sample times than the first; save runs of one scenario.")
        key = str(name).replace("-", "_")
        cols[f"y_{key}"], cols[f"omega_{key}"], cols[f"u_{key}"] = r.y, r.omega, r.u
    from labkit.safefiles import atomic_write

    p = Path(path)
    with atomic_write(p, force=True, what="runs file") as fh:    # replaced whole, never written through
        fh.write(f"# sample_time: {first.sample_time!r}\n")
        for k, v in metadata.items():
            fh.write(f"# {k}: {v}\n")
        pd.DataFrame(cols).to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
    return p


def compare_modes(model, controller: PID, setpoint, duration: float = 5.0,
                  modes=("none", "conditional", "back-calculation"), **kw) -> pd.DataFrame:
    """Run the same scenario with each anti-windup mode; one row of metrics per mode."""
    rows = {}
    for mode in modes:
        pid = copy.copy(controller)
        pid.anti_windup = mode
        rows[mode] = simulate_closed_loop(model, pid, setpoint, duration, **kw).metrics()
    return pd.DataFrame(rows).T
