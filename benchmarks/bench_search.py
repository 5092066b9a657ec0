"""Benchmark of the effect-set search of ``labkit diagnose`` on a corpus with known truth.

Run: ``.venv/bin/python benchmarks/bench_search.py [CORPUS_DIR] [--greedy] [--only PATTERN] [--out rows.json]
[--timing]``

Without a corpus (or with ``--timing``) it times one round of candidates, the beam search and the
greedy rounds on generated 3,000-sample runs (budget on 2 cores: 10 s and 30 s).

``CORPUS_DIR`` holds measurement CSVs and a ``truth.json`` mapping each file name to an entry
with ``effects`` (the true set, ``[]`` for none), ``layout``, ``sample_time`` and ``motor``
(the independent reference corpus of issue 9). Every file goes through the command line,
``labkit diagnose FILE --json``; the diagnosed set is ``{c["effect"] for c in chain}``.
Prints right/wrong per true effect set, per layout and per sample time, the false-positive rate on
no-effect files, the files refused (exit 2, with the one-line message) and the time per file.

With ``--greedy`` the same files are also diagnosed by the alternative, one-at-a-time greedy
search (:func:`labkit.discovery.search.diagnose_all`), in the same run, and both rates and
times are printed side by side.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import time
from collections import defaultdict
from pathlib import Path


def run_cli(path: Path) -> tuple[int, dict | None, str, float, float]:
    from labkit.cli import main

    out, err = io.StringIO(), io.StringIO()
    w0, c0 = time.perf_counter(), time.process_time()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(["diagnose", str(path), "--json"])
        except Exception as exc:          # a traceback is a bug to report, not to hide
            rc, err = 99, io.StringIO(f"TRACEBACK {type(exc).__name__}: {exc}")
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    j = json.loads(out.getvalue()) if rc == 0 else None
    return rc, j, err.getvalue().strip().splitlines()[-1:] and err.getvalue().strip().splitlines()[-1], wall, cpu


def run_greedy(path: Path) -> tuple[set, float]:
    from labkit.discovery.search import diagnose_all

    w0 = time.perf_counter()
    try:
        rounds = diagnose_all(path, max_effects=4)
    except Exception:
        return {"<error>"}, time.perf_counter() - w0
    return {r.verdict for r in rounds} - {"none"}, time.perf_counter() - w0


def timing(seeds=(1, 2, 3)) -> None:
    """Wall and CPU time of one round and of the whole search on 3,000-sample runs (budget: 10 s, 30 s)."""
    from labkit.discovery.search import diagnose, diagnose_all
    from labkit.measurement.data import Data
    from labkit.discovery.mystery import make_mystery

    df, _ = make_mystery("delay", 0, n_samples=600)
    diagnose(Data.from_frame(df), max_effects=1)            # warm-up (numba compile cache)
    print(f"{'run (3000 samples)':34s} {'one round':>16s} {'beam search':>22s} {'greedy rounds':>22s}")
    for effect in ("none", "delay", "asymmetric_friction,delay"):
        for seed in seeds:
            data = Data.from_frame(make_mystery(effect, seed, n_samples=3000)[0])
            cols = []
            for f in (lambda d=data: diagnose(d, max_effects=1), lambda d=data: diagnose(d),
                      lambda d=data: diagnose_all(d)):
                w, c = time.perf_counter(), time.process_time()
                r = f()
                found = [x.effect for x in r.chain] if hasattr(r, "chain") else [x.verdict for x in r][:-1]
                cols.append(f"{time.perf_counter() - w:5.1f} s ({time.process_time() - c:5.1f} cpu) "
                            f"{'+'.join(found) or 'none'}")
            print(f"{effect + ' seed ' + str(seed):34s} " + " | ".join(cols), flush=True)


def table(title: str, groups: dict) -> None:
    print(f"\n{title}")
    for key in sorted(groups):
        rows = groups[key]
        ok = sum(r["right"] for r in rows)
        line = f"  {key:40s} {ok:3d}/{len(rows):<3d} right"
        if any("greedy_right" in r for r in rows):
            line += f"   greedy {sum(r['greedy_right'] for r in rows):3d}/{len(rows):<3d}"
        print(line)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", default=None)
    ap.add_argument("--timing", action="store_true", help="time one round and the search on 3,000 samples")
    ap.add_argument("--greedy", action="store_true", help="also run the greedy one-at-a-time search")
    ap.add_argument("--only", default="", help="only files whose name contains this")
    ap.add_argument("--out", default=None, help="write the per-file rows as JSON here")
    ap.add_argument("--shard", default="0/1", metavar="I/N", help="only every N-th file, starting at I")
    args = ap.parse_args(argv)
    if args.timing or args.corpus is None:
        timing()
        if args.corpus is None:
            return 0
    root = Path(args.corpus)
    truth = json.loads((root / "truth.json").read_text())
    rows = []
    i, n = (int(x) for x in args.shard.split("/"))
    for j, name in enumerate(sorted(truth)):
        if args.only not in name or not (root / name).is_file() or j % n != i:
            continue
        entry = truth[name]
        rc, j, msg, wall, cpu = run_cli(root / name)
        found = {c["effect"] for c in j["chain"]} if j else {"<refused>"}
        true = set(entry["effects"])
        row = {"file": name, "true": sorted(true), "found": sorted(found), "right": found == true, "rc": rc,
               "message": msg if rc else "", "wall_s": wall, "cpu_s": cpu, "layout": entry.get("layout"),
               "sample_time": entry.get("sample_time"), "samples": entry.get("samples"),
               "verdict": j["verdict"] if j else None, "equivalents": j["equivalents"] if j else None,
               "chain": j["chain"] if j else None, "candidates": j["candidates"][:3] if j else None}
        if args.greedy:
            g, gw = run_greedy(root / name)
            row.update(greedy=sorted(g), greedy_right=g == true, greedy_wall_s=gw)
        rows.append(row)
        print(f"{'ok ' if row['right'] else 'BAD'} {name:58s} found {sorted(found)!s:42s} "
              f"{wall:6.1f} s wall {cpu:6.1f} s cpu" + (f"  [{msg}]" if rc else ""), flush=True)
    if not rows:
        print("no files")
        return 1
    by_effect, by_layout, by_ts = defaultdict(list), defaultdict(list), defaultdict(list)
    for r in rows:
        by_effect["+".join(r["true"]) or "none"].append(r)
        by_layout[str(r["layout"])].append(r)
        by_ts[f"{1e3 * float(r['sample_time'] or 0):g} ms"].append(r)
    table("per true effect set", by_effect)
    table("per layout", by_layout)
    table("per sample time", by_ts)
    none = by_effect.get("none", [])
    fp = sum(1 for r in none if r["found"] and r["rc"] == 0)
    right = sum(r["right"] for r in rows)
    print(f"\nright set: {right}/{len(rows)} = {100 * right / len(rows):.0f} %; false positives on no-effect "
          f"files: {fp}/{len(none)}; refused: {sum(r['rc'] != 0 for r in rows)}")
    walls = sorted(r["wall_s"] for r in rows)
    cpus = sorted(r["cpu_s"] for r in rows)
    print(f"time per file: median {walls[len(walls) // 2]:.1f} s wall ({cpus[len(cpus) // 2]:.1f} s cpu), "
          f"max {walls[-1]:.1f} s wall ({cpus[-1]:.1f} s cpu)")
    if args.greedy:
        g = sum(r["greedy_right"] for r in rows)
        print(f"greedy one-at-a-time search: {g}/{len(rows)} right; beam/greedy time ratio "
              f"{sum(r['wall_s'] for r in rows) / max(1e-9, sum(r['greedy_wall_s'] for r in rows)):.2f}")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
