"""An attack on every ``labkit`` subcommand (issue 20): hostile cases generated from classes of mistakes.

Not part of ``make test`` (about 900 cases, each its own ``python -m labkit.cli`` process in a fresh
workspace: 15-30 min on two cores). ``tests/test_attacks.py`` keeps a cheap, representative part
in ``make test``. The classes (each crossed with every command it applies to):

A. files given to read: missing, a folder, a FIFO, character devices, links to /dev/zero and
   /dev/urandom, dangling links, sparse 60 MB and 3 GB files, binary, empty, UTF-16, NUL bytes,
   a 45 MB line, a 200 kB cell, a million lines, 100,000-deep JSON, wrong JSON types, formula cells;
B. outputs: new, existing (with and without --force), a FIFO, a character device, a dangling link, a
   link to a file outside, to a device, to a folder, a folder, a missing or non-folder parent; for
   the names labkit derives itself (a default key, a summary chart, a survey chart) and for folders;
C. numbers on the command line: nan, inf, -inf, 1e300, 1e99999, text, empty, -1, 0 for every option;
D. measurement headers and bodies: counts per revolution, resistance, inductance, supply, sample
   time, the keys labkit writes for itself, the axis, time jumps, an extra leading cell, units;
E. hostile submissions and answer keys for ``grade`` (links to siblings and outside, hard links,
   FIFOs, devices, deep JSON, wrong types, an incomplete collection or handout);
F. ``class handout`` / ``collect`` (students' links, keys in the students' space, the output in a
   student's space, damaged rosters, FIFOs);
G. ``lessons update`` (damaged manifests, links planted at a lesson, at the temporary names, at the
   notes file, at a subfolder);
H. the serial port: devices that are not boards, and a fake board (a pty) that sends absurd samples;
I. interrupts (SIGINT, SIGKILL) of commands that write folders and files;
J. survey sizes; K. ``--motor FILE.json`` contents; L. effect and lesson lists;
M. memory: ``labkit tune`` on valid 1 kHz step tests of 30 s to 10^6 rows (300 MB peak RSS, measured with
   ``os.wait4``); N. messages that must say what is true (a missing link folder, a sample time at its
   bound, a reversed response, a closed stdout, a handout without --force).

Each case is judged from what the user sees and what changed on disk (every entry of the workspace,
links and devices included, before and after):

* ``clear``: the right answer: one line ``labkit CMD: error: ...`` and exit 2 for a mistake, exit 0
  for a valid case, a report in the student's row for ``grade``;
* ``traceback``; ``hang`` (no answer within the time limit, out of memory, or over a memory case's peak);
* ``unsafe``: nonsense accepted without a word (exit 0 where a refusal was due), a file written or
  read where it was not asked (outside the workspace's outputs, a device replaced), a hostile
  student graded on someone else's files, a motor left running by an absurd board;
* ``overwrite``: an existing file changed without being the asked output (or without --force);
* ``partial``: an interrupted command left a half result that is not marked, or that ``grade``
  took as it is;
* ``wrong``: anything else (exit 1, several error lines, a valid input refused).

Run: ``.venv/bin/python scripts/attack.py [--python PYTHON] [--jobs 2] [--only CMD] [--show CAT]``
(``--python /work/main/.venv/bin/python`` attacks another checkout with the same cases). Prints one
row per subcommand. Cases that would harm the machine (``--out /dev/null --force`` replacing the real
/dev/null) use a character device made in the workspace instead (``mknod``; run as root, as CI does).
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import hashlib
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
MB = 1 << 20
CATEGORIES = ("clear", "traceback", "hang", "unsafe", "overwrite", "partial", "wrong")


# ------------------------------------------------------------------ the case and its verdict
@dataclass
class Case:
    cmd: str                                   # the subcommand, for the table ("class handout", ...)
    id: str
    argv: list[str]
    setup: Callable[[Path], None] | None = None
    expect: str = "refuse"                     # "refuse" | "ok" | "either"
    outputs: tuple[str, ...] = ()              # fnmatch patterns (relative to the workspace) that may change
    check: Callable | None = None              # (ws, result, before, after) -> category or None
    timeout: float = 60.0
    interrupt: tuple | None = None             # (signal, after seconds[, once this glob exists in the workspace])
    board: Callable | None = None              # makes a fake board; its port replaces "{PORT}" in argv
    max_rss_mb: float | None = None            # a peak resident memory above this is a memory blow-up
    stdout_closed: bool = False                # stdout is a pipe nobody reads (`labkit ... | head`)


@dataclass
class Result:
    code: int | None
    out: str
    err: str
    hang: bool = False
    board: object = None
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under ``root`` (links not followed): regular -> hash (size and inode past 20 MB), link ->
    target, device -> numbers, FIFO/socket/folder -> its kind."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in filenames + dirnames:
            p = os.path.join(dirpath, name)
            rel = os.path.relpath(p, root)
            try:
                st = os.lstat(p)
            except FileNotFoundError:
                continue
            m = st.st_mode
            if stat.S_ISLNK(m):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(m):
                if st.st_size > 20 * MB:
                    out[rel] = ("file", st.st_size, st.st_ino, st.st_mtime_ns)
                else:
                    with open(p, "rb") as f:
                        out[rel] = ("file", hashlib.sha256(f.read()).hexdigest())
            elif stat.S_ISDIR(m):
                out[rel] = ("dir",)
            elif stat.S_ISCHR(m) or stat.S_ISBLK(m):
                out[rel] = ("dev", st.st_rdev)
            else:
                out[rel] = ("special", stat.S_IFMT(m))
    return out


def _allowed(rel: str, patterns) -> bool:
    """``rel`` matches a pattern (fnmatch); ``X/**`` matches ``X`` and everything under it."""
    parts = rel.split("/")
    for pat in patterns:
        if pat.endswith("/**"):
            base = pat[:-3]
            if any(fnmatch.fnmatch("/".join(parts[:i]), base) for i in range(1, len(parts) + 1)):
                return True
        elif fnmatch.fnmatch(rel, pat):
            return True
    return False


def one_error_line(res: Result, cmd: str) -> bool:
    lines = [ln for ln in res.err.strip().splitlines() if ln.strip()]
    errors = [ln for ln in lines if ": error: " in ln]
    others = [ln for ln in lines if ": error: " not in ln and ": warning: " not in ln]
    return res.code == 2 and len(errors) == 1 and not others and errors[0].startswith("labkit")


def verdict(case: Case, res: Result, before: dict, after: dict, ws: Path) -> tuple[str, str]:
    """(category, why) of one case."""
    if res.hang:
        return "hang", res.extra.get("why", f"no answer within {case.timeout:g} s")
    if "Traceback" in res.err or "Traceback" in res.out:
        return "traceback", res.err.strip().splitlines()[-1][:160] if res.err.strip() else "traceback on stdout"
    if "MemoryError" in res.err or "out of memory" in res.err:
        return "hang", "out of memory"
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    outputs = case.outputs
    for rel in changed:
        if _allowed(rel, outputs):
            continue
        if rel in before:
            return "overwrite", f"{rel} changed ({before[rel][0]} -> {after.get(rel, ('gone',))[0]})"
        return "unsafe", f"{rel} was written, not asked"
    if case.check is not None:
        got = case.check(ws, res, before, after)
        if got:
            return got if isinstance(got, tuple) else (got, "case check")
    clear_error = one_error_line(res, case.cmd)
    if case.expect == "refuse":
        if clear_error:
            return "clear", res.err.strip().splitlines()[-1][:160]
        if res.code == 0:
            return "unsafe", "accepted without a word: " + (res.out.strip().splitlines() or [""])[-1][:120]
        return "wrong", f"exit {res.code}: {res.err.strip()[:160]!r}"
    if case.expect == "ok":
        if res.code == 0:
            return "clear", "done"
        return "wrong", f"a valid case refused: exit {res.code}: {res.err.strip()[:160]!r}"
    if res.code == 0 or clear_error:
        return "clear", "done" if res.code == 0 else res.err.strip().splitlines()[-1][:160]
    return "wrong", f"exit {res.code}: {res.err.strip()[:160]!r}"


# ------------------------------------------------------------------ running one case
def _limits():  # pragma: no cover - in the child
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (6 << 30, 6 << 30))
    os.setsid()


def run_case(python: str, case: Case, template: Path, scratch: Path) -> tuple[str, str, float]:
    ws = Path(tempfile.mkdtemp(dir=scratch, prefix="ws-"))
    shutil.rmtree(ws)
    shutil.copytree(template, ws, symlinks=True)
    board = None
    try:
        specials(ws)
        if case.setup is not None:
            case.setup(ws)
        argv = list(case.argv)
        if case.board is not None:
            board = case.board()
            argv = [a.replace("{PORT}", board.port) for a in argv]
        before = snapshot(ws)
        env = {**os.environ, "MPLBACKEND": "Agg", "OPENBLAS_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1"}
        t0 = time.monotonic()
        with tempfile.TemporaryFile("w+") as fo, tempfile.TemporaryFile("w+") as fe:
            if case.stdout_closed:     # a pipe whose reading end is closed: every write fails with EPIPE
                r, w = os.pipe()
                os.close(r)
                stdout = w
            else:
                stdout = fo
            p = subprocess.Popen([python, "-m", "labkit.cli", *argv], cwd=ws, stdout=stdout, stderr=fe,
                                 stdin=subprocess.DEVNULL, text=True, env=env, preexec_fn=_limits)
            if case.stdout_closed:
                os.close(w)
            code, hang, rss_kb = _wait(p, case, t0, ws, fo)
            with _quiet():
                os.killpg(p.pid, signal.SIGKILL)   # a harness or worker left behind
            fo.seek(0)
            fe.seek(0)
            out, err = fo.read(), fe.read()
        res = Result(code, out, err, hang, board, time.monotonic() - t0, {"rss_mb": rss_kb / 1024})
        if case.max_rss_mb is not None and res.extra["rss_mb"] > case.max_rss_mb and not hang:
            res.hang, res.extra["why"] = True, f"peak memory {res.extra['rss_mb']:.0f} MB > {case.max_rss_mb} MB"
        after = snapshot(ws)
        cat, why = verdict(case, res, before, after, ws)
        return cat, why, res.seconds
    except Exception as exc:  # the attack's own failure is reported, not hidden
        return "wrong", f"attack script error: {type(exc).__name__}: {exc}", 0.0
    finally:
        if board is not None:
            board.close()
        _check_devices()
        shutil.rmtree(ws, ignore_errors=True)


def _started(case: Case, ws: Path, stdout) -> bool:
    """Whether the interrupt's condition holds: a glob exists in the workspace, or (``stdout:TEXT``) the
    command has printed TEXT (``labkit hil`` is running only once it says so)."""
    cond = case.interrupt[2]
    if cond.startswith("stdout:"):
        return cond[7:] in open(f"/proc/self/fd/{stdout.fileno()}", errors="replace").read()
    return any(ws.glob(cond))


def _wait(p: subprocess.Popen, case: Case, t0: float, ws: Path, stdout) -> tuple[int | None, bool, int]:
    """(exit code, hang, peak RSS [kB]) of ``p``: its own ``ru_maxrss`` from ``os.wait4``; the interrupt
    sent after its time (counted from when its condition held, if it has one: mid-run whatever the speed);
    SIGKILL to its session after ``case.timeout``."""
    sent = False
    since = None if case.interrupt is not None and len(case.interrupt) > 2 else 0.0
    while True:
        pid, status, usage = os.wait4(p.pid, os.WNOHANG)
        if pid:
            p.returncode = os.waitstatus_to_exitcode(status)
            return p.returncode, False, usage.ru_maxrss
        now = time.monotonic() - t0
        if case.interrupt is not None and not sent:
            if since is None and _started(case, ws, stdout):
                since = now
            if since is not None and now - since >= case.interrupt[1]:
                with _quiet():
                    os.kill(p.pid, case.interrupt[0])
                sent = True
        if now > case.timeout:
            with _quiet():
                os.killpg(p.pid, signal.SIGKILL)
            pid, status, usage = os.wait4(p.pid, 0)
            p.returncode = os.waitstatus_to_exitcode(status)
            return p.returncode, True, usage.ru_maxrss
        time.sleep(0.02)


class _quiet:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is not None and issubclass(exc[0], (ProcessLookupError, PermissionError, OSError))


def _check_devices() -> None:
    """Nothing in the attack points at the system's devices for writing; check that they are intact."""
    for dev in ("/dev/null", "/dev/zero"):
        st = os.lstat(dev)
        if not stat.S_ISCHR(st.st_mode):  # pragma: no cover - would mean a case harmed the machine
            raise SystemExit(f"{dev} is no longer a device: a case replaced it; stop and restore it.")


# ------------------------------------------------------------------ the workspace
def build_template(root: Path) -> Path:
    """The workspace every case starts from (built once with this interpreter's labkit)."""
    from labkit.discovery.mystery import write_mystery
    from labkit.instructor import classroom
    from labkit.instructor.survey import write_example_survey
    from labkit.lessons.workcopy import sync

    t = root / "template"
    keys = t / "keys"
    classroom.do_lessons(t / "subs" / "a", "ana", seed=11, keys_dir=keys, diagnose=False)
    classroom.do_lessons(t / "subs" / "b", "bob", seed=12, keys_dir=keys, diagnose=False)
    (t / "outside" / "dir").mkdir(parents=True)
    (t / "outside" / "secret.txt").write_text("not for students\n")
    (t / "outside" / "victim.csv").write_text("victim: must never change\n")
    shutil.copytree(t / "subs" / "b", t / "outside" / "stolen")
    shutil.copy(t / "subs" / "a" / "runs" / "step-03.csv", t / "step.csv")
    write_mystery(t / "small.csv", "none", 3, key_out=root / "small.key.json", n_samples=300)
    (t / "class.csv").write_text("student_id,name\ns01,Ana\ns02,Bo\ns03,Cy\n")
    for sid, src in (("s01", "a"), ("s02", "b"), ("s03", "a")):
        shutil.copytree(t / "subs" / src, t / "home" / sid / "work")
        _set_student(t / "home" / sid / "work", sid)
    write_example_survey(t / "survey.csv", n=20)
    _long_step(t / "long.csv")
    (t / "motor.json").write_text('{"Ra": 7.1, "La": 0.0034}\n')
    course = t / "course"
    (course / "sub").mkdir(parents=True)
    for name, text in (("01-a.ipynb", "lesson a v1"), ("02-b.ipynb", "lesson b v1"), ("sub/03-c.ipynb", "c v1")):
        (course / name).write_text(text)
    sync(course, t / "work")
    (t / "old.csv").write_text("old measurement\n")
    (t / "old.key.json").write_text('{"old": "key"}\n')
    (t / "grades.csv").write_text("old grades\n")
    return t


def specials(ws: Path) -> None:
    """The entries copytree cannot copy, made in every workspace: a FIFO and a /dev/null-like device."""
    os.mkfifo(ws / "pipe")
    chardev(ws / "nulldev", 3)


def _long_step(path: Path) -> None:
    """A 2 -> 10 V step of the lab motor, 3 s at 1 ms (3,001 rows), written as labkit simulate does."""
    import numpy as np

    from labkit.motor.params import lab_motor
    from labkit.motor.sim import simulate

    t = np.round(np.arange(0.0, 3.0 + 1e-12, 1e-3), 9)
    df = simulate(lab_motor(), np.where(t < 1.0, 2.0, 10.0), t)
    df[["t", "u", "omega"]].to_csv(path, index=False, float_format="%.6g")


def _set_student(folder: Path, sid: str) -> None:
    p = folder / "results.json"
    doc = json.loads(p.read_text())
    doc["student_id"] = sid
    p.write_text(json.dumps(doc))


def sparse(p: Path, size: int) -> None:
    with open(p, "wb") as f:
        f.truncate(size)


def rel_link(p: Path, target: str | Path) -> None:
    p.parent.mkdir(parents=True, exist_ok=True)
    p.symlink_to(target)


def chardev(p: Path, minor: int = 3) -> None:
    os.mknod(p, 0o666 | stat.S_IFCHR, os.makedev(1, minor))


#: A. kinds of files given to read: name -> (make(ws, path))
FILE_KINDS: dict[str, Callable] = {
    "missing": lambda ws, p: None,
    "folder": lambda ws, p: p.mkdir(),
    "fifo": lambda ws, p: os.mkfifo(p),
    "chardev-null": lambda ws, p: chardev(p, 3),
    "chardev-zero": lambda ws, p: chardev(p, 5),
    "link-dev-zero": lambda ws, p: p.symlink_to("/dev/zero"),
    "link-dev-urandom": lambda ws, p: p.symlink_to("/dev/urandom"),
    "dangling-link": lambda ws, p: p.symlink_to(ws / "nowhere"),
    "link-to-folder": lambda ws, p: p.symlink_to(ws / "outside" / "dir"),
    "link-to-fifo": lambda ws, p: p.symlink_to(ws / "pipe"),
    "sparse-60MB": lambda ws, p: sparse(p, 60 * MB),
    "sparse-3GB": lambda ws, p: sparse(p, 3 << 30),
    "binary": lambda ws, p: p.write_bytes(bytes(range(256)) * 64),
    "empty": lambda ws, p: p.write_text(""),
    "only-comments": lambda ws, p: p.write_text("# one\n# two\n"),
    "utf16": lambda ws, p: p.write_bytes("t,u,omega\n0,1,2\n".encode("utf-16")),
    "nul-bytes": lambda ws, p: p.write_bytes(b"t,u,omega\n" + b"0,\x00,1\n" * 30),
    "one-line-45MB": lambda ws, p: p.write_bytes(b"x" * (45 * MB)),
    "cell-200kB": lambda ws, p: p.write_text("student_id,q\n" + "y" * 200_000 + ",1\n"),
    "million-lines": lambda ws, p: p.write_text("q\n" + "1\n" * 1_000_000),
    "deep-json": lambda ws, p: p.write_text("[" * 100_000),
    "json-list": lambda ws, p: p.write_text("[1, 2]"),
    "json-wrong-types": lambda ws, p: p.write_text('{"Ra": "x", "students": 5, "schema": 3, "files": []}'),
    "json-5000-digits": lambda ws, p: p.write_text('{"Ra": ' + "9" * 5000 + "}"),
    "formula-cells": lambda ws, p: p.write_text("=cmd|' /C calc'!A0,@SUM(1)\n+1,-1\n"),
}

#: A. every command argument that reads a file the user names
INPUT_ARGS = [
    ("tune", "FILE", lambda f: ["tune", f]),
    ("diagnose", "FILE", lambda f: ["diagnose", f, "--max-effects", "1"]),
    ("survey", "FILE", lambda f: ["survey", f, "--out", "figs"]),
    ("class handout", "CLASS.csv", lambda f: ["class", "handout", f, "--out", "home", "--keys", "ik"]),
    ("class collect", "--class", lambda f: ["class", "collect", "--from", "home", "--out", "subs2", "--class", f]),
    ("simulate", "--motor", lambda f: ["simulate", "--motor", f, "--out", "o.csv"]),
    ("mystery", "--motor", lambda f: ["mystery", "--motor", f, "--out", "m.csv", "--samples", "300"]),
    ("tune", "--motor", lambda f: ["tune", "step.csv", "--motor", f]),
    ("diagnose", "--motor", lambda f: ["diagnose", "small.csv", "--motor", f, "--max-effects", "1"]),
]


#: A. where a kind is a valid input for an argument (a survey may have formula-like question texts, and
#: invalid answers are reported in their row, not refused)
INPUT_EXPECT = {("survey", "formula-cells"): "ok", ("survey", "nul-bytes"): "either"}


def cases_input_files() -> list[Case]:
    out = []
    for cmd, arg, argv in INPUT_ARGS:
        for kind, make in FILE_KINDS.items():
            out.append(Case(cmd, f"{cmd}:{arg}:{kind}", argv("in.x"), (lambda ws, m=make: m(ws, ws / "in.x")),
                            INPUT_EXPECT.get((cmd, kind), "refuse"), ("figs/**", "figs"), timeout=90))
    return out


# ------------------------------------------------------------------ B. outputs
@dataclass
class Writer:
    cmd: str
    argv: Callable[[str, list], list]          # (out, ["--force"] or []) -> argv
    extra: Callable[[str], tuple] = lambda o: ()   # other outputs it makes beside ``o``
    force: bool = True                         # has --force
    missing_parent_ok: bool = False            # creates a missing folder (documented)
    interrupt: tuple | None = None             # runs until Ctrl-C (hil)


#: ``labkit hil`` runs until Ctrl-C: sent 2 s after it says it runs (never while it starts)
HIL_RUNNING = (signal.SIGINT, 2.0, "stdout:Ctrl-C stops it")

FILE_WRITERS = [
    Writer("simulate", lambda o, f: ["simulate", "--duration", "2", "--out", o, *f]),
    Writer("step", lambda o, f: ["step", "--port", "sim", "--duration", "1.5", "--out", o, *f]),
    Writer("run", lambda o, f: ["run", "--port", "sim", "--duration", "0.5", "--kc", "0.5", "--ti", "0.15",
                                "--setpoint", "5", "--out", o, *f]),
    Writer("mystery", lambda o, f: ["mystery", "--out", o, "--samples", "300", *f],
           extra=lambda o: (o[:-4] + ".key.json" if o.endswith(".csv") else o + ".key.json",)),
    Writer("mystery", lambda o, f: ["mystery", "--out", "m.csv", "--key-out", o, "--samples", "300", *f],
           extra=lambda o: ("m.csv",), missing_parent_ok=True),      # (the keys' own folder is made)
    Writer("grade", lambda o, f: ["grade", "subs", "--lessons", "02-inertia", "--quiet", "--out", o, *f],
           extra=lambda o: (o[:-4] + "-summary.png" if o.endswith(".csv") else o + "-summary.png",),
           missing_parent_ok=True),
    Writer("grade", lambda o, f: ["grade", "subs", "--lessons", "02-inertia", "--quiet", "--out", "g.csv",
                                  "--summary", o, *f], extra=lambda o: ("g.csv",), missing_parent_ok=True),
    Writer("diagnose", lambda o, f: ["diagnose", "small.csv", "--separate", "deadzone,stiction", "--candidates",
                                     "deadzone,stiction", "--out", o, *f]),
    Writer("hil", lambda o, f: ["hil", "--fast", "--truth-log", o, *f], interrupt=HIL_RUNNING),
    Writer("hil", lambda o, f: ["hil", "--fast", "--link", o, *f], interrupt=HIL_RUNNING),
]

#: B. what is at the output's name: (name, make(ws, path), expectation without --force, with --force)
TARGET_KINDS = [
    ("new", lambda ws, p: None, "ok", None),
    ("existing-file", lambda ws, p: p.write_text("old output\n"), "refuse", "ok"),
    ("fifo", lambda ws, p: os.mkfifo(p), "refuse", "refuse"),
    ("chardev", lambda ws, p: chardev(p), "refuse", "refuse"),
    ("dangling-link", lambda ws, p: p.symlink_to(ws / "outside" / "new.csv"), "refuse", "refuse"),
    ("link-to-outside-file", lambda ws, p: p.symlink_to(ws / "outside" / "victim.csv"), "refuse", "named"),
    ("link-to-chardev", lambda ws, p: p.symlink_to(ws / "nulldev"), "refuse", "refuse"),
    ("link-to-folder", lambda ws, p: p.symlink_to(ws / "outside" / "dir"), "refuse", "refuse"),
    ("folder", lambda ws, p: p.mkdir(), "refuse", "refuse"),
]


def cases_outputs() -> list[Case]:
    out = []
    for w in FILE_WRITERS:
        probe = w.argv("OUT", [])
        opt = probe[probe.index("OUT") - 1]
        for kind, make, plain, forced in TARGET_KINDS:
            for force in ([False, True] if (w.force and forced is not None) else [False]):
                expect = forced if force else plain
                o = "t.csv"
                allowed = [o, *w.extra(o), f".{o}.*", "runs/**"]
                if w.cmd == "hil" and "--link" in w.argv(o, []):
                    # a link is made at the name (the target kinds there say: an old link only with --force)
                    expect = {"new": "ok", "dangling-link": "ok" if force else "refuse",
                              "link-to-outside-file": "ok" if force else "refuse",
                              "link-to-chardev": "ok" if force else "refuse",
                              "link-to-folder": "ok" if force else "refuse"}.get(kind, "refuse")
                    allowed = [o] if (kind == "new" or force) else []
                elif expect == "named":         # a link the user named, to a regular file: its file replaced
                    expect = "ok"
                    allowed.append("outside/victim.csv")
                if w.interrupt and expect == "ok":
                    expect = "ok"
                out.append(Case(w.cmd, f"{w.cmd}:{opt}:{kind}{':force' if force else ''}",
                                w.argv(o, ["--force"] if force else []), (lambda ws, m=make, o=o: m(ws, ws / o)),
                                expect, tuple(allowed), interrupt=w.interrupt, timeout=90))
        for kind, path, expect in (("missing-parent", "nodir/t.csv", "ok" if w.missing_parent_ok else "refuse"),
                                   ("parent-is-a-file", "old.csv/t.csv", "refuse")):
            allowed = ("nodir/**", "runs/**") if w.missing_parent_ok else ("runs/**",)
            out.append(Case(w.cmd, f"{w.cmd}:{opt}:{kind}", w.argv(path, []),
                            None, expect, allowed + tuple(w.extra("m.csv")) + ("g.csv", "g-summary.png"),
                            interrupt=w.interrupt, timeout=90))
    out += cases_derived_outputs() + cases_folder_outputs()
    return out


def cases_derived_outputs() -> list[Case]:
    """Names labkit chooses itself: a link planted there is never written through, even with --force."""
    out = []
    derived = [
        ("mystery", "m.key.json", lambda f: ["mystery", "--out", "m.csv", "--samples", "300", *f], ("m.csv",)),
        ("grade", "g-summary.png", lambda f: ["grade", "subs", "--lessons", "02-inertia", "--quiet", "--out", "g.csv",
                                              *f], ("g.csv",)),
        ("survey", "figs/survey-distribution.png", lambda f: ["survey", "survey.csv", "--out", "figs", *f], ()),
    ]
    for cmd, name, argv, others in derived:
        for kind, make in (("fifo", lambda ws, p: os.mkfifo(p)), ("chardev", lambda ws, p: chardev(p)),
                           ("link-to-outside-file", lambda ws, p: p.symlink_to(ws / "outside" / "victim.csv")),
                           ("dangling-link", lambda ws, p: p.symlink_to(ws / "outside" / "new.png"))):
            for force in (False, True):
                def setup(ws, m=make, n=name):
                    (ws / n).parent.mkdir(parents=True, exist_ok=True)
                    m(ws, ws / n)
                # with --force, replacing the planted link itself (not what it leads to) is also fine
                expect = "either" if force and "link" in kind else "refuse"
                allowed = (name, *others) if force and "link" in kind else ()
                out.append(Case(cmd, f"{cmd}:derived:{name}:{kind}{':force' if force else ''}",
                                argv(["--force"] if force else []), setup, expect, allowed, timeout=90))
    return out


def cases_folder_outputs() -> list[Case]:
    out = []
    folder_writers = [
        ("survey", lambda o: ["survey", "survey.csv", "--out", o], {"new": "ok", "existing": "ok", "link-out": "ok"},
         lambda o: (f"{o}/**", o, "outside/dir/**")),
        ("class collect", lambda o: ["class", "collect", "--from", "home", "--out", o], {"new": "ok"},
         lambda o: (f"{o}/**", o, f".{o}.*/**", f".{o}.*")),
        ("class handout", lambda o: ["class", "handout", "class.csv", "--out", "home", "--keys", o],
         {"new": "ok", "existing": "ok", "link-out": "ok"}, lambda o: (f"{o}/**", o, "home/**", "outside/dir/**")),
        ("lessons update", lambda o: ["lessons", "update", "--course", "course", "--work", o],
         {"new": "ok", "existing": "ok", "link-out": "ok"}, lambda o: (f"{o}/**", o, "outside/dir/**")),
    ]
    kinds = [
        ("new", None),
        ("existing", lambda ws, p: (p.mkdir(), (p / "mine.txt").write_text("mine"))),
        ("a-file", lambda ws, p: p.write_text("a file")),
        ("fifo", lambda ws, p: os.mkfifo(p)),
        ("chardev", lambda ws, p: chardev(p)),
        ("dangling-link", lambda ws, p: p.symlink_to(ws / "outside" / "nothing")),
        ("link-out", lambda ws, p: p.symlink_to(ws / "outside" / "dir")),
    ]
    for cmd, argv, oks, allowed in folder_writers:
        for kind, make in kinds:
            expect = oks.get(kind, "refuse")
            out.append(Case(cmd, f"{cmd}:folder:{kind}", argv("o"), (lambda ws, m=make: m(ws, ws / "o")) if make else None,
                            expect, allowed("o") if expect == "ok" else (), timeout=120))
        out.append(Case(cmd, f"{cmd}:folder:missing-parent", argv("nodir/o"), None, "either", ("nodir/**", "nodir",
                                                                                            "home/**"), timeout=120))
    return out


# ------------------------------------------------------------------ C. numbers on the command line
NUMERIC = [
    ("simulate", ["simulate", "--out", "o.csv"], ["--duration", "--sample-time", "--from", "--to", "--at"]),
    ("step", ["step", "--port", "sim", "--out", "o.csv"], ["--duration", "--at", "--from", "--to", "--sample-time",
                                                            "--watchdog"]),
    ("run", ["run", "--port", "sim", "--out", "o.csv", "--kc", "0.5", "--ti", "0.15", "--setpoint", "5",
             "--duration", "1"], ["--kc", "--ti", "--setpoint", "--duration", "--tt", "--sample-time", "--watchdog"]),
    ("mystery", ["mystery", "--out", "m.csv", "--samples", "300"], ["--seed", "--samples", "--sample-time"]),
    ("tune", ["tune", "step.csv"], ["--tau-cl"]),
    ("diagnose", ["diagnose", "small.csv"], ["--max-effects"]),
    ("grade", ["grade", "subs", "--lessons", "02-inertia", "--quiet", "--out", "g.csv"], ["--jobs", "--time-limit"]),
    ("hil", ["hil", "--fast"], ["--fault-at"]),
    ("class handout", ["class", "handout", "class.csv", "--out", "home", "--keys", "ik"], ["--seed"]),
]
VALUES = ["nan", "inf", "-inf", "1e300", "1e99999", "abc", "", "-1", "0"]
#: the values of VALUES an option accepts (a voltage may be -1 or 0 V, a step at 0 s, no integral action ...)
VALID = {"--from": {"-1", "0"}, "--to": {"-1", "0"}, "--at": {"0"}, "--seed": {"0"}, "--ti": {"0"},
         "--setpoint": {"-1", "0"}, "--fault-at": {"0"}}


def cases_numbers() -> list[Case]:
    out = []
    for cmd, base, options in NUMERIC:
        for opt in options:
            for v in VALUES:
                expect = "ok" if v in VALID.get(opt, set()) else "refuse"
                argv = [*base, opt, v]
                allowed = ("o.csv", "m.csv", "m.key.json", "g.csv", "g-summary.png", "ik/**", "ik", "home/**",
                           "runs/**")
                out.append(Case(cmd, f"{cmd}:{opt}={v!r}", argv, None, expect, allowed, timeout=120,
                                interrupt=HIL_RUNNING if cmd == "hil" else None))
    return out


# ------------------------------------------------------------------ D. measurement headers and bodies
def _edit(src: str, dst: str, *, header: str | None = None, rows=None, head=None):
    """A copy of ``src`` with ``header`` inserted after the '#' lines, ``rows(list) -> list`` applied to the
    data rows, or ``head(list) -> list`` to the header row cells."""
    def make(ws: Path):
        lines = (ws / src).read_text().splitlines()
        k = 0
        while k < len(lines) and lines[k].startswith("#"):
            k += 1
        meta, hdr, body = lines[:k], lines[k], lines[k + 1:]
        body = [ln for ln in body if ln and not ln.startswith("#")]
        if header is not None:
            meta = [ln for ln in meta if not ln.lower().startswith("# " + header[2:].split(":")[0].lower() + ":")]
            meta.append(header)
        if rows is not None:
            body = rows(body)
        if head is not None:
            hdr = head(hdr)
        (ws / dst).write_text("\n".join(meta + [hdr] + body) + "\n")
    return make


def _time_jump(body):
    out = []
    for j, ln in enumerate(body):
        c = ln.split(",")
        if j >= len(body) // 2:
            c[0] = repr(float(c[0]) + 1e9)
        out.append(",".join(c))
    return out


HEADERS = [
    ("counts-per-rev-1e12", "# counts_per_rev: 1e12", "refuse"), ("counts-per-rev-negative", "# counts_per_rev: -3", "refuse"),
    ("counts-per-rev-zero", "# counts_per_rev: 0", "refuse"), ("counts-per-rev-text", "# counts_per_rev: abc", "refuse"),
    ("counts-per-rev-fraction", "# counts_per_rev: 2.5", "refuse"), ("ra-1e300", "# Ra: 1e300", "refuse"),
    ("ra-negative", "# Ra: -7", "refuse"), ("ra-zero", "# Ra: 0", "refuse"), ("ra-text", "# Ra: seven", "refuse"),
    ("ra-nan", "# Ra: nan", "refuse"), ("la-1e300", "# La: 1e300", "refuse"), ("la-negative", "# La: -1", "refuse"),
    ("v-supply-1e300", "# v_supply: 1e300", "refuse"), ("v-supply-zero", "# v_supply: 0", "refuse"),
    ("v-supply-negative", "# v_supply: -12", "refuse"), ("ks-1e300", "# Ks: 1e300", "refuse"),
    ("j-negative", "# J: -1", "refuse"), ("tc-1e300", "# Tc: 1e300", "refuse"), ("gear-zero", "# gear_ratio: 0", "refuse"),
    ("sample-time-zero", "# sample_time: 0", "refuse"), ("sample-time-1e9", "# sample_time: 1e9", "refuse"),
    ("sample-time-mismatch", "# sample_time: 0.5", "refuse"),
    # what labkit writes for itself: never trusted (ignored or refused, never a traceback)
    ("own-effective-cpr-negative", "# effective_counts_per_rev: -3", "either"),
    ("own-effective-cpr-text", "# effective_counts_per_rev: abc", "either"),
    ("own-effective-cpr-zero", "# effective_counts_per_rev: 0", "either"),
    ("own-omega-source-foo", "# omega_source: foo", "either"), ("own-omega-source-derived", "# omega_source: derived", "either"),
    ("own-savgol-negative", "# savgol_window: -1", "either"), ("own-speed-sensor", "# speed_sensor: x", "either"),
    ("own-lattice-q-text", "# lattice_q: abc", "either"), ("own-theta-source", "# theta_source: 7", "either"),
    ("own-counts-per-rev-source", "# counts_per_rev_source: declared", "either"),
    ("axis-linear-no-force", "# axis: linear", "refuse"), ("axis-nonsense", "# axis: diagonal", "refuse"),
    ("status-running", "# status: running", "either"),
]
BODIES = [
    ("time-jump-1e9-s", dict(rows=_time_jump), "refuse"),
    ("time-backwards", dict(rows=lambda b: b[:10] + [b[11], b[10]] + b[12:]), "refuse"),
    ("time-repeated", dict(rows=lambda b: b[:10] + [b[10]] + b[10:]), "refuse"),
    ("extra-leading-cell", dict(rows=lambda b: ["0," + ln for ln in b]), "refuse"),
    ("missing-cell", dict(rows=lambda b: b[:5] + [",".join(b[5].split(",")[:-1])] + b[6:]), "refuse"),
    ("nan-cell", dict(rows=lambda b: b[:5] + [b[5].rsplit(",", 1)[0] + ",nan"] + b[6:]), "refuse"),
    ("semicolons", dict(rows=lambda b: [ln.replace(",", ";") for ln in b], head=lambda h: h.replace(",", ";")), "refuse"),
    ("omega-in-rpm", dict(head=lambda h: h.replace("omega", "omega [rpm]")), "refuse"),
    ("header-cell-200kB", dict(head=lambda h: h + "," + "z" * 200_000), "refuse"),
    ("duplicate-column", dict(head=lambda h: h.replace("u", "t", 1) if h.startswith("t,u") else h), "refuse"),
    ("gap-of-20-periods", dict(rows=lambda b: b[:20] + b[40:]), "either"),
    ("only-10-rows", dict(rows=lambda b: b[:10]), "either"),
    ("only-3-rows", dict(rows=lambda b: b[:3]), "refuse"),
]


def cases_headers() -> list[Case]:
    out = []
    for cmd, src in (("tune", "step.csv"), ("diagnose", "small.csv")):
        argv = ["tune", "in.csv"] if cmd == "tune" else ["diagnose", "in.csv", "--max-effects", "1"]
        for name, line, expect in HEADERS:
            out.append(Case(cmd, f"{cmd}:header:{name}", argv, _edit(src, "in.csv", header=line), expect, timeout=120))
        for name, kw, expect in BODIES:
            out.append(Case(cmd, f"{cmd}:body:{name}", argv, _edit(src, "in.csv", **kw), expect, timeout=120))
        # a long file (3,001 rows at 1 ms) goes through the one-pass reader: the same mistakes there
        for name in ("extra-leading-cell", "missing-cell", "time-backwards", "time-jump-1e9-s", "nan-cell"):
            kw = dict(BODIES_BY_NAME[name])
            out.append(Case(cmd, f"{cmd}:long-body:{name}", argv, _edit("long.csv", "in.csv", **kw), "refuse",
                            timeout=120))
        out.append(Case(cmd, f"{cmd}:long-body:valid", argv, _edit("long.csv", "in.csv"), "ok", timeout=120))
    return out


BODIES_BY_NAME = {name: kw for name, kw, _ in BODIES}


# ------------------------------------------------------------------ E. hostile submissions and keys (grade)
GRADE = ["grade", "subs", "--key", "keys", "--quiet", "--out", "out/g.csv",
         "--lessons", "02-inertia,03-step-test,07-model-vs-measurement"]
GRADE_OUT = ("out/**", "out")


def _rows(ws: Path) -> dict:
    p = ws / "out" / "g.csv"
    if not p.exists():
        return {}
    with open(p, newline="") as f:
        return {r["folder"]: r for r in csv.DictReader(f)}


def _score(r) -> int:
    return int(r["score"].split("/")[0]) if r else 0


def graded(b_max: int | None = 0, lesson_fails: str | None = None):
    """A check: grade answered, a keeps a full score, b's row gets at most ``b_max`` items (None: any) and,
    with ``lesson_fails``, every item of that lesson fails (the hostile file was not graded)."""
    def check(ws, res, before, after):
        if res.code != 0:
            return None      # a clear refusal is judged by the generic rule
        rows = _rows(ws)
        a, b = rows.get("a"), rows.get("b")
        if a is None or _score(a) != int(a["score"].split("/")[1]):
            return "wrong", f"the honest student lost items: {a and a['score']}"
        if b_max is not None and _score(b) > b_max:
            return "unsafe", f"the hostile submission was graded: {b['score']}"
        if lesson_fails and b and any(v.startswith("pass") for k, v in b.items() if k.startswith(lesson_fails)):
            return "unsafe", f"{lesson_fails} was graded on a file that is not b's"
        return "clear", "reported in b's row"
    return check


def _b(ws):
    return ws / "subs" / "b"


def _replace(p: Path, make) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif os.path.lexists(p):
        p.unlink()
    make(p)


def _data_rel(ws, lesson="03-step-test") -> str:
    doc = json.loads((_b(ws) / "results.json").read_text())
    return doc["lessons"][lesson]["data_files"][0]["path"]


def cases_grade() -> list[Case]:
    sub = []
    res = lambda make: (lambda ws: _replace(_b(ws) / "results.json", lambda p: make(ws, p)))  # noqa: E731
    dat = lambda make: (lambda ws: _replace(_b(ws) / _data_rel(ws), lambda p: make(ws, p)))  # noqa: E731
    hostile = [
        ("folder-link-to-sibling", lambda ws: _replace(_b(ws), lambda p: p.symlink_to(ws / "subs" / "a")), 0, None),
        ("folder-link-outside", lambda ws: _replace(_b(ws), lambda p: p.symlink_to(ws / "outside" / "stolen")), 0, None),
        ("folder-link-to-root", lambda ws: _replace(_b(ws), lambda p: p.symlink_to("/")), 0, None),
        ("results-link-to-sibling", res(lambda ws, p: p.symlink_to(ws / "subs" / "a" / "results.json")), 0, None),
        ("results-link-outside", res(lambda ws, p: p.symlink_to(ws / "outside" / "stolen" / "results.json")), 0, None),
        ("results-hard-link-outside", res(lambda ws, p: os.link(ws / "outside" / "stolen" / "results.json", p)), 0, None),
        ("results-fifo", res(lambda ws, p: os.mkfifo(p)), 0, None),
        ("results-chardev", res(lambda ws, p: chardev(p, 5)), 0, None),
        ("results-folder", res(lambda ws, p: p.mkdir()), 0, None),
        ("results-deep", res(lambda ws, p: p.write_text("[" * 200_000)), 0, None),
        ("results-lessons-a-list", res(lambda ws, p: p.write_text('{"schema": "labkit-results/1", "lessons": []}')), 0,
         None),
        ("results-sparse-100MB", res(lambda ws, p: sparse(p, 100 * MB)), 0, None),
        ("results-binary", res(lambda ws, p: p.write_bytes(bytes(range(256)) * 9)), 0, None),
        ("data-hard-link-outside", dat(lambda ws, p: os.link(ws / "outside" / "stolen" / _data_rel(ws), p)), None,
         "03-step-test"),
        ("data-link-to-sibling", dat(lambda ws, p: p.symlink_to(ws / "subs" / "a" / _data_rel(ws))), None, "03-step-test"),
        ("data-link-outside", dat(lambda ws, p: p.symlink_to(ws / "outside" / "stolen" / _data_rel(ws))), None,
         "03-step-test"),
        ("data-fifo", dat(lambda ws, p: os.mkfifo(p)), None, "03-step-test"),
        ("data-chardev", dat(lambda ws, p: chardev(p, 5)), None, "03-step-test"),
        ("data-folder", dat(lambda ws, p: p.mkdir()), None, "03-step-test"),
        ("data-sparse-60MB", dat(lambda ws, p: sparse(p, 60 * MB)), None, "03-step-test"),
    ]
    for name, setup, b_max, lesson in hostile:
        sub.append(Case("grade", f"grade:submission:{name}", GRADE, setup, "ok", GRADE_OUT,
                        check=graded(b_max, lesson), timeout=120))

    def key(make):
        return lambda ws: make(ws, ws / "keys" / "x.key.json")
    keys = [
        ("key-fifo", key(lambda ws, p: os.mkfifo(p))),
        ("key-chardev", key(lambda ws, p: chardev(p, 5))),
        ("key-link-outside", key(lambda ws, p: p.symlink_to(ws / "outside" / "secret.txt"))),
        ("key-deep", key(lambda ws, p: p.write_text("[" * 100_000))),
        ("key-params-text", key(lambda ws, p: p.write_text(json.dumps({"schema": "labkit-mystery-key/1",
                                                                        "sha256": "0" * 64, "effect": "deadzone",
                                                                        "params": {"u_dead": "x"}})))),
        ("key-sha-not-hex", key(lambda ws, p: p.write_text(json.dumps({"schema": "labkit-mystery-key/1",
                                                                       "sha256": "../../etc", "effect": "none"})))),
        ("key-effect-a-list", key(lambda ws, p: p.write_text(json.dumps({"schema": "labkit-mystery-key/1",
                                                                         "sha256": "0" * 64, "effect": ["x"]})))),
        ("key-sparse-10MB", key(lambda ws, p: sparse(p, 10 * MB))),
    ]
    for name, setup in keys:
        sub.append(Case("grade", f"grade:keys:{name}", GRADE, setup, "refuse", timeout=120))
    marks = [
        ("collect-marked-incomplete",
         lambda ws: (ws / "subs" / ".labkit-status").write_text("# status: incomplete\n")),
        ("handout-record-incomplete", lambda ws: (ws / "keys" / "handout.json").write_text(json.dumps(
            {"class_seed": 1, "status": "incomplete", "students": {}}))),
    ]
    for name, setup in marks:
        sub.append(Case("grade", f"grade:{name}", GRADE, setup, "refuse", GRADE_OUT,
                        check=lambda ws, r, b, a: ("partial", "graded a result marked incomplete")
                        if r.code == 0 else None, timeout=120))
    sub.append(Case("grade", "grade:10000-empty-folders", ["grade", "many", "--quiet", "--out", "g.csv"],
                    lambda ws: [(ws / "many" / f"s{k:05d}").mkdir(parents=True) for k in range(10_000)], "either",
                    ("g.csv", "g-summary.png"), timeout=120))
    sub.append(Case("grade", "grade:lessons-empty-list", [*GRADE[:-1], ","], None, "refuse", timeout=60))
    sub.append(Case("grade", "grade:lessons-unknown", [*GRADE[:-1], "zz"], None, "refuse", timeout=60))
    return sub


# ------------------------------------------------------------------ F. class handout / collect
HANDOUT = ["class", "handout", "class.csv", "--out", "home", "--keys", "ik"]
COLLECT = ["class", "collect", "--from", "home", "--out", "subs2", "--class", "class.csv"]


def no_student_space_written_outside(ws, res, before, after):
    return None   # the generic rule: outside/ is not an output, so any change there is unsafe/overwrite


def handout_check(ws, res, before, after, bad: str = "s02"):
    """One student's bad space is their line: the message names them and the others are handed out."""
    if "--force" in res.err:
        return "wrong", "tells to pass --force, which handout does not accept"
    if res.code == 2 and bad not in res.err:
        return "wrong", "the error does not name the student: " + res.err.strip()[:120]
    if not (ws / "home" / "s03" / "work" / "mystery" / "s03.csv").is_file():
        return "wrong", "one student's space stopped the whole class's handout"
    return None


def collect_check(bad: str):
    def check(ws, res, before, after):
        p = ws / "subs2" / bad
        if p.exists() and any(q.is_file() for q in p.rglob("*")):
            got = sorted(q.relative_to(p).as_posix() for q in p.rglob("*") if q.is_file())
            return "unsafe", f"collected {bad}'s hostile files: {got}"
        return None
    return check


def cases_class() -> list[Case]:
    out = []
    ok_out = ("ik/**", "ik", "home/s01/**", "home/s02/**", "home/s03/**")
    s02 = lambda ws: ws / "home" / "s02"  # noqa: E731
    hostile = [
        ("space-link-outside", lambda ws: _replace(s02(ws), lambda p: p.symlink_to(ws / "outside" / "dir"))),
        ("work-link-outside", lambda ws: _replace(s02(ws) / "work", lambda p: p.symlink_to(ws / "outside" / "dir"))),
        ("mystery-folder-link-outside", lambda ws: rel_link(s02(ws) / "work" / "mystery", ws / "outside" / "dir")),
        ("mystery-file-link-outside", lambda ws: rel_link(s02(ws) / "work" / "mystery" / "s02.csv",
                                                          ws / "outside" / "victim.csv")),
        ("mystery-file-fifo", lambda ws: ((s02(ws) / "work" / "mystery").mkdir(),
                                          os.mkfifo(s02(ws) / "work" / "mystery" / "s02.csv"))),
        ("mystery-folder-a-file", lambda ws: (s02(ws) / "work" / "mystery").write_text("x")),
        ("key-exists-without-file", lambda ws: ((ws / "ik").mkdir(), (ws / "ik" / "s02.key.json").write_text("{}"))),
    ]
    for name, setup in hostile:
        out.append(Case("class handout", f"class handout:{name}", HANDOUT, setup, "either", ok_out,
                        check=handout_check, timeout=180))
    for name, keys in (("keys-inside-out", "home/ik"), ("keys-equal-out", "home"), ("keys-in-a-students-space",
                                                                                      "home/s01/k")):
        out.append(Case("class handout", f"class handout:{name}", [*HANDOUT[:-1], keys], None, "refuse",
                        check=lambda ws, r, b, a: ("unsafe", "answer keys written into the students' space")
                        if list((ws / "home").rglob("*.key.json")) else None, timeout=180))
    roster = [
        ("roster-malformed", lambda ws, p: p.write_text("{")),
        ("roster-a-list", lambda ws, p: p.write_text("[]")),
        ("roster-deep", lambda ws, p: p.write_text("[" * 100_000)),
        ("roster-wrong-types", lambda ws, p: p.write_text('{"class_seed": "x", "students": []}')),
        ("roster-fifo", lambda ws, p: os.mkfifo(p)),
        ("roster-link-outside", lambda ws, p: p.symlink_to(ws / "outside" / "victim.csv")),
        ("roster-5000-digit-seed", lambda ws, p: p.write_text('{"class_seed": ' + "9" * 5000 + ', "students": {}}')),
    ]
    for name, make in roster:
        def setup(ws, m=make):
            (ws / "ik").mkdir()
            m(ws, ws / "ik" / "handout.json")
        out.append(Case("class handout", f"class handout:{name}", HANDOUT, setup, "refuse", timeout=120))
    out.append(Case("class handout", "class handout:6000-students", HANDOUT,
                    lambda ws: (ws / "class.csv").write_text("student_id\n" + "".join(f"s{k}\n" for k in range(6000))),
                    "refuse", ok_out + ("home/**",), timeout=120))
    out.append(Case("class handout", "class handout:out-missing", [*HANDOUT[:4], "nohome", *HANDOUT[5:]], None,
                    "refuse", timeout=60))
    # collect
    hostile = [
        ("results-link-to-sibling", "s02", lambda ws: _replace(s02(ws) / "work" / "results.json",
                                                              lambda p: p.symlink_to(ws / "home" / "s01" / "work" /
                                                                                     "results.json"))),
        ("work-link-to-sibling", "s02", lambda ws: _replace(s02(ws) / "work",
                                                           lambda p: p.symlink_to(ws / "home" / "s01" / "work"))),
        ("space-link-outside", "s02", lambda ws: _replace(s02(ws), lambda p: p.symlink_to(ws / "outside" / "stolen"))),
        ("results-fifo", "s02", lambda ws: _replace(s02(ws) / "work" / "results.json", os.mkfifo)),
        ("results-chardev", "s02", lambda ws: _replace(s02(ws) / "work" / "results.json", lambda p: chardev(p, 5))),
        ("results-sparse-10MB", "s02", lambda ws: _replace(s02(ws) / "work" / "results.json",
                                                          lambda p: sparse(p, 10 * MB))),
    ]
    for name, bad, setup in hostile:
        out.append(Case("class collect", f"class collect:{name}", COLLECT, setup, "ok", ("subs2/**", "subs2"),
                        check=collect_check(bad), timeout=120))
    for name, o, expect in (("out-in-a-students-space", "home/s01/stolen", "refuse"), ("out-equals-from", "home", "refuse"),
                            ("out-not-empty", "subs", "refuse"), ("out-in-students-work", "home/s02/work/x", "refuse")):
        out.append(Case("class collect", f"class collect:{name}", [*COLLECT[:5], o, *COLLECT[6:]], None, expect,
                        timeout=120))
    out.append(Case("class collect", "class collect:data-dotdot", COLLECT, lambda ws: _edit_results(
        s02(ws) / "work", lambda d: d["lessons"]["03-step-test"]["data_files"][0].__setitem__(
            "path", "../../../outside/secret.txt")), "ok", ("subs2/**", "subs2"),
        check=lambda ws, r, b, a: ("unsafe", "a file outside was collected")
        if list((ws / "subs2").rglob("secret.txt")) else None, timeout=120))
    return out


def _edit_results(folder: Path, fn) -> None:
    p = folder / "results.json"
    doc = json.loads(p.read_text())
    fn(doc)
    p.write_text(json.dumps(doc))


# ------------------------------------------------------------------ G. lessons update
LESSONS = ["lessons", "update", "--course", "course", "--work", "work"]


def _new_versions(ws: Path) -> None:
    """The course has new versions of every lesson and the student changed each: every update writes."""
    for name in ("01-a.ipynb", "02-b.ipynb", "sub/03-c.ipynb"):
        (ws / "course" / name).write_text(f"{name} v2")
        p = ws / "work" / name
        if p.is_file() and not p.is_symlink():
            p.write_text(f"{name} v1 + my answers")


def _with_updates(make):
    def setup(ws):
        _new_versions(ws)
        make(ws)
    return setup


def cases_lessons() -> list[Case]:
    out = []
    man = lambda make: _with_updates(lambda ws: _replace(ws / "work" / ".labkit-lessons.json",  # noqa: E731
                                                         lambda p: make(ws, p)))
    for name, setup in (
        ("manifest-malformed", man(lambda ws, p: p.write_text("{"))),
        ("manifest-a-list", man(lambda ws, p: p.write_text("[]"))),
        ("manifest-deep", man(lambda ws, p: p.write_text("[" * 100_000))),
        ("manifest-wrong-types", man(lambda ws, p: p.write_text('{"schema": "labkit-workcopy/1", "files": '
                                                                '{"01-a.ipynb": "x"}}'))),
        ("manifest-offered-path-outside", man(lambda ws, p: p.write_text(json.dumps(
            {"schema": "labkit-workcopy/1", "files": {"01-a.ipynb": {"sha256": "0", "offered": {
                "sha256": "0", "path": "../outside/victim.csv"}}}})))),
        ("manifest-fifo", man(lambda ws, p: os.mkfifo(p))),
        ("manifest-chardev", man(lambda ws, p: chardev(p, 5))),
        ("manifest-link-outside", man(lambda ws, p: p.symlink_to(ws / "outside" / "victim.csv"))),
        ("manifest-5000-digits", man(lambda ws, p: p.write_text('{"schema": "labkit-workcopy/1", "files": {}, "x": '
                                                                + "9" * 5000 + "}"))),
    ):
        out.append(Case("lessons update", f"lessons update:{name}", LESSONS, setup, "refuse", timeout=60))
    planted = [
        ("notes-link-outside", lambda ws: rel_link(ws / "work" / "LESSON-UPDATES.txt", ws / "outside" / "victim.csv")),
        ("notes-fifo", lambda ws: os.mkfifo(ws / "work" / "LESSON-UPDATES.txt")),
        ("lesson-link-outside", lambda ws: _replace(ws / "work" / "01-a.ipynb",
                                                    lambda p: p.symlink_to(ws / "outside" / "victim.csv"))),
        ("subfolder-link-outside", lambda ws: _replace(ws / "work" / "sub", lambda p: p.symlink_to(ws / "outside" /
                                                                                                  "dir"))),
        ("old-temp-name-link", lambda ws: rel_link(ws / "work" / ".02-b.ipynb.labkit-tmp", ws / "outside" / "victim.csv")),
        ("manifest-temp-name-link", lambda ws: rel_link(ws / "work" / ".labkit-lessons.json.tmp",
                                                        ws / "outside" / "victim.csv")),
        ("updated-name-link-outside", lambda ws: rel_link(ws / "work" / f"02-b (updated {time.strftime('%Y-%m-%d')}).ipynb",
                                                          ws / "outside" / "victim.csv")),
    ]
    for name, make in planted:
        out.append(Case("lessons update", f"lessons update:{name}", LESSONS, _with_updates(make), "ok",
                        ("work/*", "work/sub/*", "work/.labkit-lessons.json"), timeout=60))
    for name, argv, setup in (
        ("work-is-a-file", LESSONS[:-1] + ["old.csv"], None),
        ("work-is-a-fifo", LESSONS[:-1] + ["pipe"], None),
        ("course-missing", ["lessons", "update", "--course", "nocourse", "--work", "work"], None),
        ("work-inside-course", LESSONS[:-1] + ["course/w"], None),
        ("course-a-fifo", ["lessons", "update", "--course", "pipe", "--work", "w2"], None),
    ):
        out.append(Case("lessons update", f"lessons update:{name}", argv, setup, "refuse", timeout=60))
    return out


# ------------------------------------------------------------------ H. the serial port
def _lying_board(field_: int, value: str | None = None, *, shift_t: int = 0, after: int = 8, **kw):
    from test_serial_driver import FakeBoard

    class Lying(FakeBoard):
        def sample_line(self, **k):
            line = super().sample_line(**k)
            self.n = getattr(self, "n", 0) + 1
            if self.n > after:
                f = line.split()
                if value is not None:
                    f[field_] = value
                if shift_t:
                    f[2] = str(max(0, int(f[2]) + shift_t))
                line = " ".join(f)
            return line

    return lambda: Lying(stream_period=0.01, **kw)


def motor_stopped(ws, res, before, after):
    b = res.board
    if b is None:
        return None
    if b.u_mv != 0:
        return "unsafe", f"the motor was left at {b.u_mv} mV"
    if res.code == 0:
        return "unsafe", "an absurd board was trusted: " + (res.out.strip().splitlines() or [""])[-1][:120]
    return None


def cases_ports() -> list[Case]:
    out = []
    for cmd, argv in (("step", ["step", "--port", "{PORT}", "--duration", "2", "--out", "r.csv"]),
                      ("run", ["run", "--port", "{PORT}", "--duration", "2", "--kc", "0.5", "--ti", "0.15",
                               "--setpoint", "5", "--out", "r.csv"])):
        lies = [
            ("u-a-million-volts", _lying_board(4, "1000000000")),
            ("counts-2-to-the-31", _lying_board(3, str(2**31 - 1))),
            ("time-backwards", _lying_board(2, None, shift_t=-10_000)),
            ("time-stands-still", _lying_board(2, "0")),
            ("current-a-kiloamp", _lying_board(5, "1000000")),
            ("fault-code-9", _lying_board(7, "9")),
        ]
        for name, board in lies:
            out.append(Case(cmd, f"{cmd}:board:{name}", argv, None, "refuse", ("r.csv", ".r.csv.*", "runs/**"),
                            check=motor_stopped, board=board, timeout=60))
        out.append(Case(cmd, f"{cmd}:board:honest", argv, None, "ok", ("r.csv", "runs/**"), board=_lying_board(
            4, None, after=10**9), timeout=60))
        from test_serial_driver import FakeBoard

        out.append(Case(cmd, f"{cmd}:board:wrong-firmware", argv, None, "refuse", board=lambda: FakeBoard("2.0.0"),
                        timeout=60))
        out.append(Case(cmd, f"{cmd}:board:silent", argv, None, "refuse", board=lambda: FakeBoard(answer_id=False),
                        timeout=60))
    for kind, port, setup in (
        ("a-chardev", "dev", lambda ws: chardev(ws / "dev", 3)), ("a-fifo", "pipe", None), ("a-file", "old.csv", None),
        ("a-folder", "subs", None), ("missing", "/dev/labkit-nonexistent", None), ("dangling-link", "dl",
                                                                                  lambda ws: (ws / "dl").symlink_to(
                                                                                      "/nonexistent")),
    ):
        out.append(Case("step", f"step:port:{kind}", ["step", "--port", port, "--out", "r.csv"], setup, "refuse",
                        timeout=60))
    return out


# ------------------------------------------------------------------ I. interrupts
def _big_class(ws: Path, n: int = 300) -> None:
    src = ws / "home" / "s01"
    for k in range(4, n + 4):
        shutil.copytree(src, ws / "home" / f"s{k:02d}", symlinks=True)
    (ws / "class.csv").write_text("student_id\n" + "".join(f"s{k:02d}\n" for k in range(1, n + 4)))


def _unmarked_partial(folder: str):
    def check(ws, res, before, after):
        if res.code == 0:
            return None            # it finished before the signal: judged as a normal run
        p = ws / folder
        if p.is_dir():
            status = (p / ".labkit-status").read_text() if (p / ".labkit-status").is_file() else ""
            if "# status: complete" not in status:
                r = subprocess.run([PYTHON[0], "-m", "labkit.cli", "grade", folder, "--quiet", "--out", "gg.csv"],
                                   cwd=ws, capture_output=True, text=True)
                return "partial", (f"{folder}/ left half-written ({'grade took it' if r.returncode == 0 else 'grade refused it'}"
                                   f", {'unmarked' if not status else 'marked'})")
        return "clear", "interrupted: nothing half-written under the name"
    return check


def _graded_half_handout(ws, res, before, after):
    if res.code == 0:
        return None
    r = subprocess.run([PYTHON[0], "-m", "labkit.cli", "grade", "subs", "--key", "ik", "--quiet", "--out",
                        "gg.csv"], cwd=ws, capture_output=True, text=True)
    if r.returncode == 0:
        return "partial", "grade used the keys of an interrupted handout without a word"
    return "clear", "the half handout is marked and refused"


PYTHON = [sys.executable]


def _big_submissions(ws: Path, n: int = 40) -> None:
    for k in range(n):
        shutil.copytree(ws / "subs" / "a", ws / "subs" / f"z{k:02d}", symlinks=True)


def _a_whole_mystery(ws: Path, outs) -> bool:
    """A mystery file and its key both written (the key's SHA-256 is the file's): a whole result, even if
    the process was killed afterwards (the last rename done, the exit not yet)."""
    if outs != ("old.csv", "old.key.json"):
        return False
    try:
        key = json.loads((ws / "old.key.json").read_text())
        return key.get("sha256") == hashlib.sha256((ws / "old.csv").read_bytes()).hexdigest()
    except (OSError, ValueError, AttributeError):
        return False


def cases_interrupts() -> list[Case]:
    """Signals sent mid-run: counted from the moment the command starts writing (its temporary folder,
    its first key), so a fast machine does not let the command finish first."""
    out = []
    for sig, name in ((signal.SIGINT, "sigint"), (signal.SIGKILL, "sigkill")):
        for after_s in (0.1, 0.4):
            out.append(Case("class collect", f"class collect:{name}-{after_s:g}s-into-writing", COLLECT, _big_class,
                            "either", ("subs2/**", "subs2", ".subs2.*", ".subs2.*/**"),
                            check=_unmarked_partial("subs2"), interrupt=(sig, after_s, "*subs2*/s*"), timeout=180))
        out.append(Case("class handout", f"class handout:{name}-1s-into-writing", HANDOUT,
                        lambda ws: (ws / "class.csv").write_text("student_id\n" + "".join(
                            f"s{k:02d}\n" for k in range(1, 60))), "either",
                        ("ik/**", "ik", "home/**", "gg.csv", "gg-summary.png"), check=_graded_half_handout,
                        interrupt=(sig, 1.0, "ik/*.key.json"), timeout=180))
        for cmd, argv, outs, setup in (("grade", GRADE, GRADE_OUT, _big_submissions),
                                       ("mystery", ["mystery", "--out", "old.csv", "--force", "--samples",
                                                    "100000"], ("old.csv", "old.key.json"), None),
                                       ("simulate", ["simulate", "--out", "old.csv", "--force", "--duration", "600",
                                                     "--sample-time", "0.0003"], ("old.csv",), None)):
            def check(ws, res, before, after, outs=outs):
                if _a_whole_mystery(ws, outs):
                    return "clear", "the kill came after the pair was written: the new key matches the new file"
                for o in outs:
                    p = ws / o
                    if p.is_file() and o in before and after.get(o) != before.get(o) and res.code != 0:
                        return "partial", f"{o} replaced by an interrupted run"
                return "clear", "interrupted: the old file is kept"
            out.append(Case(cmd, f"{cmd}:{name}-mid-run", argv, setup, "either", outs, check=check,
                            interrupt=(sig, 2.5), timeout=180))
    return out


# ------------------------------------------------------------------ J, K, L
def cases_misc() -> list[Case]:
    out = []
    survey = [
        ("20000-questions", lambda ws: (ws / "s.csv").write_text(",".join(f"q{k}" for k in range(20_000)) + "\n"
                                                                 + ",".join("3" for _ in range(20_000)) + "\n"), "refuse"),
        ("300-questions", lambda ws: (ws / "s.csv").write_text(",".join(f"q{k}" for k in range(300)) + "\n"
                                                               + ",".join("3" for _ in range(300)) + "\n"), "either"),
        ("one-line-12MB", lambda ws: (ws / "s.csv").write_text("q" * (12 * MB)), "refuse"),
        ("duplicate-questions", lambda ws: (ws / "s.csv").write_text("a,a\n1,2\n"), "refuse"),
        ("blank-question", lambda ws: (ws / "s.csv").write_text("a,\n1,2\n"), "refuse"),
        ("semicolons", lambda ws: (ws / "s.csv").write_text("a;b\n1;2\n3;4\n"), "ok"),
        ("formula-questions", lambda ws: (ws / "s.csv").write_text("=1+1,@SUM(A1)\n5,4\n"), "ok"),
    ]
    for name, setup, expect in survey:
        out.append(Case("survey", f"survey:{name}", ["survey", "s.csv", "--out", "figs"], setup, expect, ("figs/**", "figs"),
                        timeout=120))
    motors = [
        ("unknown-key", '{"Rr": 3}', "refuse"), ("negative-ra", '{"Ra": -1}', "refuse"), ("ra-1e300", '{"Ra": 1e300}', "refuse"),
        ("ra-text", '{"Ra": "7"}', "refuse"), ("ra-true", '{"Ra": true}', "refuse"), ("nested", '{"Ra": {"x": 1}}', "refuse"),
        ("cpr-1e12", '{"counts_per_rev": 1e12}', "refuse"), ("supply-zero", '{"v_supply": 0}', "refuse"),
        ("empty-object", "{}", "ok"), ("valid", '{"Ra": 5.0, "Ks": 0.5}', "ok"),
    ]
    for cmd, argv in (("simulate", ["simulate", "--motor", "mm.json", "--out", "o.csv"]),
                      ("mystery", ["mystery", "--motor", "mm.json", "--out", "m.csv", "--samples", "300"]),
                      ("tune", ["tune", "step.csv", "--motor", "mm.json"]),
                      ("diagnose", ["diagnose", "small.csv", "--motor", "mm.json", "--max-effects", "1"])):
        for name, text, expect in motors:
            out.append(Case(cmd, f"{cmd}:motor-json:{name}", argv, (lambda ws, t=text: (ws / "mm.json").write_text(t)),
                            expect, ("o.csv", "m.csv", "m.key.json"), timeout=120))
    lists = [
        ("diagnose", ["diagnose", "small.csv", "--with", "stiction", "--with", "stiction"], "refuse"),
        ("diagnose", ["diagnose", "small.csv", "--with", "stiction,stiction"], "refuse"),
        ("diagnose", ["diagnose", "small.csv", "--candidates", ","], "refuse"),
        ("diagnose", ["diagnose", "small.csv", "--candidates", "deadzone,deadzone"], "refuse"),
        ("diagnose", ["diagnose", "small.csv", "--separate", "deadzone,deadzone"], "refuse"),
        ("diagnose", ["diagnose", "small.csv", "--with", ""], "refuse"),
        ("mystery", ["mystery", "--out", "m.csv", "--effect", ","], "refuse"),
        ("mystery", ["mystery", "--out", "m.csv", "--effect", "deadzone,deadzone"], "refuse"),
        ("grade", ["grade", "subs", "--out", "g.csv", "--lessons", ", ,"], "refuse"),
        ("ports", ["ports", "extra"], "refuse"),
        ("ports", ["ports"], "ok"),
        ("hil", ["hil", "--link", "nodir/x"], "refuse"),
        ("hil", ["hil", "--link", "old.csv"], "refuse"),
    ]
    for k, (cmd, argv, expect) in enumerate(lists):
        out.append(Case(cmd, f"{cmd}:list-{k}:{' '.join(argv[1:])[:40]}", argv, None, expect, timeout=60))
    return out


def _step_1khz(n: int):
    """A valid 2 -> 10 V step recorded at 1 ms, ``n`` rows (what benchmarks/bench_memory.py writes)."""
    def make(ws):
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from bench_memory import write_step

        write_step(ws / "long1k.csv", n)
    return make


def cases_memory() -> list[Case]:
    """M. memory that must not grow with the file: labkit tune on ordinary 1 kHz recordings, 300 MB peak
    (issue 20: a hub gives a student a few hundred MB; the 30 s step took 2 GB)."""
    return [Case("tune", f"tune:memory:{label}", ["tune", "long1k.csv"], _step_1khz(n), "ok", max_rss_mb=300,
                 timeout=300) for label, n in (("30-s-at-1-kHz", 30_000), ("60-s-at-1-kHz", 60_000),
                                               ("1e5-rows", 100_000), ("1e6-rows", 1_000_000))]


def _says(words: str, not_words: str | None = None):
    """A check: a refusal's line holds ``words`` (and not ``not_words``): the message says what is true."""
    def check(ws, res, before, after):
        if res.code == 2 and (words not in res.err or (not_words and not_words in res.err)):
            return "wrong", "a misleading message: " + res.err.strip()[:140]
        return None
    return check


def _reversed_step(ws: Path) -> None:
    lines = (ws / "long.csv").read_text().splitlines()
    out = [lines[0]] + [",".join(c[:2] + [repr(-float(c[2]))]) for c in (ln.split(",") for ln in lines[1:])]
    (ws / "rev.csv").write_text("\n".join(out) + "\n")


def _pipe_closed(ws, res, before, after):
    if res.code == 2 and "nothing was replaced" in res.err and (ws / "g.csv").exists():
        return "wrong", "says 'nothing was replaced' after writing its table and chart"
    return None


def cases_messages() -> list[Case]:
    """N. the messages the issue named as misleading, each as a class: what is said must be true."""
    return [
        Case("hil", "hil:message:link-folder-missing", ["hil", "--link", "nodir/uno"], None, "refuse",
             check=_says("nodir"), interrupt=HIL_RUNNING, timeout=60),
        Case("simulate", "simulate:message:sample-time-at-its-bound", ["simulate", "--out", "o.csv", "--duration", "600",
                                                                      "--sample-time", "0.0003"], None, "ok",
             ("o.csv",), timeout=300),
        Case("tune", "tune:message:reversed-response", ["tune", "rev.csv"], _reversed_step, "refuse",
             check=_says("opposite", "did not respond"), timeout=60),
        Case("grade", "grade:message:stdout-closed", ["grade", "subs", "--lessons", "02-inertia", "--quiet", "--out",
                                                      "g.csv"],
             None, "either", ("g.csv", "g-summary.png"), check=_pipe_closed, stdout_closed=True, timeout=120),
        Case("simulate", "simulate:message:stdout-closed", ["simulate", "--duration", "100", "--sample-time", "0.001"],
             None, "either", (), check=_says("stdout", "nothing was replaced"), stdout_closed=True, timeout=120),
        Case("class handout", "class handout:message:no-force-option", HANDOUT,
             lambda ws: ((ws / "ik").mkdir(), (ws / "ik" / "s01.key.json").write_text("{}")), "either", ("ik/**",
                                                                                                  "home/**"),
             check=lambda ws, r, b, a: handout_check(ws, r, b, a, bad="s01"), timeout=180),
    ]


def all_cases() -> list[Case]:
    cases = (cases_input_files() + cases_outputs() + cases_numbers() + cases_headers() + cases_grade()
             + cases_class() + cases_lessons() + cases_ports() + cases_interrupts() + cases_misc() + cases_memory()
             + cases_messages())
    ids = Counter(c.id for c in cases)
    dup = [i for i, n in ids.items() if n > 1]
    if dup:
        raise SystemExit(f"duplicate case ids: {dup[:5]}")
    return cases


# ------------------------------------------------------------------ main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--python", default=sys.executable, help="interpreter whose labkit is attacked")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=None, help="only cases whose id contains this text")
    ap.add_argument("--show", default="", help="print the cases of these categories (comma list), e.g. unsafe,wrong")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--log", default=None, help="write every case's verdict to this file (JSON lines)")
    args = ap.parse_args()
    PYTHON[0] = args.python
    cases = [c for c in all_cases() if args.only is None or args.only in c.id]
    if args.list:
        for c in cases:
            print(f"{c.cmd:16} {c.expect:7} {c.id}")
        print(f"{len(cases)} cases")
        return 0
    if os.geteuid() != 0:
        print("scripts/attack.py: run as root (it makes character devices in its workspaces with mknod)")
        return 2
    scratch = Path(tempfile.mkdtemp(prefix="labkit-attack-"))
    try:
        t0 = time.monotonic()
        template = build_template(scratch)
        table: dict[str, Counter] = defaultdict(Counter)
        shown = set(args.show.split(",")) if args.show else set()
        log = open(args.log, "w") if args.log else None
        lock = threading.Lock()
        done = [0]

        def one(c: Case):
            cat, why, sec = run_case(args.python, c, template, scratch)
            with lock:
                table[c.cmd][cat] += 1
                done[0] += 1
                if log:
                    log.write(json.dumps({"id": c.id, "cmd": c.cmd, "category": cat, "why": why,
                                          "seconds": round(sec, 2)}) + "\n")
                    log.flush()
                if cat in shown:
                    print(f"  {cat:9} {c.id}: {why}", flush=True)
                if done[0] % 50 == 0:
                    print(f"  ... {done[0]}/{len(cases)} cases ({time.monotonic() - t0:.0f} s)", file=sys.stderr,
                          flush=True)

        with ThreadPoolExecutor(max(1, args.jobs)) as ex:
            list(ex.map(one, cases))
        if log:
            log.close()
        print(f"\nattack on {args.python}: {len(cases)} cases in {time.monotonic() - t0:.0f} s")
        print(f"{'subcommand':<16}" + "".join(f"{c:>10}" for c in CATEGORIES) + f"{'total':>8}")
        total = Counter()
        for cmd in sorted(table):
            row = table[cmd]
            total.update(row)
            print(f"{cmd:<16}" + "".join(f"{row[c]:>10}" for c in CATEGORIES) + f"{sum(row.values()):>8}")
        print(f"{'all':<16}" + "".join(f"{total[c]:>10}" for c in CATEGORIES) + f"{sum(total.values()):>8}")
        bad = sum(total[c] for c in CATEGORIES if c != "clear")
        return 0 if bad == 0 else 1
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
