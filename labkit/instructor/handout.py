"""Handing out a class's mystery files and collecting their results, on a hub or from folders.

Layout of a student's space (``SPACE`` = their home on a class hub, or ``DIR/<student>``)::

    SPACE/work/                  the working copy of the lessons (labkit.lessons.workcopy)
    SPACE/work/mystery/<id>.csv  their own mystery measurement (lesson 07), from `class handout`
    SPACE/work/results.json      the lessons' exported results (labkit.instructor.results)
    SPACE/work/runs/...          the data files results.json names

:func:`handout` writes each student's mystery file (``labkit mystery`` with a seed of
their own) into their space, owned by them and readable by them only, and the answer
keys into the instructor's key folder only (mode 0700). :func:`collect` copies each
student's ``results.json`` and exactly the data files it names (regular files, no
links followed, size-limited) into ``SUBMISSIONS/<id>/``, the layout ``labkit grade``
reads. It also reads nbgrader's ``submitted/<student>/<assignment>/`` layout.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import re
import secrets
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from labkit.errors import DataFileError, ParameterError
from labkit.instructor import results
from labkit.instructor.safefs import UnsafePath, open_dir, open_path, read_regular, relative_parts, write_new

WORK = "work"
MYSTERY_DIR = "mystery"
ID_COLUMNS = ("student_id", "username", "id")
#: a student id is also their hub and system user name and a folder name: lowercase POSIX user names
ID_RE = re.compile(r"^[a-z_][a-z0-9_-]{0,31}$")
#: collect: largest results.json [bytes], largest data file, most per student
MAX_RESULTS = 1 << 20
MAX_FILE = 20 << 20
MAX_TOTAL = 100 << 20


def read_class_list(path: str | os.PathLike) -> list[str]:
    """The student ids of a class list CSV (a header row with a ``student_id`` column).

    Raises
    ------
    DataFileError
        The file is missing, has no id column, an id is not a valid user name, or repeats.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise DataFileError(f"class list {str(p)!r} does not exist; give a CSV with a 'student_id' column.") from None
    except UnicodeDecodeError:
        raise DataFileError(f"class list {str(p)!r} is not UTF-8 text; save it as CSV (UTF-8).") from None
    rows = list(csv.reader(text.splitlines()))
    header = [h.strip().lower() for h in rows[0]] if rows else []
    col = next((header.index(c) for c in ID_COLUMNS if c in header), None)
    if col is None:
        raise DataFileError(f"class list {str(p)!r} has no 'student_id' column (header {header!r}); the first "
                            "row must name the columns, e.g. 'student_id'.")
    ids: list[str] = []
    for line, row in enumerate(rows[1:], start=2):
        if not any(c.strip() for c in row):
            continue
        sid = row[col].strip() if col < len(row) else ""
        if not ID_RE.match(sid):
            raise DataFileError(f"class list {str(p)!r} line {line}: student id {sid!r} is not a valid user name; "
                                "use 1-32 lowercase letters, digits, '-' or '_', starting with a letter.")
        if sid in ids:
            raise DataFileError(f"class list {str(p)!r} line {line}: student id {sid!r} appears twice.")
        ids.append(sid)
    if not ids:
        raise DataFileError(f"class list {str(p)!r} lists no students.")
    return ids


def student_seed(class_seed: int, student_id: str) -> int:
    """The student's mystery seed: a hash of the class seed and their id (0 <= seed < 2^31)."""
    digest = hashlib.sha256(f"labkit-class/{class_seed}/{student_id}".encode()).digest()
    return int.from_bytes(digest[:4], "big") & 0x7FFFFFFF


def _system_user(name: str) -> tuple[int, int] | None:
    """(uid, gid) of the system user ``name`` (a hub student whose home is not made yet), else ``None``."""
    import pwd

    try:
        u = pwd.getpwnam(name)
    except KeyError:
        return None
    return u.pw_uid, u.pw_gid


def _owner(fd: int) -> tuple[int, int]:
    st = os.fstat(fd)
    return st.st_uid, st.st_gid


@dataclass
class HandoutReport:
    """What :func:`handout` wrote: per student, the mystery file in their space (or why not)."""

    keys_dir: Path
    written: dict[str, str] = field(default_factory=dict)
    kept: dict[str, str] = field(default_factory=dict)

    def message(self) -> str:
        lines = [f"handed out {len(self.written)} mystery file(s); answer keys in {str(self.keys_dir)!r} "
                 "(readable by you only)"]
        lines += [f"  {sid}: kept, {why}" for sid, why in self.kept.items()]
        return "\n".join(lines)


def handout(class_csv, out_dir, keys_dir, *, class_seed: int | None = None, effect: str = "random",
            **mystery_kwargs) -> HandoutReport:
    """Write each student's own mystery file into their space and the keys into ``keys_dir`` only.

    Parameters
    ----------
    class_csv : path
        Class list (:func:`read_class_list`).
    out_dir : path
        Folder holding the students' spaces: ``/home`` on a hub (each home owned by its
        student: the files are made theirs) or any folder (``DIR/<id>`` created).
    keys_dir : path
        The instructor's answer-key folder (created, mode 0700); must not be inside a student's space.
    class_seed : int, optional
        Seed of the whole class (default: drawn at random and saved in ``keys_dir/handout.json``);
        each student's seed is :func:`student_seed` of it.
    effect : str
        Passed to :func:`labkit.discovery.mystery.write_mystery`.

    A student who already has a mystery file keeps it (nothing is overwritten).
    """
    from labkit.discovery.mystery import write_mystery

    ids = read_class_list(class_csv)
    out, keys = Path(out_dir), Path(keys_dir)
    if not out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is not a folder; give the folder holding the students' "
                             "spaces (e.g. /home on the class hub).")
    for sid in ids:
        if keys.resolve().is_relative_to((out / sid).resolve()):
            raise ParameterError(f"key folder {str(keys)!r} is inside student {sid!r}'s space; keep the keys "
                                 "in the instructor's own folder.")
    if class_seed is None:
        class_seed = secrets.randbelow(2**31)
    keys.mkdir(parents=True, exist_ok=True)
    os.chmod(keys, 0o700)
    tmp = keys / ".handout-tmp"
    tmp.mkdir(mode=0o700, exist_ok=True)
    report = HandoutReport(keys)
    roster_path = keys / "handout.json"
    roster = json.loads(roster_path.read_text(encoding="utf-8")) if roster_path.exists() else {"students": {}}
    roster["class_seed"] = roster.get("class_seed", class_seed)
    out_fd = open_dir(None, str(out))
    try:
        for sid in ids:
            try:
                _handout_one(out_fd, sid, keys, tmp, roster, int(class_seed), effect, report, write_mystery,
                             mystery_kwargs)
            except PermissionError as exc:
                raise ParameterError(f"cannot write into student {sid!r}'s space {str(out / sid)!r} ({exc.strerror}); "
                                     "run the handout as the hub's administrator (root).") from None
    finally:
        os.close(out_fd)
        shutil.rmtree(tmp, ignore_errors=True)
    roster_path.write_text(json.dumps(roster, indent=1) + "\n", encoding="utf-8")
    os.chmod(roster_path, 0o600)
    return report


def _handout_one(out_fd, sid, keys, tmp, roster, class_seed, effect, report, write_mystery, kwargs) -> None:
    space = open_dir(out_fd, sid, create=True, owner=_system_user(sid))
    fds = [space]
    try:
        owner = _owner(space)
        fds.append(open_dir(space, WORK, create=True, owner=owner))
        fds.append(open_dir(fds[-1], MYSTERY_DIR, create=True, owner=owner))
        name = f"{sid}.csv"
        try:
            os.stat(name, dir_fd=fds[-1], follow_symlinks=False)
            report.kept[sid] = f"{WORK}/{MYSTERY_DIR}/{name} already exists (delete it to hand out a new one)"
            return
        except FileNotFoundError:
            pass
        seed = student_seed(class_seed, sid)
        csv_path, key_path = write_mystery(tmp / name, effect, seed, key_out=keys / f"{sid}.key.json",
                                           command=f"labkit class handout (student {sid}, seed {seed})",
                                           **kwargs)
        os.chmod(key_path, 0o600)
        write_new(fds[-1], name, csv_path.read_bytes(), mode=0o600, owner=owner)
        csv_path.unlink()
        roster["students"][sid] = {"seed": seed, "file": f"{WORK}/{MYSTERY_DIR}/{name}",
                                   "key": key_path.name}
        report.written[sid] = f"{WORK}/{MYSTERY_DIR}/{name}"
    finally:
        for fd in reversed(fds):
            os.close(fd)


# ------------------------------------------------------------------------------------ collect
@dataclass
class Collected:
    """One student's collected submission."""

    student_id: str
    files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class CollectReport:
    out_dir: Path
    layout: str
    students: list[Collected] = field(default_factory=list)

    def message(self) -> str:
        n = sum(bool(s.files) for s in self.students)
        lines = [f"collected {n} of {len(self.students)} student(s) ({self.layout} layout) into "
                 f"{str(self.out_dir)!r}; grade with: labkit grade {self.out_dir}"]
        for s in self.students:
            for note in s.notes:
                lines.append(f"  {s.student_id}: {note}")
        return "\n".join(lines)


def _nbgrader_assignment(sub: Path, assignment: str | None) -> str:
    names = sorted({a.name for s in sub.iterdir() if s.is_dir() and not s.is_symlink()
                    for a in s.iterdir() if a.is_dir() and not a.is_symlink()})
    if assignment is None:
        if len(names) != 1:
            raise ParameterError(f"{str(sub)!r} holds assignments {names!r}; choose one with --assignment.")
        return names[0]
    if assignment not in names:
        raise ParameterError(f"no student submitted assignment {assignment!r} in {str(sub)!r}; "
                             f"submitted: {names!r}.")
    return assignment


def collect(from_dir, out_dir, *, class_csv=None, work: str = WORK, assignment: str | None = None,
            max_file: int = MAX_FILE, max_total: int = MAX_TOTAL) -> CollectReport:
    """Copy each student's ``results.json`` and the data files it names into ``out_dir/<id>/``.

    Parameters
    ----------
    from_dir : path
        The students' spaces (``/home`` on the hub; ``DIR`` with ``DIR/<id>/work/results.json``),
        or an nbgrader course folder holding ``submitted/<id>/<assignment>/``.
    out_dir : path
        New (or empty) folder to write; ``labkit grade OUT_DIR`` grades it.
    class_csv : path, optional
        Class list: every listed student gets a folder (empty if nothing was found, so the grades
        table lists them). Default: every folder of ``from_dir`` with a results file.
    work : str
        The working copy's folder in a student's space (default ``work``).
    assignment : str, optional
        nbgrader assignment name (needed if more than one was submitted).
    max_file, max_total : int
        Size limits [bytes] per data file and per student.

    Only regular files are copied; links are not followed, paths leaving the folder and
    files not owned by the student are refused (and said so in the report).
    """
    src, out = Path(from_dir), Path(out_dir)
    if not src.is_dir():
        raise ParameterError(f"--from {str(src)!r} is not a folder.")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ParameterError(f"--out {str(out)!r} exists and is not empty; collect into a new folder "
                             "(e.g. submissions-DATE) so no earlier collection is mixed in.")
    if (src / "submitted").is_dir():
        layout, base = "nbgrader", src / "submitted"
        inner = [_nbgrader_assignment(base, assignment)]
    else:
        layout, base = "labkit", src
        inner = relative_parts(work)
    if class_csv is not None:
        ids = read_class_list(class_csv)
    else:
        ids = sorted(p.name for p in base.iterdir() if ID_RE.match(p.name) and p.is_dir() and not p.is_symlink()
                     and (p.joinpath(*inner) / results.DEFAULT_PATH).is_file())
    out.mkdir(parents=True, exist_ok=True)
    report = CollectReport(out, layout)
    base_fd = open_dir(None, str(base))
    try:
        for sid in ids:
            try:
                report.students.append(_collect_one(base_fd, sid, inner, out, max_file, max_total))
            except PermissionError as exc:   # not the hub's administrator: say so in the report
                report.students.append(Collected(sid, notes=[f"cannot read their files ({exc.strerror}); "
                                                             "collect as the hub's administrator (root)"]))
    finally:
        os.close(base_fd)
    return report


def _collect_one(base_fd: int, sid: str, inner: list[str], out: Path, max_file: int, max_total: int) -> Collected:
    got = Collected(sid)
    dest = out / sid
    dest.mkdir(mode=0o700)
    try:
        space = open_dir(base_fd, sid)
    except (FileNotFoundError, UnsafePath) as exc:
        got.notes.append(f"no space to collect from ({exc if isinstance(exc, UnsafePath) else 'missing'})")
        return got
    uid = os.fstat(space).st_uid
    owner_uid = uid if uid != os.geteuid() else None
    try:
        wfd = open_path(space, inner)
    except (FileNotFoundError, UnsafePath) as exc:
        got.notes.append(f"{'/'.join(inner)} refused: {exc}" if isinstance(exc, UnsafePath)
                         else f"no {'/'.join(inner)} folder")
        os.close(space)
        return got
    os.close(space)
    try:
        try:
            raw = read_regular(wfd, results.DEFAULT_PATH, MAX_RESULTS, owner_uid=owner_uid)
        except FileNotFoundError:
            got.notes.append("no results.json (no lesson exported)")
            return got
        except UnsafePath as exc:
            got.notes.append(f"results.json refused: {exc}")
            return got
        (dest / results.DEFAULT_PATH).write_bytes(raw)
        got.files.append(results.DEFAULT_PATH)
        try:
            doc = results.parse(raw.decode("utf-8"), source=f"{sid}/results.json")
        except (DataFileError, UnicodeDecodeError) as exc:
            got.notes.append(f"results.json unusable, copied as it is for the grader: {exc}")
            return got
        if doc.get("student_id") not in (None, sid):
            got.notes.append(f"results.json says student_id {doc.get('student_id')!r}")
        total = len(raw)
        for rel in _named_files(doc):
            try:
                parts = relative_parts(rel)
                dfd = open_path(wfd, parts[:-1])
                try:
                    data = read_regular(dfd, parts[-1], min(max_file, max_total - total), owner_uid=owner_uid)
                finally:
                    os.close(dfd)
            except FileNotFoundError:
                got.notes.append(f"data file {rel!r} is missing")
                continue
            except UnsafePath as exc:
                got.notes.append(f"data file {rel!r} refused: {exc}")
                continue
            total += len(data)
            target = dest.joinpath(*parts)
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
            got.files.append("/".join(parts))
    finally:
        os.close(wfd)
    return got


def _named_files(doc: dict) -> list[str]:
    """Every data file path the results document names (each once, in order)."""
    seen: list[str] = []
    for entry in doc["lessons"].values():
        files = entry.get("data_files", []) if isinstance(entry, dict) else []
        for f in files if isinstance(files, list) else []:
            rel = f.get("path") if isinstance(f, dict) else None
            if isinstance(rel, str) and rel not in seen:
                seen.append(rel)
    return seen
