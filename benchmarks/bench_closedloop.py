"""Benchmark: one 5 s closed-loop run, labkit against a per-period solve_ivp loop.

Scenario (the widgets' unit of work): the lab motor (EMG30 + record-and-plates
load) with all friction -- Coulomb and viscous (Eq. 2), stiction (breakaway
0.03 N m above Coulomb) and direction-dependent friction -- under the IMC PI
(Eq. 7, tau_cl = tau/2, conditional anti-windup) at Ts = 50 ms, plant at 1 kHz,
speed from encoder counts per period; setpoint 0 -> 15 -> -8 -> 1 rad/s, so the
output saturates, the shaft reverses and crawls at low speed.

The alternative is what one writes without labkit: the same controller
(labkit.control.controller.PID) and encoder arithmetic, with the plant ODE (Eqs. 1-5 +
the same friction, stick/slip handled by events) integrated by
scipy.integrate.solve_ivp from sample to sample (LSODA, rtol 1e-8, atol 1e-10).

Target (issue 3): labkit <= 20 ms per run. Prints both times, the ratio and the
largest speed difference at the samples. Exit code 1 if the target is missed.

Run: ``.venv/bin/python benchmarks/bench_closedloop.py``
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

from labkit.control.closedloop import simulate_closed_loop, steps
from labkit.control.controller import PID
from labkit.motor.model import MotorModel
from labkit.motor.params import lab_motor
from labkit.control.tuning import imc_tuning

TS, DURATION, DT = 0.05, 5.0, 1e-3
SETPOINT = steps((0.0, 0.0), (0.2, 15.0), (2.0, -8.0), (3.5, 1.0))


def make_model() -> MotorModel:
    from labkit.motor.effects import create

    return MotorModel(lab_motor()).with_effects(
        create("stiction", dT_break=0.03), create("asymmetric_friction", dTc=0.02, dB=1e-3))


def ivp_hold(c, x, stuck: bool, v: float, t0: float, t1: float):
    """The plant ODE (Eqs. 1-5 + the model's friction: stick/slip by events) from ``t0`` to ``t1`` [s]
    with the voltage ``v`` [V] held, by solve_ivp (LSODA, rtol 1e-8); ``x`` = (i, omega, theta).
    ``c``: the model's PlantCoefficients. Returns the new ``(x, stuck)``."""
    R, L, K, J = c.R, c.L, c.Ks, c.J
    t = t0
    while t < t1 - 1e-12:
        if stuck:
            def f(_t, s, v=v):
                return [(v - R * s[0]) / L, 0.0, 0.0]

            def ev(_t, s):
                d = K * s[0]
                return (d - c.Tbrk_pos) if d >= 0 else (-d - c.Tbrk_neg)
            ev.direction = 1
        else:
            sgn = 1.0 if x[1] > 0 else -1.0
            B = c.B_pos if sgn > 0 else c.B_neg
            Tc = c.Tc_pos if sgn > 0 else c.Tc_neg

            def f(_t, s, sgn=sgn, B=B, Tc=Tc, v=v):
                return [(v - K * s[1] - R * s[0]) / L, (K * s[0] - sgn * Tc - B * s[1]) / J, s[1]]

            def ev(_t, s):
                return s[1]
            ev.direction = 0
        ev.terminal = True
        sol = solve_ivp(f, (t, t1), x, method="LSODA", rtol=1e-8, atol=1e-10, events=ev)
        x = sol.y[:, -1].copy()
        t = float(sol.t[-1])
        if sol.status == 1:
            if stuck:
                stuck = False
                x[1] = 1e-12 * (1 if x[0] > 0 else -1)
            else:
                d = K * x[0]
                x[1] = 0.0
                if d > c.Tbrk_pos or -d > c.Tbrk_neg:
                    x[1] = 1e-12 * (1 if d > 0 else -1)
                else:
                    stuck = True
    return x, stuck


def ivp_loop(model: MotorModel, pid: PID):
    """The same loop with solve_ivp between samples (events for stick/slip)."""
    c = model.coefficients()
    cpr = model.params.counts_per_rev
    n = int(round(DURATION / TS))
    x = np.array([0.0, 0.0, 0.0])    # i, omega, theta
    stuck = True
    pid = PID(pid.Kc, pid.Ti, pid.Td, sample_time=TS, output_limits=pid.output_limits, anti_windup=pid.anti_windup)
    c_prev = 0
    ys, us, ws = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        t0 = k * TS
        cnt = math.floor(x[2] * cpr / (2 * math.pi) + 1e-9)
        y = 0.0 if k == 0 else (cnt - c_prev) * 2 * math.pi / (cpr * TS)
        c_prev = cnt
        pid.setpoint = float(SETPOINT(np.array([t0]))[0])
        u = pid(y, dt=TS)
        ys[k], us[k], ws[k] = y, u, x[1]
        v = max(-c.v_supply, min(c.v_supply, u))
        x, stuck = ivp_hold(c, x, stuck, v, t0, t0 + TS)
    return ys, us, ws


def best_of(fn, repeat):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> int:
    model = make_model()
    p = model.params
    pid = imc_tuning(p.static_gain, p.tau_mechanical, tau_cl=p.tau_mechanical / 2).pid(anti_windup="conditional")
    simulate_closed_loop(model, pid, SETPOINT, DURATION)          # load the compiled kernel
    t_lab, res = best_of(lambda: simulate_closed_loop(model, pid, SETPOINT, DURATION, sample_time=TS, dt=DT), 30)
    t_ivp, (ys, us, ws) = best_of(lambda: ivp_loop(model, pid), 2)
    peak = float(np.max(np.abs(res.omega)))
    dw = float(np.max(np.abs(res.omega - ws)))
    du = float(np.max(np.abs(res.u - us)))
    m = res.metrics(t_step=0.2)
    print(f"5 s closed loop, Ts = {TS * 1e3:.0f} ms, plant at {1 / DT:.0f} Hz, Coulomb + viscous + stiction + "
          f"asymmetric friction, encoder speed, {res.t.size} controller periods")
    print(f"  labkit simulate_closed_loop : {t_lab * 1e3:8.2f} ms  (best of 30; target <= 20 ms)")
    print(f"  per-period solve_ivp loop   : {t_ivp * 1e3:8.1f} ms  (best of 2, LSODA rtol 1e-8)")
    print(f"  ratio                       : {t_ivp / t_lab:8.0f} x faster")
    print(f"  max |omega difference| at the samples: {dw:.3g} rad/s ({100 * dw / peak:.2f} % of the peak {peak:.3g} rad/s);"
          f" max |u difference| {du:.3g} V")
    print(f"  first step 0 -> 15 rad/s: overshoot {m['overshoot']:.1f} %, settling {m['settling_time']:.2f} s, "
          f"time saturated {m['time_saturated']:.2f} s (whole run)")
    ok = t_lab <= 0.020
    print("  target met" if ok else "  TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
