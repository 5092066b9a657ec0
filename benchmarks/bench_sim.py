"""Benchmark: labkit's simulator against python-control on the same nonlinear motor model.

Same model (paper Eqs. 1-5 with Coulomb + viscous friction, lab load), same input
(the paper's 2 V -> 10 V step, from the steady state at 2 V so that friction is
the same Tc sign(omega) in both), same horizon (10 s) and 1 kHz output grid.
python-control integrates with solve_ivp (RK45, rtol 1e-6, atol 1e-9); labkit with
its exact-ZOH 1 kHz kernel. Also the same labkit kernel run as plain Python
(what the numba dependency buys). Prints times, ratios and the max difference.

Run: ``.venv/bin/python benchmarks/bench_sim.py``
"""

from __future__ import annotations

import time

import numpy as np

import control as ct
from labkit import lab_motor, simulate
from labkit.motor import kernel
from labkit.motor.model import MotorModel


def best_of(fn, repeat):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> dict:
    p = lab_motor()
    T_end, dt = 10.0, 1e-3
    t = np.round(np.arange(0.0, T_end + 1e-12, dt), 9)
    u = np.where(t < 1.0, 2.0, 10.0)
    w0 = p.steady_speed(2.0)
    i0 = (p.Tc + p.B * w0) / p.Ks  # steady current at 2 V
    x0 = {"i": i0, "omega": w0, "theta": 0.0}

    simulate(p, u, t, x0=x0)  # compile / load the cached kernel
    t_lab, df = best_of(lambda: simulate(p, u, t, x0=x0), 20)

    def upd(tt, x, uu, params):
        i, w = x[0], x[1]
        return [(uu[0] - p.Ks * w - p.Ra * i) / p.La,
                (p.Ks * i - p.Tc * np.sign(w) - p.B * w) / p.J,
                w]

    sys = ct.nlsys(upd, lambda tt, x, uu, params: x[1], inputs=1, outputs=1, states=3, name="emg30")
    kw = dict(solve_ivp_method="RK45", solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-9})
    t_ct, resp = best_of(lambda: ct.input_output_response(sys, t, u, X0=[i0, w0, 0.0], **kw), 3)
    w_ct = np.asarray(resp.outputs).ravel()

    # the same kernel without numba (plain Python), for 1 s only (it is slow), scaled to 10 s
    coef = MotorModel(p).coefficients().to_array(dt)
    n = 1000
    state = np.zeros(kernel.N_STATE)
    state[kernel.S_I], state[kernel.S_OMEGA] = i0, w0
    outs = [np.empty(n) for _ in range(4)]
    py_run = getattr(kernel.run, "py_func", kernel.run)
    t_py, _ = best_of(lambda: py_run(coef, state.copy(), np.zeros(1), np.full(n, 10.0), dt, *outs), 1)
    t_py *= (t.size - 1) / n

    peak = np.max(np.abs(df.omega))
    diff = np.max(np.abs(df.omega.to_numpy() - w_ct)) / peak
    result = {
        "labkit_ms": 1e3 * t_lab,
        "python_control_ms": 1e3 * t_ct,
        "speedup_vs_python_control": t_ct / t_lab,
        "labkit_plain_python_ms": 1e3 * t_py,
        "speedup_numba_vs_plain_python": t_py / t_lab,
        "max_diff_percent_of_peak": 100 * diff,
    }
    print("10 s step 2 V -> 10 V at 1 kHz, lab load (tau ~ 157 ms)")
    print(f"  labkit (numba kernel)         {result['labkit_ms']:9.2f} ms   (target <= 20 ms)")
    print(f"  python-control nlsys + input_output_response (RK45, rtol 1e-6)"
          f" {result['python_control_ms']:9.1f} ms")
    print(f"  labkit kernel as plain Python {result['labkit_plain_python_ms']:9.1f} ms (scaled from 1 s)")
    print(f"  ratio python-control / labkit: {result['speedup_vs_python_control']:.0f}x   (target >= 20x)")
    print(f"  ratio plain Python / numba:    {result['speedup_numba_vs_plain_python']:.0f}x")
    print(f"  max |omega difference|: {result['max_diff_percent_of_peak']:.3f} % of peak   (target <= 1 %)")
    return result


if __name__ == "__main__":
    main()
