"""Build the discovery corpus: ``python -m tests.refsim.corpus OUTDIR [--small | --test] [--held-out] [--jobs 2]``.

Writes one measurement CSV per file spec and ``truth.json`` (file -> true effect set, motor,
layout, sample time, declared/actual encoder, effect parameters, output-shaft motor values).

Main corpus: every kind of :data:`tests.refsim.effects.KINDS` (the ten effects, the four gear-motor
effects, a Stribeck friction scored as ``stiction`` and two kinds of physics outside labkit's
catalogue) and ``none``, on each of the four layouts, at 10 ms and 50 ms and a third sample
time (1 ms or 20 ms, alternating), the three motors rotated over the classes (gear_efficiency: the
two geared motors, every file with the current); plus two-effect runs, three no-effect files
that declare a fixed inertia, and a force-input linear axis (1 kHz).
``--small`` writes a subset of about 36 files (every kind and layout, 10 and 50 ms);
``--test`` the files of ``tests/test_discovery_corpus.py``. Seeds are fixed: the same
command writes the same files. ``--held-out`` writes the same specs with another base seed
(:data:`HELD_OUT_SEED`): new draws of every parameter, disturbance and excitation. Nobody tunes on
it: it is scored once, when the work is done (``benchmarks/bench_discovery.py`` marks it scored).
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

from .backlash import simulate_backlash
from .effects import (KINDS, OUTSIDE, THERMAL_TARGET, TrueEffects, catalogue_names, draw_effects,
                      where_truth)
from .excitation import make_excitation
from .layouts import MAIN_LAYOUTS, measure, write_csv
from .linear import Axis, simulate_axis
from .motor import MOTORS, Disturbance, simulate, with_thermal

MOTOR_ORDER = ("gm6v100", "gm24v15", "dd12v")
#: gear_efficiency needs a gearbox: the two geared motors only
GEARED = ("gm6v100", "gm24v15")
LAYOUT_ORDER = MAIN_LAYOUTS
#: gear_efficiency files log the current in every layout (the speed slot becomes speed_current too)
WITH_CURRENT = {"speed": "speed_current", "angle": "angle_current", "counts": "counts_current",
                "speed_current": "speed_current"}
#: run length [s] per sample time [s]
DURATION = {0.001: 10.0, 0.01: 20.0, 0.02: 24.0, 0.05: 40.0}
TWO_EFFECTS = (("asymmetric_friction", "delay"), ("deadzone", "load_torque"),
               ("stiction", "voltage_saturation"), ("current_limit", "thermal_drift"))
BASE_SEED = 20260916
#: base seed of the held-out corpus (``--held-out``): scored once, never tuned on
HELD_OUT_SEED = 20270217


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
    kinds: tuple = ()        # the physics (KINDS) when it differs from ``effects`` (stribeck, outside_*)
    declare_j: bool = False  # '# J:' (lesson 02's inertia, within 2 %) and '# fixed: J' in the header
    duration: float | None = None   # run length [s]; None: DURATION[ts]
    base_seed: int = BASE_SEED

    @property
    def seed(self) -> int:
        return self.base_seed + zlib.crc32(self.name.encode())

    @property
    def physics(self) -> tuple:
        """The kinds of physics in the run (``kinds``, else the effect names)."""
        return self.kinds or self.effects


def _ms(ts: float) -> str:
    return f"{int(round(ts * 1000))}ms"


def class_spec(kind: str, layout: str, ts: float, motor: str, declare: bool, **kw) -> Spec:
    """The spec of one single-kind (or ``none``) file; its name is ``kind__layout__Tms__motor``."""
    physics = () if kind == "none" else (kind,)
    effects = tuple(catalogue_names(physics))
    kinds = physics if physics and effects != physics else ()
    return Spec(f"{kind}__{layout}__{_ms(ts)}__{motor}", effects, motor, layout, ts, declare, kinds=kinds, **kw)


def main_specs(base_seed: int = BASE_SEED) -> list[Spec]:
    """The main corpus: 12 files of each class (``none`` and every kind: 4 layouts x 3 sample times),
    8 two-effect files, 3 no-effect files with a fixed declared inertia, 2 linear-axis runs."""
    specs = []
    classes = ("none",) + KINDS
    for ie, eff in enumerate(classes):
        for il, layout in enumerate(LAYOUT_ORDER):
            extra = 0.001 if (ie + il) % 2 == 0 else 0.02
            for j, ts in enumerate((0.01, 0.05, extra)):
                motor = MOTOR_ORDER[(ie + il + j) % 3]
                lay, fixed_j = layout, False
                if eff == "gear_efficiency":
                    motor, lay, fixed_j = GEARED[(ie + il + j) % 2], WITH_CURRENT[layout], True
                # counts need the resolution to mean an angle; encoder_quantization is "coarser than
                # declared"; otherwise about one file in three leaves the resolution to be inferred
                declare = layout == "counts" or eff == "encoder_quantization" or (ie + 2 * il + j) % 3 != 0
                specs.append(class_spec(eff, lay, ts, motor, declare, declare_j=fixed_j, base_seed=base_seed))
    for k, pair in enumerate(TWO_EFFECTS):
        for j, (layout, ts) in enumerate((("speed", 0.01), ("counts", 0.05))):
            motor = MOTOR_ORDER[(k + j) % 3]
            specs.append(Spec(f"{'+'.join(pair)}__{layout}__{_ms(ts)}__{motor}", pair, motor, layout, ts,
                              declare_cpr=True, base_seed=base_seed))
    # a fixed declared inertia alone is no effect: the direct drive (no gearbox, eta = 1), with the current
    for layout, ts in (("speed_current", 0.01), ("angle_current", 0.05), ("counts_current", 0.02)):
        specs.append(Spec(f"none-fixedJ__{layout}__{_ms(ts)}__dd12v", (), "dd12v", layout, ts, True,
                          declare_j=True, base_seed=base_seed))
    specs.append(Spec("asymmetric_friction__linear__1ms__axis", ("asymmetric_friction",), "axis", "linear",
                      0.001, True, axis="linear", base_seed=base_seed))
    specs.append(Spec("none__linear__1ms__axis", (), "axis", "linear", 0.001, True, axis="linear",
                      base_seed=base_seed))
    return specs


def spec_class(spec: Spec) -> str:
    """The class a spec belongs to: its kind (``none`` for none; ``a+b`` for a pair)."""
    return "+".join(spec.physics) if spec.physics else "none"


def _pick(specs, names):
    by = {s.name: s for s in specs}
    return [by[n] for n in names]


def small_specs() -> list[Spec]:
    """About 36 files: each class twice (10 ms and 50 ms, two layouts), two pairs, the linear axis."""
    specs = main_specs()
    out = []
    classes = ("none",) + KINDS
    for ie, eff in enumerate(classes):
        for ts, shift in ((0.01, 0), (0.05, 2)):
            layout = LAYOUT_ORDER[(ie + shift) % 4]
            if eff == "gear_efficiency":
                layout = WITH_CURRENT[layout]
            out += [s for s in specs if spec_class(s) == eff and s.layout == layout and s.ts == ts
                    and not s.name.startswith("none-")]
    out += [s for s in specs if s.effects in (TWO_EFFECTS[0], TWO_EFFECTS[1]) and
            ((s.effects == TWO_EFFECTS[0] and s.ts == 0.01) or (s.effects == TWO_EFFECTS[1] and s.ts == 0.05))]
    out += [s for s in specs if s.name == "asymmetric_friction__linear__1ms__axis"]
    return out


def ci_specs() -> list[Spec]:
    """The files of the CI test: each catalogue class once (layouts rotate, 10/50 ms alternate), the
    new kinds once each, one out-of-catalogue file, a second no-effect file, one two-effect file
    and the linear axis."""
    small = small_specs()
    out = []
    classes = ("none",) + KINDS
    for ie, eff in enumerate(classes):
        if eff == OUTSIDE[1]:
            continue                       # one out-of-catalogue file in CI (the rest: the benchmark)
        want = 0.01 if ie % 2 == 0 else 0.05
        out += [s for s in small if spec_class(s) == eff and s.ts == want]
    out += [s for s in small if s.effects == () and not s.kinds and s.ts == 0.05]
    out += [s for s in small if s.effects == TWO_EFFECTS[0]]
    out += [s for s in small if s.axis == "linear"]
    return out


#: The blind classes issue 17 named (``--blind``): stiction at the paper's 50 ms seen through counts
#: only, in closed loop (a PI on the counts, :mod:`tests.refsim.closedloop`) next to no-effect closed
#: loops, and a second, angle-dependent effect beside a current limit in an angle-only file.
BLIND_SEED = 20261218


def blind_specs(base_seed: int = BLIND_SEED) -> list[Spec]:
    """Closed-loop stiction and no-effect runs at 50 ms (each motor) and current limit + position ripple
    in angle-only files (each motor at 10 ms and 50 ms)."""
    specs = []
    for motor in MOTOR_ORDER:
        for kind in ("stiction", "none"):
            specs.append(class_spec(kind, "counts_closedloop", 0.05, motor, True, base_seed=base_seed))
        for ts in (0.01, 0.05):
            specs.append(Spec(f"current_limit+position_ripple__angle__{_ms(ts)}__{motor}",
                              ("current_limit", "position_ripple"), motor, "angle", ts, True, base_seed=base_seed))
    return specs


def build_one(spec: Spec, outdir: Path) -> dict:
    """Simulate, measure and write one file; returns its truth.json entry."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(spec.seed)
    if spec.axis == "linear":
        return _build_linear(spec, outdir, rng, t0)
    if spec.layout.endswith("_closedloop"):
        return _build_closed_loop(spec, outdir, rng, t0)
    motor = MOTORS[spec.motor]
    duration = spec.duration or DURATION[spec.ts]
    t, u = make_excitation(motor.v_supply, spec.ts, duration, rng)
    eff = draw_effects(spec.physics, motor, spec.ts, rng, duration)
    dist = Disturbance.draw(motor.dist, rng)
    if eff.eta is not None:
        motor = replace(motor, eta=eff.eta)
    if "thermal_drift" in spec.effects:
        pilot = simulate(motor, replace(eff, rth=None), t, u, t, dist)
        eff = with_thermal(eff, float(np.mean(motor.R * pilot.i ** 2)), THERMAL_TARGET)
    traj = _simulate(motor, eff, t, u, dist)
    change = _effect_change(motor, eff, t, u, dist, traj, spec.ts) if spec.physics else {}
    cols = {"t": t, "u": u}
    cols.update(measure(traj, motor, eff.edge_step, spec.ts, spec.layout, rng))
    meta = {"sample_time": spec.ts, "v_supply": motor.v_supply, "supply_voltage": motor.v_supply,
            "Ra": motor.R, "La": motor.L, "gear_ratio": motor.N}
    if spec.declare_cpr:
        meta["counts_per_rev"] = motor.cpr
    j_declared = None
    if spec.declare_j:
        # lesson 02's inertia (geometry and the rotor's datasheet value): within 2 % of the truth
        j_declared = eff.j_declared if eff.j_declared is not None else float(
            motor.J * (1.0 + rng.uniform(-0.02, 0.02)))
        meta["J"] = f"{j_declared:.6g}"
        meta["fixed"] = "J"
    fname = spec.name + ".csv"
    write_csv(outdir / fname, cols, meta, comment="generated by tests/refsim (independent reference simulator)")
    entry = {
        "effects": sorted(spec.effects), "kind": spec_class(spec), "outside": any(k in OUTSIDE for k in spec.physics),
        "where": where_truth(eff),
        "motor": spec.motor, "layout": spec.layout, "sample_time": spec.ts,
        "samples": int(t.size), "axis": "rotary", "seed": spec.seed, "held_out": spec.base_seed != BASE_SEED,
        "counts_per_rev": motor.cpr, "counts_per_rev_declared": spec.declare_cpr,
        "effective_counts_per_rev": motor.cpr // eff.edge_step,
        "j_declared": None if j_declared is None else float(meta["J"]), "fixed": ["J"] if spec.declare_j else [],
        "effect_params": eff.as_dict(), "motor_params": motor.output_shaft(),
        "effect_rms_change": change.get("rms_change", 0.0),
        "effect_over_noise": change.get("over_noise", 0.0),
        "max_temperature_rise": float(np.max(traj.temp)), "mode_switches": traj.events,
        "seconds": time.perf_counter() - t0,
    }
    if eff.backlash is not None:
        entry["motor_params"].update(J_motor_side=motor.N ** 2 * motor.j_rotor, J_load=motor.j_load)
    return {fname: entry}


def _build_closed_loop(spec: Spec, outdir: Path, rng, t0) -> dict:
    """A PI speed loop on the counts (:func:`tests.refsim.closedloop.run_pi`): ``t, u, counts`` recorded."""
    from .closedloop import run_pi

    motor = MOTORS[spec.motor]
    duration = spec.duration or DURATION[spec.ts]
    eff = draw_effects(spec.physics, motor, spec.ts, rng, duration)
    run = run_pi(motor, eff, spec.ts, duration, rng, Disturbance.draw(motor.dist, rng))
    meta = {"sample_time": spec.ts, "v_supply": motor.v_supply, "supply_voltage": motor.v_supply,
            "Ra": motor.R, "La": motor.L, "gear_ratio": motor.N, "counts_per_rev": motor.cpr}
    fname = spec.name + ".csv"
    write_csv(outdir / fname, {"t": run["t"], "u": run["u"], "counts": run["counts"]}, meta,
              comment="generated by tests/refsim (independent reference simulator): a closed PI loop on the counts")
    return {fname: {
        "effects": sorted(spec.effects), "kind": spec_class(spec), "outside": False, "where": where_truth(eff),
        "motor": spec.motor, "layout": spec.layout, "sample_time": spec.ts, "samples": int(run["t"].size),
        "axis": "rotary", "seed": spec.seed, "held_out": spec.base_seed != BASE_SEED,
        "counts_per_rev": motor.cpr, "counts_per_rev_declared": True, "effective_counts_per_rev": motor.cpr,
        "j_declared": None, "fixed": [], "effect_params": eff.as_dict(), "motor_params": motor.output_shaft(),
        "closed_loop": True, "seconds": time.perf_counter() - t0}}


def _simulate(motor, eff, t, u, dist):
    if eff.backlash is not None:
        return simulate_backlash(motor, eff, t, u, t, dist)
    return simulate(motor, eff, t, u, t, dist)


def _effect_change(motor, eff, t, u, dist, traj, ts) -> dict:
    """How much the effects change the run, against the same run (input, disturbance) without them.

    ``rms_change``: RMS(speed with - speed without) / RMS(speed without), on the true speed for the
    physical effects; on the firmware speed (counts per sample) for encoder_quantization (a sensor
    effect, invisible in the true speed) and backlash (its gap crossings last less than a sample).
    ``over_noise``: RMS(firmware speed with - without) over the RMS of the firmware speed's own
    rounding, ``q / sqrt(12)`` with ``q = 2 pi / (cpr Ts)`` (how far above the sensor's noise the
    effect shows). Without gear_efficiency means eta = 1; without the others, no effect at all.
    """
    from .sensors import encoder_counts, firmware_speed

    def fw(tr, step=1):
        return firmware_speed(encoder_counts(tr.theta, motor.cpr, 0.0, step), motor.cpr, ts)

    if eff.eta is not None:
        ref = simulate(replace(motor, eta=1.0), replace(eff, eta=None), t, u, t, dist)
    else:
        ref = simulate(motor, TrueEffects(), t, u, t, dist)
    if eff.names == ("encoder_quantization",):
        w, w0 = fw(traj, eff.edge_step), fw(traj)
    elif eff.backlash is not None:
        w, w0 = fw(traj), fw(ref)
    else:
        w, w0 = traj.omega, ref.omega
    d_fw = fw(traj, eff.edge_step) - (fw(traj) if eff.names == ("encoder_quantization",) else fw(ref))
    q = 2 * np.pi / (motor.cpr * ts)
    return {"rms_change": float(np.sqrt(np.mean((w - w0) ** 2)) / np.sqrt(np.mean(w0 ** 2))),
            "over_noise": float(np.sqrt(np.mean(d_fw ** 2)) / (q / np.sqrt(12.0)))}


def _build_linear(spec: Spec, outdir: Path, rng, t0) -> dict:
    ax = Axis() if spec.effects else Axis(fc_pos=17.0, fc_neg=17.0)
    run = simulate_axis(ax, spec.ts, 20.0, rng)
    fname = spec.name + ".csv"
    write_csv(outdir / fname, {"t": run["t"], "torque": run["force"], "theta": run["position"]},
              {"sample_time": spec.ts, "axis": "linear"},
              comment="generated by tests/refsim - linear axis, torque is the force [N], theta the position [m]")
    entry = {"effects": sorted(spec.effects), "kind": spec_class(spec), "outside": False, "where": [],
             "motor": "axis", "layout": "linear", "sample_time": spec.ts,
             "samples": int(run["t"].size), "axis": "linear", "seed": spec.seed, "mass": ax.M,
             "held_out": spec.base_seed != BASE_SEED,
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
    g.add_argument("--small", action="store_true", help="the ~36-file subset")
    g.add_argument("--test", action="store_true", help="the files of the CI test")
    g.add_argument("--blind", action="store_true", help="the blind classes (closed-loop stiction, angle-only pair)")
    g.add_argument("--held-out", action="store_true",
                   help=f"the main specs with the held-out base seed {HELD_OUT_SEED}: score it ONCE, never tune on it")
    ap.add_argument("--jobs", type=int, default=1)
    a = ap.parse_args(argv)
    specs = (small_specs() if a.small else ci_specs() if a.test else blind_specs() if a.blind else
             main_specs(HELD_OUT_SEED) if a.held_out else main_specs())
    t0 = time.perf_counter()

    def progress(k, n, e):
        (name, v), = e.items()
        print(f"[{k}/{n}] {name} ({v['seconds']:.1f} s)", file=sys.stderr)

    build(a.outdir, specs, a.jobs, progress)
    print(f"{len(specs)} files in {a.outdir} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
