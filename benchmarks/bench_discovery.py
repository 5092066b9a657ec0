"""Score ``labkit diagnose`` on the independent reference corpus (issue 9, part 7; issue 17).

Run (build the corpus first, once: ``python -m tests.refsim.corpus CORPUS --jobs 2``, ~10 min)::

    .venv/bin/python benchmarks/bench_discovery.py CORPUS [--jobs 2] [--leave-one-out]
        [--files GLOB,GLOB] [--effects KIND,KIND] [--only SUBSTRING] [--limit N]
        [--cache DIR | --no-cache] [--json-out FILE] [--cli] [--mystery K]

``CORPUS`` holds the CSV files and ``truth.json`` written by ``python -m tests.refsim.corpus``
(default: the small corpus is generated into a temporary folder). Each file goes through
``labkit diagnose FILE --json`` run in-process (``labkit.cli.main``; ``--cli``: in a subprocess);
an exit 2 (a refusal, its one line kept) or a traceback counts as a miss. The JSON is scored by
:mod:`tests.refsim.score` (read its docstring for the rules: right set with declared equivalents,
``unexplained`` and where its ``where`` points, the leave-one-out's *bad* files).

Printed: the targets of issue 17 with their numbers (right effect set; ``unexplained`` null on the
no-effect files; ``unexplained`` set and ``where`` pointing at the truth on the out-of-catalogue
files), tables per kind, per layout, per sample time and per motor, the wrong files, the time per
file. A labkit whose JSON has no ``unexplained`` key yet gets "n/a" there. The same run scores
the trivial alternative "always answer none" as the chance level.

``--leave-one-out``: for each catalogue effect E, E's single-effect files are diagnosed with
``--candidates`` = the catalogue without E and E's equivalents: the share that gets ``unexplained``
(target >= 90 %) and the count with a verdict outside E's class and ``unexplained`` null (target 0).

Resumable: each diagnosis is cached as JSON under ``CORPUS/.score-cache/<labkit revision>/<mode>/``
(the revision is the git tree of labkit/, plus a hash of uncommitted changes under it), keyed by
the CSV's SHA-256 and the arguments; an interrupted run continues where it stopped, and a changed
labkit starts afresh (a commit that leaves labkit/ alone keeps the cache). Progress goes to stderr, one line per file.

The held-out corpus (``python -m tests.refsim.corpus HELDOUT --held-out``; another base seed) is
looked at ONCE: nobody tunes on it. Scoring it writes ``HELD-OUT-SCORED.txt`` into it; a second
look warns that its numbers are no longer held-out evidence.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import fnmatch
import hashlib
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # thin Jacobians: threads only wait (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from refsim import score as S  # noqa: E402

HELD_OUT_MARK = "HELD-OUT-SCORED.txt"


# ----------------------------------------------------------------------------- running labkit

def diagnose_json(path: str, candidates=None, use_subprocess: bool = False) -> tuple[dict | None, str | None]:
    """``labkit diagnose PATH --json [--candidates ...]``: (JSON, None), or (None, the error's one line)."""
    argv = ["diagnose", str(path), "--json"] + (["--candidates", ",".join(candidates)] if candidates else [])
    if use_subprocess:
        p = subprocess.run([sys.executable, "-m", "labkit.cli", *argv], capture_output=True, text=True)
        rc, out, err = p.returncode, p.stdout, p.stderr
    else:
        from labkit.cli import main

        fo, fe = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(fo), contextlib.redirect_stderr(fe):
            try:
                rc = main(argv)
            except Exception as exc:  # noqa: BLE001 - a traceback is a bug to report, not to hide
                rc = 99
                fe.write(f"TRACEBACK {type(exc).__name__}: {exc}")
        out, err = fo.getvalue(), fe.getvalue()
    if rc != 0:
        lines = err.strip().splitlines()
        return None, f"exit {rc}: {(lines[-1] if lines else '')[:200]}"
    try:
        return json.loads(out), None
    except json.JSONDecodeError as exc:
        return None, f"not JSON on stdout ({exc})"


def _git(*args) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True).stdout.strip()


def labkit_revision() -> str:
    """What the diagnoses depend on: the git tree of labkit/ (unchanged by commits elsewhere), with
    ``-dirty-<hash>`` when labkit/ has uncommitted changes (untracked files under it included)."""
    tree = _git("rev-parse", "--short=12", "HEAD:labkit") or "unknown"
    diff = _git("diff", "HEAD", "--", "labkit") + _git("ls-files", "--others", "--exclude-standard", "labkit")
    return "tree-" + tree + (f"-dirty-{hashlib.sha256(diff.encode()).hexdigest()[:8]}" if diff else "")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _key(job: dict) -> dict:
    return {"sha256": job["sha256"], "candidates": job["candidates"]}


def cached_result(job: dict) -> dict | None:
    """The job with its cached diagnosis (same CSV and arguments), or None."""
    cache = Path(job["cache"]) if job.get("cache") else None
    if cache is None or not cache.exists():
        return None
    try:
        got = json.loads(cache.read_text())
        if got.get("key") == _key(job):
            return dict(job, js=got["js"], error=got["error"], seconds=got["seconds"], cached=True)
    except (OSError, ValueError, KeyError):
        pass
    return None


def run_job(job: dict) -> dict:
    """Diagnose one file (or read its cached diagnosis); returns the job with js, error, seconds, cached."""
    hit = cached_result(job)
    if hit is not None:
        return hit
    cache = Path(job["cache"]) if job.get("cache") else None
    key = _key(job)
    t0 = time.perf_counter()
    js, err = diagnose_json(job["path"], job["candidates"], job.get("subprocess", False))
    seconds = time.perf_counter() - t0
    if cache:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp")
        tmp.write_text(json.dumps({"key": key, "js": js, "error": err, "seconds": seconds}))
        tmp.replace(cache)
    return dict(job, js=js, error=err, seconds=seconds, cached=False)


def run_all(jobs: list, n_jobs: int) -> list:
    """Run ``jobs`` (cached ones first, then ``n_jobs`` in parallel), printing progress to stderr."""
    done, n = [], len(jobs)

    def progress(r):
        done.append(r)
        row = S.score(r["js"], r["entry"], r["error"], r.get("left_out"))
        if r["error"]:
            state = "ERROR"
        elif r.get("left_out"):
            state = {True: "BAD", False: "ok ", S.NA: "n/a"}[row["bad"]]
        else:
            state = "outside" if row["class"] == "outside" else ("ok " if row["right"] else "BAD")
        u = row["unexplained"]
        print(f"[{len(done)}/{n}] {r['mode']} {r['file']}: {state} verdict={row['verdict']} "
              f"chain={'+'.join(row['got'] or []) or '-'}"
              f" unexplained={'n/a' if u == S.NA else ('set' if u else 'null')} {r['seconds']:.1f} s"
              + (" (cached)" if r["cached"] else ""), file=sys.stderr, flush=True)

    todo = []
    for j in jobs:
        hit = cached_result(j)
        if hit is None:
            todo.append(j)
        else:
            progress(hit)
    if n_jobs > 1 and len(todo) > 1:
        from multiprocessing import get_context
        with get_context("spawn").Pool(n_jobs) as pool:
            for r in pool.imap_unordered(run_job, todo):
                progress(r)
    else:
        for j in todo:
            progress(run_job(j))
    order = {j["file"] + j["mode"]: k for k, j in enumerate(jobs)}
    return sorted(done, key=lambda r: order[r["file"] + r["mode"]])


# ----------------------------------------------------------------------------- choosing files

def select(truth: dict, files: str | None = None, effects: str | None = None, only: str | None = None,
           limit: int | None = None) -> list:
    """File names of ``truth`` matching ``files`` (comma-separated globs), ``effects`` (comma-separated
    kinds, e.g. ``backlash,none,outside_a``), ``only`` (a substring), the first ``limit``."""
    names = sorted(truth)
    if files:
        pats = [p.strip() for p in files.split(",") if p.strip()]
        names = [f for f in names if any(fnmatch.fnmatch(f, p) or fnmatch.fnmatch(f, p + ".csv") for p in pats)]
    if effects:
        kinds = {k.strip() for k in effects.split(",") if k.strip()}
        names = [f for f in names if truth[f].get("kind", "+".join(truth[f]["effects"]) or "none") in kinds]
    if only:
        names = [f for f in names if only in f]
    return names[:limit] if limit else names


def catalogue_for(entry: dict) -> list:
    """labkit's candidate effects for this file's input (the catalogue; mechanical ones for a torque input)."""
    if entry.get("axis") == "linear":
        from labkit.discovery.fitters import MECHANICAL
        return [m for m in MECHANICAL if m != "position_ripple"]
    from labkit.motor.effects import CATALOGUE
    return list(CATALOGUE)


def loo_plan(truth: dict, names: list) -> list:
    """(file, E, candidates) for every single-effect catalogue file: E's class out of the candidates."""
    plan = []
    for f in names:
        e = truth[f]
        if e.get("outside") or len(e["effects"]) != 1:
            continue
        (effect,) = e["effects"]
        plan.append((f, effect, S.loo_candidates(effect, catalogue_for(e))))
    return plan


# ----------------------------------------------------------------------------- the report

def _table(rows: list, group, keys: list, title: str) -> list:
    lines = [f"{title}:"]
    tables = {k: S.grouped(rows, group, k) for k in keys}
    for g in tables[keys[0]]:
        cells = [f"{k} {S.fmt_share(tables[k][g]):>18s}" for k in keys]
        lines.append(f"  {str(g):44s} " + "   ".join(cells))
    return lines


def report(results: list, truth: dict) -> tuple[str, dict]:
    rows = []
    for r in results:
        row = S.score(r["js"], r["entry"], r["error"])
        e = r["entry"]
        row.update(file=r["file"], layout=e["layout"], ts_ms=int(round(e["sample_time"] * 1000)),
                   motor=e["motor"], seconds=r["seconds"], declared=e.get("counts_per_rev_declared", True))
        if e.get("axis") == "linear" and r["js"]:
            m = S.fitted_mass(r["js"])
            row["mass"], row["mass_error"] = m, None if m is None else abs(m / e["mass"] - 1)
        rows.append(row)
    s = S.summary(rows)
    scored = [r for r in rows if r["class"] != "outside"]
    outside = [r for r in rows if r["class"] == "outside"]
    n_cls = {c: sum(r["class"] == c for r in rows) for c in ("catalogue", "none", "outside")}
    lines = [f"files: {len(rows)} (catalogue {n_cls['catalogue']}, no-effect {n_cls['none']}, "
             f"out-of-catalogue {n_cls['outside']})",
             f"right effect set (catalogue and no-effect files; declared equivalents count): "
             f"{S.fmt_share(s['right'], S.TARGETS['right'])}",
             f"  strict (equivalents not counted): {S.fmt_share(s['strict'])}"]
    chance = n_cls["none"]
    if scored:
        lines.append(f"  alternative 'always none' in the same run: {S.fmt_share((chance, len(scored)))}"
                     + (f"; engine / always-none = {s['right'][0] / chance:.2f}" if chance else ""))
    lines += [f"no-effect files, unexplained null: {S.fmt_share(s['none_null'], S.TARGETS['none_null'])}",
              f"out-of-catalogue files, unexplained set: {S.fmt_share(s['outside_set'], S.TARGETS['outside_set'])}",
              f"out-of-catalogue files, unexplained set and its where points at the truth: "
              f"{S.fmt_share(s['outside_points_at'], S.TARGETS['outside_points_at'])}",
              f"catalogue files whose unexplained is set (the chain leaves more than noise): "
              f"{S.fmt_share(s['catalogue_unexplained_set'])}"]
    errs = [r for r in rows if r["error"]]
    lines.append(f"refused / failed: {len(errs)}/{len(rows)}")
    lines += [f"    {r['file']}: {r['error']}" for r in errs]
    if scored:
        keys = ["right", "strict", "unexplained"]
        lines += _table(scored, lambda r: r["kind"], keys, "per kind (catalogue and no-effect files)")
        lines += _table(scored, lambda r: r["layout"], keys[:1], "per layout")
        lines += _table(scored, lambda r: r["ts_ms"], keys[:1], "per sample time [ms]")
        lines += _table(scored, lambda r: r["motor"], keys[:1], "per motor")
        lines += _table(scored, lambda r: r["declared"], keys[:1], "per counts_per_rev declared")
    if outside:
        keys = ["unexplained", "points_at"]
        lines += _table(outside, lambda r: r["kind"], keys, "out-of-catalogue, per kind")
        lines += _table(outside, lambda r: r["layout"], keys, "out-of-catalogue, per layout")
        lines += _table(outside, lambda r: r["ts_ms"], keys, "out-of-catalogue, per sample time [ms]")
        lines += _table(outside, lambda r: r["motor"], keys, "out-of-catalogue, per motor")
        lines.append("out-of-catalogue files:")
        for r in outside:
            u = "n/a" if r["unexplained"] == S.NA else f"ratio {r['ratio']}, top where {r['top']}" \
                if r["unexplained"] else "null"
            lines.append(f"    {r['file']}: got {'+'.join(r['got'] or []) or r['verdict']}; unexplained {u}; "
                         f"points at: {r['points_at']}; truth where {truth[r['file']]['where']}")
    for r in rows:
        if "mass" in r:
            e = truth[r["file"]]
            me = r["mass_error"]
            lines.append(f"linear axis {r['file']}: got {r['got']}, true {e['effects']}; mass "
                         + ("not reported" if me is None else
                            f"{r['mass']:.3g} kg vs {e['mass']:.3g} kg ({100 * me:.1f} %)"))
    wrong = [r for r in scored if not r["right"]]
    lines.append("wrong files:" if wrong else "wrong files: none")
    for r in wrong:
        lines.append(f"    {r['file']}: true {'+'.join(r['truth']) or 'none'}, got "
                     + ("ERROR" if r["got"] is None else "+".join(r["got"]) or "none")
                     + ("" if r["unexplained"] == S.NA else f" (unexplained {'set' if r['unexplained'] else 'null'})"))
    lines += _times(rows)
    return "\n".join(lines), {"summary": s, "rows": rows}


def report_loo(results: list) -> tuple[str, dict]:
    rows = []
    for r in results:
        row = S.score(r["js"], r["entry"], r["error"], loo=r["left_out"])
        row.update(file=r["file"], left_out=r["left_out"], seconds=r["seconds"])
        rows.append(row)
    per = S.loo_summary(rows)
    lines = ["leave-one-out: each effect's files diagnosed with the effect and its equivalents removed "
             "from --candidates",
             f"  {'left out':22s} {'files':>5s}  {'unexplained set':>24s}  {'bad (verdict outside, null)':>28s}  "
             "verdicts"]
    for e, v in per.items():
        bad = v["bad"]
        lines.append(f"  {e:22s} {v['set'][1]:5d}  {S.fmt_share(v['set']):>24s}  "
                     f"{'n/a' if bad[0] is None else bad[0]:>28}  "
                     + ", ".join(f"{k} {n}" for k, n in sorted(v["verdicts"].items())))
    tot_set, tot_bad = S.share(rows, "unexplained"), S.share(rows, "bad")
    lines.append(f"all left-out files, unexplained set: {S.fmt_share(tot_set, S.TARGETS['loo_set'])}")
    lines.append("all left-out files, bad (verdict outside the class with unexplained null): "
                 + ("n/a" if tot_bad[0] is None else f"{tot_bad[0]}/{tot_bad[1]}  [target 0: "
                    f"{'met' if tot_bad[0] == 0 else 'NOT met'}]"))
    for r in rows:
        if r["bad"] is True or r["error"]:
            lines.append(f"    {r['file']} (without {r['left_out']}): verdict {r['verdict']}"
                         + (f", {r['error']}" if r["error"] else ", unexplained null"))
    lines += _times(rows)
    return "\n".join(lines), {"leave_one_out": per, "rows": rows}


def _times(rows: list) -> list:
    ts = sorted(r["seconds"] for r in rows)
    if not ts:
        return []
    return [f"time per file: mean {sum(ts) / len(ts):.1f} s, median {statistics.median(ts):.1f} s, max {ts[-1]:.1f} s, "
            f"total {sum(ts):.0f} s (cached diagnoses keep the time of their first run)"]


def score_mystery(k: int) -> list:
    """Diagnose ``make_mystery(effect, seed)`` for every catalogue effect and none, ``k`` seeds each."""
    from labkit.discovery.mystery import make_mystery
    from labkit.discovery.search import diagnose
    from labkit.measurement.data import Data
    from refsim.effects import EFFECTS

    rows = []
    for eff in ("none",) + EFFECTS:
        for seed in range(900, 900 + k):
            df, _key = make_mystery(eff, seed)
            got = S.effect_set(diagnose(Data.from_frame(df)).to_json())
            truth = set() if eff == "none" else {eff}
            rows.append({"file": f"{eff}-{seed}", "got": sorted(got), "right": got == truth})
            print(f"  mystery {eff}-{seed}: {'ok ' if got == truth else 'BAD'}", file=sys.stderr)
    return rows


def _held_out_check(folder: Path, truth: dict, names: list, rev: str) -> None:
    if not any(truth[f].get("held_out") for f in names):
        return
    mark = folder / HELD_OUT_MARK
    if mark.exists():
        msg = (f"WARNING: this held-out corpus was scored before ({mark}):\n{mark.read_text().strip()}\n"
               "A second look is no longer held-out evidence; report the first numbers.")
        print(msg, file=sys.stderr)
        print(msg)
    with mark.open("a", encoding="utf-8") as fh:
        fh.write(f"{datetime.datetime.now().isoformat(timespec='seconds')} labkit {rev}: {len(names)} files\n")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("corpus", nargs="?", help="folder with the CSV files and truth.json "
                                              "(default: generate the small corpus into a temp folder)")
    ap.add_argument("--leave-one-out", action="store_true",
                    help="each effect's files without that effect (and its equivalents) among the candidates")
    ap.add_argument("--jobs", type=int, default=1, help="files diagnosed in parallel (the machine is shared: 2)")
    ap.add_argument("--files", default=None, help="only these files: comma-separated globs (backlash__*,none__speed*)")
    ap.add_argument("--effects", default=None, help="only these kinds: comma-separated (backlash,none,outside_a)")
    ap.add_argument("--only", default=None, help="only files whose name contains this")
    ap.add_argument("--limit", type=int, default=None, help="only the first N files")
    ap.add_argument("--cache", default=None, help="cache folder (default CORPUS/.score-cache/<labkit revision>)")
    ap.add_argument("--no-cache", action="store_true", help="diagnose every file again, cache nothing")
    ap.add_argument("--cli", action="store_true", help="run `labkit diagnose` in a subprocess, not in-process")
    ap.add_argument("--json-out", default=None, help="write the summary and per-file rows as JSON here")
    ap.add_argument("--mystery", type=int, default=0, metavar="K",
                    help="also score K labkit-made mystery files per effect (and none), for the ratio")
    a = ap.parse_args(argv)
    if a.corpus is None:
        from refsim.corpus import build, small_specs
        folder = Path(tempfile.mkdtemp(prefix="labkit-corpus-"))
        t0 = time.perf_counter()
        build(folder, small_specs(), jobs=a.jobs)
        print(f"generated the small corpus in {folder} ({time.perf_counter() - t0:.0f} s)")
    else:
        folder = Path(a.corpus)
    truth = json.loads((folder / "truth.json").read_text())
    names = select(truth, a.files, a.effects, a.only, a.limit)
    rev = labkit_revision()
    _held_out_check(folder, truth, names, rev)
    cache_root = None if a.no_cache else Path(a.cache) if a.cache else folder / ".score-cache" / rev
    if a.leave_one_out:
        plan = [(f, e, c) for f, e, c in loo_plan(truth, names)]
    else:
        plan = [(f, None, None) for f in names]
    jobs = []
    for f, left_out, cands in plan:
        mode = f"without-{left_out}" if left_out else "full"
        jobs.append({"file": f, "path": str(folder / f), "entry": truth[f], "mode": mode, "left_out": left_out,
                     "candidates": cands, "sha256": _sha256(folder / f), "subprocess": a.cli,
                     "cache": None if cache_root is None else str(cache_root / mode / (f + ".json"))})
    print(f"corpus {folder}; labkit {rev}; {len(jobs)} diagnoses ({'leave-one-out' if a.leave_one_out else 'full'})"
          + (f"; cache {cache_root}" if cache_root else ""), file=sys.stderr)
    results = run_all(jobs, a.jobs)
    header = (f"corpus: {folder} (held-out: {any(truth[f].get('held_out') for f in names)}); "
              f"labkit {rev} (commit {_git('rev-parse', '--short=12', 'HEAD')})")
    if a.leave_one_out:
        missing = sorted({e for _, e, _ in plan} - set(catalogue_for({})))
        text, data = report_loo(results)
        if missing:
            text += f"\nnot in labkit's catalogue (their files were diagnosed with the full catalogue): {missing}"
    else:
        text, data = report(results, truth)
    print(header)
    print(text)
    if a.mystery:
        own = score_mystery(a.mystery)
        ok = sum(r["right"] for r in own)
        right = sum(S.right_set(r["js"] or {}, r["entry"]["effects"]) for r in results if r["js"])
        print(f"labkit's own mystery files (make_mystery, {a.mystery} seed(s) per class): {ok}/{len(own)} right"
              f" = {100 * ok / len(own):.0f} %; independent / own = "
              f"{(right / max(len(results), 1)) / max(ok / len(own), 1e-9):.2f}")
    if a.json_out:
        Path(a.json_out).write_text(json.dumps(data, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
