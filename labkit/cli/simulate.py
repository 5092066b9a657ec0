"""``labkit simulate``: a quick open-loop step on the simulated EMG30, written as CSV."""

from __future__ import annotations

import argparse
import sys

from labkit.cli import args as checks
from labkit.cli.args import add_force, add_motor


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate a voltage step on the EMG30 model and write CSV")
    p.add_argument("--from", dest="v_from", type=float, default=2.0, help="initial voltage [V] (default 2)")
    p.add_argument("--to", dest="v_to", type=float, default=10.0, help="voltage after the step [V] (default 10)")
    p.add_argument("--at", type=float, default=1.0, help="step time [s] (default 1)")
    p.add_argument("--duration", type=float, default=3.0, help="run length [s] (default 3)")
    p.add_argument("--sample-time", type=float, default=0.01, help="output sample time [s] (default 0.01)")
    p.add_argument("--lab-load", action="store_true", help="drive the lab's record-and-plates load")
    p.add_argument("--out", default="-", help="output CSV (default: stdout); an existing file is refused "
                                              "unless --force")
    add_force(p)
    add_motor(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from labkit import safefiles
    from labkit.motor.params import EMG30, lab_motor
    from labkit.motor.sim import simulate

    duration = checks.duration("--duration", args.duration)
    ts = checks.number("--sample-time", args.sample_time, "s", 1e-4, duration / 2)
    checks.samples_bound(duration, ts)
    at = checks.step_time("--at", args.at, duration)
    motor = checks.motor_arg(args)
    supply = motor.v_supply if motor is not None else checks.SUPPLY_V
    v_from = checks.voltage("--from", args.v_from, supply)
    v_to = checks.voltage("--to", args.v_to, supply)
    if args.out != "-":
        safefiles.check_output(args.out, force=args.force, what="--out file")
    if motor is not None:
        from labkit.motor.inertia import paper_load

        params = motor.replace(J=motor.J + paper_load().J) if args.lab_load else motor
    else:
        params = lab_motor() if args.lab_load else EMG30
    t = np.round(np.arange(0.0, duration + 1e-12, ts), 9)
    u = np.where(t < at, v_from, v_to)
    df = simulate(params, u, t)
    if args.out == "-":
        df.to_csv(sys.stdout, index=False, float_format="%.6g")
    else:
        with safefiles.atomic_write(args.out, force=args.force, what="--out file") as fh:
            df.to_csv(fh, index=False, float_format="%.6g", lineterminator="\n")
        print(f"wrote {len(df)} samples to {args.out}", file=sys.stderr)
    return 0
