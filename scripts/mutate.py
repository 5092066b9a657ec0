"""``make mutate``: mutation testing (cosmic-ray) of four areas, survivors printed, kill rate per area.

Each area is one module (optionally only some of its functions) and a small, fast test
selection. The module is mutated in a copy of the tree under ``build/mutate/<area>/`` (the
working tree is never touched); each mutant runs the selection with ``pytest -x`` and the
copy first on ``PYTHONPATH``. Mutation operators that only make noise are left out:
replacements *into* bitwise, shift, modulo, floor-division and power operators (a physics
formula mutated into ``a ^ b`` dies at once or is plainly equivalent, and ``X | None`` in
annotations, never evaluated here, gives hundreds of equivalent mutants) and decorator
removal (``@dataclass``/``@property``/``@njit``: crashes, not behaviour).

Usage::

    python scripts/mutate.py                    # all areas
    python scripts/mutate.py controller kernel  # some
    python scripts/mutate.py --list             # the areas, their modules and tests
    python scripts/mutate.py kernel --since main  # only mutants on the lines changed since a git ref

Each survivor is printed with its verdict: ``equivalent: <why>`` when it is in
:data:`EQUIVALENT` / :data:`EQUIVALENT_RULES` (checked by hand: no input the code can get tells
it apart), otherwise ``NOT KILLED``; then one line per survivor and the table per area.

Time measured on the 2 shared cores under a load of 6-15 (issue 12): controller 100 sampled
mutants ~15 min, rule 103 ~30 min, grader 40 sampled ~10 min, kernel 100 sampled ~18 min; on
an idle machine about a third of that. ``scripts/mutate_recheck.py AREA`` re-runs the survivors
of the last run against the tests as they are now.
"""

from __future__ import annotations

import argparse
import os
import random
import re
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "mutate"

#: Operators left out (regular expressions on cosmic-ray's operator names), see the docstring.
EXCLUDED_OPERATORS = [
    r"core/ReplaceBinaryOperator_\w+_(BitOr|BitAnd|BitXor|LShift|RShift|Mod|FloorDiv|Pow)$",
    r"core/ReplaceBinaryOperator_(BitOr|BitAnd|BitXor|LShift|RShift)_\w+$",
    r"core/RemoveDecorator$",
]


def _rule_area() -> dict:
    """The diagnosis verdict rule as pure functions (issue 12), in the discovery layer."""
    tests = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests").glob("test_rule*.py"))
    return {"module": "labkit/discovery/rule.py", "functions": None, "tests": tests or ["tests/test_diagnose.py"]}


AREAS = {
    "controller": {"module": "labkit/control/controller.py", "functions": None,
                   "tests": ["tests/test_controller.py"], "sample": 100},
    "rule": _rule_area(),
    "grader": {"module": "labkit/instructor/grading_lessons.py",
               "functions": r"^(grade_\w+|_closest|_effect_param_outcome|_step_identification)$",
               "tests": ["tests/test_grading_checks.py", "tests/test_grading.py", "-k",
                         "not executed_lesson and not parallel"],
               "sample": 40},     # ~15 s per mutant (the graded class is simulated first)
    "kernel": {"module": "labkit/motor/kernel.py",
               "functions": ["discretize", "_from_rest", "_advance", "_discretize_pair", "_scaled_by_efficiency",
                             "run", "run_hooked", "advance", "delay_buffer"],
               "tests": ["tests/test_kernel_edges.py", "tests/test_effects_mechanism.py", "tests/test_effects.py",
                         "tests/test_gear_effects.py", "tests/test_backlash.py", "tests/test_sim.py"],
               "env": {"NUMBA_DISABLE_JIT": "1"},   # the same function, uncompiled: no compile per mutant
               "sample": 100},    # of ~1440; ~5-20 s per mutant
}


#: Surviving mutants checked by hand to be equivalent, per area: (line before, line after), as in
#: cosmic-ray's diff with the indentation stripped -> why no input the code can get tells them apart.
#: Matched by the text of the line, not its number. Only mutants someone checked belong here: a
#: survivor not listed is printed as NOT KILLED (write a test that kills it, or check it and add it).
_RATIO = "if 0.0 < ratio < 1.0:  # always, but for rounding: the threshold current lies between i and i_end"
_RATIO_WHY = ("ratio = (i_thr - i_inf) / (i - i_inf) is in [exp(-R hs / L), 1): the threshold current i_thr lies "
              "between i (below it) and i_end (past it); this test of it differs only if rounding puts ratio "
              "on 0 or 1")
_RAMP_WHY = ("ramp = hypot(T_sin, T_cos) is 0 or in (0, 0.71] N m (position_ripple bounds), and with ramp = 0 "
             "the ripple term adds 0.0 * sin(...): evaluating it or not is the same")
_EMPTY_WHY = "a 10-slot work array: discretize writes and run reads slots 0-8 only"

EQUIVALENT: dict[str, dict[tuple[str, str], str]] = {
    "kernel": {
        ("return np.zeros(int(coef[DELAY_STEPS]) + 1)", "return np.zeros(int(coef[DELAY_STEPS]) + 2)"):
            "one slot longer: run() rings over nd + 1 slots (nd from coef, not the buffer), the extra one is "
            "never read or written",
        ("dpos = np.empty(9)", "dpos = np.empty(10)"): _EMPTY_WHY,
        ("dneg = np.empty(9)", "dneg = np.empty(10)"): _EMPTY_WHY,
        ("dtmp = np.empty(9)", "dtmp = np.empty(10)"): _EMPTY_WHY,
        **{(_RATIO, _RATIO.replace("0.0 < ratio < 1.0", v, 1)): _RATIO_WHY for v in (
            "0.0 <= ratio < 1.0", "0.0 < ratio <= 1.0", "-1.0 < ratio < 1.0", "0.0 < ratio < 2.0",
            "0.0 is not ratio < 1.0", "0.0 != ratio < 1.0", "0.0 < ratio != 1.0", "0.0 < ratio is not 1.0")},
        ("return i_end, 0.0, 0.0, True  # rounding only: past the breakaway the net torque drives omega",
         "return i_end, 0.0, 0.0, False  # rounding only: past the breakaway the net torque drives omega"):
            "after a breakaway the net torque sgn (K_s i + T_ext) - T_c >= T_brk - T_c >= 0 and the current moves "
            "further past the threshold, so omega leaves 0 in the drive direction; omega <= 0 here needs rounding "
            "(a sub-step of ~1e-20 s)",
        **{("if ramp != 0.0:", f"if ramp {v}:"): _RAMP_WHY
           for v in ("!= -1.0", "!= 1.0", "> 0.0", ">= 0.0", "is not 0.0")},
        ("if abs(Rnew - Rcur) > 1e-5 * Ra0:  # re-discretise when R moved by 0.001 %",
         "if abs(Rnew / Rcur) > 1e-5 * Ra0:  # re-discretise when R moved by 0.001 %"):
            "below resolution (not strictly equivalent): Rnew / Rcur ~ 1 > 1e-5 R_a for any R_a under "
            "1e5 ohm, so it re-discretises every step instead of when R moved by 1e-5 R_a; the speed moves by less "
            "than that resolution (the thermal equilibrium test: 1.6e-7), only the run time grows",
        ("side = int(drive < 0.0)", "side = int(drive <= 0.0)"):
            "drive is outside the breakaway band [-T_brk-, T_brk+] here, so it is not 0",
        ("side = int(w < 0.0)", "side = int(w <= 0.0)"):
            "omega is not 0 here (the shaft moves, or has just broken away with omega in the drive direction)",
        ("if fr > 0.0 and buf.shape[0] < nd + 1:", "if fr >= 0.0 and buf.shape[0] < nd + 1:"):
            "with fr = 0 the branch sets fr = 0: no change",
        ("if fr > 0.0 and buf.shape[0] < nd + 1:", "if fr > -1.0 and buf.shape[0] < nd + 1:"):
            "fr >= 0 (the fraction of a step); with fr = 0 the branch sets fr = 0: no change",
        ("if abs(Rnew - Rcur) > 1e-5 * Ra0:  # re-discretise when R moved by 0.001 %",
         "if abs(Rnew - Rcur) >= 1e-5 * Ra0:  # re-discretise when R moved by 0.001 %"):
            "differs only when R has moved by exactly 1e-5 Ra0 (a float equality), and then re-discretises one "
            "step earlier: below the resolution the threshold sets",
        ("if not stuck and abs(i) > imax:", "if not stuck and abs(i) >= imax:"):
            "differs only at |i| = i_max exactly, where the held-current step moves the shaft under K_s i_max = "
            "K_s i: the same torque",
        ("if w1 * sgn > 0.0:", "if w1 * sgn >= 0.0:"):
            "differs only when the free part of the step ends at exactly zero speed (a float equality, never met "
            "on a path): the mutant then takes that part to rest, the original the whole step under the held "
            "current",
        # issue 17's hooks (checked by reading kernel.run):
        **{("if rs > 0.0:", f"if rs {v}:"): "R_s >= 0 (supply_sag's bounds): with R_s = 0 the guarded line adds "
           "0 * |v| / V_s = 0 to the resistance (V_s > 0: the sag's supply or v_supply) or subtracts 0 from the "
           "reported voltage: the same numbers" for v in (">= 0.0", "> -1.0", "!= 0.0", "is not 0.0")},
        ("if w_new * sgn <= 0.0:", "if w_new * sgn < 0.0:"):
            "differs only when the step ends at exactly zero speed (a float equality, never met on a path): the "
            "mutant then carries a shaft at omega = 0.0 as moving into the next step instead of testing it for "
            "sticking",
        **{("if gap > 0.0:", f"if gap {v}:"): "re-discretises the motor side's own pair without backlash too: it "
           "is never read then (the gap's branch is not taken), so only the run time grows"
           for v in (">= 0.0", "> -1.0", "!= 0.0", "is not 0.0")},
        ("if -hg <= dnew <= hg:", "if -hg <= dnew < hg:"):
            "differs only when the free step ends exactly on the gap's edge (a float equality): the mutant takes "
            "the impact at the end of this step (f = 1, a zero-length rest), the original at the start of the "
            "next (f = 0): the same instant and the same momentum exchange",
        ("if -hg <= dnew <= hg:", "if -hg < dnew <= hg:"):
            "the same float equality at the other edge of the gap (see the line above)",
        ("if abs(i) < imax:", "if abs(i) is not imax:"):
            "i is clamped to +/-i_max at the end of every step, so |i| <= i_max here; at |i| = i_max the mutant "
            "computes f = 0: a step of 0 s (w1 = w, no angle added, hh = h), the same as skipping it",
    },
    "grader": {
        ("rtol, atol = EFFECT_PARAM_TOLERANCES.get(name, (0.35, 0.0))",
         "rtol, atol = EFFECT_PARAM_TOLERANCES.get(name, (0.35, -1.0))"):
            "lim = max(rtol |true|, atol) and rtol |true| >= 0, so a floor of -1 is the floor 0",
    },
    "controller": {     # checked by reading PI._update (y, setpoint and gains are finite, validated)
        ("if self._Td > 0.0 and self._y_prev is not None:", "if self._Td >= 0.0 and self._y_prev is not None:"):
            "with Td = 0 the derivative term is -Kc 0 (y - y_prev) / Ts = 0: adding it changes no output",
        ("elif u < self._lo:", "elif u <= self._lo:"): "at u = lo, u is set to lo: the same value",
        ("if not ((u_unsat > self._hi and e > 0) or (u_unsat < self._lo and e < 0)):",
         "if not ((u_unsat > self._hi and e >= 0) or (u_unsat < self._lo and e < 0)):"):
            "with e = 0 the integral would gain Ki 0 = 0: holding it or updating it is the same",
        ("if not ((u_unsat > self._hi and e > 0) or (u_unsat < self._lo and e < 0)):",
         "if not ((u_unsat > self._hi and e > 0) or (u_unsat < self._lo and e <= 0)):"):
            "with e = 0 the integral would gain Ki 0 = 0: holding it or updating it is the same",
    },
    "rule": {     # checked by reading rule.rank
        ("if len(ordered) > 1:", "if len(ordered) >= 1:"): "with one item ordered[1:] is empty: nothing moves",
        ("if len(ordered) > 1:", "if len(ordered) > 0:"): "with one item ordered[1:] is empty: nothing moves",
        ("simpler = [c for c in ordered[1:] if c.k < lead.k and c.delta_bic < lead.delta_bic + OCCAM_MARGIN]",
         "simpler = [c for c in ordered[0:] if c.k < lead.k and c.delta_bic < lead.delta_bic + OCCAM_MARGIN]"):
            "the lead itself fails c.k < lead.k, so including it changes nothing",
    },
}
#: Classes of equivalent mutants, per area: (test on (line before, line after), why).
EQUIVALENT_RULES = {
    "kernel": [
        (lambda old, new: any(old[:k] + "/sgn" + old[k + 4:] == new for k in range(len(old)) if old.startswith("*sgn", k)
                              and not old[k + 4:k + 5].isidentifier()),
         "x / sgn for x * sgn: sgn is +1 or -1 (math.copysign(1.0, ...)), so dividing by it is multiplying by it"),
    ],
}


def _changed_lines(diff: str) -> tuple[str, str]:
    """The first removed and the first added line of a mutant's diff, stripped."""
    lines = diff.split("--- mutation diff ---", 1)[-1].splitlines()
    old = next((x[1:].strip() for x in lines if x.startswith("-") and not x.startswith("---")), "")
    new = next((x[1:].strip() for x in lines if x.startswith("+") and not x.startswith("+++")), "")
    return old, new


def _squeeze(line: str) -> str:
    return "".join(line.split())     # cosmic-ray writes a replaced number as "( 10)"


def explain(area: str, diff: str) -> str | None:
    """Why a surviving mutant of ``area`` is equivalent, or None when nobody checked it."""
    old, new = (_squeeze(x) for x in _changed_lines(diff))
    for (o, n), why in EQUIVALENT.get(area, {}).items():
        if (_squeeze(o), _squeeze(n)) == (old, new):
            return why
    for test, why in EQUIVALENT_RULES.get(area, []):
        if test(old, new):
            return why
    return None


def _verdict(why: str) -> str:
    return why if why.startswith("below resolution") else f"equivalent: {why}"


def _copy_tree(dest: Path) -> None:
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for name in ("labkit", "tests", "data", "firmware", "notebooks"):
        src = ROOT / name
        if src.exists():
            if name in ("data", "firmware", "notebooks"):
                (dest / name).symlink_to(src)        # read-only inputs some tests open
            else:
                shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(ROOT / "pyproject.toml", dest / "pyproject.toml")


def _config(area: dict, dest: Path) -> Path:
    tests = " ".join(f"'{t}'" if " " in t else t for t in area["tests"])
    cfg = dest / "cosmic-ray.toml"
    cfg.write_text(
        "[cosmic-ray]\n"
        f'module-path = "{area["module"]}"\n'
        "timeout = 120.0\n"
        "excluded-modules = []\n"
        f'test-command = "{sys.executable} -m pytest -x -q -p no:cacheprovider {tests}"\n'
        "[cosmic-ray.distributor]\n"
        'name = "local"\n'
    )
    return cfg


def changed_lines(module: str, since: str) -> set[int]:
    """Line numbers of ``module`` (as it is now) added or changed since the git ref ``since``."""
    diff = subprocess.run(["git", "diff", "-U0", since, "--", module], cwd=ROOT, capture_output=True, text=True,
                          check=True).stdout
    rows: set[int] = set()
    for m in re.finditer(r"^@@ -\S+ \+(\d+)(?:,(\d+))? @@", diff, flags=re.M):
        start, count = int(m.group(1)), int(m.group(2) or 1)
        rows.update(range(start, start + count))
    return rows


def _select(db: Path, functions, sample: int | None = None, lines: set[int] | None = None) -> tuple[int, int]:
    """Keep the mutants of the chosen functions and operators (and, with ``lines``, on those line numbers,
    counted from 1 as cosmic-ray's ``start_pos_row``), a seeded random ``sample`` of them if given; returns
    (kept, dropped)."""
    con = sqlite3.connect(db)
    # ordered by place and operator (job ids are random), so the seeded sample is the same every run
    rows = con.execute("SELECT job_id, operator_name, definition_name, start_pos_row FROM mutation_specs ORDER BY "
                       "start_pos_row, start_pos_col, operator_name, occurrence").fetchall()
    drop = []
    for job, op, name, row in rows:
        if any(re.search(p, op) for p in EXCLUDED_OPERATORS):
            drop.append(job)
        elif lines is not None and row not in lines:
            drop.append(job)
        elif functions is not None:
            keep = (re.search(functions, name or "") is not None) if isinstance(functions, str) else name in functions
            if not keep:
                drop.append(job)
    if sample is not None:
        gone = set(drop)
        left = [j for j, _, _, _ in rows if j not in gone]
        if len(left) > sample:
            keep = set(random.Random(12).sample(left, sample))
            drop += [j for j in left if j not in keep]
    con.executemany("DELETE FROM mutation_specs WHERE job_id = ?", [(j,) for j in drop])
    con.executemany("DELETE FROM work_items WHERE job_id = ?", [(j,) for j in drop])
    con.commit()
    con.close()
    return len(rows) - len(drop), len(drop)


def _report(db: Path) -> dict:
    con = sqlite3.connect(db)
    res = con.execute(
        "SELECT r.worker_outcome, r.test_outcome, r.diff, s.definition_name, s.operator_name, s.start_pos_row "
        "FROM work_results r JOIN mutation_specs s ON r.job_id = s.job_id ORDER BY s.start_pos_row").fetchall()
    con.close()
    out = {"killed": 0, "survived": 0, "timeout": 0, "incompetent": 0, "survivors": []}
    for worker, test, diff, name, op, row in res:
        worker, test = str(worker).lower(), str(test).lower()
        if worker == "timeout":
            out["timeout"] += 1
        elif test == "killed":
            out["killed"] += 1
        elif test == "survived":
            out["survived"] += 1
            out["survivors"].append((row, name, op, diff))
        else:
            out["incompetent"] += 1
    return out


def run_area(name: str, area: dict, full: bool = False, since: str | None = None) -> dict:
    dest = BUILD / name
    _copy_tree(dest)
    cfg = _config(area, dest)
    db = dest / "session.sqlite"
    env = dict(os.environ, PYTHONPATH=str(dest), **area.get("env", {}))
    env.pop("PYTEST_ADDOPTS", None)
    cr = Path(sys.executable).with_name("cosmic-ray")
    subprocess.run([str(cr), "init", str(cfg), str(db)], cwd=dest, env=env, check=True)
    lines = changed_lines(area["module"], since) if since else None
    kept, dropped = _select(db, area["functions"], None if full else area.get("sample"), lines)
    print(f"[{name}] {area['module']}: {kept} mutants ({dropped} left out), tests: {' '.join(area['tests'])}",
          flush=True)
    t0 = time.monotonic()
    subprocess.run([str(cr), "exec", str(cfg), str(db)], cwd=dest, env=env, check=True)
    rep = _report(db)
    rep["minutes"] = (time.monotonic() - t0) / 60.0
    rep["total"] = kept
    return rep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("areas", nargs="*", help=f"areas to run, of {list(AREAS)} (default: all)")
    ap.add_argument("--list", action="store_true", help="list the areas and exit")
    ap.add_argument("--report", action="store_true", help="only report the sessions of the last run")
    ap.add_argument("--full", action="store_true", help="every mutant, not the seeded sample of the large areas")
    ap.add_argument("--since", metavar="REF", default=None,
                    help="only the mutants on lines changed since the git ref REF (e.g. main): new code")
    args = ap.parse_args(argv)
    if args.list:
        for n, a in AREAS.items():
            print(f"{n:10s} {a['module']}  functions={a['functions']}  tests={' '.join(a['tests'])}  "
                  f"sample={a.get('sample')}")
        return 0
    unknown = [a for a in args.areas if a not in AREAS]
    if unknown:
        ap.error(f"unknown area(s) {unknown!r}; the areas are {list(AREAS)!r}.")
    results = {}
    for name in args.areas or list(AREAS):
        if args.report:
            rep = _report(BUILD / name / "session.sqlite")
            rep["total"], rep["minutes"] = rep["killed"] + rep["timeout"] + rep["survived"] + rep["incompetent"], 0.0
        else:
            rep = run_area(name, AREAS[name], full=args.full, since=args.since)
        results[name] = rep
        rep["equivalent"] = 0
        for row, fn, op, diff in rep["survivors"]:
            why = explain(name, diff)
            rep["equivalent"] += why is not None
            verdict = _verdict(why) if why else "NOT KILLED (not explained: kill it with a test, or check it)"
            print(f"\n--- [{name}] survivor: line {row} in {fn} ({op})\n    {verdict}\n{diff.strip()}")
    print("\nsurvivors, one line each:")
    for name, r in results.items():
        for row, _fn, _op, diff in r["survivors"]:
            old, new = _changed_lines(diff)
            why = explain(name, diff)
            print(f"  [{name}] line {row}: {old!r} -> {new!r}: {_verdict(why) if why else 'NOT KILLED'}")
    print("\narea        mutants  killed  timeout  survived (explained, not explained)  incompetent  kill rate  minutes")
    for name, r in results.items():
        done = r["killed"] + r["timeout"] + r["survived"]
        rate = 100.0 * (r["killed"] + r["timeout"]) / done if done else float("nan")
        print(f"{name:10s} {r['total']:8d} {r['killed']:7d} {r['timeout']:8d} {r['survived']:9d} "
              f"({r['equivalent']:3d}, {r['survived'] - r['equivalent']:3d}){'':19s} {r['incompetent']:12d} "
              f"{rate:9.1f} % {r['minutes']:7.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
