"""``labkit diagnose FILE.csv``: which physical effects are missing from the motor model?"""

from __future__ import annotations

import argparse
import os
import json
import sys
import time
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "diagnose",
        help="fit the motor model to a measurement and find the missing physical effects",
        description="Fit the paper's motor model (Eqs. 1-5) to a measurement CSV and search sets of effects "
                    "of the catalogue (a beam search, width 3, up to 4 effects; your own with --effects): each effect is added, "
                    "everything refitted, and the addition kept only when an information criterion that "
                    "charges for extra parameters falls by more than 10 and the RMSE by at least 5 %. "
                    "The verdict is the first effect of the best chain; else 'unexplained' when the final "
                    "residual is not the data's noise (it follows the input or has episodes), or none.",
    )
    p.add_argument("file", help="measurement CSV (t, u or torque, omega and/or theta/counts; see "
                                "labkit.measurement.files)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    p.add_argument("--with", dest="with_effects", action="append", default=[], metavar="A[,B...]",
                   help="start from the base model plus these effects (comma list, or repeat)")
    p.add_argument("--candidates", default=None, metavar="A,B,...",
                   help="comma-separated effects to try (default: the catalogue and the --effects ones; five "
                        "mechanical ones for a torque-input run)")
    p.add_argument("--effects", dest="effects_files", action="append", default=[], metavar="MY_EFFECTS.py",
                   help="a Python file of your own effects (@torque_effect / @voltage_effect functions, "
                        "labkit.motor.effects.user): they are fitted and searched like the catalogue's. "
                        "The file is run as your own code; repeat for several files")
    p.add_argument("--max-effects", type=int, default=4, metavar="N",
                   help="largest number of effects in a chain (default 4; 1 = a single round)")
    p.add_argument("--separate", default=None, metavar="A,B",
                   help="design an input (t, u) under which the models with A and with B differ most; "
                        "prints the predicted difference (write it with --out)")
    p.add_argument("--jobs", default=None, metavar="N",
                   help="fit each round's models in N processes, or 'auto' (one per CPU); the result is the same "
                        "(default: $LABKIT_JOBS, else 1)")
    p.add_argument("--out", default=None, metavar="PLAN.csv", help="with --separate: write the designed input")
    p.add_argument("--force", action="store_true", help="with --out: replace an existing file")
    from labkit.cli.args import add_motor

    add_motor(p)
    p.set_defaults(func=run)


def _names(text: str, option: str, user: tuple = ()) -> list[str]:
    from labkit.errors import ParameterError
    from labkit.motor.effects import CATALOGUE

    from labkit.cli.args import names_once

    known = list(CATALOGUE) + [n for n in user if n not in CATALOGUE]
    names = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in known]
    if bad or not names:
        extra = "" if user else " (your own effects: --effects MY_EFFECTS.py)"
        raise ParameterError(f"{option} {text!r}: unknown effect(s) {bad or [text]!r}; use names from {known!r}{extra}.")
    return names_once(option, names)


def _jobs(text) -> int | None:
    """``--jobs``: None (the default: $LABKIT_JOBS, else 1), a whole number 1-64, or 'auto'."""
    from labkit.errors import ParameterError

    if text is None:
        return None
    if text.strip() == "auto":
        return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        n = int(text)
    except ValueError:
        n = 0
    if not 1 <= n <= 64:
        raise ParameterError(f"--jobs {text!r}: give a whole number of processes from 1 to 64, or 'auto'.")
    return n


def load_user_effects(files) -> tuple[str, ...]:
    """The effects defined in the ``--effects`` files (each run as the user's own code)."""
    from labkit.motor.effects.user import load_effects

    names: list[str] = []
    for f in files:
        names += load_effects(f)
    return tuple(dict.fromkeys(names))


def _check_out(args) -> Path | None:
    from labkit import safefiles
    from labkit.errors import ParameterError

    if args.out is None:
        if args.force:
            raise ParameterError("--force only makes sense with --out PLAN.csv.")
        return None
    if args.separate is None:
        raise ParameterError(f"--out {args.out!r} writes the input designed by --separate A,B; add --separate.")
    # an existing file only with --force; a link only to a regular file, a FIFO or device never
    return safefiles.check_output(args.out, force=args.force, what="--out")


def write_plan(frame, out: Path, force: bool = False) -> None:
    """Write the ``t, u`` table through a temporary file in the same folder, renamed into place."""
    from labkit import safefiles

    with safefiles.atomic_write(out, force=force, what="--out") as f:
        frame.to_csv(f, index=False, float_format="%.6g")


class Counter:
    """``progress(done, total, label)`` for the CLI: silent for the first ``after_s`` seconds, then one
    updating line on a terminal (or a line at most every ``every_s`` seconds otherwise), on stderr."""

    def __init__(self, stream=None, clock=time.monotonic, after_s: float = 5.0, every_s: float = 10.0) -> None:
        self.stream = stream or sys.stderr
        self.clock = clock
        self.t0 = clock()
        self.after_s, self.every_s = after_s, every_s
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.last = None
        self.shown = False

    def __call__(self, done: int, total: int, label: str) -> None:
        now = self.clock()
        if now - self.t0 < self.after_s:
            return
        if not self.tty and self.last is not None and now - self.last < self.every_s:
            return
        self.last = now
        text = f"labkit diagnose: fit {done}/{total} ({now - self.t0:.0f} s) {label}"
        if self.tty:
            self.stream.write("\r" + text[:100].ljust(100))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.tty and self.shown:
            self.stream.write("\r" + " " * 100 + "\r")
            self.stream.flush()


def run(args: argparse.Namespace) -> int:
    from labkit.progress import command_progress

    counter = command_progress("labkit diagnose", Counter)   # a bar in a notebook, stderr on a terminal
    try:
        return _run(args, counter)
    except KeyboardInterrupt:
        counter.close()  # the app prints the one line: "labkit diagnose: interrupted; ..."
        args.on_interrupt = f"{args.file} was being diagnosed; nothing was written"
        raise
    finally:
        counter.close()


def _run(args: argparse.Namespace, counter) -> int:
    from labkit.errors import ParameterError
    from labkit.discovery.search import diagnose
    from labkit.discovery.fitters import fitter_for
    from labkit.discovery.separate import separating_input
    from labkit.cli.args import motor_arg, names_once
    from labkit.measurement.files import load_measurement

    user = load_user_effects(args.effects_files)
    with_effects = names_once("--with", [n for text in args.with_effects for n in _names(text, "--with", user)])
    candidates = _names(args.candidates, "--candidates", user) if args.candidates else None
    pair = _names(args.separate, "--separate", user) if args.separate else None
    motor = motor_arg(args)
    if pair is not None and len(pair) != 2:
        raise ParameterError(f"--separate {args.separate!r}: give exactly two effects, e.g. "
                             "--separate load_torque,asymmetric_friction.")
    jobs = _jobs(args.jobs)
    if not 1 <= args.max_effects <= 6:
        raise ParameterError(f"--max-effects {args.max_effects!r}: use 1 to 6.")
    out = _check_out(args)
    df = load_measurement(args.file, motor=motor, motor_file=f"--motor {args.motor}")
    fitter = fitter_for(df)             # voltage input: output error; torque input: inverse dynamics
    if user:
        from labkit.discovery.fitters import is_torque_input
        from labkit.motor.effects import CATALOGUE

        if is_torque_input(df):
            raise ParameterError(f"--effects: your effects {list(user)!r} are fitted by simulating the voltage-driven "
                                 f"motor, but {args.file!r} has a torque input; use a run recorded with a voltage "
                                 "command u [V].")
        if candidates is None:
            candidates = list(CATALOGUE) + [n for n in user if n not in CATALOGUE]
    data = fitter.prepare(df)
    del df                              # a long run's columns are not kept while it is fitted (issue 20)
    baseline = None
    sim = fitter.simulator(data)
    if with_effects:
        # the extended model, built the way the search builds it: each effect added and refitted in turn
        baseline = fitter.fit(data, sim=sim)
        for name in with_effects:
            baseline = fitter.add(data, baseline, name, sim=sim)
    if pair is not None:
        cands = list(dict.fromkeys(pair + (candidates or [])))
        result = diagnose(data, candidates=cands, baseline=baseline, sim=sim, max_effects=1, progress=counter,
                          fitter=fitter)
        plan = separating_input(result, pair[0], pair[1])
        counter.close()
        if out is not None:
            write_plan(plan.to_frame(), out, force=args.force)
        print(plan.summary())
        if out is not None:
            print(f"wrote {out} ({plan.t.size} samples of t [s], u); record it and run labkit diagnose on it")
        return 0
    result = diagnose(data, candidates=candidates, baseline=baseline, sim=sim, max_effects=args.max_effects,
                      progress=counter, fitter=fitter, jobs=jobs)
    counter.close()
    if args.json:
        sys.stdout.write(json.dumps(result.to_json(), allow_nan=False) + "\n")
    else:
        print(f"{args.file}: {data.n} samples every {data.sample_time * 1e3:.3g} ms; "
              f"model: base" + "".join(f" + {n}" for n in with_effects))
        print(result.report())
        print(f"({result.seconds:.1f} s, {result.fits} fits)")
    return 0
