"""``labkit hil``: run the simulated Arduino (the real firmware on simavr) in the foreground."""

from __future__ import annotations

import argparse
import os

from labkit.cli import args as checks
from labkit.cli.args import add_force


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "hil",
        help="run the simulated Arduino (real firmware + simulated EMG30) on a pseudo-terminal",
        description=(
            "Runs firmware/build/labkit_motor.elf on a simulated ATmega328P wired to labkit's motor "
            "model (paper Eqs. 1-5) and prints the serial port it is on. Point `labkit step --port`, "
            "`labkit run --port` or a notebook at that port. Stops with Ctrl-C. Needs `make firmware`."
        ),
    )
    p.add_argument("--link", metavar="PATH", help="also make PATH a symlink to the port (e.g. /tmp/labkit-uno)")
    p.add_argument("--truth-log", metavar="FILE", help="write the simulated motor's true t, v, i, omega (CSV)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--realtime", dest="realtime", action="store_true", default=True,
                      help="simulated time follows the wall clock, as a real board (default)")
    pace.add_argument("--fast", dest="realtime", action="store_false",
                      help="run as fast as the computer allows (for scripts that use the device clock)")
    p.add_argument("--motor", choices=("lab", "emg30"), default="lab",
                   help="lab: EMG30 + the record-and-plates load (default); emg30: small wheel load only")
    p.add_argument("--driver", choices=("mc33926", "l6207"), default="mc33926",
                   help="motor-driver build to simulate (default mc33926, the Pololu shield)")
    p.add_argument("--fault-at", type=float, metavar="S", help="simulate a driver fault (nSF low) at S seconds")
    p.add_argument("--backlash", type=float, default=0.0, metavar="DEG",
                   help="a gearbox dead angle [deg at the output shaft] between the motor side and the load "
                        "(labkit's backlash effect; default 0: none)")
    p.add_argument("--encoder", choices=("motor", "load"), default="motor",
                   help="where the simulated encoder is: the motor shaft (the EMG30's, default) or the load")
    add_force(p, "truth log and --link")
    p.set_defaults(func=run, on_interrupt="the simulated Arduino was stopped")


def run(args: argparse.Namespace) -> int:
    from labkit.errors import SimulatorError
    from labkit.hardware.hil import SimulatedArduino
    from labkit.motor.params import EMG30, lab_motor

    from labkit import safefiles

    if args.fault_at is not None:
        checks.number("--fault-at", args.fault_at, "s", 0.0, 1e6)
    if args.truth_log:
        safefiles.check_output(args.truth_log, force=args.force, what="--truth-log file")
    if args.link:
        _check_link(args.link, args.force)
    params = lab_motor() if args.motor == "lab" else EMG30
    plant = params
    backlash = checks.number("--backlash", args.backlash, "deg", 0.0, 20.0)
    if backlash:
        import math

        from labkit.motor.effects import create
        from labkit.motor.model import MotorModel

        plant = MotorModel(params).with_effects(create("backlash", gap=math.radians(backlash)))
    sim = SimulatedArduino(
        plant, realtime=args.realtime, truth_log=args.truth_log, link=args.link,
        fault_at=args.fault_at, driver=args.driver, encoder=args.encoder,
    )
    try:
        sim.start()
        print(f"simulated Arduino ({args.driver}, {'real time' if args.realtime else 'fast'}) on {sim.port}", flush=True)
        if args.link:
            print(f"  linked at {args.link}", flush=True)
        if args.truth_log:
            print(f"  truth log {args.truth_log}", flush=True)
        print(f"  motor: J = {params.J:.4g} kg m^2, tau_mech = {params.tau_mechanical * 1e3:.0f} ms, "
              f"{params.steady_speed(10):.2f} rad/s at 10 V", flush=True)
        if backlash or args.encoder != "motor":
            print(f"  gearbox backlash {backlash:g} deg, encoder on the {args.encoder} side", flush=True)
        print(f"  try: labkit step --port {args.link or sim.port} --from 2 --to 10 --duration 3 --out step.csv", flush=True)
        print("  Ctrl-C stops it.", flush=True)
        while True:
            status = sim.wait(0.5)
            if status is not None:
                raise SimulatorError(
                    f"the simulated Arduino stopped by itself (status {status}): {sim.log_tail() or 'no message'}."
                )
    except KeyboardInterrupt:
        stats = sim.close()
        print(f"stopped. {stats}".rstrip(), flush=True)
        return 0
    finally:
        sim.close()


def _check_link(link: str, force: bool) -> None:
    """``--link`` makes a new symlink: its folder must exist, and nothing may be at its name (an old link
    only with ``--force``; a file, folder or device never)."""
    from labkit.errors import ParameterError

    folder = os.path.dirname(link) or "."
    if not os.path.isdir(folder):
        raise ParameterError(f"--link {link!r}: the folder {folder!r} does not exist; create it first or choose "
                             "another path (e.g. /tmp/labkit-uno).")
    if os.path.lexists(link):
        if not os.path.islink(link):
            raise ParameterError(f"--link {link!r} exists and is not a link; choose a path that does not exist "
                                 "(e.g. /tmp/labkit-uno).")
        if not force:
            raise ParameterError(f"--link {link!r} already exists (a link to {os.readlink(link)!r:.80}); pass --force "
                                 "to replace it (an old simulated Arduino's?), or choose another path.")
