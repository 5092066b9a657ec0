"""An independent reference of a geared motor with backlash: two inertias and a dead angle, with scipy's
solve_ivp and events (used only by tests).

States ``[i, omega_m, theta_m, omega_l, theta_l]`` (output-shaft units). The motor side carries the
inertia ``Jm``, the Coulomb friction ``Tc`` (which sticks) and the viscous ``B``; the load ``Jl`` turns
freely. Modes: *free* (the load coasts; the motor slides or sticks) and *contact* on side ``s`` (+1: the
motor's forward face pushes the load at ``theta_m - theta_l = +g/2``; -1 the other face), in which the
two turn as one inertia (sliding or stuck). Events: the gap closing (inelastic impact, momentum kept),
the motor side's net torque changing sign in contact (it can push the load, not pull it: the two
separate), stops and breakaways.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def solve_backlash(p, gap: float, share: float, u_of_t, t_end: float, t_eval: np.ndarray, breaks=(),
                   rtol: float = 1e-10, delta0: float = 0.0):
    """Motor-side speed and angle, load speed and angle at ``t_eval`` for voltage ``u_of_t(t)`` [V].

    ``p`` a MotorParams (output shaft), ``gap`` [rad], ``share`` = Jl / J; the load starts at rest at
    ``theta_m - theta_l = delta0`` (inside the gap). Returns a dict of arrays.
    """
    R, L, K, B, Tc = p.Ra, p.La, p.Ks, p.B, p.Tc
    J = p.J
    Jl = share * J
    Jm = J - Jl
    hg = 0.5 * gap
    x = np.array([0.0, 0.0, 0.0, 0.0, -delta0])
    t0 = 0.0
    mode, side, moving = "free", 0, False        # motor stuck at rest, load at rest in the gap
    out = {k: np.full(t_eval.shape, np.nan) for k in ("omega", "theta", "omega_load", "theta_load", "i")}
    edges = sorted(set(b for b in breaks if 0 < b < t_end) | {t_end})
    count = 0
    while t0 < t_end - 1e-13:
        count += 1
        if count > 20000:
            raise RuntimeError("reference: too many events")
        t1 = min(e for e in edges if e > t0 + 1e-13)
        sgn = float(np.sign(x[1])) if moving else 0.0
        events = []
        if mode == "free":
            def f(t, y, sgn=sgn, moving=moving):
                di = (u_of_t(t) - R * y[0] - K * y[1]) / L
                dw = (K * y[0] - sgn * Tc - B * y[1]) / Jm if moving else 0.0
                return [di, dw, y[1], 0.0, y[3]]

            def closes_fwd(t, y):
                return (y[2] - y[4]) - hg
            closes_fwd.terminal, closes_fwd.direction = True, 1

            def closes_rev(t, y):
                return (y[2] - y[4]) + hg
            closes_rev.terminal, closes_rev.direction = True, -1
            events += [closes_fwd, closes_rev]
        else:
            def f(t, y, sgn=sgn, moving=moving):
                di = (u_of_t(t) - R * y[0] - K * y[1]) / L
                dw = (K * y[0] - sgn * Tc - B * y[1]) / J if moving else 0.0
                return [di, dw, y[1], dw, y[1]]

            if moving:
                def separates(t, y, sgn=sgn, s=side):
                    return s * (K * y[0] - sgn * Tc - B * y[1])
                separates.terminal, separates.direction = True, -1
                events.append(separates)
        if moving:
            def stops(t, y):
                return y[1]
            stops.terminal, stops.direction = True, 0
            events.append(stops)
        else:
            def breaks_away(t, y):
                return abs(K * y[0]) - Tc
            breaks_away.terminal, breaks_away.direction = True, 1
            events.append(breaks_away)
        sol = solve_ivp(f, (t0, t1), x, method="Radau", rtol=rtol, atol=1e-13, events=events, dense_output=True)
        t_stop = sol.t[-1]
        m = (t_eval >= t0) & (t_eval <= t_stop)
        if m.any():
            y = sol.sol(t_eval[m])
            out["i"][m], out["omega"][m], out["theta"][m] = y[0], y[1], y[2]
            out["omega_load"][m], out["theta_load"][m] = y[3], y[4]
        x = sol.y[:, -1].copy()
        t0 = t_stop
        if sol.status != 1:
            continue
        which = next(k for k, ev in enumerate(sol.t_events) if ev.size)
        name = events[which].__name__
        if name in ("closes_fwd", "closes_rev"):
            s = 1 if name == "closes_fwd" else -1
            w = (Jm * x[1] + Jl * x[3]) / J              # inelastic impact
            x[1] = x[3] = w
            x[4] = x[2] - s * hg
            mode, side = "contact", s
            moving = abs(w) > 1e-12 or abs(K * x[0]) > Tc
            if moving and abs(w) <= 1e-12:
                x[1] = x[3] = 1e-12 * np.sign(x[0])
            if moving and side * (K * x[0] - np.sign(x[1]) * Tc - B * x[1]) < 0:
                mode, side = "free", 0                   # the drive already falls back: no push
        elif name == "separates":
            mode, side = "free", 0                       # the motor side leaves the load
        elif name == "stops":
            x[1] = 0.0
            if mode == "contact":
                x[3] = 0.0
            if abs(K * x[0]) > Tc:                       # driven through zero: breaks away at once
                moving = True
                x[1] = 1e-12 * np.sign(x[0])
                if mode == "contact":
                    if np.sign(x[0]) == side:
                        x[3] = x[1]
                    else:
                        mode, side = "free", 0
            else:
                moving = False
        elif name == "breaks_away":
            moving = True
            x[1] = 1e-12 * np.sign(x[0])
            if mode == "contact":
                if np.sign(x[0]) == side:
                    x[3] = x[1]
                else:
                    mode, side = "free", 0
    return out
