"""``labkit diagnose FILE.csv``: which physical effect is missing from the motor model?"""

from __future__ import annotations

import argparse
import json
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "diagnose",
        help="fit the motor model to a measurement and find the missing physical effect",
        description="Fit the paper's motor model (Eqs. 1-5) to a measurement CSV, add each effect of the "
                    "catalogue in turn, refit, and rank them by an information criterion that charges for "
                    "extra parameters. The verdict is an effect only when the improvement is significant.",
    )
    p.add_argument("file", help="measurement CSV (t, u, omega and/or theta/counts; see labkit.identification.measurement)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--with", dest="with_effects", action="append", default=[], metavar="EFFECT",
                   help="start from the base model plus this effect (repeat for several): the second round "
                        "after a first verdict")
    p.add_argument("--candidates", default=None, metavar="A,B,...",
                   help="comma-separated effects to try (default: all ten)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.identification.diagnose import diagnose
    from labkit.motor.effects import CATALOGUE
    from labkit.errors import ParameterError
    from labkit.identification.fit import Data, Simulator, fit_model, fit_with_effect
    from labkit.identification.measurement import load_measurement

    for name in args.with_effects:
        if name not in CATALOGUE:
            raise ParameterError(f"--with {name!r} is not an effect; use one of {list(CATALOGUE)!r}.")
    candidates = None
    if args.candidates:
        candidates = [c.strip() for c in args.candidates.split(",") if c.strip()]
        bad = [c for c in candidates if c not in CATALOGUE]
        if bad:
            raise ParameterError(f"--candidates: unknown effect(s) {bad!r}; use names from {list(CATALOGUE)!r}.")
    df = load_measurement(args.file)
    data = Data.from_frame(df)
    baseline = None
    if args.with_effects:
        # the extended model, built the way diagnose builds it: each effect added and refitted in turn
        sim = Simulator(data)
        baseline = fit_model(data, sim=sim)
        for name in args.with_effects:
            baseline = fit_with_effect(data, baseline, name, sim=sim)
    result = diagnose(data, candidates=candidates, baseline=baseline)
    if args.json:
        json.dump(result.to_json(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{args.file}: {data.n} samples every {data.sample_time * 1e3:.0f} ms; "
              f"model: base" + "".join(f" + {n}" for n in args.with_effects))
        print(result.report())
        print(f"({result.seconds:.1f} s)")
    return 0

