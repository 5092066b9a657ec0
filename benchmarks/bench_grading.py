"""Benchmark: grading a class of 300 submissions (`labkit grade`), target <= 60 s on 2 cores.

Builds 300 different made-up submissions on the simulated kit (each student's own load,
step tests, windup runs and mystery file; lesson 07 answered with the key's truth so that
building the class takes seconds, not hours), then times

* ``labkit grade`` end to end in a fresh process (imports, numba cache load, writing the CSV
  and the summary PNG), with one process (the default; the number the target is about) and
  with ``--jobs 2``;
* the grading itself in this process, per lesson;
* 10 hostile submissions mixed in (issue 10: a results.json that is a folder, 200,000 nested
  brackets, a 5,000-digit number, a link to /dev/zero, a FIFO, links leading outside the class,
  a FIFO and a 60 MB data file, a spreadsheet-formula student id with a data path to /etc/passwd):
  each must be reported in its own row, the other 290 must pass every item, and no cell of
  grades.csv may be a live formula;
* the alternative the issue rules out: refitting each student's mystery file from scratch with
  ``labkit.discovery.search`` (what grading the effect would cost without the answer keys), timed on a
  few submissions and extrapolated to 300, with the ratio.

Run: ``.venv/bin/python benchmarks/bench_grading.py [N]`` (default N = 300).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

N = int(sys.argv[1]) if len(sys.argv) > 1 and __name__ == "__main__" else 300
TARGET_S = 60.0
#: The commit before issue 10's safety work (the grader it is compared with).
BASE = "f275ea0"
ROUNDS = 2
N_REFIT = 3


def _edit(folder: Path, fn) -> None:
    p = folder / "results.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))


def _replace(folder: Path, make) -> None:
    p = folder / "results.json"
    if p.is_dir():
        p.rmdir()
    else:
        p.unlink()
    make(p)


def make_hostile(subs: Path, outside: Path) -> dict[str, str]:
    """Break 10 submissions spread through the class; returns folder -> what was done."""
    names = sorted(p.name for p in subs.iterdir())
    picks = [names[k] for k in range(7 if len(names) > 20 else 0, len(names), max(1, len(names) // 10))][:10]
    shutil.copytree(subs / picks[0], outside / "stolen")
    hostile = {
        "folder": lambda f: _replace(f, lambda p: p.mkdir()),
        "nested": lambda f: _replace(f, lambda p: p.write_text("[" * 200_000)),
        "5000 digits": lambda f: _replace(f, lambda p: p.write_text('{"schema": "labkit-results/1", "lessons": {}, '
                                                                     '"x": ' + "9" * 5000 + "}")),
        "/dev/zero": lambda f: _replace(f, lambda p: p.symlink_to("/dev/zero")),
        "FIFO": lambda f: _replace(f, os.mkfifo),
        "results link outside": lambda f: _replace(f, lambda p: p.symlink_to(outside / "stolen" / "results.json")),
        "folder link outside": lambda f: (shutil.rmtree(f), f.symlink_to(outside / "stolen")),
        "data FIFO": lambda f: ((f / "runs" / "step-03.csv").unlink(), os.mkfifo(f / "runs" / "step-03.csv")),
        "60 MB data": lambda f: ((f / "runs" / "step-06.csv").unlink(),
                                 open(f / "runs" / "step-06.csv", "wb").truncate(60 << 20)),
        "formula id, /etc/passwd": lambda f: _edit(f, lambda d: (
            d.__setitem__("student_id", '=HYPERLINK("http://x/?"&A1,"click")'),
            d["lessons"]["05-windup"]["data_files"][0].__setitem__("path", "/etc/passwd"))),
    }
    done = {}
    for name, (what, fn) in zip(picks, hostile.items()):
        fn(subs / name)
        done[name] = what
    return done


def main() -> int:
    from labkit.instructor import classroom, grading
    from labkit.measurement.files import load_measurement

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        subs, keys = root / "class", root / "keys"
        t0 = time.perf_counter()
        for k in range(N):
            classroom.do_lessons(subs / f"s{k:03d}", f"s{k:03d}", seed=10_000 + k, keys_dir=keys, diagnose=False)
        t_build = time.perf_counter() - t0
        print(f"built {N} submissions in {t_build:.1f} s (not part of the grading time)")
        # 0. the cost of the safety checks: the grader before them (labkit at BASE, exported read-only
        #    with git archive) against this one, same honest class, same machine, back to back
        honest = root / "honest"
        shutil.copytree(subs, honest)
        t_base = t_safe = None
        old_src = root / "old-labkit"
        old_src.mkdir()
        repo = Path(__file__).resolve().parent.parent
        arch = subprocess.run(["git", "-C", str(repo), "archive", BASE, "labkit"], capture_output=True)
        if arch.returncode == 0:
            subprocess.run(["tar", "-x", "-C", str(old_src)], input=arch.stdout, check=True)
            warm = root / "warm"
            for name in sorted(p.name for p in honest.iterdir())[:2]:
                shutil.copytree(honest / name, warm / name)
            runs = {"before the safety checks": dict(os.environ, PYTHONPATH=str(old_src)),
                    "with the safety checks": dict(os.environ)}
            best = {label: math.inf for label in runs}
            for label, env in runs.items():
                # a first run on two submissions fills each version's numba cache (not timed)
                subprocess.run([sys.executable, "-m", "labkit.cli", "grade", str(warm), "--key", str(keys), "--out",
                                str(root / f"warm-{len(label)}.csv")], capture_output=True, env=env, cwd=root)
            for rnd in range(ROUNDS):  # alternated, best of ROUNDS: the machine is shared and its load drifts
                for label, env in runs.items():
                    cmd = [sys.executable, "-m", "labkit.cli", "grade", str(honest), "--key", str(keys),
                           "--out", str(root / f"honest-{rnd}-{len(label)}.csv")]  # (no --quiet: the old one lacks it)
                    t0 = time.perf_counter()
                    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=root)
                    dt = time.perf_counter() - t0
                    if r.returncode != 0:
                        print(r.stdout, r.stderr[-2000:])
                        return 1
                    best[label] = min(best[label], dt)
                    print(f"honest class ({N}), labkit grade {label}, round {rnd + 1}: {dt:.1f} s")
            t_base, t_safe = best.values()
            print(f"  best of {ROUNDS}: {t_base:.1f} s before, {t_safe:.1f} s with the safety checks: "
                  f"{t_safe / t_base:.2f}x the time")
        else:
            print(f"(no git history for {BASE}: the before/after comparison is skipped)")
        (root / "outside").mkdir()
        hostile = make_hostile(subs, root / "outside")
        print(f"{len(hostile)} of them made hostile: {', '.join(hostile.values())}")

        # 1. the command, end to end, in a fresh process: one process, then two workers
        t_cmd = {}
        for jobs in (1, 2):
            cmd = [sys.executable, "-m", "labkit.cli", "grade", str(subs), "--key", str(keys),
                   "--out", str(root / f"grades-{jobs}.csv"), "--jobs", str(jobs), "--quiet"]
            t0 = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True)
            t_cmd[jobs] = time.perf_counter() - t0
            if r.returncode != 0:
                print(r.stdout, r.stderr)
                return 1
            head = r.stdout.splitlines()[0]
            print(f"labkit grade --jobs {jobs}, fresh process, {N} submissions: {t_cmd[jobs]:.1f} s wall "
                  f"({1e3 * t_cmd[jobs] / N:.0f} ms each)  [{head}]")
        same = (root / "grades-1.csv").read_text() == (root / "grades-2.csv").read_text()
        with open(root / "grades-1.csv", newline="", encoding="utf-8") as f:
            rows = {r["folder"]: r for r in csv.DictReader(f)}
        formula = sum(str(v).startswith(("=", "+", "-", "@", "\t", "\r")) for r in rows.values() for v in r.values())
        full = {r["score"].split("/")[1] for r in rows.values()}.pop()
        reported = [n for n in hostile if n in rows and rows[n]["score"] != f"{full}/{full}"]
        honest_full = sum(r["score"] == f"{full}/{full}" for n, r in rows.items() if n not in hostile)
        print(f"  hostile submissions reported in their own row: {len(reported)}/{len(hostile)}; honest ones with "
              f"a full score: {honest_full}/{N - len(hostile)}; rows {len(rows)}; formula cells {formula}")
        for n in hostile:
            r = rows[n]
            why = r["problems"] or next((v for k, v in r.items() if str(v).startswith("fail")), "")
            print(f"    {n} ({hostile[n]}): {r['score']}  {why[:110]}")
        print(f"  --jobs 2 vs 1: {t_cmd[1] / t_cmd[2]:.2f}x faster, identical grades.csv: {same}")
        t_cli = t_cmd[1]

        # 2. in process, per lesson (warm)
        g = grading.Grader(grading.AnswerKeys.load(keys))
        per = {name: 0.0 for name in grading.LESSONS}
        orig = {name: les.grade for name, les in grading.LESSONS.items()}
        try:
            for name, fn in orig.items():
                def timed(ctx, fn=fn, name=name):
                    t = time.perf_counter()
                    try:
                        return fn(ctx)
                    finally:
                        per[name] += time.perf_counter() - t
                les = grading.LESSONS[name]
                grading.LESSONS[name] = grading.Lesson(les.name, les.items, timed, les.doc)
            t0 = time.perf_counter()
            grades = g.grade_class(subs)
            t_inproc = time.perf_counter() - t0
        finally:
            for name, fn in orig.items():
                les = grading.LESSONS[name]
                grading.LESSONS[name] = grading.Lesson(les.name, les.items, fn, les.doc)
        all_pass = sum(s.passed == s.graded for s in grades.students if s.folder not in hostile)
        print(f"in process: {t_inproc:.1f} s; {all_pass}/{N - len(hostile)} honest submissions pass every item")
        for name, sec in per.items():
            print(f"  {name:26s} {sec:6.2f} s  ({1e3 * sec / N:5.1f} ms per submission)")

        # 3. the alternative: refit the mystery effect from scratch (no answer keys)
        from labkit.discovery.search import diagnose

        t0 = time.perf_counter()
        for k in range(N_REFIT):
            diagnose(load_measurement(subs / f"s{k:03d}" / "runs" / "mystery-07.csv"))
        t_refit = (time.perf_counter() - t0) / N_REFIT
        t07 = per["07-model-vs-measurement"] / N
        print(f"lesson 07 per submission: against the key {1e3 * t07:.1f} ms, refitted with labkit.discovery.search "
              f"{t_refit:.1f} s (mean of {N_REFIT}) -> {t_refit / t07:.0f}x slower; "
              f"{N} refits would take ~{N * t_refit / 60:.0f} min")

        ok = (t_cli <= TARGET_S and all_pass == N - len(hostile) and same and len(reported) == len(hostile)
              and honest_full == N - len(hostile) and formula == 0 and len(rows) == N)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(f"target: {N} submissions <= {TARGET_S:.0f} s (one process) -> {'met' if ok else 'MISSED'} "
              f"({t_cli:.1f} s, {t_cli / TARGET_S:.2f} of the budget; load average now {load:.1f} "
              f"on {os.cpu_count()} cores)")
        return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
