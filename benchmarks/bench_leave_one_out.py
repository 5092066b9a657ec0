"""Leave-one-out on the independent reference corpus, and what ``unexplained`` costs (issue 17).

Run::

    .venv/bin/python benchmarks/bench_leave_one_out.py CORPUS_DIR [--results DIR] [--jobs N] [--only SUBSTRING]
                                                        [--skip-1ms] [--no-full]

``CORPUS_DIR`` holds the CSV files and ``truth.json`` written by ``python -m tests.refsim.corpus``.
For every rotary or linear file:

* the **full** diagnosis (every candidate), as ``labkit diagnose FILE --json``;
* for every true effect ``E`` of the file, the **leave-one-out** diagnosis: the candidates without ``E``
  and its equivalence class (:data:`CLASS`: a load below the friction is an asymmetric friction).

Each diagnosis is saved as JSON in ``--results`` (default ``CORPUS_DIR/leave-one-out``) and reused when
the script runs again (so it can be stopped and resumed), with the final fit's prediction and the data
(``.npz``, voltage-input runs) so that a changed residual rule can be judged again without refitting.
Printed:

* per effect ``E`` (its single-effect files, then the two-effect files apart): ``unexplained`` set,
  verdict ``unexplained``, verdict in ``E``'s class, verdict in the class of the effects the full run
  reported as equivalent to ``E`` on that file, **wrong with unexplained null** (a verdict outside the
  class and nothing said to be left), ``none`` with null;
* the no-effect files: ``unexplained`` null (no false alarm);
* the right effect set (the full run's chain equals the truth) and, among the right ones, how often
  ``unexplained`` is still set;
* the cost: the time :func:`labkit.discovery.unexplained.check_residual` takes inside each diagnosis,
  as a share of the diagnosis (the same process, the same run).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from multiprocessing import Pool
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from refsim.score import effect_set  # noqa: E402

#: an effect's equivalence class: the effects that are the same model (labkit.discovery.names)
CLASS = {"asymmetric_friction": {"asymmetric_friction", "load_torque"},
         "load_torque": {"asymmetric_friction", "load_torque"}}


def effect_class(effect: str) -> set:
    return CLASS.get(effect, {effect})


_SPENT: list = []


def _timed_check() -> list:
    """Wrap ``search.check_residual`` once to add up its time; returns the (emptied) list the seconds go to."""
    from labkit.discovery import search

    if not getattr(search.check_residual, "timed", False):
        inner = search.check_residual

        def timed(*a, **kw):
            t0 = time.perf_counter()
            try:
                return inner(*a, **kw)
            finally:
                _SPENT.append(time.perf_counter() - t0)

        timed.timed = True
        search.check_residual = timed
    _SPENT.clear()
    return _SPENT


def run_one(args) -> dict:
    """One diagnosis (``left_out`` None: every candidate), saved as JSON; returns its row."""
    path, left_out, dest = args
    dest = Path(dest)
    if dest.exists():
        return json.loads(dest.read_text())
    from labkit.discovery.fitters import candidate_effects
    from labkit.discovery.search import diagnose
    from labkit.measurement.files import load_measurement

    spent = _timed_check()
    df = load_measurement(path)
    cands = None
    if left_out is not None:
        cands = [c for c in candidate_effects(df) if c not in effect_class(left_out)]
    t0 = time.perf_counter()
    try:
        d = diagnose(df, candidates=cands)
        js, err = d.to_json(), None
        _save_arrays(d, dest.with_suffix(".npz"))
    except Exception as exc:  # noqa: BLE001 - a refusal is a row with its message
        js, err = None, f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"
    row = {"file": Path(path).name, "left_out": left_out, "json": js, "error": err,
           "seconds": time.perf_counter() - t0, "check_seconds": sum(spent)}
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_text(json.dumps(row))
    return row


def _save_arrays(d, path: Path) -> None:
    """The final fit's prediction and the data it was compared with (to judge a changed rule later
    without refitting); voltage-input runs only."""
    import numpy as np

    data = d.data
    if data is None or not hasattr(data, "omega"):
        return
    fit = d.chain[-1].fit if d.chain else d.baseline
    pred = fit.prediction
    arrays = {"t": data.t, "u": data.u, "omega": data.omega, "residuals": fit.residuals,
              "pred_omega": pred["omega"], "pred_theta": pred["theta"], "pred_i": pred["i"]}
    for key in ("theta", "i", "counts"):
        if getattr(data, key) is not None:
            arrays[key] = getattr(data, key)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays, meta=np.array(json.dumps({
        "speed_sensor": data.speed_sensor, "sample_time": data.sample_time, "counts_per_rev": data.counts_per_rev,
        "effective_counts_per_rev": data.effective_counts_per_rev, "theta_source": data.theta_source,
        "noise": float(data.noise_std()), "current_noise": float(data.current_noise_std()),
        "chain": [c.effect for c in d.chain]})))


def rescore(row: dict, npz: Path) -> dict:
    """``row`` with ``unexplained``, ``residual`` and the verdict judged again by the current
    :func:`labkit.discovery.unexplained.check_residual` on the saved final fit (the search is not run)."""
    import numpy as np

    from labkit.discovery import search
    from labkit.discovery.unexplained import UNEXPLAINED, check_residual
    from labkit.measurement.data import Data

    z = np.load(npz)
    meta = json.loads(str(z["meta"]))
    data = Data(t=z["t"], u=z["u"], omega=z["omega"], theta=z["theta"] if "theta" in z else None,
                counts=z["counts"].astype(np.int64) if "counts" in z else None, i=z["i"] if "i" in z else None,
                sample_time=meta["sample_time"], counts_per_rev=meta["counts_per_rev"],
                speed_sensor=meta["speed_sensor"], theta_source=meta["theta_source"],
                effective_counts_per_rev=meta["effective_counts_per_rev"])

    class Fit:
        prediction = {"omega": z["pred_omega"], "theta": z["pred_theta"], "i": z["pred_i"]}
        residuals = z["residuals"]
        effects = tuple(meta["chain"])

    chain = meta["chain"]
    coarse = search._lattice_evidence(data)
    lattice = coarse if (row["left_out"] != search.LATTICE_EFFECT and coarse is not None) else None
    unresolved = coarse if lattice is None and search.LATTICE_EFFECT not in chain else None
    check = check_residual(data, Fit, data.effective_counts_per_rev if lattice else None,
                           coarser=None if unresolved is None else (data.effective_counts_per_rev, unresolved[2]))
    js = dict(row["json"])
    js["unexplained"] = check.to_json() if not check.consistent else None
    js["residual"] = check.summary()
    if not js.get("chain"):
        js["verdict"] = UNEXPLAINED if not check.consistent else "none"
    return {**row, "json": js}


def jobs_for(folder: Path, truth: dict, results: Path, only=None, skip_1ms=False, full=True) -> list:
    out = []
    for name, entry in sorted(truth.items()):
        if only and only not in name or skip_1ms and "__1ms__" in name:
            continue
        if full:
            out.append((str(folder / name), None, str(results / "full" / (name + ".json"))))
        for e in entry["effects"]:
            out.append((str(folder / name), e, str(results / f"loo-{e}" / (name + ".json"))))
    return out


def report(truth: dict, rows: list) -> str:
    full = {r["file"]: r for r in rows if r["left_out"] is None}
    lines = []
    # leave-one-out, per effect
    table = defaultdict(lambda: defaultdict(list))
    for r in rows:
        e = r["left_out"]
        if e is None:
            continue
        group = e if len(truth[r["file"]]["effects"]) == 1 else "(two-effect files)"
        js = r["json"] or {}
        left = js.get("unexplained") is not None
        verdict = js.get("verdict", "error")
        eq = set((full.get(r["file"], {}).get("json") or {}).get("equivalents", {}).get(e, []))
        t = table[group]
        t["files"].append(r["file"])
        if left:
            t["unexplained"].append(r["file"])
        if verdict == "unexplained":
            t["verdict_unexplained"].append(r["file"])
        if verdict in effect_class(e):
            t["right_class"].append(r["file"])
        if verdict in eq:
            t["run_equivalent"].append(r["file"])
        if not left and verdict not in effect_class(e) | {"none"}:
            t["wrong_null"].append(f"{r['file']} ({verdict})")
        if not left and verdict == "none":
            t["none_null"].append(r["file"])
        if r["error"]:
            t["errors"].append(f"{r['file']}: {r['error']}")
    head = (f"{'left out':22s} {'files':>5s} {'unexpl.':>8s} {'%':>6s} {'verdict u.':>10s} {'right cls':>9s} "
            f"{'run equiv':>9s} {'wrong&null':>10s} {'none&null':>9s}")
    lines += ["leave-one-out (candidates without E and its class)", head]
    tot = defaultdict(int)
    for group in sorted(table, key=lambda g: (g.startswith("("), g)):
        t = table[group]
        n = len(t["files"])
        vals = {k: len(t[k]) for k in ("unexplained", "verdict_unexplained", "right_class", "run_equivalent",
                                       "wrong_null", "none_null")}
        if not group.startswith("("):
            tot["files"] += n
            for k, v in vals.items():
                tot[k] += v
        lines.append(f"{group:22s} {n:5d} {vals['unexplained']:8d} {100 * vals['unexplained'] / max(n, 1):5.0f}% "
                     f"{vals['verdict_unexplained']:10d} {vals['right_class']:9d} {vals['run_equivalent']:9d} "
                     f"{vals['wrong_null']:10d} {vals['none_null']:9d}")
    n = max(tot["files"], 1)
    lines.append(f"{'single-effect total':22s} {tot['files']:5d} {tot['unexplained']:8d} "
                 f"{100 * tot['unexplained'] / n:5.0f}% {tot['verdict_unexplained']:10d} {tot['right_class']:9d} "
                 f"{tot['run_equivalent']:9d} {tot['wrong_null']:10d} {tot['none_null']:9d}")
    for group, t in sorted(table.items()):
        for k in ("wrong_null", "none_null", "errors"):
            for f in t[k]:
                lines.append(f"  {group}: {k}: {f}")
    # the full runs
    none_files = [r for r in full.values() if not truth[r["file"]]["effects"]]
    alarms = [r["file"] for r in none_files if (r["json"] or {}).get("unexplained") is not None]
    lines += ["", f"no-effect files: {len(none_files) - len(alarms)} of {len(none_files)} with unexplained null "
                  f"(false alarms: {alarms or 'none'})"]
    right = [r for r in full.values() if r["json"] and effect_set(r["json"]) == set(truth[r["file"]]["effects"])]
    lines.append(f"right effect set: {len(right)} of {len(full)} full runs "
                 f"({100 * len(right) / max(len(full), 1):.0f} %)")
    still = [r["file"] for r in right if truth[r["file"]]["effects"] and r["json"].get("unexplained") is not None]
    lines.append(f"right chains still flagged unexplained: {len(still)} of "
                 f"{sum(1 for r in right if truth[r['file']]['effects'])} ({still or 'none'})")
    wrong = [f"{r['file']}: {sorted(effect_set(r['json'])) if r['json'] else r['error']}"
             for r in full.values() if r not in right]
    for w in wrong:
        lines.append(f"  wrong: {w}")
    secs = [r["seconds"] for r in rows if r["seconds"]]
    check = [r["check_seconds"] for r in rows if r["seconds"]]
    if secs:
        lines.append(f"cost of the residual check: {sum(check):.1f} s of {sum(secs):.1f} s of diagnosis "
                     f"({100 * sum(check) / sum(secs):.2f} %; largest share in one run "
                     f"{100 * max(c / s for c, s in zip(check, secs) if s > 0):.1f} %)")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("corpus", type=Path)
    p.add_argument("--results", type=Path, default=None)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--only", default=None)
    p.add_argument("--skip-1ms", action="store_true")
    p.add_argument("--no-full", action="store_true", help="leave-one-out runs only")
    p.add_argument("--rescore", action="store_true",
                   help="judge the saved final fits again with the current residual rule (no search is run)")
    a = p.parse_args(argv)
    truth = json.loads((a.corpus / "truth.json").read_text())
    results = a.results or a.corpus / "leave-one-out"
    todo = jobs_for(a.corpus, truth, results, a.only, a.skip_1ms, not a.no_full)
    if a.rescore:
        rows = []
        for _, _, dest in todo:
            dest = Path(dest)
            if dest.exists() and dest.with_suffix(".npz").exists():
                rows.append(rescore(json.loads(dest.read_text()), dest.with_suffix(".npz")))
            elif dest.exists():
                rows.append(json.loads(dest.read_text()))
        print(f"judged again: {len(rows)} saved diagnoses")
        print(report(truth, rows))
        return 0
    rows = []
    with Pool(a.jobs) if a.jobs > 1 else _Serial() as pool:
        for k, row in enumerate(pool.imap_unordered(run_one, todo), 1):
            rows.append(row)
            js = row["json"] or {}
            print(f"[{k}/{len(todo)}] {row['file']} {row['left_out'] or 'full'}: {js.get('verdict', row['error'])} "
                  f"unexplained={'set' if js.get('unexplained') else 'null'} ({row['seconds']:.1f} s)", flush=True)
    print(report(truth, rows))
    return 0


class _Serial:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    @staticmethod
    def imap_unordered(fn, items):
        return map(fn, items)


if __name__ == "__main__":
    raise SystemExit(main())
