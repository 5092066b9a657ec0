"""``labkit mystery``: a realistic simulated measurement with a hidden effect, for instructors."""

from __future__ import annotations

import argparse
import shlex

from labkit.cli import args as checks
from labkit.cli.args import add_force, add_motor

#: Most samples of a mystery run (its simulation at 0.2 ms steps takes ~1 s per 10,000 samples).
MAX_MYSTERY_SAMPLES = 200_000


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "mystery",
        help="write a simulated measurement with a hidden physical effect, and its answer key",
        description="Generate a realistic EMG30 run (motor and load within realistic ranges, sensor noise, "
                    "360-count encoder, varied excitation) with one hidden effect. The answer key goes to a "
                    "separate JSON file: keep it away from students.",
    )
    p.add_argument("--effect", default="random",
                   help="effect to hide: a catalogue name, 'none' or 'random' (default: random); "
                        "'a,b' hides two effects")
    p.add_argument("--seed", type=int, default=0, help="seed: each student gets a different one (default 0)")
    p.add_argument("--out", required=True, help="measurement CSV to write")
    p.add_argument("--key-out", default=None, help="answer key JSON (default: FILE.key.json next to --out)")
    p.add_argument("--samples", type=int, default=3000, help="number of samples (default 3000)")
    p.add_argument("--sample-time", type=float, default=None,
                   help="sample time [s] (default: drawn from 0.01 and 0.02)")
    p.add_argument("--current", action="store_true", help="also record the armature current i [A]")
    p.add_argument("--outside", nargs="?", const="random", default=None, metavar="KIND",
                   help="hide physics that is NOT in the catalogue (labkit.discovery.outside): magnet_brake (an "
                        "eddy-current brake for part of the run), torsion_spring or cold_grease (a drag that fades "
                        "as the gearbox warms); default random. Instead of --effect")
    p.add_argument("--experiment", choices=("speed", "position"), default="speed",
                   help="speed: an open-loop run with a hidden effect (default); position: lesson 09's position "
                        "step on a kit with the student's own hidden backlash, limit-cycling (labkit.instructor."
                        "position_mystery; --effect, --samples, --sample-time and --current do not apply)")
    add_force(p, "measurement and key (a handed-out file must keep matching its key)")
    add_motor(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.motor.effects import CATALOGUE
    from labkit.errors import ParameterError
    from labkit.discovery.mystery import write_mystery

    if args.outside is not None:
        return _run_outside(args)
    if getattr(args, "experiment", "speed") == "position":
        return _run_position(args)
    for name in args.effect.split(","):
        if name.strip() not in (*CATALOGUE, "none", "random"):
            raise ParameterError(f"--effect {name.strip()!r} is not known; use one of {list(CATALOGUE)!r}, "
                                 "'none' or 'random' (or several names separated by commas).")
    cmd = _checked_command(args, ["--effect", args.effect])
    motor = checks.motor_arg(args)
    if motor is not None:
        cmd += ["--motor", args.motor]
    out, key = write_mystery(args.out, args.effect, args.seed, key_out=args.key_out, command=shlex.join(cmd),
                             n_samples=args.samples, sample_time=args.sample_time, with_current=args.current,
                             force=args.force, motor=motor)
    print(f"wrote {out} ({args.samples} samples) and its answer key {key} (keep the key from students)")
    return 0


def _checked_command(args: argparse.Namespace, what: list[str]) -> list[str]:
    """Check ``--seed``, ``--samples`` and ``--sample-time``; the command line that remakes the file (for its key)."""
    checks.count("--seed", args.seed, 0, 2**32 - 1)
    checks.count("--samples", args.samples, 200, MAX_MYSTERY_SAMPLES)
    if args.sample_time is not None:
        checks.number("--sample-time", args.sample_time, "s", 0.002, 0.1)
    cmd = ["labkit", "mystery", *what, "--seed", str(args.seed), "--out", args.out]
    if args.samples != 3000:
        cmd += ["--samples", str(args.samples)]
    if args.sample_time is not None:
        cmd += ["--sample-time", str(args.sample_time)]
    if args.current:
        cmd.append("--current")
    return cmd


def _run_outside(args: argparse.Namespace) -> int:
    """``--outside [KIND]``: a run whose hidden physics is outside the catalogue, and its key."""
    from labkit.errors import ParameterError
    from labkit.discovery.outside import OUTSIDE_KINDS, write_outside_mystery

    if args.outside not in (*OUTSIDE_KINDS, "random"):
        raise ParameterError(f"--outside {args.outside!r} is not known; use one of {list(OUTSIDE_KINDS)!r} or 'random'.")
    if args.effect != "random":
        raise ParameterError("--outside hides physics outside the catalogue; leave out --effect.")
    cmd = _checked_command(args, ["--outside", args.outside])
    out, key = write_outside_mystery(args.out, args.outside, args.seed, key_out=args.key_out,
                                     command=shlex.join(cmd), n_samples=args.samples,
                                     sample_time=args.sample_time, with_current=args.current, force=args.force)
    print(f"wrote {out} ({args.samples} samples; physics outside the catalogue) and its answer key {key} "
          "(keep the key from students)")
    return 0


def _run_position(args: argparse.Namespace) -> int:
    """``--experiment position``: a limit-cycling position run with the student's own backlash."""
    from labkit.errors import ParameterError
    from labkit.instructor.position_mystery import write_position_mystery

    if args.effect not in ("random", "backlash") or args.samples != 3000 or args.sample_time is not None or args.current:
        raise ParameterError("--experiment position hides a backlash in a fixed 40 s, 50 ms run: leave out --effect "
                             "(or give backlash), --samples, --sample-time and --current.")
    checks.count("--seed", args.seed, 0, 2**32 - 1)
    cmd = ["labkit", "mystery", "--experiment", "position", "--seed", str(args.seed), "--out", args.out]
    out, key = write_position_mystery(args.out, args.seed, key_out=args.key_out, command=shlex.join(cmd),
                                      force=args.force)
    print(f"wrote {out} (a position run with a hidden backlash) and its answer key {key} (keep the key from students)")
    return 0
