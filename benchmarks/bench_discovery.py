"""Score ``labkit diagnose`` on the independent reference corpus (issue 9, part 7).

Run::

    .venv/bin/python benchmarks/bench_discovery.py [CORPUS_DIR] [--cli] [--jobs N] [--limit N]
                                                   [--only SUBSTRING] [--json-out FILE]

``CORPUS_DIR`` holds the CSV files and ``truth.json`` written by
``python -m tests.refsim.corpus`` (default: the small corpus is generated into a temporary folder).
Each file is diagnosed in-process (``diagnose(load_measurement(file)).to_json()``) or, with
``--cli``, by ``labkit diagnose FILE --json`` in a subprocess. The diagnosed effect set is the
set of ``chain`` effects when the JSON has a ``chain`` (the new engine), else ``{verdict}``
minus ``none`` (the current engine); it is right only when it equals the true set.

Printed: right/wrong per true effect class, per layout, per sample time, per motor; false
positives on the no-effect files; errors (files the engine refused, with the first line of the
message); time per file. The same run scores the trivial alternative "always answer none",
so the engine's accuracy is reported as a ratio to that chance level; with ``--mystery K`` it
also scores K files per effect made by labkit's own ``make_mystery`` (labkit's kernel and
effects), and reports the accuracy on independent data as a ratio to that on labkit's own data.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from refsim.score import effect_set, fitted_mass  # noqa: E402


def diagnose_in_process(path: str) -> dict:
    """``labkit.discovery.search.diagnose`` on ``load_measurement(path)``, as JSON."""
    from labkit.discovery.search import diagnose
    from labkit.measurement.files import load_measurement

    return diagnose(load_measurement(path)).to_json()


def diagnose_cli(path: str) -> dict:
    """``labkit diagnose FILE --json`` in a subprocess; a refusal raises RuntimeError(stderr)."""
    p = subprocess.run([sys.executable, "-m", "labkit.cli", "diagnose", path, "--json"],
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError((p.stderr.strip().splitlines() or ["exit %d" % p.returncode])[-1])
    return json.loads(p.stdout)


def score_one(args) -> dict:
    """Diagnose one file and compare with its truth entry."""
    path, entry, use_cli = args
    t0 = time.perf_counter()
    try:
        js = diagnose_cli(path) if use_cli else diagnose_in_process(path)
        got, err = effect_set(js), None
    except Exception as exc:  # noqa: BLE001 - a refusal or crash is scored as wrong and reported
        js, got, err = {}, None, f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
    seconds = time.perf_counter() - t0
    truth = set(entry["effects"])
    row = {"file": Path(path).name, "truth": sorted(truth), "got": None if got is None else sorted(got),
           "right": got == truth, "error": err, "seconds": seconds}
    if entry.get("axis") == "linear" and js:
        m = fitted_mass(js)
        row["mass"] = m
        row["mass_error"] = None if m is None else abs(m / entry["mass"] - 1)
    return row


def score_mystery(k: int) -> list:
    """Diagnose ``make_mystery(effect, seed)`` for every catalogue effect and none, ``k`` seeds each."""
    from labkit.discovery.search import diagnose
    from labkit.measurement.data import Data
    from labkit.discovery.mystery import make_mystery
    from refsim.effects import EFFECTS

    rows = []
    for eff in ("none",) + EFFECTS:
        for seed in range(900, 900 + k):
            df, _key = make_mystery(eff, seed)
            got = effect_set(diagnose(Data.from_frame(df)).to_json())
            truth = set() if eff == "none" else {eff}
            rows.append({"file": f"{eff}-{seed}", "got": sorted(got), "right": got == truth})
            print(f"  mystery {eff}-{seed}: {'ok ' if got == truth else 'BAD'}", file=sys.stderr)
    return rows


def _label(truth: list) -> str:
    return "+".join(truth) if truth else "none"


def table(rows: list, truth: dict, key) -> list[str]:
    """Lines 'group  right/total  %' grouped by ``key(entry, row)``."""
    acc = defaultdict(lambda: [0, 0])
    for r in rows:
        k = key(truth[r["file"]], r)
        acc[k][1] += 1
        acc[k][0] += bool(r["right"])
    out = []
    for k in sorted(acc, key=str):
        right, n = acc[k]
        out.append(f"  {str(k):42s} {right:3d}/{n:<3d} {100 * right / n:5.0f} %")
    return out


def report(rows: list, truth: dict) -> str:
    lines = []
    n = len(rows)
    right = sum(r["right"] for r in rows)
    none_rows = [r for r in rows if not truth[r["file"]]["effects"]]
    chance = len(none_rows)
    lines.append(f"files: {n}; right effect set: {right}/{n} = {100 * right / max(n, 1):.0f} %")
    if chance:
        lines.append(f"alternative 'always none' in the same run: {chance}/{n} = {100 * chance / n:.0f} %"
                     f"; engine / always-none = {right / chance:.2f}")
    fp = [r for r in none_rows if r["got"]]
    lines.append(f"false positives on no-effect files: {len(fp)}/{len(none_rows)}"
                 + "".join(f"\n    {r['file']}: {r['got']}" for r in fp))
    errs = [r for r in rows if r["error"]]
    lines.append(f"refused / failed: {len(errs)}/{n}")
    for r in errs:
        lines.append(f"    {r['file']}: {r['error']}")
    for title, key in (("per true effect set", lambda e, r: _label(e["effects"])),
                       ("per layout", lambda e, r: e["layout"]),
                       ("per sample time [ms]", lambda e, r: int(round(e["sample_time"] * 1000))),
                       ("per motor", lambda e, r: e["motor"]),
                       ("per counts_per_rev declared", lambda e, r: e.get("counts_per_rev_declared", True))):
        lines.append(f"{title}:")
        lines += table(rows, truth, key)
    lin = [r for r in rows if "mass" in r]
    for r in lin:
        e = truth[r["file"]]
        me = r["mass_error"]
        lines.append(f"linear axis {r['file']}: got {r['got']}, true {e['effects']}; mass "
                     + ("not reported" if me is None else f"{r['mass']:.3g} kg vs {e['mass']:.3g} kg ({100 * me:.1f} %)"))
    lines.append("wrong files:")
    for r in rows:
        if not r["right"]:
            lines.append(f"    {r['file']}: true {_label(r['truth'])}, got "
                         + ("ERROR" if r["got"] is None else _label(r["got"])))
    ts = sorted(r["seconds"] for r in rows)
    if ts:
        lines.append(f"time per file: mean {sum(ts) / len(ts):.1f} s, median {ts[len(ts) // 2]:.1f} s, "
                     f"max {ts[-1]:.1f} s, total {sum(ts):.0f} s")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", help="folder with the CSV files and truth.json "
                                              "(default: generate the small corpus into a temp folder)")
    ap.add_argument("--cli", action="store_true", help="run `labkit diagnose FILE --json` in a subprocess")
    ap.add_argument("--jobs", type=int, default=1, help="files diagnosed in parallel (the machine is shared)")
    ap.add_argument("--limit", type=int, default=None, help="only the first N files")
    ap.add_argument("--only", default=None, help="only files whose name contains this")
    ap.add_argument("--json-out", default=None, help="write the per-file rows as JSON here")
    ap.add_argument("--mystery", type=int, default=0, metavar="K",
                    help="also score K labkit-made mystery files per effect (and none), for the ratio")
    a = ap.parse_args(argv)
    if a.corpus is None:
        from refsim.corpus import build, small_specs
        folder = tempfile.mkdtemp(prefix="labkit-corpus-")
        t0 = time.perf_counter()
        build(folder, small_specs(), jobs=a.jobs)
        print(f"generated the small corpus in {folder} ({time.perf_counter() - t0:.0f} s)")
    else:
        folder = a.corpus
    truth = json.loads((Path(folder) / "truth.json").read_text())
    names = sorted(truth)
    if a.only:
        names = [f for f in names if a.only in f]
    if a.limit:
        names = names[: a.limit]
    jobs = [(os.path.join(folder, f), truth[f], a.cli) for f in names]
    rows = []
    if a.jobs > 1:
        from multiprocessing import Pool
        with Pool(a.jobs) as pool:
            for r in pool.imap(score_one, jobs):
                rows.append(r)
                print(f"  {r['file']}: {'ok ' if r['right'] else 'BAD'} {r['seconds']:.1f} s", file=sys.stderr)
    else:
        for j in jobs:
            r = score_one(j)
            rows.append(r)
            print(f"  {r['file']}: {'ok ' if r['right'] else 'BAD'} {r['seconds']:.1f} s", file=sys.stderr)
    print(report(rows, truth))
    if a.mystery:
        own = score_mystery(a.mystery)
        ok = sum(r["right"] for r in own)
        right = sum(r["right"] for r in rows)
        print(f"labkit's own mystery files (make_mystery, {a.mystery} seed(s) per class): {ok}/{len(own)} right"
              f" = {100 * ok / len(own):.0f} %; independent / own = "
              f"{(right / len(rows)) / max(ok / len(own), 1e-9):.2f}")
        for r in own:
            if not r["right"]:
                print(f"    mystery {r['file']}: got {_label(r['got'] or [])}")
    if a.json_out:
        Path(a.json_out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
