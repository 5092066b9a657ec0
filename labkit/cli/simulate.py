"""``labkit simulate``: a quick open-loop step on the simulated EMG30, written as CSV."""

from __future__ import annotations

import argparse
import sys

from labkit.errors import ParameterError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate a voltage step on the EMG30 model and write CSV")
    p.add_argument("--from", dest="v_from", type=float, default=2.0, help="initial voltage [V] (default 2)")
    p.add_argument("--to", dest="v_to", type=float, default=10.0, help="voltage after the step [V] (default 10)")
    p.add_argument("--at", type=float, default=1.0, help="step time [s] (default 1)")
    p.add_argument("--duration", type=float, default=3.0, help="run length [s] (default 3)")
    p.add_argument("--sample-time", type=float, default=0.01, help="output sample time [s] (default 0.01)")
    p.add_argument("--lab-load", action="store_true", help="drive the lab's record-and-plates load")
    p.add_argument("--out", default="-", help="output CSV (default: stdout)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from labkit.motor.params import EMG30, lab_motor
    from labkit.motor.sim import simulate

    if args.sample_time <= 0 or args.duration <= args.sample_time:
        raise ParameterError(
            f"need 0 < --sample-time < --duration, got {args.sample_time!r} and {args.duration!r} s."
        )
    params = lab_motor() if args.lab_load else EMG30
    t = np.round(np.arange(0.0, args.duration + 1e-12, args.sample_time), 9)
    u = np.where(t < args.at, args.v_from, args.v_to)
    df = simulate(params, u, t)
    if args.out == "-":
        df.to_csv(sys.stdout, index=False, float_format="%.6g")
    else:
        df.to_csv(args.out, index=False, float_format="%.6g")
    return 0
