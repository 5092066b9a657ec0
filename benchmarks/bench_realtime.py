"""Benchmark: host-side control-loop timing at Ts = 50 ms against the simulated Arduino.

Scenario: a student's speed controller running in Python on the host
(labkit.controller.PID, IMC gains, conditional anti-windup) talking to the real
firmware on the simulated Arduino (labkit.hil.SimulatedArduino, real-time mode)
through the serial driver (labkit.serial_motor.SerialMotor). Each period: read
the newest sample, compute u, send ``V u`` and wait for its ``OK`` (a round trip
over the pty). 600 periods (30 s) each:

* labkit.realtime.RealTimeLoop: absolute deadlines t0 + k Ts on the monotonic clock;
* the alternative one writes first: the same body followed by ``time.sleep(Ts)``.

Period error = measured time between consecutive period starts minus Ts. Target
(issue 5): p99 of |period error| <= 2 ms over 600 samples. Prints p50/p99/max of
|period error|, the drift after 600 periods, missed deadlines, and the ratio of
the naive loop's p99 to labkit's. Exit code 1 if the target is missed.

Run: ``.venv/bin/python benchmarks/bench_realtime.py [--n 600]`` (needs ``make firmware``).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from labkit.controller import PID
from labkit.params import lab_motor
from labkit.realtime import RealTimeLoop

TS = 0.05
TARGET_P99 = 2e-3   # [s], issue 5


def imc_pid(setpoint: float) -> PID:
    p = lab_motor()
    K, tau = p.static_gain, p.tau_mechanical          # FOPDT of the model (Eq. 6), td = 0
    return PID(Kc=tau / (K * tau), Ti=tau, setpoint=setpoint, sample_time=TS)   # IMC, Eq. 7, tau_cl = tau


def body(motor, pid, dt, rtt):
    s = motor.latest()
    u = pid(s.omega, dt=dt)
    t = time.perf_counter()
    motor.set_voltage(u)
    rtt.append(time.perf_counter() - t)
    return s


def stats(starts: np.ndarray, ks: np.ndarray) -> dict:
    pe = np.abs(np.diff(starts) - TS * np.diff(ks))
    late = starts - TS * ks
    return {"p50": np.percentile(pe, 50), "p99": np.percentile(pe, 99), "max": pe.max(),
            "drift": late[-1] - late[0], "n": len(starts)}


def run_realtime(motor, n: int) -> tuple[dict, list, object]:
    pid, rtt = imc_pid(10.0), []
    loop = RealTimeLoop(TS, n=n)
    for tick in loop:
        body(motor, pid, tick.dt, rtt)
    st = loop.stats
    return stats(np.asarray(st.starts), np.asarray(st.ks, dtype=float)), rtt, st


def run_naive(motor, n: int) -> tuple[dict, list]:
    pid, rtt, starts = imc_pid(10.0), [], []
    t0 = time.monotonic()
    for _ in range(n):
        starts.append(time.monotonic() - t0)
        body(motor, pid, TS, rtt)
        time.sleep(TS)
    return stats(np.asarray(starts), np.arange(n, dtype=float)), rtt


def show(name: str, s: dict, rtt: list) -> None:
    print(f"{name:<28} |period error| p50 {s['p50'] * 1e3:6.3f} ms  p99 {s['p99'] * 1e3:6.3f} ms  "
          f"max {s['max'] * 1e3:6.3f} ms  drift after {s['n']} periods {s['drift'] * 1e3:8.1f} ms  "
          f"(V round trip median {np.median(rtt) * 1e3:.2f} ms)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=600, help="periods per loop (default 600 = 30 s)")
    args = ap.parse_args(argv)
    try:
        from labkit.hil import SimulatedArduino

        board = SimulatedArduino(realtime=True).start()
    except Exception as exc:  # noqa: BLE001 - report any reason the harness cannot start, then skip
        print(f"SKIP: the simulated Arduino is not available ({exc}); run `make firmware`.")
        return 0
    from labkit.serial_motor import SerialMotor

    try:
        with SerialMotor(board.port) as motor:
            motor.latest()
            rt, rtt_rt, loop_stats = run_realtime(motor, args.n)
            motor.stop()
            naive, rtt_naive = run_naive(motor, args.n)
            lost = motor.lost_samples
    finally:
        board.close()
    print(f"host loop at Ts = {TS * 1e3:.0f} ms against the simulated Arduino (real time), {args.n} periods each, "
          f"{lost} sample lines lost")
    show("labkit RealTimeLoop", rt, rtt_rt)
    show("naive time.sleep(Ts) loop", naive, rtt_naive)
    print(f"labkit loop: {loop_stats.n_missed} missed deadlines ({loop_stats.n_skipped} skipped)")
    ratio = naive["p99"] / rt["p99"] if rt["p99"] > 0 else float("inf")
    print(f"ratio naive/labkit p99 |period error|: {ratio:.1f}x")
    ok = rt["p99"] <= TARGET_P99
    print(f"target p99 <= {TARGET_P99 * 1e3:.0f} ms: {'met' if ok else 'MISSED'} ({rt['p99'] * 1e3:.3f} ms)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
