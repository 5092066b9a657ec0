"""Benchmark: peak memory of ``labkit tune`` and ``labkit diagnose`` on long 1 kHz recordings (issue 20, item 6).

A 1 kHz recording is ordinary, and a class hub gives a student a few hundred MB, so memory must not
grow with the file beyond the file itself. This writes step tests sampled at 1 ms (the paper's 2 -> 10 V
step at 1 s on a first-order response, tau = 0.15 s, seeded speed noise) of 30 s, 60 s, 10^5 and 10^6 rows, runs each command as its own
process and reads its peak resident set (``ru_maxrss`` from ``os.wait4``: this process, not its
siblings). Target: every run under 300 MB.

The same files are run by the interpreter given with ``--before PYTHON`` (e.g. the venv of a checkout
of ``main``) in the same run, so the table compares like with like and prints the ratio.

The peak includes what any process importing numba (the compiled kernel ``diagnose`` needs) holds:
measured here, a diagnose of a 3,000-sample file peaks at about 290 MB in ``.venv`` (pyenv's Python
3.11.7) and 250 MB in the class hub's venv (Debian's 3.11.2), about 100 MB of it libllvmlite's shared
pages; ``tune`` does not load numba.

Run: ``.venv/bin/python benchmarks/bench_memory.py [--before-source /work/main | --before PY] [--after PY] [--quick]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: Peak resident set a command may reach on these files [MB] (issue 20: a hub student has a few hundred MB).
TARGET_MB = 300.0


def write_step(path: Path, n: int, ts: float = 1e-3) -> None:
    """A 2 -> 10 V step at 1 s, ``n`` samples every ``ts`` s: a first-order response (K = 0.85 (rad/s)/V,
    tau = 0.15 s, the lab load's order of magnitude) with seeded white speed noise of 0.03 rad/s (a
    speed timed from encoder edges, as ``labkit mystery`` writes)."""
    rng = np.random.default_rng(20)
    t = np.arange(n) * ts
    t_step = 1.0
    K, tau = 0.85, 0.15
    u = np.where(t < t_step, 2.0, 10.0)
    w = K * 2.0 + K * 8.0 * (-np.expm1(-np.maximum(t - t_step, 0.0) / tau)) + rng.normal(0.0, 0.03, n)
    with open(path, "w", encoding="utf-8") as f:
        f.write(f"# sample_time: {ts}\nt,u,omega\n")
        for k in range(0, n, 100_000):
            sl = slice(k, k + 100_000)
            np.savetxt(f, np.column_stack([t[sl], u[sl], w[sl]]), fmt=["%.3f", "%g", "%.5f"], delimiter=",")


#: Address space each command may take [GB]: the old tune would take ~65 GB on 10^6 rows and stall the machine.
CAP_GB = 8


def _cap() -> None:  # pragma: no cover - runs in the child
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (CAP_GB << 30, CAP_GB << 30))


def peak_mb(python: str, argv: list[str], cwd: Path, timeout: float = 900.0,
            source: str | None = None) -> tuple[float, float, int, str]:
    """(peak RSS [MB], seconds, exit code, last stderr line) of ``python -m labkit.cli ARGV``, in at most
    :data:`CAP_GB` of address space (past it the command says "out of memory" and exits 2)."""
    t0 = time.monotonic()
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    if source:   # another checkout's labkit on this interpreter (ahead of the installed one)
        env["PYTHONPATH"] = source
    p = subprocess.Popen([python, "-m", "labkit.cli", *argv], cwd=cwd, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True, env=env, preexec_fn=_cap)
    deadline = t0 + timeout
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            break
        if time.monotonic() > deadline:
            p.kill()
            pid, status, usage = os.wait4(p.pid, 0)
            break
        time.sleep(0.05)
    err = p.stderr.read().strip().splitlines()
    code = os.waitstatus_to_exitcode(status)
    return usage.ru_maxrss / 1024.0, time.monotonic() - t0, code, (err[-1] if err else "")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", default=None, help="interpreter of the version to compare with (same files)")
    ap.add_argument("--before-source", default=None, metavar="DIR",
                    help="a checkout (e.g. /work/main) whose labkit runs on the --after interpreter as 'before': "
                         "the same interpreter and libraries for both (the resident pages of a shared library, "
                         "libllvmlite's 100 MB, depend on what the page cache holds, so two venvs can differ by "
                         "40 MB running the same code)")
    ap.add_argument("--after", default=sys.executable,
                    help="interpreter of the version measured (default this one; e.g. the class hub's venv, "
                         "deploy/hub/venv/bin/python, the students' environment)")
    ap.add_argument("--quick", action="store_true", help="30 s and 10^5 rows only")
    args = ap.parse_args()
    sizes = [("30 s at 1 kHz", 30_000), ("60 s at 1 kHz", 60_000), ("10^5 rows", 100_000),
             ("10^6 rows", 1_000_000)]
    if args.quick:
        sizes = sizes[:1] + sizes[2:3]
    commands = [("tune", lambda f: ["tune", f]), ("diagnose", lambda f: ["diagnose", f, "--max-effects", "1"])]
    pythons = [("after", args.after, None)]
    if args.before_source:
        pythons.append(("before", args.after, args.before_source))
    elif args.before:
        pythons.append(("before", args.before, None))
    ok = True
    print(f"{'file':<15}{'command':<10}" + "".join(f"{label + ' MB':>11}{label + ' s':>9}" for label, *_ in pythons)
          + ("   ratio" if len(pythons) > 1 else "") + "  note")
    with tempfile.TemporaryDirectory() as tmp:
        for label, n in sizes:
            path = Path(tmp) / f"step-{n}.csv"
            write_step(path, n)
            for cmd, argv in commands:
                cells, mbs, notes = "", [], []
                for who, py, source in pythons:
                    mb, sec, code, last = peak_mb(py, argv(str(path)), Path(tmp), source=source)
                    mbs.append(mb)
                    cells += f"{mb:11.0f}{sec:9.1f}"
                    if code != 0:
                        notes.append(f"{who}: exit {code}: {last[:90]}")
                    if who == "after" and (mb > TARGET_MB or code != 0):
                        ok = False
                ratio = f"{mbs[1] / mbs[0]:8.1f}" if len(mbs) > 1 else ""
                print(f"{label:<15}{cmd:<10}{cells}{ratio}  {'; '.join(notes)}", flush=True)
            path.unlink()
    print(f"target: every 'after' run under {TARGET_MB:g} MB peak RSS and exit 0: {'met' if ok else 'MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
