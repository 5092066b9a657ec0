"""Build the discovery corpus: ``python -m tests.refsim.corpus OUTDIR [--small | --test] [--jobs 2]``.

Writes one measurement CSV per file spec and ``truth.json`` (file -> true effect set, motor,
layout, sample time, declared/actual encoder, effect parameters, output-shaft motor values).

Main corpus: every effect of :data:`tests.refsim.effects.EFFECTS` and ``none``, on each of the four
layouts, at 10 ms and 50 ms and a third sample time (1 ms or 20 ms, alternating), the three
motors rotated over the classes; plus two-effect runs and a force-input linear axis (1 kHz).
``--small`` writes a subset of about 24 files (every effect and layout, 10 and 50 ms);
``--test`` the 14 files of ``tests/test_discovery_corpus.py``. Seeds are fixed: the same
command writes the same files.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .effects import EFFECTS, THERMAL_TARGET, draw_effects
from .excitation import make_excitation
from .layouts import LAYOUTS, measure, write_csv
from .linear import Axis, simulate_axis
from .motor import MOTORS, Disturbance, simulate, with_thermal

MOTOR_ORDER = ("gm6v100", "gm24v15", "dd12v")
LAYOUT_ORDER = tuple(LAYOUTS)
#: run length [s] per sample time [s]
DURATION = {0.001: 10.0, 0.01: 20.0, 0.02: 24.0, 0.05: 40.0}
TWO_EFFECTS = (("asymmetric_friction", "delay"), ("deadzone", "load_torque"),
               ("stiction", "voltage_saturation"), ("current_limit", "thermal_drift"))
BASE_SEED = 20260916


@dataclass(frozen=True)
class Spec:
    """One file of the corpus."""

    name: str
    effects: tuple
    motor: str
    layout: str
    ts: float
    declare_cpr: bool
    axis: str = "rotary"

    @property
    def seed(self) -> int:
        return BASE_SEED + zlib.crc32(self.name.encode())


def _ms(ts: float) -> str:
    return f"{int(round(ts * 1000))}ms"


def main_specs() -> list[Spec]:
    """The main corpus (132 single-effect / no-effect files, 8 two-effect files, 2 linear-axis runs)."""
    specs = []
    classes = ("none",) + EFFECTS
    for ie, eff in enumerate(classes):
        for il, layout in enumerate(LAYOUT_ORDER):
            extra = 0.001 if (ie + il) % 2 == 0 else 0.02
            for j, ts in enumerate((0.01, 0.05, extra)):
                motor = MOTOR_ORDER[(ie + il + j) % 3]
                effects = () if eff == "none" else (eff,)
                # counts need the resolution to mean an angle; encoder_quantization is "coarser than
                # declared"; otherwise about one file in three leaves the resolution to be inferred
                declare = layout == "counts" or eff == "encoder_quantization" or (ie + 2 * il + j) % 3 != 0
                specs.append(Spec(f"{eff}__{layout}__{_ms(ts)}__{motor}", effects, motor, layout, ts, declare))
    for k, pair in enumerate(TWO_EFFECTS):
        for j, (layout, ts) in enumerate((("speed", 0.01), ("counts", 0.05))):
            motor = MOTOR_ORDER[(k + j) % 3]
            specs.append(Spec(f"{'+'.join(pair)}__{layout}__{_ms(ts)}__{motor}", pair, motor, layout, ts,
                              declare_cpr=True))
    specs.append(Spec("asymmetric_friction__linear__1ms__axis", ("asymmetric_friction",), "axis", "linear",
                      0.001, True, axis="linear"))
    specs.append(Spec("none__linear__1ms__axis", (), "axis", "linear", 0.001, True, axis="linear"))
    return specs


def _pick(specs, names):
    by = {s.name: s for s in specs}
    return [by[n] for n in names]


def small_specs() -> list[Spec]:
    """About 24 files: each class twice (10 ms and 50 ms, two layouts), two pairs, the linear axis."""
    specs = main_specs()
    out = []
    classes = ("none",) + EFFECTS
    for ie, eff in enumerate(classes):
        for ts, shift in ((0.01, 0), (0.05, 2)):
            layout = LAYOUT_ORDER[(ie + shift) % 4]
            out += [s for s in specs if s.effects == (() if eff == "none" else (eff,))
                    and s.layout == layout and s.ts == ts]
    out += [s for s in specs if s.effects in (TWO_EFFECTS[0], TWO_EFFECTS[1]) and
            ((s.effects == TWO_EFFECTS[0] and s.ts == 0.01) or (s.effects == TWO_EFFECTS[1] and s.ts == 0.05))]
    out += [s for s in specs if s.name == "asymmetric_friction__linear__1ms__axis"]
    return out


def ci_specs() -> list[Spec]:
    """14 files for the CI test: each class once (layouts rotate, 10/50 ms alternate), a second
    no-effect file, one two-effect file and the linear axis."""
    small = small_specs()
    out = []
    classes = ("none",) + EFFECTS
    for ie, eff in enumerate(classes):
        want = 0.01 if ie % 2 == 0 else 0.05
        out += [s for s in small if s.effects == (() if eff == "none" else (eff,)) and s.ts == want]
    out += [s for s in small if s.effects == () and s.ts == 0.05]
    out += [s for s in small if s.effects == TWO_EFFECTS[0]]
    out += [s for s in small if s.axis == "linear"]
    return out


def build_one(spec: Spec, outdir: Path) -> dict:
    """Simulate, measure and write one file; returns its truth.json entry."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    if spec.axis == "linear":
        return _build_linear(spec, outdir, rng, t0)
    motor = MOTORS[spec.motor]
    duration = DURATION[spec.ts]
    t, u = make_excitation(motor.v_supply, spec.ts, duration, rng)
    eff = draw_effects(spec.effects, motor, spec.ts, rng, duration)
    dist = Disturbance.draw(motor.dist, rng)
    if "thermal_drift" in spec.effects:
        pilot = simulate(motor, replace(eff, rth=None), t, u, t, dist)
        eff = with_thermal(eff, float(np.mean(motor.R * pilot.i ** 2)), THERMAL_TARGET)
    traj = simulate(motor, eff, t, u, t, dist)
    change = _effect_change(motor, eff, t, u, dist, traj, spec.ts) if spec.effects else 0.0
    cols = {"t": t, "u": u}
    cols.update(measure(traj, motor, eff.edge_step, spec.ts, spec.layout, rng))
    meta = {"sample_time": spec.ts, "v_supply": motor.v_supply, "Ra": motor.R, "La": motor.L,
            "gear_ratio": motor.N}
    if spec.declare_cpr:
        meta["counts_per_rev"] = motor.cpr
    fname = spec.name + ".csv"
    write_csv(outdir / fname, cols, meta, comment="generated by tests/refsim (independent reference simulator)")
    entry = {
        "effects": sorted(spec.effects), "motor": spec.motor, "layout": spec.layout, "sample_time": spec.ts,
        "samples": int(t.size), "axis": "rotary", "seed": spec.seed,
        "counts_per_rev": motor.cpr, "counts_per_rev_declared": spec.declare_cpr,
        "effective_counts_per_rev": motor.cpr // eff.edge_step,
        "effect_params": eff.as_dict(), "motor_params": motor.output_shaft(),
        "effect_rms_change": change,
        "max_temperature_rise": float(np.max(traj.temp)), "mode_switches": traj.events,
        "seconds": time.perf_counter() - t0,
    }
    return {fname: entry}


def _effect_change(motor, eff, t, u, dist, traj, ts) -> float:
    """How much the effects change the run: RMS of (speed with - speed without the effects) over
    the RMS speed, same input and disturbance. The true speed for the physical effects; the
    firmware speed for encoder_quantization (a sensor effect, invisible in the true speed)."""
    from .sensors import encoder_counts, firmware_speed
    from .effects import TrueEffects

    if eff.names == ("encoder_quantization",):
        w = firmware_speed(encoder_counts(traj.theta, motor.cpr, 0.0, eff.edge_step), motor.cpr, ts)
        w0 = firmware_speed(encoder_counts(traj.theta, motor.cpr, 0.0, 1), motor.cpr, ts)
    else:
        w, w0 = traj.omega, simulate(motor, TrueEffects(), t, u, t, dist).omega
    return float(np.sqrt(np.mean((w - w0) ** 2)) / np.sqrt(np.mean(w0 ** 2)))


def _build_linear(spec: Spec, outdir: Path, rng, t0) -> dict:
    ax = Axis() if spec.effects else Axis(fc_pos=17.0, fc_neg=17.0)
    run = simulate_axis(ax, spec.ts, 20.0, rng)
    fname = spec.name + ".csv"
    write_csv(outdir / fname, {"t": run["t"], "torque": run["force"], "theta": run["position"]},
              {"sample_time": spec.ts, "axis": "linear"},
              comment="generated by tests/refsim - linear axis, torque is the force [N], theta the position [m]")
    entry = {"effects": sorted(spec.effects), "motor": "axis", "layout": "linear", "sample_time": spec.ts,
             "samples": int(run["t"].size), "axis": "linear", "seed": spec.seed, "mass": ax.M,
             "effect_params": ({"asymmetric_friction": {"fc_pos": ax.fc_pos, "fc_neg": ax.fc_neg}}
                               if spec.effects else {}),
             "motor_params": {"M": ax.M, "Fv": ax.Fv, "Fc_pos": ax.fc_pos, "Fc_neg": ax.fc_neg,
                              "offset": ax.offset, "position_resolution": ax.dq},
             "seconds": time.perf_counter() - t0}
    return {fname: entry}


def _job(args):
    spec, outdir = args
    return build_one(spec, Path(outdir))


def build(outdir, specs=None, jobs: int = 1, progress=None) -> dict:
    """Write the files of ``specs`` (default: the main corpus) and ``truth.json`` into ``outdir``."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    specs = main_specs() if specs is None else specs
    truth = {}
    if jobs > 1:
        from multiprocessing import Pool
        with Pool(jobs) as pool:
            for k, e in enumerate(pool.imap(_job, [(s, str(out)) for s in specs])):
                truth.update(e)
                if progress:
                    progress(k + 1, len(specs), e)
    else:
        for k, s in enumerate(specs):
            e = build_one(s, out)
            truth.update(e)
            if progress:
                progress(k + 1, len(specs), e)
    (out / "truth.json").write_text(json.dumps(truth, indent=1, sort_keys=True))
    return truth


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.refsim.corpus", description=__doc__.splitlines()[0])
    ap.add_argument("outdir")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--small", action="store_true", help="the ~24-file subset")
    g.add_argument("--test", action="store_true", help="the 14 files of the CI test")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args(argv)
    specs = small_specs() if a.small else ci_specs() if a.test else main_specs()
    t0 = time.perf_counter()

    def progress(k, n, e):
        (name, v), = e.items()
        print(f"[{k}/{n}] {name} ({v['seconds']:.1f} s)", file=sys.stderr)

    build(a.outdir, specs, a.jobs, progress)
    print(f"{len(specs)} files in {a.outdir} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
