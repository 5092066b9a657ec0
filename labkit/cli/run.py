"""``labkit run``: a closed-loop run of the on-board PI (gains from the IMC rule), recorded to CSV."""

from __future__ import annotations

import argparse

from labkit.cli import args as checks
from labkit.cli.step import add_device_options, check_device_args, mean_last, motor_driven, open_from_args


#: Largest setpoint magnitude [rad/s]: 1.5 x the EMG30's no-load output speed at 12 V
#: (216 rpm = 22.6 rad/s, EMG30 datasheet); a larger one cannot be reached.
MAX_SPEED = 34.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="closed-loop speed control with the on-board PI, recorded to CSV",
        description="Run the board's PI controller (at the sample time) on a speed setpoint for --duration "
                    "seconds and record t, u, omega, counts, i, setpoint to --out as samples arrive. "
                    "Gains: `labkit tune STEP.csv` prints the IMC ones (paper Eq. 7). The motor is left at 0 V.",
    )
    p.add_argument("--kc", type=float, required=True, help="controller gain Kc [V/(rad/s)]")
    p.add_argument("--ti", type=float, required=True, help="integral time Ti [s] (0: no integral action)")
    p.add_argument("--setpoint", type=float, required=True, help="speed setpoint [rad/s]")
    p.add_argument("--duration", type=float, default=5.0, help="length of the run [s] (default 5)")
    p.add_argument("--anti-windup", default="conditional",
                   help="none, conditional (the paper's fix, default) or back-calculation")
    p.add_argument("--tt", type=float, default=None, help="tracking time of back-calculation [s] (default Ti)")
    add_device_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.hardware.runs import run_pi_steps
    from labkit.hardware.validate import check_pi

    kc, ti, sp, mode, tt = check_pi(args.kc, args.ti, args.setpoint, args.anti_windup, args.tt)
    checks.number("--kc", kc, "V/(rad/s)", 0.0, 1000.0, lo_open=True)
    checks.number("--ti", ti, "s (0: no integral action)", 0.0, 1000.0)
    checks.number("--setpoint", sp, "rad/s (1.5 x the EMG30's no-load speed)", -MAX_SPEED, MAX_SPEED)
    if tt is not None:
        checks.number("--tt", tt, "s", 0.0, 1000.0, lo_open=True)
    duration = checks.duration("--duration", args.duration)
    out = check_device_args(args, "run")
    with open_from_args(args) as motor:
        motor_driven(args, out)
        samples = run_pi_steps(motor, kc, ti, sp, duration=duration, anti_windup=mode, tt=tt, record=out,
                               command="labkit run")
        rows, lost = motor.last_recorder.rows, motor.lost_samples
    omegas = [s.omega for s in samples]
    peak = max(omegas) if sp >= 0 else min(omegas)
    overshoot = 100.0 * (peak - sp) / sp if sp else float("nan")
    print(f"PI Kc={kc:g} V/(rad/s) Ti={ti:g} s ({mode}) on {motor.source}: {rows} samples, {lost} lost, "
          f"written to {out}")
    print(f"setpoint {sp:g} rad/s: speed at the end {mean_last(omegas, 0.2):.2f} rad/s, peak {peak:.2f} rad/s "
          f"(overshoot {max(0.0, overshoot):.0f} %), max |u| {max(abs(s.u) for s in samples):.2f} V")
    return 0
