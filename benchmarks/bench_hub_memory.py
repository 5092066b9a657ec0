"""Memory of one student on the class hub (deploy/hub/): idle, with lesson 03 open, with 03 and 07 open.

Runs the real hub on 127.0.0.1 with one throwaway system user (needs root, `make hub-deps`),
executes notebooks 03 and 07 in the student's own server through the kernel websocket (each in
its own kernel, as two open notebook tabs are) and reads PSS/RSS of all the student's processes
from /proc/PID/smaps_rollup. Prints how many such students a 24 GiB server holds (2 GiB kept for
the system and the hub's own PSS taken off), by PSS (this student alone: shared libraries counted
whole) and by USS (private pages: what each further student adds), compared with the idle case.
"""

import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from hub_harness import ClassHub, pss_kib  # noqa: E402

GIB = 1024 * 1024   # KiB


def main() -> int:
    if os.geteuid() != 0:
        print("bench_hub_memory: needs root (it creates a throwaway system user); skipped")
        return 0
    with ClassHub(1) as hub:
        (name,) = hub.students
        hub.login(name)
        t0 = time.monotonic()
        hub.start_servers([name])
        start_s = time.monotonic() - t0
        rows = [("idle server", hub.memory_kib(name), start_s)]
        for nb in ("work/03-step-test.ipynb", "work/07-model-vs-measurement.ipynb"):
            t0 = time.monotonic()
            ran = hub.open_kernel(name, nb).execute(hub.notebook_code(name, nb), timeout=300)
            bad = [r for r in ran if r["status"] != "ok"]
            if bad:
                print(f"{nb}: {bad[0]['error']}")
                return 1
            rows.append((f"+ {Path(nb).stem} kernel", hub.memory_kib(name), time.monotonic() - t0))
        hub_pss = sum(pss_kib(p)[1] for p in hub._session_pids(hub.proc.pid))
    free = 24 * GIB - 2 * GIB - hub_pss
    print(f"hub + proxy: PSS {hub_pss / 1024:.0f} MiB")
    print(f"{'one student':<34} {'PSS MiB':>8} {'USS MiB':>8} {'RSS MiB':>8} {'seconds':>8} "
          f"{'students/24 GiB (PSS)':>22} {'(USS)':>6}")
    for label, (rss, pss, uss), sec in rows:
        print(f"{label:<34} {pss / 1024:8.0f} {uss / 1024:8.0f} {rss / 1024:8.0f} {sec:8.1f} "
              f"{int(free // pss):22d} {int(free // uss):6d}")
    idle, last = rows[0][1][1], rows[-1][1][1]
    print(f"two lessons open cost {last / idle:.1f}x the idle server")
    return 0


if __name__ == "__main__":
    sys.exit(main())
