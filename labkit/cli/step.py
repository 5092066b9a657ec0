"""``labkit step``: the paper's open-loop step test (2 V -> 10 V) on the board or the simulator, as CSV."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from labkit.cli import args as checks
from labkit.cli.args import add_force


def add_device_options(p: argparse.ArgumentParser) -> None:
    """Options shared by the hardware commands (``step``, ``run``)."""
    p.add_argument("--port", default="auto",
                   help="'sim' (in-process simulator), 'auto' (the one Arduino found by USB id, default) "
                        "or a serial device: /dev/ttyACM0, COM3, the simulated Arduino's pty")
    p.add_argument("--sample-time", type=float, default=0.05,
                   help="sample period Ts [s], whole ms (default 0.05, the paper's)")
    p.add_argument("--out", default=None,
                   help="CSV file to write as samples arrive (default runs/<command>-<date>-<time>.csv); "
                        "an existing file is refused unless --force")
    add_force(p, "recording")
    p.add_argument("--realtime", action="store_true",
                   help="with --port sim: pace the simulator by the wall clock (default: as fast as it computes)")
    p.add_argument("--watchdog", type=float, default=0.5,
                   help="board watchdog [s] (0.05-5, default 0.5): 0 V if the host goes silent this long; "
                        "use 5 for a simulated Arduino in --fast mode")


def check_device_args(args: argparse.Namespace, command: str) -> str:
    """Check the shared options before any motor is opened; returns the recording's path."""
    from labkit import safefiles
    from labkit.hardware.validate import check_sample_time

    check_sample_time(checks.number("--sample-time", args.sample_time, "s", 0.001, 1.0))
    checks.number("--watchdog", args.watchdog, "s", 0.05, 5.0)
    out = args.out or default_out(command)
    if not args.out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
    safefiles.check_output(out, force=args.force, what="recording")
    return out


def motor_driven(args: argparse.Namespace, out: str) -> None:
    """From now on Ctrl-C says the motor was commanded to 0 V and where the samples are."""
    args.on_interrupt = (f"the samples so far are in {out} (no '# status: complete' line); "
                         "motor commanded to 0 V")


def open_from_args(args: argparse.Namespace):
    """The motor the options name (the simulator takes ``--realtime``, a board ``--watchdog``)."""
    from labkit.hardware.connect import open_motor

    options = {}
    if str(args.port).strip().lower() == "sim":
        options["realtime"] = args.realtime
    else:
        options["watchdog"] = args.watchdog
    return open_motor(args.port, sample_time=args.sample_time, **options)


def default_out(command: str) -> str:
    return time.strftime(f"runs/{command}-%Y%m%d-%H%M%S.csv")


def mean_last(values, fraction: float = 0.25) -> float:
    n = max(1, int(len(values) * fraction))
    tail = values[-n:]
    return sum(tail) / len(tail) if tail else float("nan")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "step",
        help="open-loop voltage step (the paper's 2 -> 10 V test), recorded to CSV",
        description="Apply --from volts, step to --to volts at --at seconds, record --duration seconds of "
                    "samples (t, u, omega, counts, i, setpoint) to --out as they arrive. The motor is left at 0 V.",
    )
    p.add_argument("--from", dest="v_from", type=float, default=2.0, help="voltage before the step [V] (default 2)")
    p.add_argument("--to", dest="v_to", type=float, default=10.0, help="voltage after the step [V] (default 10)")
    p.add_argument("--at", type=float, default=1.0, help="step time after the start of the recording [s] (default 1)")
    p.add_argument("--duration", type=float, default=3.0, help="length of the recording [s] (default 3)")
    add_device_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.hardware.runs import run_step
    from labkit.errors import ParameterError

    duration = checks.duration("--duration", args.duration)
    at = checks.step_time("--at", args.at, duration)
    v_from = checks.voltage("--from", args.v_from)
    v_to = checks.voltage("--to", args.v_to)
    out = check_device_args(args, "step")
    with open_from_args(args) as motor:
        for v in (v_from, v_to):
            if abs(v) > motor.v_supply:
                raise ParameterError(f"{v!r} V is beyond the {motor.v_supply:g} V supply; the board would clamp it.")
        motor_driven(args, out)
        samples = run_step(motor, v_from, v_to, at=at, duration=duration, record=out, command="labkit step")
        rows, lost = motor.last_recorder.rows, motor.lost_samples
    t0 = samples[0].t
    before = [s.omega for s in samples if s.t - t0 < at - 0.5 * motor.sample_time]
    after = [s.omega for s in samples if s.t - t0 >= at - 0.5 * motor.sample_time]
    print(f"step {v_from:g} V -> {v_to:g} V at {at:g} s on {motor.source}: {rows} samples, {lost} lost, "
          f"written to {out}")
    print(f"speed before the step {mean_last(before):.2f} rad/s, at the end {mean_last(after):.2f} rad/s")
    return 0
