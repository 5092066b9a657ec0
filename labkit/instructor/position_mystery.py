"""Mystery position-control runs for lesson 09: each student's own backlash, limit-cycling.

:func:`make_position_mystery` draws a motor and load as :func:`labkit.discovery.mystery.draw_motor`
does, a gearbox dead angle (``backlash``: 1.5-4 degrees at the output shaft, a load share of the
inertia of 0.6-0.95; :class:`labkit.motor.effects.gearbox.Backlash`) and runs the lesson's loop
on it: a 90 degree step of a fast PID on the angle (IMC for the integrating plant with
``tau_cl`` 40-70 ms, from the drawn motor's own first-order gain and time constant, SIMC
integral), the encoder on the load, 50 ms samples, 40 s. Draws whose loop does not cycle are
drawn again, so every student gets a cycle to measure. The answer key holds the backlash, the
gains, the motor and the cycle as :func:`labkit.control.position.limit_cycle` measures it over the
last 25 s.

The CSV has the columns of a kit recording (``t, u, omega, counts, setpoint``; the setpoint in
counts), as ``labkit move`` writes them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from labkit import __version__
from labkit.errors import ParameterError
from labkit.discovery.mystery import KEY_SCHEMA, draw_motor, sha256_of
from labkit.motor.effects import create
from labkit.motor.model import MotorModel

#: Dead angles drawn [deg at the output shaft]: the gearbox's typical range (Backlash.TYPICAL_GAP_DEG
#: is 1-4 degrees); below 1.5 degrees the cycle is one count, the encoder's own flicker.
GAP_DEG = (1.5, 4.0)
LOAD_SHARE = (0.6, 0.95)
TAU_CL = (0.04, 0.07)      # [s]: fast enough for integral action to cycle across the gap
DURATION = 40.0            # [s]
SAMPLE_TIME = 0.05         # [s], the paper's


def make_position_mystery(seed: int = 0) -> tuple[pd.DataFrame, dict]:
    """A limit-cycling position run with a hidden backlash, and its answer key (module docstring)."""
    from labkit.control.position import imc_position_tuning, limit_cycle, simulate_position

    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ParameterError(f"seed must be a whole number >= 0, got {seed!r}.")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 19090]))
    draws = 0
    while True:
        draws += 1
        if draws > 50:  # pragma: no cover - every seed tried cycles within a few draws
            raise ParameterError(f"seed {seed!r}: no limit-cycling draw in 50 tries; use another seed.")
        motor = draw_motor(rng)
        gap_deg = float(rng.uniform(*GAP_DEG))
        share = float(rng.uniform(*LOAD_SHARE))
        tau_cl = float(rng.uniform(*TAU_CL))
        model = MotorModel(motor).with_effects(create("backlash", gap=math.radians(gap_deg), load_share=share))
        tuning = imc_position_tuning(motor.static_gain, motor.tau_mechanical, tau_cl=tau_cl, sample_time=SAMPLE_TIME)
        run = simulate_position(model, tuning.controller(), math.pi / 2, DURATION, sample_time=SAMPLE_TIME,
                                sensor="load")
        cycle = limit_cycle(run.t, run.counts, t_from=DURATION - 25.0, counts_per_rev=motor.counts_per_rev)
        if cycle.cycling:
            break
    cpr = motor.counts_per_rev
    counts = run.counts
    omega = np.zeros(counts.size)
    omega[1:] = np.diff(counts) * (2 * math.pi / cpr) / SAMPLE_TIME
    df = pd.DataFrame({"t": np.round(run.t, 6), "u": np.round(run.u, 4), "omega": np.round(omega, 5),
                       "counts": counts, "setpoint": np.round(run.setpoint_counts).astype(np.int64)})
    df.attrs.update({"sample_time": SAMPLE_TIME, "counts_per_rev": int(cpr), "v_supply": float(motor.v_supply),
                     "source": "labkit mystery --experiment position (simulated; the backlash is in the key)",
                     "experiment": "position step to 90 counts", "controller": run.controller,
                     "encoder": "load side", "setpoint_unit": "counts"})
    key = {
        "schema": KEY_SCHEMA,
        "labkit_version": __version__,
        "seed": int(seed),
        "experiment": "position",
        "effect": "backlash",
        "effects": ["backlash"],
        "params": {"gap": math.radians(gap_deg), "load_share": share},
        "params_by_effect": {"backlash": {"gap": math.radians(gap_deg), "load_share": share}},
        "gap_deg": gap_deg,
        "controller": {"structure": "pid", "Kp": tuning.Kp, "Ti": tuning.Ti, "Td": tuning.Td, "tau_cl": tau_cl},
        "motor": {k: float(v) for k, v in motor.as_dict().items()},
        "cycle": cycle.as_dict(),
        "draws": draws,
        "sample_time": SAMPLE_TIME,
        "n_samples": int(counts.size),
    }
    return df, key


def write_position_mystery(out, seed: int = 0, *, key_out=None, command: str | None = None,
                           force: bool = False) -> tuple[Path, Path]:
    """Write a position mystery run (``out``) and its answer key, as
    :func:`labkit.discovery.mystery.write_mystery` writes a speed run: an existing file is refused
    unless ``force``; both go to temporary files renamed into place, the key first."""
    from labkit.discovery.mystery import mystery_outputs
    from labkit.measurement.files import write_measurement
    from labkit.safefiles import atomic_path

    out, key_path, named_key = mystery_outputs(out, key_out, force)
    df, key = make_position_mystery(seed)
    with atomic_path(out, force=force, what="mystery file") as tmp_csv:
        write_measurement(df, tmp_csv, comment="labkit measurement: simulated position run (labkit mystery)",
                          float_format="%.6g")
        key["file"] = out.name
        key["sha256"] = sha256_of(tmp_csv)
        if command:
            key["command"] = command
        with atomic_path(key_path, force=force, what="answer key", named=named_key) as tmp_key:
            tmp_key.write_text(json.dumps(key, indent=2) + "\n", encoding="utf-8")
    return out, key_path
