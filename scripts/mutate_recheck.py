"""Re-run the survivors of a finished ``make mutate`` area against the tests as they are now.

``python scripts/mutate_recheck.py kernel`` applies each surviving mutant's diff (from
``build/mutate/<area>/session.sqlite``) to a fresh copy of the tree and runs the area's
test selection: the survivors that tests written since the run kill, and those left.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mutate as M  # noqa: E402


def check(area: dict, diff: str) -> bool:
    """True when the area's tests fail (kill) with ``diff`` applied."""
    d = Path(tempfile.mkdtemp(prefix="recheck-"))
    try:
        for name in ("labkit", "tests"):
            shutil.copytree(M.ROOT / name, d / name, ignore=shutil.ignore_patterns("__pycache__"))
        for name in ("data", "firmware", "notebooks"):
            (d / name).symlink_to(M.ROOT / name)
        body = diff.split("--- mutation diff ---", 1)[-1].lstrip("\n").rstrip("\n") + "\n"
        subprocess.run(["patch", "-s", "-p1"], input=body, text=True, cwd=d, check=True)
        env = dict(os.environ, PYTHONPATH=str(d), **area.get("env", {}))
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *area["tests"]],
                           cwd=d, env=env, capture_output=True, text=True, timeout=600)
        return r.returncode != 0
    finally:
        shutil.rmtree(d, ignore_errors=True)


def main(name: str) -> int:
    area = M.AREAS[name]
    con = sqlite3.connect(M.BUILD / name / "session.sqlite")
    rows = con.execute(
        "SELECT s.start_pos_row, s.operator_name, r.diff FROM work_results r JOIN mutation_specs s "
        "ON r.job_id = s.job_id WHERE lower(r.test_outcome) = 'survived' ORDER BY s.start_pos_row").fetchall()
    with ThreadPoolExecutor(2) as ex:
        kills = list(ex.map(lambda row: check(area, row[2]), rows))
    left = 0
    for (row, op, diff), killed in zip(rows, kills):
        lines = [x for x in diff.splitlines() if x[:1] in "+-" and not x.startswith(("---", "+++"))]
        why = None if killed else M.explain(name, diff)
        print(f"{'killed  ' if killed else 'SURVIVES'} line {row} {op}: {' / '.join(x.strip() for x in lines)}"
              + (f"  [equivalent: {why}]" if why else ""))
        left += not killed
    print(f"[{name}] {len(rows)} survivors of the run: {len(rows) - left} now killed, {left} left")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
