"""Benchmark: what each effect costs a simulation, and a user effect against the built-in one it copies.

Same run, same input (a 30 s, 10 ms command with steps and reversals, simulated at the fits' 1 ms internal
step, as :class:`labkit.fitting.simulator.Simulator` does), interleaved repeats, the best of each:

* every catalogue effect (typical values) against the base model: the ratio of simulation times;
* the user effect ``fan`` (``@torque_effect``, ``-c omega |omega|``, compiled into the kernel's hook) against
  the built-in ``quadratic_drag`` with the same ``c``: the ratio (target: at most 3x, issue 17), and a
  user voltage effect against the built-in ``supply_sag``.

Both the kernel alone (``kernel.run``, preallocated arrays) and the fit's whole simulation
(``Simulator.run``: coefficients, kernel, sampling, sensor path) are timed. Ratios, not times, are the
result: the machine is shared.

Run: ``.venv/bin/python benchmarks/bench_effects.py``
"""

from __future__ import annotations

import math
import time

import numpy as np

from labkit import lab_motor
from labkit.fitting.simulator import Simulator
from labkit.measurement.data import Data
from labkit.motor import kernel
from labkit.motor.effects import CATALOGUE, REGISTRY, Param, create, torque_effect, voltage_effect
from labkit.motor.model import MotorModel


def _input(ts: float = 0.01, duration: float = 30.0):
    t = np.round(np.arange(0.0, duration, ts), 9)
    levels = np.array([3, 8, 12, 5, -4, -10, -12, 0, 6, 10, -7, 2, 12, -12, 7, 0, 4, -3, 9, -9], float)
    u = levels[(t // 1.5).astype(int) % levels.size]
    return t, u


def _data(model: MotorModel, t, u) -> Data:
    from labkit.motor.sim import simulate_arrays

    out = simulate_arrays(model, u, t)
    return Data(t=t, u=u, omega=out["omega"], theta=out["theta"], sample_time=float(t[1] - t[0]))


def _kernel_timer(model: MotorModel, t, u, dt=1e-3):
    pc = model.coefficients()
    coef = pc.to_array(dt)
    hooks = pc.hooks()
    n = int(round((t[-1] - t[0]) / dt))
    v = np.repeat(u, int(round((t[1] - t[0]) / dt)))[:n].copy()
    outs = [np.empty(n) for _ in range(4)]

    def once():
        state = np.zeros(kernel.N_STATE)
        state[kernel.S_STUCK] = 1.0
        kernel.advance(coef, hooks, state, kernel.delay_buffer(coef), v, dt, *outs)
    once()
    return once


def _simulator_timer(model: MotorModel, sim: Simulator):
    sim.run(model)
    return lambda: sim.run(model)


def _best(timers: dict, repeats: int) -> dict:
    best = {k: math.inf for k in timers}
    for _ in range(repeats):
        for k, fn in timers.items():          # interleaved: the same load on each
            t0 = time.perf_counter()
            fn()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def _typical(name: str):
    cls = REGISTRY[name]
    vals = {p.name: 0.5 * (p.typical[0] + p.typical[1]) for p in cls.parameters}
    if name == "encoder_quantization":
        vals["count_phase"] = 0.5
    return cls(**vals)


def main(repeats: int = 15) -> dict:
    p = lab_motor()
    t, u = _input()

    @torque_effect("bench_fan", params=[Param("c_bench", "N m s^2/rad^2", 1e-4, (0.0, 1e-2), (0.0, 5e-4),
                                              "drag coefficient")], summary="a fan on the shaft")
    def bench_fan(omega, theta, i, u, t, c_bench):
        return -c_bench * omega * abs(omega)

    @voltage_effect("bench_sag", params=[Param("R_bench", "ohm", 1.0, (0.0, 10.0), (0.3, 3.0), "source resistance")])
    def bench_sag(omega, theta, i, u, t, R_bench):
        return u - abs(u) / 12.0 * R_bench * i

    models = {"base": MotorModel(p)}
    for name in CATALOGUE:
        models[name] = MotorModel(p, (_typical(name),))
    models["user fan"] = MotorModel(p, (create("bench_fan", c_bench=2e-4),))
    models["built-in fan"] = MotorModel(p, (create("quadratic_drag", c_drag=2e-4),))
    models["user sag"] = MotorModel(p, (create("bench_sag", R_bench=1.0),))
    models["built-in sag"] = MotorModel(p, (create("supply_sag", R_s=1.0, supply_voltage=12.0),))
    sim = Simulator(_data(models["base"], t, u))
    k = _best({n: _kernel_timer(m, t, u) for n, m in models.items()}, repeats)
    s = _best({n: _simulator_timer(m, sim) for n, m in models.items()}, repeats)
    print(f"30 s at 10 ms samples, 1 ms internal steps (30,000 steps); best of {repeats}, interleaved")
    print(f"  {'model':22s} {'kernel ms':>10s} {'x base':>7s} {'Simulator.run ms':>17s} {'x base':>7s}")
    for n in models:
        print(f"  {n:22s} {1e3 * k[n]:10.3f} {k[n] / k['base']:7.2f} {1e3 * s[n]:17.3f} {s[n] / s['base']:7.2f}")
    result = {"kernel_user_over_builtin_fan": k["user fan"] / k["built-in fan"],
              "simulator_user_over_builtin_fan": s["user fan"] / s["built-in fan"],
              "kernel_user_over_builtin_sag": k["user sag"] / k["built-in sag"],
              "simulator_user_over_builtin_sag": s["user sag"] / s["built-in sag"]}
    print(f"  user fan / built-in quadratic_drag: kernel {result['kernel_user_over_builtin_fan']:.2f}x, "
          f"Simulator.run {result['simulator_user_over_builtin_fan']:.2f}x   (target <= 3x)")
    print(f"  user sag / built-in supply_sag:     kernel {result['kernel_user_over_builtin_sag']:.2f}x, "
          f"Simulator.run {result['simulator_user_over_builtin_sag']:.2f}x")
    for name in ("bench_fan", "bench_sag"):
        REGISTRY.pop(name, None)
    return result


if __name__ == "__main__":
    main()
