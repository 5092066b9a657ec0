"""Benchmark: host-side control-loop timing at Ts = 50 ms against the simulated Arduino.

Scenario: a student's speed controller running in Python on the host
(labkit.control.controller.PID, IMC gains, conditional anti-windup) talking to the real
firmware on the simulated Arduino (labkit.hardware.hil.SimulatedArduino, real-time mode)
through the serial driver (labkit.hardware.serial_motor.SerialMotor). Each period: read
the newest sample, compute u, send ``V u`` and wait for its ``OK`` (a round trip
over the pty). 600 periods (30 s) each:

* labkit.control.realtime.RealTimeLoop: absolute deadlines t0 + k Ts on the monotonic clock;
* the alternative one writes first: the same body followed by ``time.sleep(Ts)``.

The two run in alternating blocks of 100 periods, so both see the same machine
load (on a shared machine the load changes by the minute).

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

from labkit.control.controller import PID
from labkit.motor.params import lab_motor
from labkit.control.realtime import RealTimeLoop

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


class Tally:
    """Period errors and drift collected over blocks."""

    def __init__(self) -> None:
        self.errors: list[float] = []
        self.drift = 0.0
        self.periods = 0
        self.rtt: list[float] = []
        self.missed = 0
        self.skipped = 0

    def add_block(self, starts, ks) -> None:
        starts, ks = np.asarray(starts), np.asarray(ks, dtype=float)
        self.errors += list(np.abs(np.diff(starts) - TS * np.diff(ks)))
        late = starts - TS * ks
        self.drift += late[-1] - late[0]
        self.periods += len(starts) - 1

    def summary(self) -> dict:
        pe = np.asarray(self.errors)
        return {"p50": np.percentile(pe, 50), "p99": np.percentile(pe, 99), "max": pe.max(),
                "drift": self.drift, "n": self.periods}


def block_realtime(motor, pid, n: int, tally: Tally) -> None:
    loop = RealTimeLoop(TS, n=n)
    for tick in loop:
        body(motor, pid, tick.dt, tally.rtt)
    tally.add_block(loop.stats.starts, loop.stats.ks)
    tally.missed += loop.stats.n_missed
    tally.skipped += loop.stats.n_skipped


def block_naive(motor, pid, n: int, tally: Tally) -> None:
    starts = []
    t0 = time.monotonic()
    for _ in range(n):
        starts.append(time.monotonic() - t0)
        body(motor, pid, TS, tally.rtt)
        time.sleep(TS)
    tally.add_block(starts, np.arange(n))


def show(name: str, s: dict, rtt: list) -> None:
    print(f"{name:<28} |period error| p50 {s['p50'] * 1e3:6.3f} ms  p99 {s['p99'] * 1e3:6.3f} ms  "
          f"max {s['max'] * 1e3:6.3f} ms  drift over {s['n']} periods {s['drift'] * 1e3:8.1f} ms  "
          f"(V round trip median {np.median(rtt) * 1e3:.2f} ms)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=600, help="periods per loop (default 600 = 30 s)")
    args = ap.parse_args(argv)
    try:
        from labkit.hardware.hil import SimulatedArduino

        board = SimulatedArduino(realtime=True).start()
    except Exception as exc:  # noqa: BLE001 - report any reason the harness cannot start, then skip
        print(f"SKIP: the simulated Arduino is not available ({exc}); run `make firmware`.")
        return 0
    from labkit.hardware.serial_motor import SerialMotor

    blocks = max(1, round(args.n / 100))
    per = args.n // blocks + 1           # +1: each block of `per` starts gives per - 1 periods
    rt_t, naive_t = Tally(), Tally()
    try:
        with SerialMotor(board.port) as motor:
            motor.latest()
            pid_rt, pid_naive = imc_pid(10.0), imc_pid(10.0)
            for _ in range(blocks):
                block_realtime(motor, pid_rt, per, rt_t)
                block_naive(motor, pid_naive, per, naive_t)
            lost = motor.lost_samples
    finally:
        board.close()
    rt, naive = rt_t.summary(), naive_t.summary()
    print(f"host loop at Ts = {TS * 1e3:.0f} ms against the simulated Arduino (real time), {rt['n']} periods each "
          f"in {blocks} alternating blocks, {lost} sample lines lost")
    show("labkit RealTimeLoop", rt, rt_t.rtt)
    show("naive time.sleep(Ts) loop", naive, naive_t.rtt)
    print(f"labkit loop: {rt_t.missed} missed deadlines ({rt_t.skipped} skipped)")
    ratio = naive["p99"] / rt["p99"] if rt["p99"] > 0 else float("inf")
    print(f"ratio naive/labkit p99 |period error|: {ratio:.1f}x")
    ok = rt["p99"] <= TARGET_P99
    print(f"target p99 <= {TARGET_P99 * 1e3:.0f} ms: {'met' if ok else 'MISSED'} ({rt['p99'] * 1e3:.3f} ms)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
