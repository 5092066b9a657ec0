"""How each lesson is graded: what is recomputed from the student's files, and the tolerances.

Each lesson's function receives a :class:`labkit.instructor.grading_core.LessonContext` (the
exported values, the verified data files, the shared cache and the answer keys) and returns one
:class:`labkit.instructor.grading_core.Outcome` per item. The registry is explicit: :data:`LESSONS`
at the end of this module lists every graded lesson, its items and its function, and
:data:`TOLERANCES` every item's tolerance; :mod:`labkit.instructor.grading` imports both (this
module never imports the grader). The reasoning behind every tolerance is in
``docs/results-schema.md``.
"""

from __future__ import annotations

import math
from pathlib import Path

from labkit.errors import DataFileError, LabkitError
from labkit.safefiles import parse_json
from labkit.instructor.grading_core import (FAIL, PASS, SKIP, ItemError, Lesson, LessonContext, Outcome, Tolerance,
                                            fmt)

#: Tolerance per item, ``lesson.item`` -> Tolerance (filled lesson by lesson below).
#: See docs/results-schema.md for the reasoning behind each.
TOLERANCES: dict[str, Tolerance] = {}


# --- reading data files -------------------------------------------------------------
def _fast_measurement(path: Path):
    """The same DataFrame as :func:`labkit.measurement.files.load_measurement`, parsed by pandas' C reader
    (about 5x faster on a 3000-line file), or ``None`` when the file is not plainly well formed
    (units in the header, a non-numeric or empty cell, ...): then the caller uses
    ``load_measurement`` itself, for its exact error message. Checks are
    :func:`labkit.measurement.files.check_measurement`, the loader's own; the metadata lines are parsed
    with the loader's own rules. ``tests/test_grading.py`` checks the two agree."""
    import io
    import re

    import pandas as pd

    from labkit.measurement.files import check_measurement, final_status, read_metadata

    try:
        text = _read(path)
    except DataFileError:
        return None
    lines = text.splitlines()
    meta, k = read_metadata(lines)
    if k >= len(lines):
        return None
    final_status(meta, text)
    names = [c.strip() for c in lines[k].split(",")]
    if len(set(names)) != len(names) or not all(re.fullmatch(r"[A-Za-z_]\w*", c) for c in names):
        return None
    try:
        df = pd.read_csv(io.StringIO("\n".join(lines[k:])), comment="#", skip_blank_lines=True)
    except (ValueError, pd.errors.ParserError):
        return None
    if list(df.columns) != names or any(df[c].dtype.kind not in "iuf" for c in names) or df.isna().to_numpy().any():
        return None
    return check_measurement(df, meta, str(path))


def _read(path: Path) -> str:
    """A verified data file's text, read through :mod:`labkit.safefiles` (a regular file, size-limited)."""
    from labkit.safefiles import DATA_MAX_BYTES, read_text

    return read_text(path, max_bytes=DATA_MAX_BYTES, what="data file", shown=path.name)


def read_table(path: Path, required=("t", "u", "omega")):
    """A measurement file as :func:`labkit.measurement.files.load_measurement` (the loader the lessons use)
    reads it, with the ``required`` columns checked."""
    from labkit.measurement.files import load_measurement

    df = _fast_measurement(path)
    if df is None:
        df = load_measurement(path)
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise DataFileError(f"{path.name!r} has no column(s) {missing!r} (it has {list(df.columns)!r}).")
    return df


# --- lesson 02: inertia --------------------------------------------------------------------
TOLERANCES.update({
    "02-inertia.J_load": Tolerance(0.01, why="pure arithmetic on the parts in the student's load file "
                                             "(Sect. 2 formulas); 1 % allows rounding"),
    "02-inertia.J_estimated": Tolerance(0.02, why="J = tau (Ks^2 + B Ra) / Ra with tau read at 63.2 % of the "
                                                  "student's step file, as the notebook's check (2 %)"),
    "02-inertia.J_motor": Tolerance(0.05, why="J_m = J - J_L is a small difference of two larger numbers; "
                                              "5 % of J_m, as the notebook's check"),
})


def grade_inertia(ctx: LessonContext) -> dict[str, Outcome]:
    """J_load from the student's load file (parts as measured), J_estimated from the time
    constant of the student's step file, J_motor = J_estimated - J_load (paper, Sect. 2)."""
    from labkit.errors import ParameterError
    from labkit.measurement.experiments import tau_63
    from labkit.motor.inertia import Load, estimate_inertia
    from labkit.motor.params import EMG30

    load_path, load_rel = ctx.data_file((".json",))
    try:
        load = Load.from_dict(parse_json(_read(load_path), load_rel))
    except ParameterError as exc:
        raise DataFileError(f"{load_rel!r}: {exc}") from None
    out = {"J_load": ctx.compare("J_load", load.J, unit="kg m^2", source=load_rel)}
    step_path, step_rel = ctx.data_file((".csv",))

    def j_total(p):
        df = read_table(p, ("t", "omega"))
        tau = tau_63(df["t"].to_numpy(float), df["omega"].to_numpy(float))
        return estimate_inertia(tau, EMG30.Ra, EMG30.Ks, EMG30.B)

    J_est = ctx.grader.cached("J_from_tau63", step_path, j_total)
    out["J_estimated"] = ctx.compare("J_estimated", J_est, unit="kg m^2", source=step_rel)
    out["J_motor"] = ctx.compare("J_motor", J_est - load.J, unit="kg m^2",
                                 source=f"{step_rel} and {load_rel}")
    return out


# --- lesson 03: step test ---------------------------------------------------------------
TOLERANCES.update({
    "03-step-test.K": Tolerance(0.05, why="the three identification methods agree on K to ~1 %; 5 % "
                                          "leaves room for reading the settled levels off a noisy plot"),
    "03-step-test.tau": Tolerance(0.10, why="tau is read off a quantised 50 ms staircase (1/3 of tau per "
                                            "sample); 10 % of the closest of the lesson's three methods"),
})


def _step_identification(ctx: LessonContext):
    from labkit.fitting.fopdt import identify_step

    path, rel = ctx.data_file()
    ident = ctx.grader.cached("identify_step", path, lambda p: identify_step(read_table(p)))
    return ident, rel


def _closest(ctx: LessonContext, item: str, candidates: dict[str, float], unit: str, rel: str,
             mistakes: dict[str, dict[str, float]] | None = None) -> Outcome:
    """Grade ``item`` against the closest of several methods' values.

    ``mistakes[method]`` are typical wrong values for that method (see :meth:`LessonContext.compare`).
    """
    try:
        a = ctx.number(item)
    except ItemError as exc:
        return Outcome(FAIL, str(exc))
    method, ref = min(candidates.items(), key=lambda kv: abs(a - kv[1]))
    return ctx.compare(item, ref, unit=unit, source=f"{rel} ({method})",
                       mistakes=(mistakes or {}).get(method))


def grade_step_test(ctx: LessonContext) -> dict[str, Outcome]:
    """K and tau against labkit's identification of the student's step file (closest of the
    63.2 %, two-point and least-squares methods the lesson teaches)."""
    ident, rel = _step_identification(ctx)
    return {
        "K": _closest(ctx, "K", {m.method: m.K for m in ident.methods}, "(rad/s)/V", rel,
                      {m.method: {"the percent gain %/% (export K in (rad/s)/V)": m.K_percent}
                       for m in ident.methods}),
        "tau": _closest(ctx, "tau", {m.method: m.tau for m in ident.methods}, "s", rel),
    }


# --- lesson 04: IMC tuning ---------------------------------------------------------------
TOLERANCES.update({
    "04-imc-tuning.Kc": Tolerance(0.10, why="Eq. (7) with the student's tau_cl and K, tau of the closest "
                                            "identification method (dead time 0 as the paper, or the "
                                            "least-squares td): K's 5 % and tau's 10 % combined"),
    "04-imc-tuning.Ti": Tolerance(0.10, why="Ti = tau, so tau's tolerance"),
})


def grade_imc_tuning(ctx: LessonContext) -> dict[str, Outcome]:
    """Kc by Eq. (7) and Ti = tau, recomputed from the student's step file and tau_cl."""
    from labkit.control.tuning import imc_tuning

    ident, rel = _step_identification(ctx)
    out: dict[str, Outcome] = {}
    try:
        tau_cl = ctx.number("tau_cl", positive=True)
        note = ""
    except ItemError as exc:
        tau_cl, note = None, f" [{exc}; used the paper's tau_cl = tau]"
    cands, cand_models = {}, []
    for m in ident.methods:
        # dead time 0 as the paper, and the method's own td (>= 0; when it is 0 the two candidates
        # are the same number and _closest's min() keeps the first, "td=0")
        for label, td in ((f"{m.method}, td=0", 0.0), (f"{m.method}, td={m.td:.3g} s", m.td)):
            cands[label] = imc_tuning(m.K, m.tau, td, tau_cl=tau_cl)
            cand_models.append(m)
    pct = {k: {"Eq. (7) with the percent gain K%/% instead of K in (rad/s)/V": g.Kc * m.K / m.K_percent}
           for (k, g), m in zip(cands.items(), cand_models)}
    kc = _closest(ctx, "Kc", {k: g.Kc for k, g in cands.items()}, "V/(rad/s)", rel, pct)
    out["Kc"] = Outcome(kc.status, kc.reason + note)
    out["Ti"] = _closest(ctx, "Ti", {m.method: m.tau for m in ident.methods}, "s", rel)
    return out


# --- lesson 05: windup -----------------------------------------------------------------------
TOLERANCES.update({
    "05-windup.overshoot_none": Tolerance(0.05, atol=1.0, why="overshoot [%] of the shaft speed in the "
                                          "student's scenario file; the file holds controller-rate samples "
                                          "(50 ms), the lesson the 1 ms plant rate: the peak differs by "
                                          "well under 1 point"),
    "05-windup.overshoot_conditional": Tolerance(0.05, atol=1.0, why="as overshoot_none"),
    "05-windup.settling_none": Tolerance(0.05, why="2 % settling time [s]; plus one sample time of the "
                                                   "file (the settling instant is only known to a sample)"),
    "05-windup.settling_conditional": Tolerance(0.05, why="as settling_none"),
})


def read_runs(path: Path):
    """A scenario file of :func:`labkit.control.closedloop.save_runs`: (DataFrame, metadata dict)."""
    import io

    import pandas as pd

    text = _read(path)
    meta = {}
    body = []
    for line in text.splitlines(keepends=True):
        if line.lstrip().startswith("#"):
            k, sep, v = line.lstrip()[1:].partition(":")
            if sep:
                meta[k.strip()] = v.strip()
        else:
            body.append(line)
    try:
        df = pd.read_csv(io.StringIO("".join(body)))
    except (ValueError, pd.errors.ParserError) as exc:
        raise DataFileError(f"{path.name!r} is not a readable CSV ({exc}).") from None
    bad = [c for c in df.columns if df[c].dtype.kind not in "iuf"]
    if bad or df.empty or "t" not in df.columns or "setpoint" not in df.columns:
        raise DataFileError(f"{path.name!r} is not a scenario file of labkit.control.closedloop.save_runs "
                            f"(columns t, setpoint, omega_<mode>, ... of numbers; got {list(df.columns)!r}).")
    if df.isna().any().any():
        raise DataFileError(f"{path.name!r} has empty cells; save the runs again.")
    return df, meta


def run_metrics(df, mode: str, sample_time: float) -> dict:
    """Step metrics (:func:`labkit.control.closedloop.step_metrics`) of one run in a scenario file."""
    import numpy as np

    from labkit.control.closedloop import ClosedLoopResult, step_metrics

    key = mode.replace("-", "_")
    cols = [f"y_{key}", f"omega_{key}", f"u_{key}"]
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise DataFileError(f"the scenario file has no run {mode!r} (columns {missing!r} missing).")
    t = df["t"].to_numpy(float)
    sp = df["setpoint"].to_numpy(float)
    y, om, u = (df[c].to_numpy(float) for c in cols)
    z = np.zeros_like(t)
    # the file's controller-rate shaft speed stands in for the plant-rate one
    res = ClosedLoopResult(t=t, setpoint=sp, y=y, omega=om, u=u, u_unsat=u, P=z, I=z, D=z, t_fine=t,
                           omega_fine=om, v_fine=u, i_fine=z, setpoint_fine=sp, sample_time=sample_time,
                           output_limits=(float(u.min()), float(u.max())), anti_windup=mode)
    return step_metrics(res)


def grade_windup(ctx: LessonContext) -> dict[str, Outcome]:
    """Overshoot [%] and 2 % settling time [s] without and with conditional integration,
    recomputed from the runs in the student's scenario file."""
    path, rel = ctx.data_file()
    df, meta = read_runs(path)
    try:
        Ts = float(meta.get("sample_time", "nan"))
    except ValueError:
        Ts = math.nan
    if not (math.isfinite(Ts) and Ts > 0):
        Ts = float(df["t"].diff().median())
    out = {}
    for mode in ("none", "conditional"):
        m = ctx.grader.cached(f"run_metrics:{mode}", path, lambda p, mode=mode: run_metrics(df, mode, Ts))
        out[f"overshoot_{mode}"] = ctx.compare(f"overshoot_{mode}", m["overshoot"], unit="%",
                                               source=f"{rel} ({mode})")
        base = TOLERANCES[f"05-windup.settling_{mode}"]
        if math.isfinite(m["settling_time"]):
            out[f"settling_{mode}"] = ctx.compare(f"settling_{mode}", m["settling_time"], unit="s",
                                                  source=f"{rel} ({mode})", tol=Tolerance(base.rtol, atol=1.01 * Ts))
        else:
            out[f"settling_{mode}"] = Outcome(FAIL, f"the {mode} run in {rel} never settles within 2 %; "
                                                    "no settling time to compare")
    return out


# --- lesson 06: hardware run ----------------------------------------------------------------------
TOLERANCES.update({
    "06-hardware-run.K": Tolerance(0.05, why="as 03-step-test.K, on the kit's step file"),
    "06-hardware-run.tau": Tolerance(0.10, why="as 03-step-test.tau, on the kit's step file"),
    "06-hardware-run.Kc": Tolerance(0.10, why="as 04-imc-tuning.Kc, Eq. (7) with tau_cl = tau (as notebook 06)"),
    "06-hardware-run.Ti": Tolerance(0.10, why="as 04-imc-tuning.Ti"),
    "06-hardware-run.rmse_vs_simulation": Tolerance(0.05, why="RMSE [rad/s] between the recorded on-board PI "
                                                              "run and the simulation of the same loop (the "
                                                              "gains from the run file's header), recomputed"),
})


def _pi_run_rmse(path: Path) -> float:
    """RMSE [rad/s] of a recorded on-board PI run against its simulation, as notebook 06 computes it."""
    import numpy as np

    from labkit.control.closedloop import simulate_closed_loop, steps
    from labkit.control.controller import PID
    from labkit.motor.params import lab_motor

    run = read_table(path, ("t", "u", "omega", "setpoint"))
    kc, ti = run.attrs.get("kc"), run.attrs.get("ti")
    if not all(isinstance(v, (int, float)) and v > 0 for v in (kc, ti)):
        raise DataFileError(f"{path.name!r} has no '# kc:' and '# ti:' header lines (the gains of the run).")
    on = run.t[run.setpoint > 0]
    if on.empty:
        raise DataFileError(f"{path.name!r}: the setpoint never rises above 0; not a PI step run.")
    t_sp = float(on.iloc[0])
    level = float(run.setpoint[run.t >= t_sp].iloc[0])
    sim = simulate_closed_loop(lab_motor(), PID(float(kc), float(ti), sample_time=0.05, output_limits=(-12, 12)),
                               steps((0.0, 0.0), (t_sp, level)), float(run.t.iloc[-1]) + 0.05)
    n = min(len(run), len(sim.t))
    err = run.omega.to_numpy()[:n] - sim.y[:n]
    return float(np.sqrt(np.mean(err**2)))


def grade_hardware_run(ctx: LessonContext) -> dict[str, Outcome]:
    """K, tau from the kit's step file; Kc, Ti by Eq. (7) with tau_cl = tau; the RMSE between the
    recorded on-board PI run and its simulation (lab kit model, the run's own gains)."""
    from labkit.fitting.fopdt import identify_step
    from labkit.control.tuning import imc_tuning

    step_path, step_rel = ctx.data_file(index=0)
    pi_path, pi_rel = ctx.data_file(index=1)
    ident = ctx.grader.cached("identify_step", step_path, lambda p: identify_step(read_table(p)))
    out = {
        "K": _closest(ctx, "K", {m.method: m.K for m in ident.methods}, "(rad/s)/V", step_rel,
                      {m.method: {"the percent gain %/% (export K in (rad/s)/V)": m.K_percent}
                       for m in ident.methods}),
        "tau": _closest(ctx, "tau", {m.method: m.tau for m in ident.methods}, "s", step_rel),
        "Kc": _closest(ctx, "Kc", {m.method: imc_tuning(m.K, m.tau).Kc for m in ident.methods},
                       "V/(rad/s)", step_rel),
        "Ti": _closest(ctx, "Ti", {m.method: m.tau for m in ident.methods}, "s", step_rel),
    }
    rmse = ctx.grader.cached("pi_run_rmse", pi_path, _pi_run_rmse)
    out["rmse_vs_simulation"] = ctx.compare("rmse_vs_simulation", rmse, unit="rad/s", source=pi_rel)
    return out


# --- lesson 07: model vs measurement -----------------------------------------------------------
#: Accepted error of each fitted effect parameter against the answer key: ``(rtol, atol)``
#: (``atol`` in the parameter's unit; ``None``: relative to the effect's magnitude, see below).
#: Set from labkit's own diagnosis of 5 mystery files per effect (seeds 100-104, 3000 samples,
#: ``labkit.discovery.search``; checked on seeds 200-204: all within), about 1.5x the largest error seen, because a fit from speed alone
#: cannot separate some parameters (labkit.fitting.output_error, "identifiability"): voltage- and time-like
#: parameters come out within 1 %, torque-like ones up to ~25 % low (they trade off with Tc
#: and B), the current limit ~40 % low, the thermal gain up to 2x high.
EFFECT_PARAM_TOLERANCES: dict[str, tuple[float, float]] = {
    "u_dead": (0.05, 0.0), "v_max": (0.05, 0.0), "t_delay": (0.05, 0.002),
    "dT_break": (0.35, 0.0), "T_load": (0.35, 0.0), "dTc": (0.35, 0.0), "dB": (0.35, 0.0),
    "T_sin": (0.35, None), "T_cos": (0.35, None), "ripple_n": (0.0, 0.5),
    "i_max": (0.55, 0.0), "thermal_tau": (0.35, 0.0), "thermal_gain": (1.5, 0.0),
    "counts_per_rev": (0.0, 0.5), "count_phase": (0.0, 0.1),
}
#: Effect parameters not compared with the key: nuisance parameters that by design absorb
#: small model errors (labkit.motor.effects docstrings), so their true value is not the fitted one.
NUISANCE_PARAMS = {"latch_offset": "the encoder's latch time also absorbs the model's small lags"}
#: Parameters whose size is the vector magnitude of a group (ripple: sqrt(T_sin^2 + T_cos^2)):
#: their ``atol`` is ``rtol`` times that magnitude, so a near-zero component is not judged alone.
_VECTOR_GROUPS = {"T_sin": ("T_sin", "T_cos"), "T_cos": ("T_sin", "T_cos")}
#: Parameters that wrap around (period): the encoder's count phase [counts].
_CYCLIC = {"count_phase": 1.0}

TOLERANCES.update({
    "07-model-vs-measurement.rmse_before": Tolerance(0.02, why="RMSE [rad/s] of the student's fitted base "
                                                               "model simulated on their mystery file"),
    "07-model-vs-measurement.rmse_after": Tolerance(0.02, why="RMSE [rad/s] of the student's fitted model "
                                                              "with the effect, simulated on their file"),
})


def _key_for(ctx: LessonContext):
    """(key or None, the mystery file's path, its recorded name); ItemError without keys."""
    path, rel = ctx.data_file()
    keys = ctx.grader.keys
    if keys is None:
        return None, path, rel
    return keys.for_file(path, ctx.grader.digest(path)), path, rel


def model_from_params(params: dict, effect: str | None):
    """The motor model a fit's flat ``params`` describe (base: Ks, J, B, Tc [, Ra]; plus the effect's).

    Base parameters not in ``params`` keep the EMG30 datasheet values, as in
    :func:`labkit.fitting.inverse_dynamics.fit_inverse_dynamics` (Ra, La fixed from the datasheet).
    """
    from labkit.motor.effects import REGISTRY, create
    from labkit.motor.model import MotorModel
    from labkit.motor.params import EMG30, UNITS

    if not isinstance(params, dict):
        raise ItemError(f"the fitted parameters must be a dict of name -> number, got {params!r:.80}")
    vals = {}
    for k, v in params.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ItemError(f"fitted parameter {k!r} = {v!r} is not a finite number")
        vals[k] = float(v)
    base = {k: v for k, v in vals.items() if k in UNITS and k not in ("gear_ratio", "counts_per_rev", "v_supply")}
    effects = ()
    if effect and effect != "none":
        if effect not in REGISTRY:
            raise ItemError(f"unknown effect {effect!r}")
        names = {p.name for p in REGISTRY[effect].parameters}
        effects = (create(effect, **{k: v for k, v in vals.items() if k in names}),)
    try:
        return MotorModel(EMG30.replace(**base), effects)
    except LabkitError as exc:
        raise ItemError(f"the fitted parameters do not make a valid model: {exc}") from None


def _effect_param_outcome(ctx: LessonContext, key: dict, claimed: str) -> Outcome:
    truth = key.get("params", {})
    if claimed != key["effect"]:
        return Outcome(FAIL, f"parameters of the wrong effect ({claimed!r}; the key says {key['effect']!r})")
    if not truth:
        return Outcome(PASS, "no hidden effect, no parameters to check")
    got = ctx.values.get("effect_params")
    if not isinstance(got, dict):
        return Outcome(FAIL, f"missing: effect_params must be a dict of name -> number, got {got!r:.60}")
    from labkit.motor.effects import REGISTRY

    specs = {p.name: p for p in REGISTRY[claimed].parameters} if claimed in REGISTRY else {}
    bad, ok = [], []
    for name, true in truth.items():
        if name in NUISANCE_PARAMS:
            continue
        v = got.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            bad.append(f"{name} missing or not a number ({v!r})")
            continue
        spec = specs.get(name)
        if spec is not None and not spec.bounds[0] <= v <= spec.bounds[1]:
            bad.append(f"{name} {fmt(v)} is outside its possible range {spec.bounds!r} {spec.unit}")
            continue
        rtol, atol = EFFECT_PARAM_TOLERANCES.get(name, (0.35, 0.0))
        if atol is None:
            group = _VECTOR_GROUPS[name]
            atol = rtol * math.hypot(*(truth.get(g, 0.0) for g in group))
        lim = max(rtol * abs(true), atol)
        diff = abs(v - true)
        if name in _CYCLIC:  # a phase in counts: 0.98 and 0.02 are 0.04 apart
            diff = abs(math.remainder(diff, _CYCLIC[name]))  # the distance to the nearest whole period
        if diff <= lim:
            ok.append(f"{name} {fmt(v)}")
        else:
            bad.append(f"{name} {fmt(v)} vs key {fmt(true)} (allowed +/-{lim:.3g})")
    if bad:
        return Outcome(FAIL, "; ".join(bad))
    return Outcome(PASS, f"{', '.join(ok)} within tolerance of the key {key.get('key_file', '')}".rstrip())


def grade_model_vs_measurement(ctx: LessonContext) -> dict[str, Outcome]:
    """The hidden effect and its parameters against the instructor's answer key (matched to the
    student's mystery file by SHA-256, not refitted); the RMSE before and after recomputed by
    simulating the student's fitted models on their file."""
    from labkit.fitting.output_error import evaluate

    key, path, rel = _key_for(ctx)
    out: dict[str, Outcome] = {}
    claimed = ctx.values.get("effect")
    if key is None:
        if ctx.grader.keys is None:
            why = Outcome(SKIP, "no answer keys given (grade with --key KEYS_DIR)")
        else:
            why = Outcome(FAIL, f"{rel} matches none of the {len(ctx.grader.keys)} answer keys: not a mystery "
                                "file handed out (or it was edited)")
        out["effect"] = out["effect_params"] = why
    elif not isinstance(claimed, str) or not claimed:
        out["effect"] = out["effect_params"] = Outcome(FAIL, f"missing: effect must be a name, got {claimed!r}")
    elif claimed == key["effect"]:
        out["effect"] = Outcome(PASS, f"{claimed} is the hidden effect ({key.get('key_file', 'key')})")
        out["effect_params"] = _effect_param_outcome(ctx, key, claimed)
    else:
        out["effect"] = Outcome(FAIL, f"{claimed!r}, but the hidden effect is {key['effect']!r} "
                                      f"({key.get('key_file', 'key')})")
        out["effect_params"] = _effect_param_outcome(ctx, key, claimed)
    # RMSE before / after: the student's own fitted models simulated on their own file
    data = None
    for item, pkey, eff in (("rmse_before", "params_before", None), ("rmse_after", "params_after", claimed)):
        if pkey not in ctx.values:
            out[item] = Outcome(FAIL, f"missing: {ctx.lesson} exported no {pkey!r} (the fitted parameters "
                                      f"{item} is recomputed from)")
            continue
        try:
            model = model_from_params(ctx.values[pkey], eff if isinstance(eff, str) else None)
            if data is None:
                data = read_table(path, ("t", "u", "omega"))
            ref = evaluate(data, model)["rmse"]
        except ItemError as exc:
            out[item] = Outcome(FAIL, str(exc))
            continue
        out[item] = ctx.compare(item, ref, unit="rad/s", source=f"{rel} with the exported {pkey}")
    if claimed != "none" and out["rmse_after"].passed \
            and out["rmse_before"].passed and ctx.values["rmse_after"] >= ctx.values["rmse_before"]:
        out["rmse_after"] = Outcome(FAIL, f"rmse_after {fmt(ctx.values['rmse_after'])} is not below rmse_before "
                                          f"{fmt(ctx.values['rmse_before'])}: the effect did not improve the model")
    return out


# --- lesson 07, last exercise: physics outside the catalogue ----------------------------------
TOLERANCES.update({
    "07-outside-physics.rmse_before": Tolerance(0.02, why="RMSE [rad/s] of the student's fitted base model "
                                                          "simulated on their --outside mystery file"),
})
#: The fall is judged as the student's RMSE over the noise floor the grader reads from the file itself: at most
#: 1.2x (issue 17: "the error falls to the noise"), and not below 0.5x (a model simulated from the input cannot
#: beat the sensor's own noise; the floor, estimated from the speed's sample-to-sample roughness, runs high
#: on a 20 ms run whose speed curves within a few samples: right answers measured down to 0.66x).
FALL_RANGE = (0.5, 1.2)


def grade_outside_physics(ctx: LessonContext) -> dict[str, Outcome]:
    """The base model's RMSE recomputed from the exported parameters on the student's ``--outside`` file; the
    fall: the student's own model's RMSE within 0.5-1.2x the noise floor the grader reads from that file, and
    below the base model's. The student's effect is physics they wrote: the grader never runs or imports it
    (its source is kept in results.json as text), it judges the numbers against the file."""
    import numpy as np

    from labkit.discovery.unexplained import speed_floor
    from labkit.fitting.output_error import evaluate
    from labkit.measurement.data import as_data

    key, path, rel = _key_for(ctx)
    out: dict[str, Outcome] = {}
    data = as_data(read_table(path, ("t", "u", "omega")))
    try:
        base = evaluate(data, model_from_params(ctx.values.get("params_before"), None))["rmse"]
    except ItemError as exc:
        out["rmse_before"] = out["fall"] = Outcome(FAIL, f"params_before: {exc}")
        return out
    out["rmse_before"] = ctx.compare("rmse_before", base, unit="rad/s", source=f"{rel} with the exported params_before")
    if ctx.grader.keys is not None and key is None:
        out["fall"] = Outcome(FAIL, f"{rel} matches none of the answer keys: not a mystery file handed out (or it "
                                    "was edited)")
        return out
    if key is not None and key.get("effect") != "outside":
        out["fall"] = Outcome(FAIL, f"{rel} is a mystery with effect {key.get('effect')!r}, not one with physics "
                                    "outside the catalogue (labkit mystery --outside)")
        return out
    try:
        after = ctx.number("rmse_after", positive=True)
    except ItemError as exc:
        out["fall"] = Outcome(FAIL, str(exc))
        return out
    floor = float(np.sqrt(np.mean(speed_floor(data, data.omega) ** 2)))
    ratio = after / floor
    lo, hi = FALL_RANGE
    said = f"rmse_after {fmt(after)} rad/s is {ratio:.3g}x the noise floor {fmt(floor)} rad/s of {rel}"
    if not lo <= ratio <= hi:
        why = "not down to the noise" if ratio > hi else "below the noise, which no model simulated from the input reaches"
        out["fall"] = Outcome(FAIL, f"{said}: {why} ({lo}-{hi}x expected)")
    elif after >= base:
        out["fall"] = Outcome(FAIL, f"{said}, but not below the base model's {fmt(base)} rad/s")
    else:
        out["fall"] = Outcome(PASS, f"{said} (base model {fmt(base)} rad/s): the error fell to the noise")
    return out


# --- the registry ---------------------------------------------------------------------------
def _lesson(name: str, items: tuple[str, ...], fn, optional: bool = False) -> Lesson:
    return Lesson(name, tuple(items), fn, (fn.__doc__ or "").strip(), optional)


#: Every graded lesson, in course order: name -> :class:`Lesson` (its items and grading function).
# --- lesson 09: position control ---------------------------------------------------------------
TOLERANCES.update({
    "09-position-control.Kp": Tolerance(0.10, why="IMC for the integrating plant, Kp = 1 / (K (tau_cl + td + Ts/2)), "
                                                  "K and tau of the closest identification method: K's 5 % and the "
                                                  "dead time's share"),
    "09-position-control.Ti": Tolerance(0.10, why="SIMC Ti = 4 (tau_cl + td + Ts/2): as Kp"),
    "09-position-control.Td": Tolerance(0.10, why="Td = tau: tau's tolerance"),
    "09-position-control.settling_time": Tolerance(0.10, atol=0.051, why="settling to +/-1 count of the student's "
                                                   "move file (position_metrics), known to one sample (50 ms)"),
    "09-position-control.overshoot_counts": Tolerance(0.10, atol=0.5, why="a whole number of counts: half a count"),
    "09-position-control.cycle_amplitude": Tolerance(0.10, atol=0.25, why="half the peak-to-peak count over the last "
                                                     "15 s of the cycle file (limit_cycle): whole counts, so a quarter"),
    "09-position-control.cycle_period": Tolerance(0.15, why="mean time between the count's rises, read off a 50 ms "
                                                  "staircase: as the notebook's check (15 %)"),
})


def grade_position_control(ctx: LessonContext) -> dict[str, Outcome]:
    """The IMC position gains from the step file and tau_cl; settling time and overshoot of the
    student's move file; amplitude and period of the limit cycle in the student's cycle file."""
    from labkit.control.position import imc_position_tuning

    ident, rel = _step_identification(ctx)
    out: dict[str, Outcome] = {}
    try:
        tau_cl = ctx.number("tau_cl", positive=True)
        gains = {m.method: imc_position_tuning(m.K, m.tau, 0.0, tau_cl=tau_cl, sample_time=0.05)
                 for m in ident.methods}      # the lesson's Ts = 50 ms
        out["Kp"] = _closest(ctx, "Kp", {k: g.Kp for k, g in gains.items()}, "V/rad", rel)
        out["Ti"] = _closest(ctx, "Ti", {k: g.Ti for k, g in gains.items()}, "s", rel)
        out["Td"] = _closest(ctx, "Td", {k: g.Td for k, g in gains.items()}, "s", rel)
    except ItemError as exc:
        out.update({k: Outcome(FAIL, f"{exc}: the gains cannot be recomputed") for k in ("Kp", "Ti", "Td")})
    out.update(_grade_position_files(ctx))
    return out


def _grade_position_files(ctx: LessonContext) -> dict[str, Outcome]:
    """settling_time, overshoot_counts from the move file; cycle_amplitude, cycle_period from the cycle file."""
    from labkit.control.position import limit_cycle, position_metrics

    out: dict[str, Outcome] = {}
    move, move_rel = ctx.data_file((".csv",), 1)
    df = read_table(move, ("t", "counts", "setpoint"))
    m = ctx.grader.cached("position_metrics", move, lambda p: position_metrics(
        df["t"].to_numpy(float), df["setpoint"].to_numpy(float), df["counts"].to_numpy(float)))
    if math.isfinite(m["settling_time"]):
        out["settling_time"] = ctx.compare("settling_time", m["settling_time"], unit="s", source=move_rel)
    else:
        out["settling_time"] = Outcome(FAIL, f"the move in {move_rel} never stays within +/-1 count: no settling time")
    out["overshoot_counts"] = ctx.compare("overshoot_counts", m["overshoot_counts"], unit="counts", source=move_rel)
    cyc, cyc_rel = ctx.data_file((".csv",), 2)
    dc = read_table(cyc, ("t", "counts"))
    t = dc["t"].to_numpy(float)
    lc = ctx.grader.cached("limit_cycle", cyc, lambda p: limit_cycle(t, dc["counts"].to_numpy(float), t_from=t[-1] - 15.0))
    out["cycle_amplitude"] = ctx.compare("cycle_amplitude", lc.amplitude_counts, unit="counts", source=cyc_rel)
    if lc.cycling:
        out["cycle_period"] = ctx.compare("cycle_period", lc.period, unit="s", source=cyc_rel)
    else:
        out["cycle_period"] = Outcome(FAIL, f"{cyc_rel} shows no limit cycle over its last 15 s: no period to compare")
    return out


# --- lesson 10: frequency response ---------------------------------------------------------------
TOLERANCES.update({
    "10-frequency-response.static_gain": Tolerance(0.05, why="|G| at the sweep's lowest frequency by lock-in; "
                                                   "reading dB off the plot: 5 % is 0.4 dB"),
    "10-frequency-response.delay": Tolerance(0.10, atol=0.005, why="slope of the phase beyond the FOPDT lag of the "
                                             "student's step file, up to half the Nyquist frequency; read off a plot"),
    "10-frequency-response.phase_margin": Tolerance(0.10, why="180 + angle of (the student's PI x the measured "
                                                    "points) at |L| = 1, interpolated: as the notebook's check"),
    "10-frequency-response.dz_gain_change_db": Tolerance(0.15, atol=0.1, why="difference of two lock-in gains "
                                                         "[dB] at 1.5 Hz, read off a plot"),
})


def grade_frequency_response(ctx: LessonContext) -> dict[str, Outcome]:
    """Lock-in of the student's sweep file: the static gain, the delay beyond the FOPDT lag of the
    step file, the phase margin with the exported PI; the deadzone's gain change at 1.5 Hz from the
    two amplitude files."""
    import numpy as np

    from labkit.control import frequency as fr
    from labkit.fitting.fopdt import identify_step
    from labkit.fitting.lockin import delay_from_phase, sweep_file_response

    sweep, sweep_rel = ctx.data_file((".csv",), 0)
    pts = ctx.grader.cached("sweep_response", sweep, sweep_file_response)
    f = np.array([p.frequency for p in pts])
    H = np.array([p.H for p in pts])
    Ts = 0.05
    out = {"static_gain": ctx.compare("static_gain", float(abs(H[np.argmin(f)])), unit="(rad/s)/V", source=sweep_rel)}
    step, step_rel = ctx.data_file((".csv",), 1)
    tau = ctx.grader.cached("identify_step", step, lambda p: identify_step(read_table(p))).p632.tau
    out["delay"] = ctx.compare("delay", delay_from_phase(f, H, tau, f_max=0.25 / Ts), unit="s",
                               source=f"{sweep_rel} and {step_rel}")
    try:
        kc, ti = ctx.number("Kc", positive=True), ctx.number("Ti", positive=True)
        pm = fr.margins_from_response(f, fr.pi_response(kc, ti, Ts, f) * H).phase_margin
        out["phase_margin"] = ctx.compare("phase_margin", pm, unit="deg", source=f"{sweep_rel}, Kc {kc:.4g}, Ti {ti:.4g}")
    except ItemError as exc:
        out["phase_margin"] = Outcome(FAIL, f"{exc}: the loop cannot be recomputed")
    small, small_rel = ctx.data_file((".csv",), 2)
    large, _ = ctx.data_file((".csv",), 3)

    def gain_at(path, freq=1.5):
        for p in ctx.grader.cached("sweep_response", path, sweep_file_response):
            if abs(p.frequency - freq) < 1e-9:
                return p.gain_db
        raise DataFileError(f"{path.name!r} has no {freq:g} Hz segment; record it with the lesson's frequencies.")

    out["dz_gain_change_db"] = ctx.compare("dz_gain_change_db", gain_at(large) - gain_at(small), unit="dB",
                                           source=f"{small_rel} and the large-amplitude file")
    return out


LESSONS: dict[str, Lesson] = {les.name: les for les in (
    _lesson("02-inertia", ("J_load", "J_estimated", "J_motor"), grade_inertia),
    _lesson("03-step-test", ("K", "tau"), grade_step_test),
    _lesson("04-imc-tuning", ("Kc", "Ti"), grade_imc_tuning),
    _lesson("05-windup", ("overshoot_none", "settling_none", "overshoot_conditional", "settling_conditional"), grade_windup),
    _lesson("06-hardware-run", ("K", "tau", "Kc", "Ti", "rmse_vs_simulation"), grade_hardware_run),
    _lesson("07-model-vs-measurement", ("effect", "effect_params", "rmse_before", "rmse_after"), grade_model_vs_measurement),
    # lesson 07's last exercise (physics outside the catalogue): optional, so a class that skips it fails nothing
    _lesson("07-outside-physics", ("rmse_before", "fall"), grade_outside_physics, optional=True),
    _lesson("09-position-control", ("Kp", "Ti", "Td", "settling_time", "overshoot_counts", "cycle_amplitude",
                                    "cycle_period"), grade_position_control),
    _lesson("10-frequency-response", ("static_gain", "delay", "phase_margin", "dz_gain_change_db"),
            grade_frequency_response),
)}
#: Course notebooks that may export practice values but are not graded (not reported as unknown).
UNGRADED_LESSONS = {"00-getting-started": "practice export", "01-modelling": "no export",
                    "08-instructor": "the instructor's notebook"}
