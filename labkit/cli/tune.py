"""``labkit tune``: identify the FOPDT model (Eq. 6) from a step-test file and print the IMC gains (Eq. 7).

Read a step-test measurement (CSV with columns t [s], u [V], omega [rad/s]; leading '# key:
value' lines allowed), find the controller-output step, estimate the first-order-plus-dead-time
model K e^(-td s)/(tau s + 1) (paper Eq. 6) by the 63.2 %, two-point and least-squares methods,
and print the IMC gains Kc = tau / (K (tau_cl + td)), Ti = tau (Eq. 7) for
labkit.control.controller.PID.
"""

from __future__ import annotations

import argparse
import json
import math

from labkit.errors import DataFileError, ParameterError

METHODS = {"lsq": "least squares", "632": "63.2%", "two-point": "two-point"}


def register(sub: argparse._SubParsersAction) -> None:
    # the description is this module's docstring after its first line
    p = sub.add_parser("tune", help="identify K, tau, td from an open-loop step file and print the IMC PI gains",
                       description=__doc__.split("\n\n", 1)[1].strip(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="STEP.csv", help="step-test measurement file")
    p.add_argument("--tau-cl", type=float, default=None, metavar="SECONDS",
                   help="desired closed-loop time constant [s] (default: tau, the paper's choice)")
    p.add_argument("--method", choices=sorted(METHODS), default="lsq",
                   help="model the gains are computed from: lsq (least squares, default; uses its td), "
                        "632 (the paper's 63.2 %% method, td = 0) or two-point")
    p.add_argument("--u-timing", choices=("auto", "start", "end"), default="auto",
                   help="when each u sample acted: from its time on (start, a simulation), during the period "
                        "ending at its time (end, the board's open-loop samples) or decide from the data (auto)")
    p.add_argument("--json", action="store_true",
                   help='print one JSON object {"K", "K_percent", "tau", "td", "tau_cl", "Kc", "Ti"}')
    from labkit.cli.args import add_motor

    add_motor(p)
    p.set_defaults(func=run)


def _load(path: str, motor=None):
    from labkit.measurement.files import load_measurement

    df = load_measurement(path, motor=motor, motor_file="the --motor file")
    if "u" not in df.columns:
        raise DataFileError(
            f"{path!r} has no voltage column 'u' [V] (columns: {list(df.columns)!r}); a step test for IMC "
            "tuning steps the controller output in volts."
        )
    if "omega" not in df.columns:
        raise DataFileError(f"{path!r} has no speed column 'omega' [rad/s] (columns: {list(df.columns)!r}).")
    return df


def run(args: argparse.Namespace) -> int:
    from labkit.fitting.fopdt import identify_step
    from labkit.control.tuning import imc_tuning

    if args.tau_cl is not None and not (math.isfinite(args.tau_cl) and 0 < args.tau_cl <= 100):
        raise ParameterError(f"--tau-cl must be a positive number of seconds, at most 100, got {args.tau_cl!r}; "
                             "e.g. --tau-cl 0.15.")
    from labkit.cli.args import input_file, motor_arg

    motor = motor_arg(args)
    df = _load(input_file("STEP.csv", args.file), motor)
    spans = {}
    if motor is not None:   # the paper's spans (0 to the supply, 0 to the no-load speed there) of this motor
        spans = {"co_span": (0.0, motor.v_supply), "pv_span": (0.0, motor.steady_speed(motor.v_supply))}
    ident = identify_step(df, u_timing=args.u_timing, **spans)
    model = {m.method: m for m in ident.methods}[METHODS[args.method]]
    gains = imc_tuning(model, tau_cl=args.tau_cl)
    result = {
        "K": model.K, "K_percent": model.K_percent, "tau": model.tau, "td": model.td,
        "tau_cl": gains.tau_cl, "Kc": gains.Kc, "Ti": gains.Ti,
    }
    if args.json:
        print(json.dumps(result))
        return 0
    w = model.window
    print(f"step test {args.file}: CO {w.u0:g} -> {w.u1:g} V at t = {w.t_step:g} s "
          f"(u timing: {w.u_timing}); PV {w.y0:.3g} -> {w.y1:.3g} rad/s")
    whose = (f"the no-load speed of {args.motor} at {motor.v_supply:g} V" if motor is not None
             else "EMG30 no-load speed at 12 V")
    print(f"spans for K%: CO {model.co_span[0]:g}-{model.co_span[1]:g} V, "
          f"PV {model.pv_span[0]:g}-{model.pv_span[1]:.4g} rad/s ({whose})")
    print()
    print(f"{'method':<15}{'K [(rad/s)/V]':>15}{'K [%/%]':>10}{'tau [s]':>10}{'td [s]':>9}{'fit [%]':>9}")
    for m in ident.methods:
        mark = "  <- used" if m is model else ""
        print(f"{m.method:<15}{m.K:>15.4g}{m.K_percent:>10.4g}{m.tau:>10.4g}{m.td:>9.3g}{m.fit_percent:>9.1f}{mark}")
    print()
    print(f"IMC (Eq. 7), tau_cl = {gains.tau_cl:.4g} s:  Kc = {gains.Kc:.4g} V/(rad/s),  Ti = {gains.Ti:.4g} s,  Td = 0")
    print(f"closed-loop time constant by design: {gains.closed_loop_time_constant:.4g} s"
          + (f" after a dead time of {gains.td:.3g} s" if gains.td > 0 else ""))
    return 0
