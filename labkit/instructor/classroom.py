"""A simulated class, for the instructor notebook, the grader's tests and its benchmark.

Everything here is **generated example data**, never real students' work:

* :func:`do_lessons` does lessons 02-07, 09 and 10 on the simulated kit the way the
  notebooks do (same labkit functions, same files, same :func:`labkit.instructor.results.export`
  calls), for one made-up student, with small student-to-student differences
  (their own load measurements, encoder noise, mystery file);
* the *mistake* functions then turn a correct submission into a typical wrong,
  tampered or malformed one;
* :func:`make_example_class` builds a whole class: mystery files and answer keys
  (as ``labkit mystery`` writes them) and one submission folder per student.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from labkit.instructor import results

RUNS = "runs"


@dataclass
class Student:
    """A made-up student's folder and what they did."""

    student_id: str
    folder: Path
    seed: int
    kit: object = None      #: MotorParams of the student's kit (EMG30 + their load)
    gains: object = None    #: IMCTuning from lesson 04
    keys_dir: Path | None = None  #: the instructor's answer-key folder (mystery, lesson 07)
    notes: list[str] = field(default_factory=list)


def _export(st: Student, lesson: str, values: dict, files) -> None:
    results.export(lesson, values, [st.folder / f for f in files], path=st.folder / results.DEFAULT_PATH,
                   student_id=st.student_id, verbose=False)


# --- the lessons, as the notebooks do them ---------------------------------------------
def lesson_02(st: Student, rng: np.random.Generator) -> None:
    """02-inertia: the student's own load (measured masses and sizes), a 12 V step, J = tau (Ks^2+B Ra)/Ra."""
    from labkit.measurement.experiments import step_test, tau_63
    from labkit.motor.inertia import Load, estimate_inertia, motor_inertia
    from labkit.motor.model import MotorModel
    from labkit.motor.params import EMG30, lab_motor

    def jitter(x, rel=0.03):  # a kitchen scale and a ruler
        return float(np.round(x * (1 + rel * rng.uniform(-1, 1)), 3))

    load = (
        Load()
        .add_disc("vinyl record", m=jitter(0.14), r=jitter(0.15))
        .add_plate("plate 1", m=jitter(0.15), a=jitter(0.10), b=jitter(0.05), r_p=jitter(0.11))
        .add_plate("plate 2", m=jitter(0.15), a=jitter(0.10), b=jitter(0.05), r_p=jitter(0.11))
    )
    runs = st.folder / RUNS
    runs.mkdir(parents=True, exist_ok=True)
    (runs / "load.json").write_text(json.dumps(load.to_dict(), indent=2))
    st.kit = lab_motor(J_load=load.J)
    kit = MotorModel(st.kit)
    step = step_test(kit, 0.0, 12.0, at=0.0, duration=1.5, sample_time=0.005, speed="shaft")
    step[["t", "u", "omega"]].to_csv(runs / "step-02.csv", index=False)
    tau = tau_63(step.t, step.omega)
    J_est = estimate_inertia(tau, EMG30.Ra, EMG30.Ks, EMG30.B)
    J_m = motor_inertia(J_est, load.J)
    _export(st, "02-inertia", {"J_load": load.J, "J_motor": J_m, "J_estimated": J_est, "tau": tau,
                               "load": load.to_dict()}, [f"{RUNS}/load.json", f"{RUNS}/step-02.csv"])


def lesson_03_04(st: Student, rng: np.random.Generator) -> None:
    """03-step-test and 04-imc-tuning: the paper's 2 -> 10 V step recorded from the simulated kit at
    50 ms (as notebook 03 does), K and tau by the 63.2 % method, IMC gains by Eq. (7) with tau_cl = tau."""
    from labkit.hardware.connect import open_motor
    from labkit.fitting.fopdt import step_632
    from labkit.measurement.files import load_measurement
    from labkit.control.tuning import imc_tuning

    runs = st.folder / RUNS
    runs.mkdir(parents=True, exist_ok=True)
    step_file = runs / "step-03.csv"
    with open_motor(None, record=step_file, model=st.kit) as motor:
        motor.set_voltage(2.0)
        for s in motor.samples(3.0):
            if s.t >= 1.0 and s.u != 10.0:
                motor.set_voltage(10.0)
    step = load_measurement(step_file)
    fit = step_632(step.t, step.u, step.omega)
    _export(st, "03-step-test", {"K": fit.K, "tau": fit.tau}, [f"{RUNS}/step-03.csv"])
    g = imc_tuning(fit.K, fit.tau, 0.0, tau_cl=fit.tau)
    st.gains = g
    _export(st, "04-imc-tuning", {"Kc": g.Kc, "Ti": g.Ti, "tau_cl": g.tau_cl}, [f"{RUNS}/step-03.csv"])


def lesson_05(st: Student, rng: np.random.Generator) -> None:
    """05-windup: the saturating scenario on the student's kit, without and with anti-windup (as notebook 05)."""
    from labkit.control.closedloop import save_runs, simulate_closed_loop
    from labkit.lessons.closedloop_widgets import windup_scenario

    sc = windup_scenario(st.kit)
    g = sc["tuning"]
    modes = ["none", "conditional", "back-calculation"]
    runs = {m: simulate_closed_loop(sc["model"], g.pid(anti_windup=m), sc["setpoint"], sc["duration"]) for m in modes}
    metrics = {m: r.metrics() for m, r in runs.items()}
    save_runs(st.folder / RUNS / "windup-05.csv", runs, Kc=g.Kc, Ti=g.Ti, tau_cl=g.tau_cl,
              setpoint_points=list(sc["points"]), duration=sc["duration"], output_limits=(-12, 12))
    _export(st, "05-windup", {"overshoot_none": metrics["none"]["overshoot"],
                              "settling_none": metrics["none"]["settling_time"],
                              "overshoot_conditional": metrics["conditional"]["overshoot"],
                              "settling_conditional": metrics["conditional"]["settling_time"]},
            [f"{RUNS}/windup-05.csv"])


def lesson_06(st: Student, rng: np.random.Generator) -> None:
    """06-hardware-run: step test and on-board PI run on the kit (here the in-process simulated kit,
    ``open_kit("sim")``, instead of the simulated Arduino, for speed), compared with the simulation."""
    from labkit.control.closedloop import simulate_closed_loop, steps
    from labkit.control.controller import PID
    from labkit.hardware.connect import open_kit
    from labkit.hardware.runs import run_pi_steps, run_step
    from labkit.fitting.fopdt import identify_step
    from labkit.measurement.files import load_measurement
    from labkit.motor.params import lab_motor
    from labkit.control.tuning import imc_tuning

    runs = st.folder / RUNS
    step_file, pi_file = runs / "step-06.csv", runs / "pi-06.csv"
    with open_kit("sim", params=st.kit) as motor:
        run_step(motor, 2.0, 10.0, at=1.0, duration=3.0, record=step_file)
    model = identify_step(load_measurement(step_file)).p632
    gains = imc_tuning(model.K, model.tau)
    with open_kit("sim", params=st.kit) as motor:
        run_pi_steps(motor, gains.Kc, gains.Ti, [(0.0, 0.0), (0.5, 10.0)], duration=3.0, record=pi_file)
    run = load_measurement(pi_file)
    t_sp = float(run.t[run.setpoint > 0].iloc[0])
    sim = simulate_closed_loop(lab_motor(), PID(gains.Kc, gains.Ti, sample_time=0.05, output_limits=(-12, 12)),
                               steps((0.0, 0.0), (t_sp, 10.0)), float(run.t.iloc[-1]) + 0.05)
    n = min(len(run), len(sim.t))
    rmse = float(np.sqrt(np.mean((run.omega.to_numpy()[:n] - sim.y[:n]) ** 2)))
    _export(st, "06-hardware-run", {"Kc": gains.Kc, "Ti": gains.Ti, "rmse_vs_simulation": rmse,
                                    "K": model.K, "tau": model.tau},
            [f"{RUNS}/step-06.csv", f"{RUNS}/pi-06.csv"])


def lesson_07(st: Student, rng: np.random.Generator, *, diagnose: bool = True) -> None:
    """07-model-vs-measurement: the student's own mystery file (``labkit mystery``, the key kept by
    the instructor), fitted and diagnosed as notebook 07 does (base fit, diagnosis, refit with the
    answer), exported with the fitted parameters.

    With ``diagnose=False`` (benchmarks, quick examples) the student reports the answer key's
    truth as their fit, with its RMSE computed the same way; the grader's work is the same.
    """
    from labkit.motor.effects import REGISTRY
    from labkit.fitting.output_error import evaluate
    from labkit.measurement.files import load_measurement
    from labkit.discovery.mystery import write_mystery

    runs = st.folder / RUNS
    runs.mkdir(parents=True, exist_ok=True)
    keys = st.keys_dir if st.keys_dir is not None else st.folder.parent / "keys"
    keys.mkdir(parents=True, exist_ok=True)
    seed = int(rng.integers(1 << 31))
    data_file, key_path = write_mystery(runs / "mystery-07.csv", "random", seed,
                                        key_out=keys / f"{st.student_id}.key.json",
                                        command=f"labkit mystery --effect random --seed {seed} "
                                                f"(student {st.student_id})")
    df = load_measurement(data_file)
    if diagnose:
        from labkit.discovery.search import diagnose as run_diagnosis
        from labkit.fitting.output_error import fit_model
        from labkit.fitting.add_effect import fit_with_effect

        base = fit_model(df)
        answer = run_diagnosis(df, baseline=base).verdict
        before, rmse_before = dict(base.params), base.rmse
        if answer not in REGISTRY:        # "none", or "unexplained": no effect of the catalogue named
            effect_params, rmse_after, after = {}, base.rmse, dict(base.params)
        else:
            final = fit_with_effect(df, base, answer)
            effect_params = {p.name: final.params[p.name] for p in REGISTRY[answer].parameters}
            rmse_after, after = final.rmse, dict(final.params)
    else:
        from labkit.instructor.grading_lessons import model_from_params

        key = json.loads(key_path.read_text(encoding="utf-8"))
        answer = key["effect"]
        before = {k: key["motor"][k] for k in ("Ks", "J", "B", "Tc", "Ra", "La")}
        effect_params = dict(key["params"])
        after = {**before, **effect_params}
        rmse_before = evaluate(df, model_from_params(before, None))["rmse"]
        rmse_after = evaluate(df, model_from_params(after, answer))["rmse"]
    _export(st, "07-model-vs-measurement",
            {"effect": answer, "effect_params": effect_params, "rmse_before": rmse_before,
             "rmse_after": rmse_after, "params_before": before, "params_after": after},
            [f"{RUNS}/mystery-07.csv"])


def lesson_09(st: Student, rng: np.random.Generator) -> None:
    """09-position-control: IMC position gains (tau_cl = 0.2 s) from the step file, the cascade's 90 degree
    step on the kit, and the limit cycle of a fast PID with 2 degrees of backlash and a load-side encoder
    (as notebook 09)."""
    import math

    from labkit.control.position import imc_position_tuning, limit_cycle, position_metrics
    from labkit.fitting.fopdt import identify_step
    from labkit.hardware.axis import run_move
    from labkit.hardware.simdevice import SimulatedMotor
    from labkit.measurement.files import load_measurement
    from labkit.motor.effects import create
    from labkit.motor.model import MotorModel

    runs = st.folder / RUNS
    model = identify_step(load_measurement(runs / "step-03.csv")).p632
    g = imc_position_tuning(model, tau_cl=0.2, sample_time=0.05)
    cascade = imc_position_tuning(model, tau_cl=0.2, sample_time=0.05, structure="cascade").controller()
    with SimulatedMotor(st.kit) as motor:
        run_move(motor, cascade, target=90, duration=4.0, record=runs / "move-09.csv")
    geared = MotorModel(st.kit).with_effects(create("backlash", gap=math.radians(2.0), load_share=0.9))
    fast = imc_position_tuning(model, tau_cl=0.05, sample_time=0.05).controller()
    with SimulatedMotor(geared, encoder="load") as motor:
        run_move(motor, fast, target=90, duration=30.0, record=runs / "cycle-09.csv")
    mv = load_measurement(runs / "move-09.csv")
    m = position_metrics(mv.t, mv.setpoint, mv.counts)
    cyc = load_measurement(runs / "cycle-09.csv")
    lc = limit_cycle(cyc.t, cyc.counts, t_from=cyc.t.iloc[-1] - 15.0)
    _export(st, "09-position-control",
            {"tau_cl": 0.2, "Kp": g.Kp, "Ti": g.Ti, "Td": g.Td, "settling_time": m["settling_time"],
             "overshoot_counts": m["overshoot_counts"], "cycle_amplitude": lc.amplitude_counts,
             "cycle_period": lc.period},
            [f"{RUNS}/step-03.csv", f"{RUNS}/move-09.csv", f"{RUNS}/cycle-09.csv"])


def lesson_10(st: Student, rng: np.random.Generator) -> None:
    """10-frequency-response: the stepped-sine sweep of the kit, its static gain, delay and phase margin with
    lesson 04's PI, and the deadzone kit's gain change between two amplitudes (as notebook 10)."""
    from labkit.control import frequency as fr
    from labkit.fitting.fopdt import identify_step
    from labkit.fitting.lockin import delay_from_phase, sweep_file_response
    from labkit.hardware.axis import run_sweep, sweep_frequencies
    from labkit.hardware.simdevice import SimulatedMotor
    from labkit.measurement.files import load_measurement
    from labkit.motor.effects import create
    from labkit.motor.model import MotorModel

    runs = st.folder / RUNS
    with SimulatedMotor(st.kit) as motor:
        run_sweep(motor, sweep_frequencies(0.05, n=14), offset=6.0, amplitude=3.0, record=runs / "sweep-10.csv")
    pts = sweep_file_response(runs / "sweep-10.csv")
    f = np.array([p.frequency for p in pts])
    H = np.array([p.H for p in pts])
    tau = identify_step(load_measurement(runs / "step-03.csv")).p632.tau
    pm = fr.margins_from_response(f, fr.pi_response(st.gains.Kc, st.gains.Ti, 0.05, f) * H).phase_margin
    dz_kit = MotorModel(st.kit).with_effects(create("deadzone", u_dead=1.5))
    gain15 = {}
    for A in (1.0, 3.5):
        path = runs / f"amplitude-dz-{A:g}V-10.csv"
        with SimulatedMotor(dz_kit) as motor:
            run_sweep(motor, [0.3, 0.8, 1.5, 3.0], offset=4.0, amplitude=A, min_seconds=4.0, record=path)
        gain15[A] = next(p.gain_db for p in sweep_file_response(path) if p.frequency == 1.5)
    _export(st, "10-frequency-response",
            {"static_gain": float(abs(H[0])), "delay": delay_from_phase(f, H, tau, f_max=5.0), "phase_margin": pm,
             "dz_gain_change_db": gain15[3.5] - gain15[1.0], "Kc": st.gains.Kc, "Ti": st.gains.Ti},
            [f"{RUNS}/sweep-10.csv", f"{RUNS}/step-03.csv", f"{RUNS}/amplitude-dz-1V-10.csv",
             f"{RUNS}/amplitude-dz-3.5V-10.csv"])


LESSONS = (lesson_02, lesson_03_04, lesson_05, lesson_06, lesson_07, lesson_09, lesson_10)


def do_lessons(folder: str | os.PathLike, student_id: str, seed: int, *,
               keys_dir: str | os.PathLike | None = None, diagnose: bool = True) -> Student:
    """One made-up student does every lesson on the simulated kit; returns the student.

    Parameters
    ----------
    folder : path
        The student's submission folder (created).
    student_id : str
    seed : int
        Seeds everything that differs between students (their load measurements, their mystery file).
    keys_dir : path, optional
        Where the instructor keeps the mystery answer keys (default: ``keys`` beside ``folder``).
    diagnose : bool
        Lesson 07 by a real diagnosis (default; a few seconds), or the key's truth (see :func:`lesson_07`).
    """
    st = Student(student_id, Path(folder), int(seed))
    st.folder.mkdir(parents=True, exist_ok=True)
    st.keys_dir = Path(keys_dir) if keys_dir is not None else st.folder.parent / "keys"
    rng = np.random.default_rng([int(seed), 808])
    for step in LESSONS:
        if step is lesson_07:
            step(st, rng, diagnose=diagnose)
        else:
            step(st, rng)
    return st


# --- typical mistakes -------------------------------------------------------------------
def _edit_results(folder: Path, edit) -> None:
    p = Path(folder) / results.DEFAULT_PATH
    doc = json.loads(p.read_text(encoding="utf-8"))
    edit(doc)
    p.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def wrong_value(folder, lesson: str, name: str, factor: float) -> None:
    """Multiply one exported number by ``factor`` (a slip, wrong units, wrong formula)."""
    def edit(doc):
        doc["lessons"][lesson]["values"][name] *= factor
    _edit_results(Path(folder), edit)


def set_value(folder, lesson: str, name: str, value) -> None:
    """Replace one exported value."""
    def edit(doc):
        doc["lessons"][lesson]["values"][name] = value
    _edit_results(Path(folder), edit)


def drop_value(folder, lesson: str, name: str) -> None:
    """Remove one exported value (an exercise not done)."""
    def edit(doc):
        del doc["lessons"][lesson]["values"][name]
    _edit_results(Path(folder), edit)


def drop_lesson(folder, lesson: str) -> None:
    """Remove a whole lesson (never exported)."""
    def edit(doc):
        del doc["lessons"][lesson]
    _edit_results(Path(folder), edit)


def tamper_data(folder, rel: str, column: str = "omega", factor: float = 1.1) -> None:
    """Edit a data file after the export (scale one column, keep its ``#`` header lines):
    its SHA-256 no longer matches the one recorded in results.json."""
    import io

    import pandas as pd

    p = Path(folder) / rel
    lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    head = [ln for ln in lines if ln.lstrip().startswith("#")]
    df = pd.read_csv(io.StringIO("".join(ln for ln in lines if not ln.lstrip().startswith("#"))))
    df[column] = df[column] * factor
    p.write_text("".join(head) + df.to_csv(index=False), encoding="utf-8")


def malform(folder) -> None:
    """Cut the results file in half (a crashed editor, a bad copy): not valid JSON any more."""
    p = Path(folder) / results.DEFAULT_PATH
    text = p.read_text(encoding="utf-8")
    p.write_text(text[: len(text) // 2], encoding="utf-8")


def future_schema(folder, schema: str = "labkit-results/2") -> None:
    """Mark the results file with a schema version this labkit does not read."""
    def edit(doc):
        doc["schema"] = schema
    _edit_results(Path(folder), edit)


# --- a whole example class ---------------------------------------------------------------
#: The example class: (student id, what they did). Each mistake is applied to a correct submission.
EXAMPLE_CLASS = (
    ("s01-ana", "correct"),
    ("s02-ben", "correct"),
    ("s03-chen", "correct"),
    ("s04-dora", "wrong: J_load in cm^2 (x 10^4), K as the percent gain, another effect"),
    ("s05-emil", "tampered: edited runs/step-03.csv after exporting"),
    ("s06-fay", "malformed: results.json cut short"),
    ("s07-gus", "incomplete: no tau, lessons 05 and 07 not exported"),
)
EXAMPLE_SEED = 2016


def _apply(kind: str, st: Student) -> None:
    f = st.folder
    if kind.startswith("wrong"):
        wrong_value(f, "02-inertia", "J_load", 1e4)
        from labkit.fitting.fopdt import step_632
        from labkit.measurement.files import load_measurement

        df = load_measurement(f / RUNS / "step-03.csv")
        set_value(f, "03-step-test", "K", step_632(df.t, df.u, df.omega).K_percent)
        v = results.load(f / results.DEFAULT_PATH)["lessons"]["07-model-vs-measurement"]["values"]
        set_value(f, "07-model-vs-measurement", "effect", "load_torque" if v["effect"] != "load_torque" else "delay")
    elif kind.startswith("tampered"):
        tamper_data(f, f"{RUNS}/step-03.csv", "omega", 1.08)
    elif kind.startswith("malformed"):
        malform(f)
    elif kind.startswith("incomplete"):
        drop_value(f, "03-step-test", "tau")
        drop_lesson(f, "05-windup")
        drop_lesson(f, "07-model-vs-measurement")


def make_example_class(root: str | os.PathLike, *, seed: int = EXAMPLE_SEED, diagnose: bool = True,
                       students=EXAMPLE_CLASS) -> Path:
    """Write an example class: ``root/class/<student>/`` submissions and ``root/keys/`` answer keys.

    Every student first does all lessons correctly (:func:`do_lessons`); the mistake named in
    ``students`` is then applied. ``root/MANIFEST.json`` lists who did what. With ``diagnose``,
    lesson 07 is a real diagnosis; a correct student whose diagnosis missed the hidden effect is
    re-drawn with the next seed (recorded in the manifest), so the "correct" ones are correct.
    """
    from labkit.instructor.grading import AnswerKeys, Grader

    root = Path(root)
    cls_dir, keys = root / "class", root / "keys"
    manifest = {"generated_by": "labkit.instructor.classroom.make_example_class (python -m labkit.instructor.classroom ROOT)",
                "note": "EXAMPLE DATA, GENERATED on the simulated kit: made-up students, not real work.",
                "seed": seed, "students": []}
    for k, (sid, kind) in enumerate(students):
        s = seed + 100 * k
        while True:
            folder = cls_dir / sid
            if folder.exists():
                import shutil

                shutil.rmtree(folder)
            st = do_lessons(folder, sid, s, keys_dir=keys, diagnose=diagnose)
            g = Grader(AnswerKeys.load(keys)).grade_folder(folder)
            if all(o.passed for o in g.outcomes.values()) or s >= seed + 100 * k + 20:
                break
            (keys / f"{sid}.key.json").unlink()
            s += 1
        _apply(kind, st)
        manifest["students"].append({"folder": sid, "seed": s, "did": kind})
    (root / "MANIFEST.json").write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    return root


if __name__ == "__main__":  # pragma: no cover
    import sys

    if len(sys.argv) != 2:
        print("usage: python -m labkit.instructor.classroom ROOT   (writes ROOT/class, ROOT/keys, ROOT/MANIFEST.json)")
        sys.exit(2)
    print(make_example_class(sys.argv[1]))
