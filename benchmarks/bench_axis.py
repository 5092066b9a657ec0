"""Benchmark: a position step for lesson 09's slider, and one frequency sweep for lesson 10.

1. **A 90 degree position step** (what ``position_widget`` re-simulates at every slider move):
   the cascade (P position around the IMC speed PI, tau_cl = 0.2 s) at Ts = 50 ms for 4 s, plant at
   1 kHz with the lab motor's friction. labkit's ``simulate_position`` against the same loop with
   the same controller (``PositionController``) and encoder arithmetic, the plant integrated by
   solve_ivp from sample to sample (LSODA, events for stick/slip; ``bench_closedloop.ivp_hold``).
   Target (issue 19): tens of milliseconds -- here <= 50 ms.
2. **One stepped-sine sweep** (lesson 10's, 14 frequencies from 0.1 Hz to 9 Hz, 3 periods and at
   least 3 s each: 123 s of kit time) at the paper's 50 ms: ``run_sweep`` on the in-process
   simulated kit, against the same sweep through the real firmware on the simulated Arduino
   (``--fast``: as fast as simavr runs it) and against the kit's own 123 s. Target: < 5 s.

Prints the times, the ratios and how far the two step responses differ. Exit code 1 if a target is missed.

Run: ``.venv/bin/python benchmarks/bench_axis.py [--no-hil]``
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from bench_closedloop import best_of, ivp_hold
from labkit.control.position import imc_position_tuning, simulate_position
from labkit.hardware.axis import run_sweep, sweep_frequencies
from labkit.hardware.simdevice import SimulatedMotor
from labkit.motor.model import MotorModel
from labkit.motor.params import lab_motor

TS, DURATION = 0.05, 4.0
TARGET = math.pi / 2


def ivp_position_loop(model: MotorModel, controller):
    """The position loop with solve_ivp between the samples."""
    c = model.coefficients()
    cpr = model.params.counts_per_rev
    ctrl = controller.copy()
    n = int(round(DURATION / TS))
    x = np.array([0.0, 0.0, 0.0])
    stuck = True
    counts = np.empty(n, dtype=np.int64)
    for k in range(n):
        cnt = math.floor(x[2] * cpr / (2 * math.pi) + 1e-9)
        counts[k] = cnt
        u = ctrl(cnt, round(TARGET * cpr / (2 * math.pi)), TS)
        x, stuck = ivp_hold(c, x, stuck, max(-c.v_supply, min(c.v_supply, u)), k * TS, (k + 1) * TS)
    return counts


def sweep_seconds(make_motor) -> float:
    t0 = time.perf_counter()
    with make_motor() as m:
        run_sweep(m, sweep_frequencies(TS, n=14), offset=6.0, amplitude=3.0)
    return time.perf_counter() - t0


def main(argv) -> int:
    p = lab_motor()
    model = MotorModel(p)
    ctrl = imc_position_tuning(p.static_gain, p.tau_mechanical, tau_cl=0.2, structure="cascade").controller()
    simulate_position(model, ctrl, TARGET, DURATION)                   # load the compiled kernel
    t_lab, res = best_of(lambda: simulate_position(model, ctrl, TARGET, DURATION, sample_time=TS), 30)
    t_ivp, counts = best_of(lambda: ivp_position_loop(model, ctrl), 2)
    dc = int(np.max(np.abs(res.counts - counts)))
    m = res.metrics()
    print(f"90 degree position step, cascade, Ts = {TS * 1e3:.0f} ms, {DURATION:g} s, plant at 1 kHz "
          f"({res.t.size} controller periods): settles to +/-1 count in {m['settling_time']:.2f} s")
    print(f"  labkit simulate_position    : {t_lab * 1e3:8.2f} ms  (best of 30; target <= 50 ms)")
    print(f"  per-period solve_ivp loop   : {t_ivp * 1e3:8.1f} ms  (best of 2, LSODA rtol 1e-8)")
    print(f"  ratio                       : {t_ivp / t_lab:8.0f} x faster")
    print(f"  largest count difference between the two: {dc} counts")
    from labkit.lessons.axis_widgets import position_widget

    lf = position_widget(p.static_gain, p.tau_mechanical, model=model)
    values = iter(np.linspace(0.05, 0.5, 40))
    t_widget, _ = best_of(lambda: setattr(lf.controls["tau_cl"], "value", float(next(values))), 20)
    print(f"  position_widget, one slider move (gains, simulation, figure update): {t_widget * 1e3:.1f} ms (best of 20)")
    ok = t_lab <= 0.050 and t_widget <= 0.1

    sweep_frequencies(TS, n=14)
    t_sim = min(sweep_seconds(lambda: SimulatedMotor(p, sample_time=TS)) for _ in range(3))
    kit_s = 123.0
    print(f"one stepped-sine sweep, 14 frequencies 0.1-9 Hz, Ts = {TS * 1e3:.0f} ms ({kit_s:.0f} s of kit time):")
    print(f"  labkit run_sweep, in-process simulated kit : {t_sim:8.3f} s  (best of 3; target < 5 s); "
          f"{kit_s / t_sim:.0f} x faster than the kit itself")
    if "--no-hil" not in argv:
        from labkit.hardware.connect import open_motor
        from labkit.hardware.hil import SimulatedArduino, build_dir

        if (build_dir() / "labkit-hil").is_file():
            board = SimulatedArduino(p, realtime=False).start()
            try:
                t_hil = sweep_seconds(lambda: open_motor(board.port, watchdog=5.0, sample_time=TS))
            finally:
                board.close()
            print(f"  the firmware on the simulated Arduino (fast) : {t_hil:8.2f} s  ({t_hil / t_sim:.0f} x slower "
                  "than the in-process kit)")
        else:
            print("  (the simulated Arduino is not built: `make firmware`)")
    ok = ok and t_sim < 5.0
    print("  targets met" if ok else "  TARGET MISSED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
