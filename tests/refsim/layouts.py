"""The file layouts (four main ones, two more with the current), written as measurement CSV files with ``# key: value`` metadata.

The writer is this module's own (the format is the contract of
``labkit/measurement/files.py``: leading ``# key: value`` lines, then a header row and
comma-separated samples); no labkit code is used to write the corpus.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .sensors import current_adc, encoder_counts, firmware_speed

#: layout name -> columns of the file
LAYOUTS = {
    "speed": ("t", "u", "omega"),
    "angle": ("t", "u", "theta"),
    "counts": ("t", "u", "counts"),
    "speed_current": ("t", "u", "omega", "i"),
    # with the current logged (the gear_efficiency files: the current shows Ke, the motion Kt)
    "angle_current": ("t", "u", "theta", "i"),
    "counts_current": ("t", "u", "counts", "i"),
}
#: The four layouts every class of the corpus is written in.
MAIN_LAYOUTS = ("speed", "angle", "counts", "speed_current")

_FORMATS = {"t": "{:.6f}", "u": "{:.6g}", "torque": "{:.6g}", "omega": "{:.10g}", "theta": "{:.10g}",
            "counts": "{:d}", "i": "{:.6g}"}


def measure(traj, motor, edge_step: int, ts: float, layout: str, rng: np.random.Generator) -> dict:
    """Sensor columns of ``layout`` for the true trajectory ``traj``.

    The encoder counts edges of the true angle (``floor(theta cpr / 2 pi)``, random mounting
    offset); ``omega`` is the firmware's counts-per-sample speed; ``theta`` is the encoder's angle
    ``2 pi counts / cpr``; ``i`` is the current ADC (noise and resolution of the motor's sense path).
    """
    if layout not in LAYOUTS:
        raise ValueError(f"unknown layout {layout!r}; use one of {list(LAYOUTS)!r}")
    offset = float(rng.uniform(0, 2 * math.pi / motor.cpr))
    counts = encoder_counts(traj.theta, motor.cpr, offset, edge_step)
    cols = {}
    for name in LAYOUTS[layout]:
        if name == "omega":
            cols[name] = firmware_speed(counts, motor.cpr, ts)
        elif name == "theta":
            cols[name] = counts * (2 * math.pi / motor.cpr)
        elif name == "counts":
            cols[name] = counts
        elif name == "i":
            cols[name] = current_adc(traj.i, motor.i_noise, motor.adc_lsb, rng)
    return cols


def write_csv(path, columns: dict, meta: dict, comment: str = "") -> Path:
    """Write ``# key: value`` lines, a header and the columns (dict name -> array) to ``path``."""
    p = Path(path)
    names = list(columns)
    arrays = [np.asarray(columns[n]) for n in names]
    n = arrays[0].size
    fmts = [_FORMATS.get(c, "{:.8g}") for c in names]
    with p.open("w", encoding="utf-8", newline="") as fh:
        if comment:
            for line in comment.splitlines():
                fh.write(f"# {line.replace(':', ' -').replace('=', ' is ')}\n")
        for key, value in meta.items():
            fh.write(f"# {key}: {value}\n")
        fh.write(",".join(names) + "\n")
        lists = [a.tolist() for a in arrays]
        for k in range(n):
            fh.write(",".join(f.format(int(col[k]) if f == "{:d}" else col[k]) for f, col in zip(fmts, lists)))
            fh.write("\n")
    return p
