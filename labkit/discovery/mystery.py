"""Mystery measurements for instructors: realistic runs with one hidden effect.

:func:`make_mystery` draws a motor and load within realistic ranges (around the
EMG30 driving the lab's record-and-plates load), an excitation program, sensor
noise and, unless ``effect="none"``, one effect of the catalogue with
parameters within its realistic range (:attr:`labkit.motor.effects.Param.typical`).
It returns the measurement (the same columns a bench run records) and its
answer key. Different seeds give different students different data.

What is realistic here
----------------------
* Motor: ``Ks`` 0.46-0.56 V s/rad, ``Ra`` 5.5-8 ohm, ``La`` 2.7-4.1 mH, ``B``
  5e-4-1.5e-3 N m s/rad, ``Tc`` 0.025-0.07 N m (around the SimTwo and MATLAB
  EMG30 parameter sets of REFERENCE.md); load inertia giving ``J`` 3e-3-8e-3
  kg m^2 (mechanical time constant about 80-220 ms, the paper reports ~150 ms).
* Sampling at 10 or 20 ms, 3000 samples by default (30 or 60 s).
* Sensors: the 360-count encoder counter (``counts``), and a speed estimate
  ``omega`` with white noise (the firmware times the
  encoder edges; 0.015-0.05 rad/s); when the hidden effect is ``encoder_quantization`` the
  firmware instead reports counts per sample, as the paper's does. Optional
  current sense (``with_current``): MC33926 feedback, 525 mV/A into a 10-bit
  ADC (9.3 mA steps) plus 15 mA noise.
* Excitation, in random order with random levels and durations: the paper's
  2 -> 10 V step, multi-level steps in both directions, slow ramps through
  zero and small constant voltages (low speed: friction, deadband, ripple,
  quantisation), full-voltage reversals (current limit, heating), coasting at
  0 V, and repeated probe steps late in the run (thermal drift).
* The truth is integrated with a 0.5 ms internal step (the fitted models use 1 ms).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd

from labkit import __version__
from labkit.motor.effects import CATALOGUE, REGISTRY, Effect
from labkit.errors import ParameterError
from labkit.motor.model import MotorModel
from labkit.motor.params import EMG30, MotorParams
from labkit.motor.sim import simulate_arrays

KEY_SCHEMA = "labkit-mystery-key/1"
#: What ``effect="random"`` draws from: the first ten effects of the catalogue, so that a seed handed out
#: before the gear-motor effects joined it still gives the same file. The four later ones are named:
#: ``backlash``, ``quadratic_drag``, ``supply_sag``, and ``gear_efficiency`` (only with the current, and
#: the inertia declared and held: ``# J:``, ``# fixed: J``).
RANDOM_EFFECTS = CATALOGUE[:10]
#: internal step of the simulated truth [s]
TRUTH_DT = 5e-4
#: MC33926 current sense: 525 mV/A into a 10-bit, 5 V ADC (REFERENCE.md)
CURRENT_LSB = 5.0 / 1024 / 0.525


def draw_motor(rng: np.random.Generator) -> MotorParams:
    """A motor + load within realistic ranges (see the module docstring)."""
    return EMG30.replace(
        Ra=float(rng.uniform(5.5, 8.0)),
        La=float(rng.uniform(2.7e-3, 4.1e-3)),
        Ks=float(rng.uniform(0.46, 0.56)),
        J=float(rng.uniform(3e-3, 8e-3)),
        B=float(rng.uniform(5e-4, 1.5e-3)),
        Tc=float(rng.uniform(0.025, 0.07)),
    )


def draw_effect(name: str, rng: np.random.Generator, motor: MotorParams) -> tuple[Effect, MotorParams]:
    """The effect ``name`` with parameters drawn in their realistic ranges.

    Returns the effect and the (possibly adjusted) motor: for
    ``asymmetric_friction`` the direction with more friction is drawn, and the
    motor's forward ``Tc``, ``B`` are the forward values.
    """
    cls = REGISTRY[name]
    values = {}
    for p in cls.parameters:
        lo, hi = p.typical
        values[p.name] = float(rng.uniform(lo, hi))
    sign = 1.0 if rng.random() < 0.5 else -1.0
    if name == "load_torque":
        # 1.3-2.5 times the Coulomb friction, so that it turns the shaft at 0 V: a load below the friction
        # is the same model as an asymmetric friction (labkit.discovery.names), no run can tell
        values["T_load"] = sign * motor.Tc * float(rng.uniform(1.3, 2.5))
    elif name == "asymmetric_friction":
        # one direction has 1.6-3x the Coulomb and 2.5-5x the viscous friction of the other
        tc_lo, b_lo = motor.Tc, motor.B
        tc_hi, b_hi = tc_lo * float(rng.uniform(1.6, 3.0)), b_lo * float(rng.uniform(2.5, 5.0))
        if sign > 0:   # reverse is the stiffer direction
            values["dTc"], values["dB"] = tc_hi - tc_lo, b_hi - b_lo
        else:          # forward is the stiffer direction
            motor = motor.replace(Tc=tc_hi, B=b_hi)
            values["dTc"], values["dB"] = tc_lo - tc_hi, b_lo - b_hi
    elif name == "position_ripple":
        amp = float(rng.uniform(0.012, 0.04))
        phase = float(rng.uniform(0, 2 * math.pi))
        values["T_sin"], values["T_cos"] = amp * math.cos(phase), amp * math.sin(phase)
        values["ripple_n"] = float(rng.choice([1.0, 2.0]))
    elif name == "encoder_quantization":
        values["counts_per_rev"] = 360.0
    return cls(**values), motor


# ----------------------------------------------------------------------------- excitation

def _blocks(rng: np.random.Generator, v_supply: float) -> dict:
    """Excitation building blocks: name -> list of (duration [s], start volts, end volts) ramps."""
    def lv(lo, hi):
        return float(np.round(rng.uniform(lo, hi), 1))

    s = 1.0 if rng.random() < 0.5 else -1.0
    ramp_top = lv(3.5, 5.0)
    hold = lambda: float(rng.uniform(0.7, 1.2))  # noqa: E731  (>= 4 mechanical time constants)
    blocks = {
        # the paper's open-loop step 2 V -> 10 V
        "paper_step": [(hold(), 2.0, 2.0), (hold() + 0.5, 10.0, 10.0)],
        # multi-level steps in both directions
        "steps": [(hold(), s * lv(3, 6), None), (hold(), s * lv(7, 12), None), (hold(), s * lv(1, 3), None),
                  (hold(), -s * lv(4, 8), None), (hold(), -s * lv(9, 12), None), (hold(), 0.0, None)],
        # slow ramps through zero: stick, breakaway, deadband, ripple at low speed
        "slow_ramp": [(float(rng.uniform(1.5, 2.5)), 0.0, s * ramp_top),
                      (float(rng.uniform(3.0, 4.5)), s * ramp_top, -s * ramp_top),
                      (float(rng.uniform(1.5, 2.5)), -s * ramp_top, 0.0)],
        # a staircase of small voltages from rest: breakaway (stiction), deadband, low-speed ripple
        "creep": [(float(rng.uniform(0.4, 0.55)), s * v, None) for v in np.round(np.linspace(0.4, 2.6, 6), 2)]
        + [(0.4, 0.0, None)]
        + [(float(rng.uniform(0.4, 0.55)), -s * v, None) for v in (0.8, 1.6, 2.4)] + [(0.4, 0.0, None)],
        # small constant voltages: slow turning
        "low": [(float(rng.uniform(1.5, 2.5)), s * lv(1.5, 3.0), None), (0.5, 0.0, None),
                (float(rng.uniform(1.5, 2.5)), -s * lv(1.5, 3.0), None), (0.5, 0.0, None)],
        # full-voltage reversals: current peaks (current limit) and heating (thermal drift)
        "reversals": [(float(rng.uniform(0.35, 0.6)), (1 if k % 2 == 0 else -1) * s * lv(10, v_supply), None)
                      for k in range(int(rng.integers(14, 24)))],
        # spin up, then coast at 0 V, then brake with a small reversed command
        "coast": [(hold(), s * lv(8, 12), None), (hold(), 0.0, None), (hold(), s * lv(6, 10), None),
                  (0.6, -s * lv(0.5, 1.5), None), (0.6, 0.0, None)],
    }
    return blocks


def excitation(rng: np.random.Generator, duration: float, sample_time: float,
               v_supply: float = 12.0) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A random excitation program of ``duration`` [s] sampled every ``sample_time`` [s].

    Returns ``t`` [s], the command ``u`` [V] (held between samples) and the list
    of blocks used, in order. Every block type appears at least once when the
    run is long enough; heating reversals are followed by probe steps.
    """
    n = int(round(duration / sample_time))
    t = np.round(np.arange(n) * sample_time, 9)
    rest = ["steps", "creep", "slow_ramp", "low", "coast"]
    rng.shuffle(rest)
    # heating reversals come in the first half, so that the probe blocks after them run on a
    # warm winding (thermal drift shows as the difference between cold and warm)
    rest.insert(int(rng.integers(0, 3)), "reversals")
    order = ["paper_step"] + rest
    planned = [_blocks(rng, v_supply)[name] for name in order]
    length = 0.3 + sum(seg[0] for block in planned for seg in block)
    scale = 1.0
    if length > duration:
        # every block once: shorten all holds to fit (down to 75 %), the rest is cut
        scale = max(0.75, (duration - 0.3) / (length - 0.3))
    pieces: list[tuple[float, float, float | None]] = [(0.3, 0.0, None)]
    used: list[str] = []
    total = 0.3
    # then more, favouring heating followed by probe steps
    extra = ["reversals", "steps", "creep", "slow_ramp", "reversals", "low", "coast", "steps"]
    k = 0
    while total < duration:
        if k < len(order):
            name, block = order[k], planned[k]
        else:
            name = extra[(k - len(order)) % len(extra)]
            block = _blocks(rng, v_supply)[name]
        k += 1
        for dur, a, b in block:
            pieces.append((dur * scale, a, b))
            total += dur * scale
        used.append(name)
    u = np.zeros(n)
    t0 = 0.0
    for dur, a, b in pieces:
        m = (t >= t0 - 1e-12) & (t < t0 + dur - 1e-12)
        if b is None:
            u[m] = a
        else:
            u[m] = a + (b - a) * (t[m] - t0) / dur
        t0 += dur
        if t0 >= duration:
            break
    return t, np.clip(np.round(u, 3), -v_supply, v_supply), used


# ----------------------------------------------------------------------------- the mystery run

def make_mystery(effect: str = "random", seed: int = 0, *, n_samples: int = 3000,
                 sample_time: float | None = None, with_current: bool = False,
                 motor: MotorParams | None = None) -> tuple[pd.DataFrame, dict]:
    """A realistic measurement with one hidden effect, and its answer key.

    Parameters
    ----------
    effect : str or list of str
        A name of :data:`labkit.motor.effects.CATALOGUE`, ``"none"`` (the base model
        only) or ``"random"`` (one of the catalogue, drawn from the seed); several
        names (a list or ``"a,b"``) hide several effects at once.
    seed : int
        Seed of every random choice; the same seed gives the same file.
    n_samples : int
        Number of samples (default 3000).
    sample_time : float, optional
        Sample time [s]; default drawn from 10 ms and 20 ms.
    with_current : bool
        Also record the armature current ``i`` [A] (driver current sense).
    motor : MotorParams, optional
        The motor and load to simulate (``--motor FILE.json``) instead of one drawn around the
        EMG30's (the seed still draws everything else the same way).

    Returns
    -------
    (DataFrame, dict)
        The measurement (columns ``t, u, omega, counts`` [+ ``i``], metadata in
        ``attrs``) and the answer key (effect, its parameters, the motor, the
        noise, the excitation).
    """
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ParameterError(f"seed must be a whole number >= 0, got {seed!r}.")
    if not isinstance(n_samples, (int, np.integer)) or n_samples < 200:
        raise ParameterError(f"n_samples must be a whole number >= 200, got {n_samples!r}.")
    # independent streams: the same seed gives the same motor, excitation and noise whatever the
    # effect, so the excitation says nothing about the hidden effect
    streams = np.random.SeedSequence([int(seed), 20240917]).spawn(5)
    rng_pick, rng_motor, rng_effect, rng_exc, rng_noise = (np.random.default_rng(s) for s in streams)
    names = [effect] if isinstance(effect, str) else list(effect)
    names = [n.strip() for part in names for n in str(part).split(",") if n.strip()]
    names = [str(RANDOM_EFFECTS[int(rng_pick.integers(len(RANDOM_EFFECTS)))]) if n == "random" else n
             for n in names]
    for n in names:
        if n != "none" and n not in CATALOGUE:
            raise ParameterError(f"unknown effect {n!r}; use one of {list(CATALOGUE)!r}, 'none' or 'random'.")
    names = [n for n in names if n != "none"]
    if len(set(names)) != len(names):
        raise ParameterError(f"effect names repeat in {names!r}; hide each effect once.")
    if "gear_efficiency" in names and not with_current:
        raise ParameterError("gear_efficiency (Kt = eta Ke) shows only with the current logged and the inertia held: "
                             "add with_current=True (labkit mystery --current).")
    effect = ",".join(names) if names else "none"
    drawn_ts = float(rng_exc.choice([0.01, 0.02]))   # drawn always, so a given sample_time changes nothing else
    if sample_time is None:
        sample_time = drawn_ts
    if not (isinstance(sample_time, (int, float)) and 0.002 <= sample_time <= 0.1):
        raise ParameterError(f"sample_time must be between 0.002 and 0.1 s, got {sample_time!r}.")
    drawn_motor = draw_motor(rng_motor)        # drawn always: a given motor changes nothing else
    motor = drawn_motor if motor is None else motor
    drawn = []
    for n in names:
        e, motor = draw_effect(n, rng_effect, motor)
        drawn.append(e)
    enc = next((e for e in drawn if e.name == "encoder_quantization"), None)
    cpr = motor.counts_per_rev
    noise_omega = float(rng_noise.uniform(0.015, 0.05))
    t, u, blocks = excitation(rng_exc, n_samples * sample_time, sample_time, motor.v_supply)
    truth = MotorModel(motor, tuple(e for e in drawn if e is not enc))
    out = simulate_arrays(truth, u, t, dt=TRUTH_DT)
    other_phase = float(rng_noise.uniform(0, 1))
    if enc is not None:
        phase = enc.count_phase
        counts = np.floor(enc.count_position(out["theta"], out["omega"]) + 1e-9).astype(np.int64)
    else:
        phase = other_phase
        counts = np.floor(out["theta"] * (cpr / (2 * math.pi)) + phase + 1e-9).astype(np.int64)
    if enc is not None:
        omega = np.zeros(n_samples)
        omega[1:] = np.diff(counts) * (2 * math.pi / cpr) / np.diff(t)
        speed_sensor = "counts per sample"
    else:
        omega = out["omega"] + rng_noise.normal(0.0, noise_omega, n_samples)
        speed_sensor = "edge timing"
    cols = {"t": t, "u": u, "omega": np.round(omega, 5), "counts": counts}
    if with_current:
        i_meas = out["i"] + rng_noise.normal(0.0, 0.015, n_samples)
        cols["i"] = np.round(np.round(i_meas / CURRENT_LSB) * CURRENT_LSB, 5)
    df = pd.DataFrame(cols)
    meta = {
        "sample_time": float(sample_time),
        "counts_per_rev": int(cpr),
        "v_supply": float(motor.v_supply),
        "source": "labkit mystery (simulated measurement; the hidden effect is in the instructor's key)",
        "speed_sensor": "firmware speed estimate",
    }
    if "gear_efficiency" in names:
        # the inertia declared as lesson 02 computes it, and held in the fits: only then can eta be seen
        meta["J"] = float(f"{motor.J:.4g}")
        meta["fixed"] = "J"
    df.attrs.update(meta)
    key = {
        "schema": KEY_SCHEMA,
        "labkit_version": __version__,
        "seed": int(seed),
        "effect": effect,
        "effects": names,
        "params": {k: v for e in drawn for k, v in e.values.items()},
        "params_by_effect": {e.name: dict(e.values) for e in drawn},
        "motor": {k: float(v) for k, v in motor.as_dict().items()},
        "noise": {"omega_std": noise_omega if enc is None else 0.0,
                  "speed_sensor": speed_sensor, "count_phase": phase,
                  "current_std": 0.015 if with_current else None},
        "sample_time": float(sample_time),
        "n_samples": int(n_samples),
        "excitation": blocks,
        "truth_dt": TRUTH_DT,
    }
    return df, key


def sha256_of(path) -> str:
    from labkit.safefiles import sha256_file

    return sha256_file(path, what="mystery file")


def default_key_path(out) -> Path:
    """``FILE.csv`` -> ``FILE.key.json`` next to it."""
    p = Path(os.fspath(out))
    return p.with_name(p.stem + ".key.json")


def mystery_outputs(out, key_out, force: bool) -> tuple[Path, Path, bool]:
    """``(out, key path, named_key)`` of a mystery file and its answer key, both checked before anything is
    made: the key defaults to ``FILE.key.json`` beside ``out`` (a default name is labkit's, never written
    through a link: ``named_key`` False), never over ``out``; an existing file is refused unless ``force``.
    The key's own folder is made when ``out``'s exists (the keys' folder, away from the handout)."""
    from labkit.safefiles import check_output

    out = Path(os.fspath(out))
    key_path = default_key_path(out) if key_out is None else Path(os.fspath(key_out))
    named_key = key_out is not None
    if key_path.resolve() == out.resolve():
        raise ParameterError("the answer key cannot be written over the measurement; pass a different --key-out.")
    check_output(out, force=force, what="mystery file")
    if not key_path.parent.exists() and out.parent.is_dir():
        key_path.parent.mkdir(parents=True)
    check_output(key_path, force=force, what="answer key", named=named_key)
    return out, key_path, named_key


def write_mystery(out, effect: str = "random", seed: int = 0, *, key_out=None, command: str | None = None,
                  force: bool = False, **kwargs) -> tuple[Path, Path]:
    """Generate a mystery run and write the CSV (``out``) and its answer key (JSON).

    The key goes to ``key_out`` (default ``FILE.key.json`` beside the CSV) and
    records the CSV's SHA-256 so graders can tell the file was not changed.
    An existing CSV or key is refused unless ``force`` (a handed-out file must keep
    matching its key); both are written to temporary files and renamed into place
    (the key first, then the CSV), so an interrupted run leaves the old pair or the new one.
    """
    from labkit.measurement.files import write_measurement
    from labkit.safefiles import atomic_path, atomic_write

    out, key_path, named_key = mystery_outputs(out, key_out, force)
    df, key = make_mystery(effect, seed, **kwargs)
    with atomic_path(out, force=force, what="mystery file") as tmp_csv:
        write_measurement(df, tmp_csv, comment="labkit measurement: simulated EMG30 run (labkit mystery)",
                          float_format="%.6g")
        key["file"] = out.name
        key["sha256"] = sha256_of(tmp_csv)
        if command:
            key["command"] = command
        with atomic_write(key_path, force=force, what="answer key", named=named_key) as fh:
            fh.write(json.dumps(key, indent=2) + "\n")
    return out, key_path
