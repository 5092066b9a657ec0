"""``labkit move`` (a position move with the on-board position loop) and ``labkit sweep`` (a stepped-sine
frequency sweep or a chirp), both recorded to CSV as samples arrive, with progress on stderr."""

from __future__ import annotations

import argparse
import math

from labkit.cli import args as checks
from labkit.cli.step import add_device_options, check_device_args, motor_driven


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "move",
        help="position move with the on-board position loop (POS), recorded to CSV",
        description="Move the shaft by --to degrees with the board's position loop (a PID on the angle or the "
                    "cascade around the speed PI, IMC-tuned for the integrating plant from --step-file or the lab "
                    "motor), as a step or along a trapezoidal / S-curve profile; record t, u, omega, counts, i, "
                    "setpoint [counts] to --out as samples arrive. Prints settling time to +/-1 count, overshoot "
                    "and whether the count still cycles. The motor is left at 0 V.",
    )
    p.add_argument("--to", type=float, required=True, help="target angle [deg of the output shaft] from where it stands")
    p.add_argument("--structure", choices=("cascade", "pid"), default="cascade",
                   help="cascade: P position around the speed PI (default); pid: PID on the angle")
    p.add_argument("--tau-cl", type=float, default=0.2, help="closed-loop time constant asked of IMC [s] (default 0.2)")
    p.add_argument("--no-integral", action="store_true", help="pid: a PD (no integral action)")
    p.add_argument("--deadband", type=int, default=0, help="dead band on the error [counts]: 0 V and no integral inside")
    p.add_argument("--step-file", default=None,
                   help="step-test CSV (lesson 03) to tune from (default: the lab motor's K and tau)")
    p.add_argument("--profile", choices=("step", "trapezoid", "s-curve"), default="step", help="how to move (default step)")
    p.add_argument("--v-max", type=float, default=4.0, help="profile speed limit [rad/s] (default 4)")
    p.add_argument("--a-max", type=float, default=10.0, help="profile acceleration limit [rad/s^2] (default 10)")
    p.add_argument("--j-max", type=float, default=80.0, help="S-curve jerk limit [rad/s^3] (default 80)")
    p.add_argument("--feedforward", type=float, default=0.0, help="cascade velocity feedforward, 0..1 (default 0)")
    p.add_argument("--duration", type=float, default=4.0, help="length of the recording [s] (default 4)")
    p.add_argument("--backlash", type=float, default=0.0,
                   help="with --port sim: a gearbox dead angle [deg] between the motor side and the load")
    p.add_argument("--encoder", choices=("motor", "load"), default="motor",
                   help="with --port sim: the encoder on the motor shaft (the EMG30's, default) or on the load")
    add_device_options(p)
    p.set_defaults(func=run_move_cmd)

    s = sub.add_parser(
        "sweep",
        help="frequency response: stepped sines (or a chirp) around an operating voltage, recorded to CSV",
        description="Drive the board with offset + amplitude sin(2 pi f t), the voltage set by the board at every "
                    "sample, at --n log-spaced frequencies from --f-min to --f-max (default 0.9 of the Nyquist limit), "
                    "or one --chirp; record t, u, omega, counts, i, setpoint [= f, Hz] to --out as samples arrive; "
                    "print gain and phase per frequency (lock-in, 95 % intervals) and, with --kc and --ti, the "
                    "speed loop's margins from the measured points. The motor is left at 0 V.",
    )
    s.add_argument("--offset", type=float, default=6.0, help="operating voltage [V] (default 6)")
    s.add_argument("--amplitude", type=float, default=3.0, help="sine amplitude [V] (default 3)")
    s.add_argument("--f-min", type=float, default=0.1, help="lowest frequency [Hz] (default 0.1)")
    s.add_argument("--f-max", type=float, default=None, help="highest frequency [Hz] (default 0.9 / (2 Ts))")
    s.add_argument("--n", type=int, default=14, help="number of frequencies (default 14)")
    s.add_argument("--periods", type=float, default=3.0, help="periods per frequency (default 3)")
    s.add_argument("--min-seconds", type=float, default=3.0, help="at least this long per frequency [s] (default 3)")
    s.add_argument("--chirp", default=None, metavar="F0:F1:T",
                   help="instead: one linear chirp from F0 to F1 Hz in T seconds (e.g. 0.2:6:60)")
    s.add_argument("--kc", type=float, default=None, help="speed PI gain [V/(rad/s)] for the margins")
    s.add_argument("--ti", type=float, default=None, help="speed PI integral time [s] for the margins")
    s.add_argument("--json", action="store_true", help="print the points (and margins) as JSON")
    add_device_options(s)
    s.set_defaults(func=run_sweep_cmd)


def _open(args: argparse.Namespace, model=None):
    from labkit.hardware.connect import open_motor

    if str(args.port).strip().lower() == "sim":
        options = {"realtime": args.realtime, "encoder": getattr(args, "encoder", "motor")}
        if model is not None:
            options["model"] = model
        return open_motor("sim", sample_time=args.sample_time, **options)
    return open_motor(args.port, sample_time=args.sample_time, watchdog=args.watchdog)


def run_move_cmd(args: argparse.Namespace) -> int:
    from labkit.control.position import imc_position_tuning, limit_cycle, position_metrics
    from labkit.control.profiles import s_curve_move, trapezoidal_move
    from labkit.errors import ParameterError
    from labkit.hardware.axis import run_move
    from labkit.progress import Progress

    to = checks.number("--to", args.to, "deg", -3600.0, 3600.0)
    tau_cl = checks.number("--tau-cl", args.tau_cl, "s", 0.0, 10.0, lo_open=True)
    deadband = checks.count("--deadband", args.deadband, 0, 1000)
    ff = checks.number("--feedforward", args.feedforward, "(0..1)", 0.0, 1.0)
    duration = checks.duration("--duration", args.duration)
    checks.samples_bound(duration, args.sample_time)
    backlash = checks.number("--backlash", args.backlash, "deg", 0.0, 20.0)
    sim = str(args.port).strip().lower() == "sim"
    if (backlash or args.encoder != "motor") and not sim:
        raise ParameterError("--backlash and --encoder set up the simulated kit: use them with --port sim.")
    if args.structure == "cascade" and args.no_integral:
        raise ParameterError("--no-integral is for --structure pid (the cascade's integral is its speed loop's).")
    model = _tuning_model(args)
    out = check_device_args(args, "move")
    g = imc_position_tuning(model, tau_cl=tau_cl, sample_time=args.sample_time, structure=args.structure,
                            integral=not args.no_integral)
    kw = {"deadband": deadband}
    if args.structure == "cascade":
        kw["velocity_feedforward"] = ff
    controller = g.controller(**kw)
    rad = math.radians(to)
    if args.profile == "trapezoid":
        profile = trapezoidal_move(rad, checks.number("--v-max", args.v_max, "rad/s", 0.0, 100.0, lo_open=True),
                                   checks.number("--a-max", args.a_max, "rad/s^2", 0.0, 1e4, lo_open=True))
    elif args.profile == "s-curve":
        profile = s_curve_move(rad, checks.number("--v-max", args.v_max, "rad/s", 0.0, 100.0, lo_open=True),
                               checks.number("--a-max", args.a_max, "rad/s^2", 0.0, 1e4, lo_open=True),
                               checks.number("--j-max", args.j_max, "rad/s^3", 0.0, 1e6, lo_open=True))
    else:
        profile = None
    plant = _sim_plant(backlash) if sim else None
    progress = Progress("move")
    state = {"n": 0}
    total = max(1, round(duration / args.sample_time))

    def tick(sample):
        state["n"] += 1
        progress(min(state["n"], total), total, f"{sample.counts} counts")

    with _open(args, plant) as motor:
        cpr = motor.counts_per_rev
        motor_driven(args, out)
        if profile is None:
            got = run_move(motor, controller, target=round(to * cpr / 360.0), duration=duration, record=out,
                           on_sample=tick, command="labkit move")
        else:
            got = run_move(motor, controller, profile=profile, duration=duration, record=out, on_sample=tick,
                           command="labkit move")
        progress(total, total)
        rows, lost, source = motor.last_recorder.rows, motor.lost_samples, motor.source
    t = [s.t - got[0].t for s in got]
    c = [s.counts for s in got]
    m = position_metrics(t, [s.setpoint for s in got], c, tail=min(2.0, t[-1] / 2))
    lc = limit_cycle(t, c, t_from=t[-1] / 2, counts_per_rev=cpr)
    print(f"{controller.describe()} on {source}: {rows} samples, {lost} lost, written to {out}")
    settle = f"{m['settling_time']:.2f} s" if math.isfinite(m["settling_time"]) else "never (within the run)"
    print(f"step {m['step']:.0f} counts: settled to +/-1 count after {settle}, overshoot {m['overshoot_counts']:.0f} "
          f"counts, final error {m['final_error']:.0f} counts")
    if lc.cycling:
        print(f"limit cycle over the second half: +/-{lc.amplitude_counts:g} counts, period {lc.period:.2f} s")
    else:
        print("no limit cycle over the second half of the run")
    return 0


def _tuning_model(args):
    """The step-test model to tune from: ``--step-file`` (lesson 03), or the lab motor's own K and tau."""
    from labkit.fitting.fopdt import identify_step
    from labkit.measurement.files import load_measurement
    from labkit.motor.params import lab_motor

    if args.step_file:
        path = checks.input_file("--step-file", args.step_file)
        return identify_step(load_measurement(path)).p632
    from types import SimpleNamespace

    p = lab_motor()      # its first-order model: Eqs. (1)-(5) with La = 0
    return SimpleNamespace(K=p.static_gain, tau=p.tau_mechanical, td=0.0)


def _sim_plant(backlash_deg: float):
    from labkit.motor.effects import create
    from labkit.motor.model import MotorModel
    from labkit.motor.params import lab_motor

    model = MotorModel(lab_motor())
    if backlash_deg:
        model = model.with_effects(create("backlash", gap=math.radians(backlash_deg)))
    return model


def run_sweep_cmd(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from labkit.control import frequency as fr
    from labkit.errors import ParameterError
    from labkit.fitting.lockin import chirp_response, sweep_response
    from labkit.hardware.axis import run_chirp, run_sweep, segment_seconds, sweep_frequencies
    from labkit.progress import Progress

    offset = checks.voltage("--offset", args.offset)
    amplitude = checks.number("--amplitude", args.amplitude, "V", 0.0, 12.0, lo_open=True)
    Ts = args.sample_time
    out = check_device_args(args, "sweep")
    if (args.kc is None) != (args.ti is None):
        raise ParameterError("give both --kc and --ti for the margins, or neither.")
    if args.kc is not None:
        checks.number("--kc", args.kc, "V/(rad/s)", 0.0, 1000.0, lo_open=True)
        checks.number("--ti", args.ti, "s", 0.0, 1000.0, lo_open=True)
    if args.chirp:
        try:
            f0, f1, T = (float(x) for x in args.chirp.split(":"))
        except ValueError:
            raise ParameterError(f"--chirp must be F0:F1:T (Hz, Hz, s), e.g. 0.2:6:60, got {args.chirp!r}.") from None
        checks.samples_bound(checks.duration("--chirp T", T), Ts)
    else:
        freqs = sweep_frequencies(Ts, f_min=checks.number("--f-min", args.f_min, "Hz", 0.0, 500.0, lo_open=True),
                                  f_max=args.f_max, n=checks.count("--n", args.n, 2, 100))
        periods = checks.number("--periods", args.periods, "periods", 1.0, 100.0)
        min_s = checks.number("--min-seconds", args.min_seconds, "s", 0.0, 600.0)
        checks.samples_bound(sum(segment_seconds(f, periods=periods, min_seconds=min_s) for f in freqs), Ts)
    with _open(args) as motor:
        motor_driven(args, out)
        if args.chirp:
            df = run_chirp(motor, f0, f1, T, offset=offset, amplitude=amplitude, record=out, command="labkit sweep")
        else:
            df = run_sweep(motor, freqs, offset=offset, amplitude=amplitude, periods=periods, min_seconds=min_s,
                           record=out, progress=Progress("sweep"), command="labkit sweep")
        rows, lost, source = motor.last_recorder.rows, motor.lost_samples, motor.source
    if args.chirp:
        est = chirp_response(df["t"], df["u"], df["omega"], f_min=min(f0, f1), f_max=max(f0, f1), segment=T / 4)
        f, H = est.frequency, est.H
        gci, pci = est.gain_ci_db, est.phase_ci_deg
    else:
        pts = sweep_response(df)
        f = np.array([p.frequency for p in pts])
        H = np.array([p.H for p in pts])
        gci = np.array([p.gain_ci_db for p in pts])
        pci = np.array([p.phase_ci_deg for p in pts])
    result = {"points": [{"f": float(a), "gain_db": float(fr.gain_db(h)), "phase_deg": float(p),
                          "gain_ci_db": _finite(gi), "phase_ci_deg": _finite(pi)}
                         for a, h, p, gi, pi in zip(f, H, fr.phase_deg(H, near=0.0), gci, pci)]}
    if args.kc is not None:
        result["margins"] = fr.margins_from_response(f, fr.pi_response(args.kc, args.ti, Ts, f) * H).as_dict()
        result["margins"] = {k: _finite(v) for k, v in result["margins"].items()}
    if args.json:
        print(json.dumps(result, indent=1))
        return 0
    print(f"{'chirp' if args.chirp else 'stepped sines'} around {offset:g} V +/- {amplitude:g} V on {source}: "
          f"{rows} samples, {lost} lost, written to {out}")
    print("    f [Hz]  gain [dB]   phase [deg]")
    for pt in result["points"][:: max(1, len(result["points"]) // 30)]:
        ci = f" +/-{pt['gain_ci_db']:.2f}" if pt["gain_ci_db"] is not None else ""
        pc = f" +/-{pt['phase_ci_deg']:.1f}" if pt["phase_ci_deg"] is not None else ""
        print(f"  {pt['f']:8.3f}  {pt['gain_db']:7.2f}{ci:8s}  {pt['phase_deg']:7.1f}{pc}")
    if "margins" in result:
        mg = result["margins"]
        gm = f"{mg['gain_margin']:.2f}" if mg["gain_margin"] is not None else "none (the phase never reaches -180 deg)"
        pm = f"{mg['phase_margin']:.1f} deg" if mg["phase_margin"] is not None else "none (|L| never crosses 1)"
        print(f"PI Kc={args.kc:g} Ti={args.ti:g}: gain margin {gm}, phase margin {pm} (from the measured points)")
    return 0


def _finite(x):
    x = float(x)
    return x if math.isfinite(x) else None
