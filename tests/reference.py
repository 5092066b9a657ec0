"""An independent reference solution of the paper's Eqs. (1)-(5) with scipy's solve_ivp.

Used only by tests and benchmarks: stick phases are integrated with omega = 0 and
left by an event when the driving torque reaches the Coulomb friction; moving
phases carry Coulomb friction of fixed sign until an event at omega = 0.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def solve_reference(p, u_of_t, t_end: float, t_eval: np.ndarray, rtol: float = 1e-9, breaks=(), with_angle=False):
    """Return omega(t_eval) [rad/s] and i(t_eval) [A] for voltage u_of_t(t) [V] (and theta [rad],
    integrated as a third state, when ``with_angle``)."""
    R, L, K, J, B, Tc = p.Ra, p.La, p.Ks, p.J, p.B, p.Tc
    t0, x = 0.0, np.array([0.0, 0.0, 0.0])
    stuck = True
    omega = np.full(t_eval.shape, np.nan)
    cur = np.full(t_eval.shape, np.nan)
    theta = np.full(t_eval.shape, np.nan)
    edges = sorted(set([b for b in breaks if 0 < b < t_end]) | {t_end})
    while t0 < t_end - 1e-12:
        t1 = min(e for e in edges if e > t0 + 1e-12)
        if stuck:
            def f(t, x):
                return [(u_of_t(t) - R * x[0]) / L, 0.0, 0.0]

            def ev(t, x):
                return abs(K * x[0]) - Tc
        else:
            sgn = np.sign(x[1])

            def f(t, x, sgn=sgn):
                return [(u_of_t(t) - K * x[1] - R * x[0]) / L, (K * x[0] - sgn * Tc - B * x[1]) / J, x[1]]

            def ev(t, x):
                return x[1]
        ev.terminal = True
        ev.direction = 1 if stuck else 0
        mask = (t_eval >= t0) & (t_eval <= t1)
        sol = solve_ivp(f, (t0, t1), x, method="Radau", rtol=rtol, atol=1e-12, events=ev, dense_output=True)
        t_stop = sol.t[-1]
        m = mask & (t_eval <= t_stop)
        if m.any():
            y = sol.sol(t_eval[m])
            cur[m], omega[m], theta[m] = y[0], y[1], y[2]
        x = sol.y[:, -1].copy()
        if sol.status == 1:  # event
            if stuck:
                stuck = False
                x[1] = 1e-12 * np.sign(x[0])
            else:
                x[1] = 0.0
                if abs(K * x[0]) > Tc:  # driven straight through zero: breaks away at once
                    x[1] = 1e-12 * np.sign(x[0])
                else:
                    stuck = True
        t0 = t_stop
    return (omega, cur, theta) if with_angle else (omega, cur)


def solve_reference_gearmotor(p, u_of_t, t_end: float, t_eval: np.ndarray, *, drag: float = 0.0, eta: float = 1.0,
                              Rs: float = 0.0, Vs: float = 12.0, torque=None, stribeck=None, breaks=(),
                              rtol: float = 1e-9):
    """Eqs. (1)-(5) with the gear-motor effects written from their physics, by solve_ivp with events:

    * the bridge passes ``d (Vs - Rs i_s)`` with duty ``d = u / Vs`` and ``i_s = sgn(d) i`` (supply sag);
    * the gearbox passes ``eta`` of the motor torque ``K i`` (``eta < 1``), the back-EMF is ``K omega``;
    * a fan's drag ``-drag omega |omega|``, and ``torque(omega, t)`` [N m] if given, act on the shaft;
    * ``stribeck = (Ts, ws)``: the sliding friction falls from the breakaway ``Ts`` at rest to ``Tc`` with speed,
      ``Tc + (Ts - Tc) exp(-(omega / ws)^2)`` (the Gaussian Stribeck curve), and a resting shaft breaks away at
      ``Ts``.

    Stick phases hold omega = 0 until ``|eta K i + T(0, t)|`` reaches ``Tc``. With ``breaks`` the input is
    taken as constant between them (its value at each piece's middle: no solver step ever straddles a
    jump). Returns omega and i at ``t_eval``.
    """
    R, L, K, J, B, Tc = p.Ra, p.La, p.Ks, p.J, p.B, p.Tc
    piece = {"u": None}

    def volts(t, i):
        u = u_of_t(t) if piece["u"] is None else piece["u"]
        d = u / Vs
        return d * (Vs - Rs * np.sign(d) * i)

    def ext(w, t):
        return -drag * w * abs(w) + (torque(w, t) if torque is not None else 0.0)

    def coulomb(w):
        if stribeck is None:
            return Tc
        Ts, ws = stribeck
        return Tc + (Ts - Tc) * np.exp(-(w / ws) ** 2)

    T_break = Tc if stribeck is None else stribeck[0]

    t0, x = 0.0, np.array([0.0, 0.0])
    stuck = True
    omega = np.full(t_eval.shape, np.nan)
    cur = np.full(t_eval.shape, np.nan)
    edges = sorted(set([b for b in breaks if 0 < b < t_end]) | {t_end})
    while t0 < t_end - 1e-12:
        t1 = min(e for e in edges if e > t0 + 1e-12)
        if breaks:
            piece["u"] = u_of_t(0.5 * (t0 + t1))
        if stuck:
            def f(t, x):
                return [(volts(t, x[0]) - R * x[0]) / L, 0.0]

            def ev(t, x):
                return abs(eta * K * x[0] + ext(0.0, t)) - T_break
        else:
            sgn = np.sign(x[1])

            def f(t, x, sgn=sgn):
                return [(volts(t, x[0]) - K * x[1] - R * x[0]) / L,
                        (eta * K * x[0] - sgn * coulomb(x[1]) - B * x[1] + ext(x[1], t)) / J]

            def ev(t, x):
                return x[1]
        ev.terminal = True
        ev.direction = 1 if stuck else 0
        mask = (t_eval >= t0) & (t_eval <= t1)
        sol = solve_ivp(f, (t0, t1), x, method="Radau", rtol=rtol, atol=1e-12, events=ev, dense_output=True)
        if sol.status < 0:
            raise RuntimeError(f"reference: solve_ivp failed on [{t0}, {t1}]: {sol.message}")
        t_stop = t1 if sol.status == 0 else sol.t[-1]     # the end of a piece exactly (no rounding drift)
        m = mask & (t_eval <= t_stop)
        if m.any():
            y = sol.sol(t_eval[m])
            cur[m], omega[m] = y[0], y[1]
        x = sol.y[:, -1].copy()
        if sol.status == 1:
            drive = eta * K * x[0] + ext(0.0, t_stop)
            if stuck:
                stuck = False
                x[1] = 1e-12 * np.sign(drive)
            else:
                x[1] = 0.0
                if abs(drive) > T_break:
                    x[1] = 1e-12 * np.sign(drive)
                else:
                    stuck = True
        t0 = t_stop
    return omega, cur
