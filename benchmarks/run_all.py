"""Run every benchmark script in this folder (``make bench``)."""

import runpy
import sys
from pathlib import Path

here = Path(__file__).parent
failed = []
for script in sorted(here.glob("bench_*.py")):
    print(f"\n=== {script.name}")
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:  # a benchmark may exit non-zero when a target is missed
        if exc.code:
            failed.append(script.name)
sys.exit(1 if failed else 0)
