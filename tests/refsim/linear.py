"""A force-input linear axis under position control, sampled at 1 kHz (an EMPS-like drive).

Mechanics (SI: N, m, kg)::

    M dv/dt = F - Fv v - Fc(sgn v) - f_offset + w          while sliding
    v = 0                                                  while |F - f_offset + w| <= Fc(direction)

``F`` is the force the current-controlled drive is commanded (held per sample, recorded in the
file); ``w`` is a small force error of the current loop (not recorded). Between two samples the
force is constant, so the motion has the exact solution
``v(t) = v_inf + (v0 - v_inf) exp(-t Fv / M)`` with ``v_inf = (F - f_offset + w - s Fc_s) / Fv``;
a stop inside the interval is found from that formula, and there the axis sticks or reverses.
(``tests/test_refsim.py`` checks this exact stepping against ``solve_ivp`` with events.)

The position controller is a PD on the encoder position ``q_m`` (resolution ``dq``) and its
backward-difference velocity, tracking smooth point-to-point moves with dwells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Axis:
    """Linear axis parameters.

    Attributes
    ----------
    M : moving mass [kg];  Fv : viscous friction [N s/m];
    fc_pos, fc_neg : Coulomb friction moving forward / backward [N];
    offset : constant force (gravity component, cable) [N];  dq : encoder resolution [m];
    f_noise : RMS of the unrecorded force error [N];  wn : closed-loop bandwidth [rad/s];  zeta : damping [-].
    """

    M: float = 35.0
    Fv: float = 60.0
    fc_pos: float = 12.0
    fc_neg: float = 22.0
    offset: float = 0.0
    dq: float = 1e-6
    f_noise: float = 0.8
    wn: float = 2 * math.pi * 5.0
    zeta: float = 0.8


def step_exact(q: float, v: float, force: float, h: float, ax: Axis) -> tuple[float, float]:
    """Advance ``(q [m], v [m/s])`` by ``h`` [s] under the constant net applied force ``force`` [N]
    (command + error - offset), with viscous and direction-dependent Coulomb friction, exactly."""
    tau = ax.M / ax.Fv
    t_left = h
    for _ in range(4):
        if t_left <= 0:
            break
        if v == 0.0:
            if force > ax.fc_pos:
                s = 1
            elif force < -ax.fc_neg:
                s = -1
            else:
                return q, 0.0      # stuck for the rest of the interval
        else:
            s = 1 if v > 0 else -1
        fc = ax.fc_pos if s > 0 else ax.fc_neg
        v_inf = (force - s * fc) / ax.Fv
        if v_inf * s < 0:          # decelerates towards 0: does it reach it within t_left?
            t_stop = tau * math.log((v - v_inf) / (0.0 - v_inf))
            if t_stop < t_left:
                q += v_inf * t_stop + (v - v_inf) * tau * (1 - math.exp(-t_stop / tau))
                v = 0.0
                t_left -= t_stop
                continue
        e = math.exp(-t_left / tau)
        q += v_inf * t_left + (v - v_inf) * tau * (1 - e)
        v = v_inf + (v - v_inf) * e
        t_left = 0.0
    return q, v


def reference_path(ts: float, duration: float, rng: np.random.Generator) -> np.ndarray:
    """Smooth point-to-point moves (cosine velocity profile) with dwells, as position [m]."""
    n = int(round(duration / ts))
    q = np.zeros(n)
    k, pos = int(0.5 / ts), 0.0
    while k < n:
        target = float(rng.uniform(-0.12, 0.18))
        if abs(target - pos) < 0.04:
            target = pos + 0.08 * (1 if target >= pos else -1)
        dur = float(rng.uniform(0.7, 1.5))
        m = int(dur / ts)
        s = 0.5 * (1 - np.cos(np.pi * np.arange(1, m + 1) / m))
        seg = pos + (target - pos) * s
        q[k:k + m] = seg[: max(0, min(m, n - k))]
        k += m
        pos = target
        dwell = int(rng.uniform(0.3, 0.8) / ts)
        q[k:k + dwell] = pos
        k += dwell
    return q


def simulate_axis(ax: Axis, ts: float, duration: float, rng: np.random.Generator) -> dict:
    """Closed-loop run: returns ``t`` [s], the commanded force ``force`` [N], the encoder position
    ``position`` [m], the true ``q`` [m] and ``v`` [m/s]."""
    ref = reference_path(ts, duration, rng)
    n = ref.size
    kp = ax.M * ax.wn ** 2
    kd = 2 * ax.zeta * ax.M * ax.wn
    q = v = 0.0
    qm_prev = 0.0
    F = np.zeros(n)
    qm = np.zeros(n)
    qt = np.zeros(n)
    vt = np.zeros(n)
    w = rng.normal(0.0, ax.f_noise, n)
    for k in range(n):
        qm[k] = math.floor(q / ax.dq) * ax.dq
        qt[k], vt[k] = q, v
        vm = (qm[k] - qm_prev) / ts if k else 0.0
        vr = (ref[k] - ref[k - 1]) / ts if k else 0.0
        F[k] = kp * (ref[k] - qm[k]) + kd * (vr - vm)
        qm_prev = qm[k]
        q, v = step_exact(q, v, F[k] + w[k] - ax.offset, ts, ax)
    return {"t": np.arange(n) * ts, "force": F, "position": qm, "q": qt, "v": vt}
