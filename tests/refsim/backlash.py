"""Backlash: a dead angle between the motor side (with the encoder) and the load, two bodies and impacts.

The EMG30's encoder sits on the motor shaft, before the gearbox, so it measures the motor side.
With a play ``g`` [rad, at the output shaft] between the motor side and the load::

    L di/dt        = v - R i - Ke omega_m
    J_m domega_m/dt = Kt i + d(t) - b_m omega_m - Tc sgn(omega_m)       in the gap (motor alone)
    J_L domega_L/dt = -b_L omega_L                                      in the gap (load coasting)
    J   domega/dt   = Kt i + d(t) - (b_m + b_L) omega - Tc sgn(omega)    in contact, J = J_m + J_L

``J_m = N^2 J_rotor`` (rotor and gears, referred to the output), ``J_L`` the load; the Coulomb
friction (brushes, gear mesh) and the share ``motor_b_share`` of the viscous ``b`` act on the
motor side, the rest of ``b`` on the load's bearing; ``d`` is the disturbance torque (brushes,
mesh). The angle between the sides, ``delta = theta_m - theta_L``, stays in ``[-g/2, g/2]``.
Reaching an end, the sides meet in a plastic impact (momentum kept:
``omega = (J_m omega_m + J_L omega_L) / J``) and move as one while the contact pushes
(``F = J_L domega/dt + b_L omega`` has the contact's sign); they part when it would pull. Sticking
of the motor side (or of both in contact) is as in :mod:`tests.refsim.motor`. Every switch is a
``solve_ivp`` event. With ``g -> 0`` this is the rigid motor of :func:`tests.refsim.motor.simulate`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from .effects import TrueEffects
from .motor import Disturbance, Motor, Trajectory, driver_voltage, solve_piece


@dataclass
class BacklashTrajectory(Trajectory):
    """A :class:`Trajectory` of the motor side (``omega``, ``theta``: what the encoder sees) plus the load."""

    omega_load: np.ndarray = None   # [rad/s]
    theta_load: np.ndarray = None   # [rad]


def simulate_backlash(motor: Motor, eff: TrueEffects, t_cmd: np.ndarray, u_cmd: np.ndarray,
                      t_samples: np.ndarray, dist: Disturbance | None = None, rtol: float = 1e-8,
                      max_step: float = 0.005) -> BacklashTrajectory:
    """Integrate the motor with backlash ``eff.backlash`` [rad] for a zero-order-hold command.

    Parameters as :func:`tests.refsim.motor.simulate` (``eff`` may hold a dead band or a voltage
    limit besides the backlash; no other effect). ``theta`` starts at ``eff.backlash_start``
    (the motor side's place in the gap; the load at 0).
    """
    others = [n for n in eff.names if n not in ("backlash", "deadzone", "voltage_saturation")]
    if others:
        raise ValueError(f"simulate_backlash models backlash alone (with a driver effect), not {others!r}")
    g = float(eff.backlash)
    if not g > 0:
        raise ValueError(f"backlash must be a positive angle [rad], got {g!r}")
    dist = dist or Disturbance.zero()
    t_samples = np.asarray(t_samples, dtype=float)
    t_end = float(t_samples[-1])
    v_cmd = driver_voltage(u_cmd, motor, eff)
    tb = np.asarray(t_cmd, dtype=float) + eff.delay
    keep = np.r_[True, np.diff(v_cmd) != 0]
    tb, vb = tb[keep], v_cmd[keep]
    seg_t = [0.0] + [float(x) for x in tb if 0.0 < x < t_end] + [t_end]
    seg_v = [0.0 if j < 0 else float(vb[j]) for j in
             (int(np.searchsorted(tb, x, side="right")) - 1 for x in seg_t[:-1])]

    Kt, Ke, R, L, tc = motor.Kt, motor.Ke, motor.R, motor.L, motor.tc
    Jm, JL = motor.N ** 2 * motor.j_rotor, motor.j_load
    J = Jm + JL
    bm, bL = eff.motor_b_share * motor.b, (1.0 - eff.motor_b_share) * motor.b
    eps_t = 1e-12 + 1e-9 * tc
    half = 0.5 * g
    # an end of the gap is reached when passed by eps_a: a side resting exactly at an end (after an
    # impact or a parting) must not trigger the event again at once
    eps_a = 1e-12 + 1e-9 * g

    def drive(t, y):
        return Kt * y[0] + dist(t)

    def contact_force(t, y, s):
        """Torque the motor side passes to the load in contact [N m] (positive: forward)."""
        a = (drive(t, y) - (bm + bL) * y[1] - tc * s) / J
        return JL * a + bL * y[1]

    def start_moving(td, margin=0.0):
        return 1 if td > tc + margin else (-1 if td < -tc - margin else 0)

    # y = [i, omega_m, theta_m, omega_L, theta_L]; c: contact side (+1 motor ahead, -1 behind, 0 in
    # the gap); s: sliding direction of the motor side (of both in contact; 0 stuck)
    y = np.array([0.0, 0.0, float(eff.backlash_start), 0.0, 0.0])
    c, s = 0, 0
    pieces = []
    n_events = 0
    atol = np.array([1e-8, 1e-8, 1e-10, 1e-8, 1e-10])
    for k in range(len(seg_t) - 1):
        ta, tz, v = seg_t[k], seg_t[k + 1], seg_v[k]
        t = ta
        stall = 0
        while t < tz - 1e-13:
            # the mode consistent with the state at the start of a piece (after chatter, a restart
            # needs the threshold passed by eps_t: as in tests.refsim.motor.simulate)
            m_eps = eps_t if stall >= 3 else 0.0
            if s == 0:
                m = start_moving(drive(t, y), m_eps)
                if m and c and m != c:
                    c = 0                       # the motor side leaves the contact into the gap
                s = m
            if c and s and c * contact_force(t, y, s) <= 0:
                c = 0

            def rhs(tt, yy, c=c, s=s, v=v):
                i, wm, _, wl, _ = yy
                di = (v - R * i - Ke * wm) / L
                if c:
                    a = (drive(tt, yy) - (bm + bL) * wm - tc * s) / J if s else 0.0
                    return [di, a, wm, a, wm]
                am = (drive(tt, yy) - bm * wm - tc * s) / Jm if s else 0.0
                return [di, am, wm if s else 0.0, -bL * wl / JL, wl]

            evs, kinds = [], []
            if s:
                w_eps = 1e-9 if stall >= 3 else 0.0    # after chatter: as in tests.refsim.motor.simulate

                def stop(tt, yy, s=s, w_eps=w_eps):
                    return yy[1] + s * w_eps
                stop.terminal, stop.direction = True, -s
                evs.append(stop)
                kinds.append("stop")
            else:
                def brk_p(tt, yy):
                    return drive(tt, yy) - tc - eps_t
                brk_p.terminal, brk_p.direction = True, 1

                def brk_n(tt, yy):
                    return drive(tt, yy) + tc + eps_t
                brk_n.terminal, brk_n.direction = True, -1
                evs += [brk_p, brk_n]
                kinds += ["break+", "break-"]
            if c:
                if s:
                    def part(tt, yy, c=c, s=s):
                        return c * contact_force(tt, yy, s)
                    part.terminal, part.direction = True, -1
                    evs.append(part)
                    kinds.append("part")
            else:
                def hit_p(tt, yy):
                    return yy[2] - yy[4] - half - eps_a
                hit_p.terminal, hit_p.direction = True, 1

                def hit_n(tt, yy):
                    return yy[2] - yy[4] + half + eps_a
                hit_n.terminal, hit_n.direction = True, -1
                evs += [hit_p, hit_n]
                kinds += ["hit+", "hit-"]
            sol = solve_piece(rhs, (t, tz), y, evs, rtol, atol, max_step)
            if sol.status < 0:
                raise RuntimeError(f"backlash integration failed at t={t}: {sol.message}")
            t_new = float(sol.t[-1])
            pieces.append((t, t_new, sol.sol))
            y = sol.y[:, -1].copy()
            if sol.status == 1:
                j = [j for j, te in enumerate(sol.t_events) if te.size][0]
                kind = kinds[j]
                y = sol.y_events[j][0].copy()
                t_new = float(sol.t_events[j][0])
                n_events += 1
                if kind == "stop":
                    y[1] = 0.0
                    if c:
                        y[3] = 0.0
                    m = start_moving(drive(t_new, y), m_eps)
                    if m and c and m != c:
                        c = 0
                    s = m
                elif kind in ("break+", "break-"):
                    m = 1 if kind == "break+" else -1
                    if c and m != c:
                        c = 0
                    s = m
                elif kind == "part":
                    c = 0
                else:                           # an impact at one end of the gap (plastic)
                    side = 1 if kind == "hit+" else -1
                    w = (Jm * y[1] + JL * y[3]) / J
                    y[1] = y[3] = w
                    y[2] = y[4] + side * half
                    s = int(np.sign(w)) if w != 0.0 else start_moving(drive(t_new, y))
                    # in contact only while it pushes; otherwise they part at once, at equal speed
                    c = side if (s == 0 or side * contact_force(t_new, y, s) > 0) else 0
                stall = stall + 1 if t_new - t < 1e-10 else 0
                if stall > 50:
                    raise RuntimeError(f"backlash integration stalls at t={t_new} (mode chatter)")
            t = t_new

    out = np.zeros((5, t_samples.size))
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, t_samples, side="right") - 1, 0, len(pieces) - 1)
    for j in np.unique(idx):
        m = idx == j
        t0, t1, f = pieces[j]
        out[:, m] = f(np.clip(t_samples[m], t0, t1))
    return BacklashTrajectory(t_samples, out[0], out[1], out[2], np.zeros(t_samples.size), n_events,
                              omega_load=out[3], theta_load=out[4])


def gap_crossing_time(motor: Motor, v: float, gap: float, b_share: float = 0.5) -> float:
    """Closed form for a test: time [s] for the motor side alone, from rest at one end of the gap,
    to cross ``gap`` [rad] after a step to ``v`` [V], with ``L -> 0`` (``i = (v - Ke omega)/R``):
    ``omega = w_inf (1 - exp(-t/tau))``, ``tau = J_m R / (R b_m + Kt Ke)``, solved for
    ``int omega dt = gap`` by bisection."""
    Jm = motor.N ** 2 * motor.j_rotor
    bm = b_share * motor.b
    den = motor.R * bm + motor.Kt * motor.Ke
    tau = Jm * motor.R / den
    w_inf = (motor.Kt * v - motor.R * motor.tc) / den

    def angle(t):
        return w_inf * (t - tau * (1.0 - math.exp(-t / tau)))

    lo, hi = 0.0, 1.0
    while angle(hi) < gap:
        hi *= 2
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if angle(mid) < gap else (lo, mid)
    return 0.5 * (lo + hi)
