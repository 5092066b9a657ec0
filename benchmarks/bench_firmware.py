"""Benchmark: the simulated Arduino (firmware/build/labkit-hil) and the firmware's parser.

1. Simulation speed, unthrottled (``--fast``), against real time and against
   simavr's own run loop (which waits on the wall clock whenever the firmware
   idles in SLEEP, so it cannot run faster than real time): 10 s of simulated
   time, idle and while streaming with the on-board PI at Ts = 10 ms.
2. Real-time mode: how closely device time follows the wall clock over 5 s,
   and the round trip of a ``PING`` over the pty (median, p99).
3. The parser fuzzer: lines per second (ASan + UBSan build).

Target: --fast at least 3x real time while streaming (the HIL tests rely on it);
real-time rate within 1 %. Exit code 1 if missed.

Run: ``.venv/bin/python benchmarks/bench_firmware.py`` (after ``make firmware``).
"""

from __future__ import annotations

import re
import subprocess
import sys
import time

import numpy as np
import serial

from labkit.hardware.hil import SimulatedArduino, build_dir, harness_params
from labkit.motor.params import lab_motor

PARAMS = lab_motor()
BUILD = build_dir()


def run_for(seconds: float, *extra: str) -> float:
    """Simulated seconds per wall second for a harness that runs `seconds` of simulated time."""
    cmd = [str(BUILD / "labkit-hil"), "--firmware", str(BUILD / "labkit_motor.elf"), *harness_params(PARAMS),
           "--duration", str(seconds), *extra]
    t0 = time.monotonic()
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    wall = time.monotonic() - t0
    m = re.search(r"stopped at t = ([\d.]+) s simulated", r.stderr)
    return float(m.group(1)) / wall


def read_until(ser, prefix: str, timeout: float = 10.0) -> str:
    deadline = time.monotonic() + timeout
    buf = b""
    while time.monotonic() < deadline:
        buf += ser.read(max(1, ser.in_waiting))
        while b"\n" in buf:
            line, buf = buf.split(b"\n", 1)
            text = line.decode("ascii", "replace")
            if text.startswith(prefix):
                return text
    raise TimeoutError(prefix)


def streaming_speed(seconds: float) -> float:
    """Simulated/wall time with the PI running at Ts = 10 ms and the host reading every line."""
    K, tau = PARAMS.static_gain, PARAMS.tau_mechanical
    with SimulatedArduino(PARAMS, realtime=False) as board:
        ser = serial.Serial(board.port, 115200, timeout=0.05)
        for c in ("WD 5000", "TS 10", f"PI {1 / K:.5f} {tau:.5f} conditional", "SP 12", "STREAM 1"):
            ser.write((c + "\n").encode())
            read_until(ser, "OK")
        first = read_until(ser, "D ")
        t0_dev, t0 = int(first.split()[2]), time.monotonic()
        n, last = 0, first
        while True:
            last = read_until(ser, "D ")
            n += 1
            if n % 50 == 0:
                ser.write(b"PING\n")
            if int(last.split()[2]) - t0_dev >= seconds * 1000:
                break
        wall = time.monotonic() - t0
        ser.close()
    return (int(last.split()[2]) - t0_dev) / 1000 / wall


def realtime_check(seconds: float) -> tuple[float, float, float]:
    with SimulatedArduino(PARAMS, realtime=True) as board:
        ser = serial.Serial(board.port, 115200, timeout=0.05)
        for c in ("WD 5000", "STREAM 1"):
            ser.write((c + "\n").encode())
            read_until(ser, "OK")
        first = read_until(ser, "D ")
        t0_dev, t0 = int(first.split()[2]), time.monotonic()
        rtt = []
        while time.monotonic() - t0 < seconds:
            ser.reset_input_buffer()
            s = time.monotonic()
            ser.write(b"PING\n")
            read_until(ser, "OK PING")
            rtt.append(time.monotonic() - s)
            time.sleep(0.02)
        last = read_until(ser, "D ")
        rate = (int(last.split()[2]) - t0_dev) / 1000 / (time.monotonic() - t0)
        ser.close()
    return rate, float(np.median(rtt)) * 1e3, float(np.percentile(rtt, 99)) * 1e3


def main() -> int:
    ok = True
    idle_ours = run_for(10.0, "--fast")
    idle_lib = run_for(3.0, "--fast", "--simavr-run")
    print(f"idle firmware, 10 s simulated: {idle_ours:5.1f}x real time with labkit-hil's run loop, "
          f"{idle_lib:4.2f}x with simavr's own (ratio {idle_ours / idle_lib:.1f})")
    stream = streaming_speed(10.0)
    print(f"streaming at Ts = 10 ms with the on-board PI, host reading every line: {stream:5.1f}x real time")
    ok &= stream >= 3.0
    rate, rtt_med, rtt_p99 = realtime_check(5.0)
    print(f"--realtime: device clock runs at {rate:.4f}x the wall clock over 5 s "
          f"(error {abs(rate - 1) * 100:.2f} %); PING round trip median {rtt_med:.2f} ms, p99 {rtt_p99:.2f} ms "
          "(115200 baud alone: 0.87 ms for the 10 characters)")
    ok &= abs(rate - 1) < 0.01
    t0 = time.monotonic()
    r = subprocess.run([str(BUILD / "fuzz_parser"), "200000", "1"], capture_output=True, text=True, timeout=600)
    dt = time.monotonic() - t0
    print(f"parser fuzzer: 200000 lines in {dt:.2f} s ({200000 / dt:,.0f} lines/s, ASan+UBSan), "
          f"{'passed' if r.returncode == 0 else 'FAILED'}")
    ok &= r.returncode == 0
    if not ok:
        print("target missed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
