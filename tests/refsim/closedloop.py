"""Closed-loop runs of the reference motor: a PI speed loop on the encoder's counts, one sample at a time.

The controller is the firmware's (its own code here, written from the description of a
discrete PI with the speed from the counts gained in the last period): at each sample time
``t_k`` the counts are read, the speed is ``2 pi (c_k - c_{k-1}) / (cpr Ts)``, and the command
``u_k = Kc (e_k + (Ts/Ti) sum e)`` (clamped to the supply; the integral frozen while clamped,
conditional integration) is held until ``t_{k+1}``. The motor is integrated by
:func:`tests.refsim.motor.simulate`, resumed from its state at every sample. The file records
``t``, ``u`` (the command), ``counts`` and the ``setpoint``: what a closed-loop bench run gives.

The gains come from the motor's own values (not labkit's tuning): the static gain
``K = Kt / (R b + Kt Ke)`` and ``tau_mech``, a PI with ``Ti = tau_mech`` and a closed-loop time
constant of about ``max(tau_mech / 2, 2 Ts)`` (``Kc = tau_mech / (K tau_cl)``).
"""

from __future__ import annotations

import math

import numpy as np

from .motor import Disturbance, Motor, simulate
from .sensors import encoder_counts


def setpoint_plan(motor: Motor, duration: float, ts: float, rng: np.random.Generator) -> np.ndarray:
    """Speed setpoints [rad/s] per sample: holds of 1-3 s at levels within +/-60 % of the no-load
    speed, a fifth of them at zero and a fifth at low speed (where friction shows)."""
    n = int(round(duration / ts))
    w_max = motor.steady_speed(motor.v_supply)
    out = np.zeros(n)
    k = 0
    while k < n:
        hold = int(round(rng.uniform(1.0, 3.0) / ts))
        r = rng.uniform()
        level = 0.0 if r < 0.2 else (rng.uniform(0.03, 0.1) if r < 0.4 else rng.uniform(0.1, 0.6))
        out[k:k + hold] = level * w_max * rng.choice([-1.0, 1.0])
        k += hold
    return out


def run_pi(motor: Motor, eff, ts: float, duration: float, rng: np.random.Generator,
           dist: Disturbance | None = None) -> dict:
    """``{"t", "u", "counts", "setpoint", "omega_true"}`` of a closed-loop run (module docstring)."""
    K = motor.Kt / (motor.R * motor.b + motor.Kt * motor.Ke)
    tau = motor.tau_mech
    tau_cl = max(0.5 * tau, 2.0 * ts)
    kc, ti = tau / (K * tau_cl), tau
    sp = setpoint_plan(motor, duration, ts, rng)
    n = sp.size
    t = ts * np.arange(n)
    u = np.zeros(n)
    counts = np.zeros(n, dtype=np.int64)
    omega = np.zeros(n)
    offset = float(rng.uniform(0, 2 * math.pi / motor.cpr))
    first = None
    state, integ, prev = None, 0.0, 0
    for k in range(n):
        if k > 0:
            tr = simulate(motor, eff, np.array([t[k - 1]]), np.array([u[k - 1]]), np.array([t[k]]), dist,
                          t_start=float(t[k - 1]), state=state)
            state = tr.final_state
            theta, omega[k] = float(tr.theta[-1]), float(tr.omega[-1])
        else:
            theta = 0.0
        edges = int(encoder_counts(np.array([0.0, theta]), motor.cpr, offset, eff.edge_step)[1])
        first = edges if first is None else first
        counts[k] = edges
        w_meas = 0.0 if k == 0 else (counts[k] - prev) * 2 * math.pi / (motor.cpr * ts)
        prev = counts[k]
        e = sp[k] - w_meas
        v = kc * (e + ts / ti * (integ + e))
        if abs(v) < motor.v_supply or v * e < 0:
            integ += e                  # conditional integration: frozen while the output is clamped
            v = kc * (e + ts / ti * integ)
        u[k] = float(np.clip(v, -motor.v_supply, motor.v_supply))
    return {"t": t, "u": u, "counts": counts, "setpoint": sp, "omega_true": omega}
