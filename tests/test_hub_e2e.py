"""End to end on a real class hub (deploy/hub/, as `make hub` runs it) on 127.0.0.1.

Three throwaway system users log in through the hub's REST API, their servers start (each
as its own user), the instructor hands out the mystery files, each student runs notebook 03 in
their own server through the Jupyter kernel websocket (one of them with a typical mistake), the
instructor collects and grades: each student gets their own row. Every process and user is
removed at the end (checked). Also measures the students' servers' memory (RSS/PSS), printed
and, if $LABKIT_HUB_MEMORY_JSON is set, written there.
"""

import csv
import json
import os
import pwd
import re
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from hub_harness import ClassHub, pss_kib, unreachable_checkout
from labkit.cli import main

pytestmark = [
    pytest.mark.skipif(os.geteuid() != 0, reason="creates system users for the students: run as root (CI does)"),
    # an environment the hub cannot serve from (said in the skip reason), not a labkit failure
    pytest.mark.skipif(unreachable_checkout() is not None, reason=f"class hub: {unreachable_checkout()}"),
]

NOTEBOOK = "work/03-step-test.ipynb"
# what each student types into the exercise cells (the third forgets to subtract the step time)
RIGHT = {"K = ...": "K = find_step(step.t, step.u, step.omega).dy / 8.0",
         "tau = ...": "tau = step_632(step.t, step.u, step.omega).tau"}
WRONG = dict(RIGHT, **{"tau = ...": "tau = step_632(step.t, step.u, step.omega).tau + 1.0   # t63 on the clock"})


def student_cells(hub: ClassHub, name: str, answers: dict) -> list[str]:
    """The code cells of the student's own copy of notebook 03 (read through their server), answered."""
    cells = []
    for src in hub.notebook_code(name, NOTEBOOK):
        for blank, typed in answers.items():
            src = re.sub(rf"^{re.escape(blank)}", typed, src, flags=re.M)
        cells.append(src)
    assert sum(any(t in s for t in answers.values()) for s in cells) == 2, "exercise cells not found in notebook 03"
    return cells


def work_as_student(hub: ClassHub, name: str, answers: dict, others: list[Path]) -> dict:
    kernel = hub.open_kernel(name, NOTEBOOK)
    ran = kernel.execute(student_cells(hub, name, answers), timeout=120)
    bad = [r for r in ran if r["status"] != "ok"]
    assert not bad, f"{name}: cell failed: {bad[0]['error']}\n{bad[0]['code'][:300]}"
    probe = ("import json, os\n"
             "def can_read(p):\n"
             "    try:\n        open(p).read(); return True\n    except PermissionError:\n        return False\n"
             "def can_list(p):\n"
             "    try:\n        os.listdir(p); return True\n    except PermissionError:\n        return False\n"
             f"print(json.dumps({{'uid': os.getuid(), 'cwd': os.getcwd(), 'K': K, 'tau': tau, "
             f"'mine': can_read('mystery/{name}.csv'), 'others': [can_read(p) for p in {[str(p) for p in others]!r}], "
             f"'homes': [can_list(p) for p in {[str(p.parents[2]) for p in others if p.name.endswith('.csv')]!r}]}}))")
    (res,) = kernel.execute([probe])
    assert res["status"] == "ok", res["error"]
    return json.loads(res["stdout"].strip().splitlines()[-1])


def test_a_class_on_one_hub(tmp_path):
    t = [time.monotonic()]
    with ClassHub(3) as hub:
        t.append(time.monotonic())
        names, homes = hub.students, hub.homes
        keys, subs = hub.instructor / "keys", hub.instructor / "submissions"
        # hand out before anyone logged in: the working copy is made around the mystery folder
        assert main(["class", "handout", str(hub.class_csv), "--out", str(homes), "--keys", str(keys),
                     "--seed", "2026"]) == 0
        # log in through the REST API: a wrong password and someone not on the class list are refused
        assert hub.login(names[0], "not-the-password")[0] == 403
        assert hub.login("intruder")[0] == 403
        for n in names:
            assert hub.login(n)[0] == 201
        t.append(time.monotonic())
        hub.start_servers(names)
        t.append(time.monotonic())
        idle = {n: hub.memory_kib(n) for n in names}
        others = {n: [homes / m / "work" / "mystery" / f"{m}.csv" for m in names if m != n]
                  + [keys / f"{n}.key.json", keys / "handout.json"] for n in names}
        plans = {names[0]: RIGHT, names[1]: RIGHT, names[2]: WRONG}
        with ThreadPoolExecutor(3) as ex:
            got = dict(zip(names, ex.map(lambda n: work_as_student(hub, n, plans[n], others[n]), names)))
        t.append(time.monotonic())
        working = {n: hub.memory_kib(n) for n in names}
        hub_rss, hub_pss, _ = (sum(x) for x in zip(*(pss_kib(p) for p in hub._session_pids(hub.proc.pid))))
        for n in names:
            assert got[n]["uid"] == pwd.getpwnam(n).pw_uid and got[n]["cwd"] == str(homes / n / "work")
            assert got[n]["mine"] is True and got[n]["others"] == [False] * len(others[n]), (n, got[n])
            assert got[n]["homes"] == [False, False], (n, got[n])      # other students' homes cannot be listed
            assert (homes / n / "work" / "runs" / "step-03.csv").stat().st_uid == pwd.getpwnam(n).pw_uid
        # collect and grade, as the instructor
        assert main(["class", "collect", "--from", str(homes), "--out", str(subs), "--class", str(hub.class_csv)]) == 0
        grades = hub.instructor / "grades.csv"
        assert main(["grade", str(subs), "--key", str(keys), "--lessons", "03-step-test", "--out", str(grades)]) == 0
        rows = {r["folder"]: r for r in csv.DictReader(open(grades, newline=""))}
        assert sorted(rows) == sorted(names)
        for n in names:
            r = rows[n]
            assert r["student_id"] == n
            assert r["03-step-test.K"].startswith("pass: ") and f"K {got[n]['K']:.4g} " in r["03-step-test.K"]
            assert f"tau {got[n]['tau']:.4g} " in r["03-step-test.tau"]
        assert [rows[n]["score"] for n in names] == ["2/2", "2/2", "1/2"]
        assert rows[names[2]]["03-step-test.tau"].startswith("fail: ")
        t.append(time.monotonic())
        pids = hub._session_pids(hub.proc.pid)
        uids = [pwd.getpwnam(n).pw_uid for n in names]
    t.append(time.monotonic())
    # everything the test made is gone: users, their processes, the hub and proxy
    for n in names:
        with pytest.raises(KeyError):
            pwd.getpwnam(n)
    assert not [p for p in pids if Path(f"/proc/{p}").exists()]
    assert not [u for u in uids if hub.run_hub.processes_of(u)]
    assert not hub.base.exists()
    mem = {"idle_pss_mib": {n: idle[n][1] / 1024 for n in names}, "working_pss_mib": {n: working[n][1] / 1024 for n in names},
           "idle_rss_mib": {n: idle[n][0] / 1024 for n in names}, "working_rss_mib": {n: working[n][0] / 1024 for n in names},
           "idle_uss_mib": {n: idle[n][2] / 1024 for n in names}, "working_uss_mib": {n: working[n][2] / 1024 for n in names},
           "hub_and_proxy_pss_mib": hub_pss / 1024, "hub_and_proxy_rss_mib": hub_rss / 1024,
           "seconds": dict(zip(["hub_up", "handout_login", "servers_start", "notebook_03", "collect_grade", "cleanup"],
                               [round(b - a, 1) for a, b in zip(t, t[1:])]))}
    per_student = max(mem["working_pss_mib"].values())
    mem["students_in_24_gib_working"] = int((24 * 1024 - 2048 - mem["hub_and_proxy_pss_mib"]) // per_student)
    print("class hub memory:", json.dumps(mem, indent=1))
    if os.environ.get("LABKIT_HUB_MEMORY_JSON"):
        Path(os.environ["LABKIT_HUB_MEMORY_JSON"]).write_text(json.dumps(mem, indent=1) + "\n")
    # a kernel that ran the lesson costs memory on top of the idle server (so the numbers measure something)
    assert all(working[n][1] > idle[n][1] + 20 * 1024 for n in names)
