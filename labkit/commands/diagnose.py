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
    p.add_argument("file", help="measurement CSV (t, u, omega and/or theta/counts; see labkit.measurement)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--with", dest="with_effects", action="append", default=[], metavar="EFFECT",
                   help="start from the base model plus this effect (repeat for several): the second round "
                        "after a first verdict")
    p.add_argument("--candidates", default=None, metavar="A,B,...",
                   help="comma-separated effects to try (default: all ten)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from labkit.diagnose import diagnose
    from labkit.effects import CATALOGUE, create
    from labkit.errors import ParameterError
    from labkit.fit import Data
    from labkit.measurement import load_measurement
    from labkit.model import MotorModel

    df = load_measurement(args.file)
    data = Data.from_frame(df)
    model = None
    if args.with_effects:
        for name in args.with_effects:
            if name not in CATALOGUE:
                raise ParameterError(f"--with {name!r} is not an effect; use one of {list(CATALOGUE)!r}.")
        from labkit.fit import fit_inverse_dynamics

        start = MotorModel(fit_inverse_dynamics(data).params_model)
        model = start.with_effects(*(create(n, **_data_fixed(n, data)) for n in args.with_effects))
    candidates = None
    if args.candidates:
        candidates = [c.strip() for c in args.candidates.split(",") if c.strip()]
        bad = [c for c in candidates if c not in CATALOGUE]
        if bad:
            raise ParameterError(f"--candidates: unknown effect(s) {bad!r}; use names from {list(CATALOGUE)!r}.")
    result = diagnose(data, model, candidates=candidates)
    if args.json:
        json.dump(result.to_json(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"{args.file}: {data.n} samples every {data.sample_time * 1e3:.0f} ms; "
              f"model: base" + "".join(f" + {n}" for n in args.with_effects))
        print(result.report())
        print(f"({result.seconds:.1f} s)")
    return 0


def _data_fixed(name: str, data) -> dict:
    from labkit.fit import _fixed_values
    from labkit.effects import REGISTRY

    return _fixed_values(REGISTRY[name], data)
