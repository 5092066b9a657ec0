"""Benchmark: long files and torque-input fits (issue 9, items 2 and 4).

1. Reading a 10^6-row measurement: the one-pass reader (pandas' C parser, the row-by-row
   reader kept only to name a bad cell) against the row-by-row reader alone, on the same
   file in the same run; prints both times and the ratio.
2. A 10^5-sample force-input run (tests/test_idim.py's independent integrator,
   asymmetric friction): the IDIM-LS fits a diagnosis needs (base, 4 single effects,
   3 pairs), against the same fits solving one least-squares problem per delay
   (no shared ``W^T W``). Target: all of it well within 60 s.

Run: ``.venv/bin/python benchmarks/bench_measurement.py``
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from labkit.fitting import torque_input as idim  # noqa: E402
from labkit.measurement import files as measurement


def bench_read(n: int = 1_000_000) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(n) * 1e-3
    df = pd.DataFrame({"t": t, "u": np.round(rng.uniform(-12, 12, n), 3), "omega": rng.normal(0, 5, n)})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.csv"
        df.to_csv(path, index=False, float_format="%.6g")
        t0 = time.perf_counter()
        fast = measurement.load_measurement(path)
        t_fast = time.perf_counter() - t0
        real = measurement._fast_rows
        measurement._fast_rows = lambda body, names: None          # the row-by-row reader only
        try:
            t0 = time.perf_counter()
            slow = measurement.load_measurement(path)
            t_slow = time.perf_counter() - t0
        finally:
            measurement._fast_rows = real
    same = np.array_equal(fast["omega"].to_numpy(), slow["omega"].to_numpy())
    print(f"read {n} rows: one pass {t_fast:.2f} s, row by row {t_slow:.2f} s, ratio {t_slow / t_fast:.1f}x, "
          f"same values: {same}")


def _fits(df) -> float:
    t0 = time.perf_counter()
    idim.fit_torque_model(df)
    for e in ("asymmetric_friction", "load_torque", "stiction", "delay"):
        idim.fit_torque_model(df, (e,))
    for e in ("load_torque", "stiction", "delay"):
        idim.fit_torque_model(df, ("asymmetric_friction", e))
    return time.perf_counter() - t0


def bench_torque(n: int = 100_000) -> float:
    from test_idim import force_run

    df = force_run(dFc=6.0, n=n)
    t_shared = _fits(df)
    real = idim._normal
    idim._normal = lambda W, m: (W[m], W[m].T @ W[m])          # recompute W^T W for every delay
    try:
        t_each = _fits(df)
    finally:
        idim._normal = real
    print(f"torque input, {n} samples, 8 IDIM-LS fits: {t_shared:.1f} s (W^T W shared) vs {t_each:.1f} s "
          f"(per delay), ratio {t_each / t_shared:.1f}x; target 60 s")
    return t_shared


if __name__ == "__main__":
    bench_read()
    sys.exit(0 if bench_torque() < 60.0 else 1)
