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

import hashlib
import os
import re
import secrets
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from labkit import safefiles
from labkit.errors import DataFileError, LabkitError, ParameterError
from labkit.instructor import results
from labkit.safefiles import UnsafePath, open_dir, open_path, read_at, relative_parts, write_new

WORK = "work"
MYSTERY_DIR = "mystery"
ID_COLUMNS = ("student_id", "username", "id")
#: a student id is also their hub and system user name and a folder name: lowercase POSIX user names
ID_RE = re.compile(r"^[a-z_][a-z0-9_-]{0,31}$")
#: collect: largest results.json [bytes], largest data file, most per student
MAX_RESULTS = 1 << 20
MAX_FILE = 20 << 20
MAX_TOTAL = 100 << 20
#: Most students in one class list, and its largest size [bytes]: one hub holds about 67 students
#: per 24 GB (README, "A whole class on one server"); 5,000 is far above any course, and keeps a
#: handout or collect of a wrong file (a 10^6-line export) from running for hours.
MAX_STUDENTS = 5000
MAX_CLASS_BYTES = 1 * safefiles.MB
#: The handout's record in the key folder (class seed, each student's seed, file and key).
ROSTER = "handout.json"
ROSTER_SCHEMA = {"class_seed": int, "status?": str,
                 "students": {...: {"seed": int, "file": str, "key": str}}}


def read_class_list(path: str | os.PathLike) -> list[str]:
    """The student ids of a class list CSV (a header row with a ``student_id`` column).

    At most :data:`MAX_STUDENTS` students and :data:`MAX_CLASS_BYTES` (a regular file, read
    through :mod:`labkit.safefiles`: a FIFO or device is refused without waiting on it).

    Raises
    ------
    DataFileError
        The file is missing, not a regular file, too big, has no id column, an id is not a
        valid user name or repeats, or it lists more than :data:`MAX_STUDENTS`.
    """
    p = Path(path)
    if not os.path.lexists(p):
        raise DataFileError(f"class list {str(p)!r} does not exist; give a CSV with a 'student_id' column.")
    text = safefiles.read_text(p, max_bytes=MAX_CLASS_BYTES, what="class list")
    rows = safefiles.csv_rows(text, str(p), what="class list", max_rows=2 * MAX_STUDENTS, max_cols=100)
    _, first = next(rows, (1, []))
    header = [h.strip().lower() for h in first]
    col = next((header.index(c) for c in ID_COLUMNS if c in header), None)
    if col is None:
        raise DataFileError(f"class list {str(p)!r} has no 'student_id' column (header {header!r:.120}); the "
                            "first row must name the columns, e.g. 'student_id'.")
    ids: list[str] = []
    seen: set[str] = set()
    for line, row in rows:
        if not any(c.strip() for c in row):
            continue
        sid = row[col].strip() if col < len(row) else ""
        if not ID_RE.match(sid):
            raise DataFileError(f"class list {str(p)!r} line {line}: student id {sid!r:.80} is not a valid user "
                                "name; use 1-32 lowercase letters, digits, '-' or '_', starting with a letter.")
        if sid in seen:
            raise DataFileError(f"class list {str(p)!r} line {line}: student id {sid!r} appears twice.")
        ids.append(sid)
        seen.add(sid)
        if len(ids) > MAX_STUDENTS:
            raise DataFileError(f"class list {str(p)!r} lists more than {MAX_STUDENTS:,} students (the limit); "
                                "is this the right file? Split the class into several lists.")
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
    #: students whose file could not be handed out, and why (the others were handed out)
    failed: dict[str, str] = field(default_factory=dict)

    def message(self) -> str:
        lines = [f"handed out {len(self.written)} mystery file(s); answer keys in {str(self.keys_dir)!r} "
                 "(readable by you only)"]
        lines += [f"  {sid}: kept, {why}" for sid, why in self.kept.items()]
        lines += [f"  {sid}: NOT handed out: {why}" for sid, why in self.failed.items()]
        return "\n".join(lines)


def _read_roster(path: Path) -> dict:
    """The key folder's ``handout.json``, checked like any input (it decides every student's seed)."""
    if not os.path.lexists(path):
        return {"students": {}}
    return safefiles.load_json(path, max_bytes=safefiles.STATE_MAX_BYTES, what="handout record", schema=ROSTER_SCHEMA,
                               hint="it holds the class seed: restore it from a backup, or hand out with a new "
                                    "--keys folder")


def _write_roster(path: Path, roster: dict) -> None:
    import json

    with safefiles.atomic_write(path, force=True, what="handout record", named=False) as f:
        f.write(json.dumps(roster, indent=1) + "\n")
    os.chmod(path, 0o600)


def check_apart(out: Path, keys: Path, ids) -> None:
    """The answer keys stay out of the students' spaces: ``keys`` may not be ``out``, inside it, or
    inside a listed student's space (also through a link)."""
    k, o = Path(os.path.realpath(keys)), Path(os.path.realpath(out))
    for sid in ids:
        if k.is_relative_to(Path(os.path.realpath(out / sid))):
            raise ParameterError(f"key folder {str(keys)!r} is inside student {sid!r}'s space; keep the keys "
                                 "in the instructor's own folder.")
    if k == o or k.is_relative_to(o):
        raise ParameterError(f"--keys {str(keys)!r} is {'--out' if k == o else 'inside --out'} {str(out)!r}, the "
                             "students' spaces; keep the keys in the instructor's own folder, outside --out.")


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
        The instructor's answer-key folder (created, mode 0700); must not be ``out_dir``, inside
        it, or inside a student's space.
    class_seed : int, optional
        Seed of the whole class (default: drawn at random and saved in ``keys_dir/handout.json``);
        each student's seed is :func:`student_seed` of it.
    effect : str
        Passed to :func:`labkit.discovery.mystery.write_mystery`.

    A student who already has a mystery file keeps it (nothing is overwritten). A problem with
    one student's space is that student's line in the report (:attr:`HandoutReport.failed`);
    the others are handed out. ``handout.json`` says ``"status": "incomplete"`` until every
    student was done, so an interrupted handout is seen as such (``labkit grade`` refuses its keys
    unless told); running it again completes it.
    """
    from labkit.discovery.mystery import write_mystery

    ids = read_class_list(class_csv)
    out, keys = Path(out_dir), Path(keys_dir)
    if not out.is_dir():
        raise ParameterError(f"--out {str(out)!r} is not a folder; give the folder holding the students' "
                             "spaces (e.g. /home on the class hub).")
    check_apart(out, keys, ids)
    keys.mkdir(parents=True, exist_ok=True)
    os.chmod(keys, 0o700)
    roster_path = keys / ROSTER
    roster = _read_roster(roster_path)
    if class_seed is None:
        class_seed = roster.get("class_seed", secrets.randbelow(2**31))
    roster["class_seed"] = roster.get("class_seed", class_seed)
    roster["status"] = "incomplete"
    _write_roster(roster_path, roster)
    tmp = keys / f".handout-tmp-{secrets.token_hex(4)}"
    tmp.mkdir(mode=0o700)
    report = HandoutReport(keys)
    out_fd = open_dir(None, str(out))
    finished = False
    try:
        for sid in ids:
            try:
                _handout_one(out_fd, sid, keys, tmp, roster, int(roster["class_seed"]), effect, report, write_mystery,
                             mystery_kwargs)
            except PermissionError as exc:
                report.failed[sid] = (f"cannot write into {str(out / sid)!r} ({exc.strerror}); run the handout as "
                                      "the hub's administrator (root)")
            except (LabkitError, OSError) as exc:
                report.failed[sid] = " ".join(str(exc).split()) or type(exc).__name__
        finished = True
    finally:   # (interrupted, or a student not handed out: the record stays 'incomplete')
        os.close(out_fd)
        shutil.rmtree(tmp, ignore_errors=True)
        roster["status"] = "complete" if finished and not report.failed else "incomplete"
        _write_roster(roster_path, roster)
    return report


def _handout_one(out_fd, sid, keys, tmp, roster, class_seed, effect, report, write_mystery, kwargs) -> None:
    space = open_dir(out_fd, sid, create=True, owner=_system_user(sid))
    fds = [space]
    try:
        owner = _owner(space)
        fds.append(open_dir(space, WORK, create=True, owner=owner))
        fds.append(open_dir(fds[-1], MYSTERY_DIR, create=True, owner=owner))
        name = f"{sid}.csv"
        where = f"{WORK}/{MYSTERY_DIR}/{name}"
        if _exists_at(fds[-1], name):
            report.kept[sid] = f"{where} already exists (delete it to hand out a new one)"
            return
        key_file = keys / f"{sid}.key.json"
        if os.path.lexists(key_file):
            raise ParameterError(f"their answer key {str(key_file)!r} exists but {where} does not (deleted?); "
                                 "to hand out a new file, delete that key first (it belongs to the old file)")
        seed = student_seed(class_seed, sid)
        csv_path, key_path = write_mystery(tmp / name, effect, seed, key_out=key_file,
                                           command=f"labkit class handout (student {sid}, seed {seed})",
                                           **kwargs)
        os.chmod(key_path, 0o600)
        try:
            data = safefiles.read_regular(csv_path, max_bytes=safefiles.DATA_MAX_BYTES, what="mystery file")
            write_new(fds[-1], name, data, mode=0o600, owner=owner)
        except BaseException:
            key_path.unlink(missing_ok=True)       # no key without the file it belongs to
            raise
        finally:
            csv_path.unlink(missing_ok=True)
        roster["students"][sid] = {"seed": seed, "file": where, "key": key_path.name}
        report.written[sid] = where
    finally:
        for fd in reversed(fds):
            os.close(fd)


def _exists_at(dir_fd: int, name: str) -> bool:
    try:
        os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
        return True
    except FileNotFoundError:
        return False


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


def _student_spaces(base: Path, ids, inner: list[str]) -> list[Path]:
    """Where the students' files are: each listed student's folder, and every folder of ``base`` that
    holds a results file (with or without a class list, a student's space is theirs)."""
    spaces = [base / sid for sid in ids]
    try:
        entries = list(os.scandir(base))
    except OSError:
        entries = []
    for e in entries[:100_000]:
        if e.name not in ids and ID_RE.match(e.name) and os.path.lexists(Path(e.path).joinpath(*inner)):
            spaces.append(Path(e.path))
    return spaces


def collect(from_dir, out_dir, *, class_csv=None, work: str = WORK, assignment: str | None = None,
            max_file: int = MAX_FILE, max_total: int = MAX_TOTAL) -> CollectReport:
    """Copy each student's ``results.json`` and the data files it names into ``out_dir/<id>/``.

    Parameters
    ----------
    from_dir : path
        The students' spaces (``/home`` on the hub; ``DIR`` with ``DIR/<id>/work/results.json``),
        or an nbgrader course folder holding ``submitted/<id>/<assignment>/``.
    out_dir : path
        New (or empty) folder to write, not inside any student's space; ``labkit grade OUT_DIR``
        grades it. It is built whole: under a hidden temporary name beside it, marked
        ``# status: incomplete`` (:data:`labkit.safefiles.STATUS_FILE`), and renamed to
        ``out_dir`` only when every student is done, so an interrupted collect leaves no
        ``out_dir`` (a killed one leaves the hidden, marked folder, which ``labkit grade`` refuses).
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
    if os.path.lexists(out) and (not out.is_dir() or out.is_symlink() or any(out.iterdir())):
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
        if len(ids) > MAX_STUDENTS:
            raise ParameterError(f"--from {str(src)!r} holds {len(ids):,} student folders, over the limit of "
                                 f"{MAX_STUDENTS:,}; collect with --class CLASS.csv.")
    real_out = Path(os.path.realpath(out))
    for space in _student_spaces(base, ids, inner):
        if real_out.is_relative_to(Path(os.path.realpath(space))):
            raise ParameterError(f"--out {str(out)!r} is inside the space of student {space.name!r} "
                                 f"({str(space)!r}): they could read and change the class's submissions; collect "
                                 "into the instructor's own folder.")
    report = CollectReport(out, layout)
    with safefiles.atomic_folder(out, what="--out folder") as tmp:
        base_fd = open_dir(None, str(base))
        try:
            for sid in ids:
                try:
                    report.students.append(_collect_one(base_fd, sid, inner, tmp, max_file, max_total))
                except PermissionError as exc:   # not the hub's administrator: say so in the report
                    report.students.append(Collected(sid, notes=[f"cannot read their files ({exc.strerror}); "
                                                                 "collect as the hub's administrator (root)"]))
                except (LabkitError, OSError) as exc:
                    report.students.append(Collected(sid, notes=[f"could not collect: {exc}"]))
        finally:
            os.close(base_fd)
    return report


def _collect_one(base_fd: int, sid: str, inner: list[str], out: Path, max_file: int, max_total: int) -> Collected:
    got = Collected(sid)
    os.mkdir(out / sid, 0o700)
    dest = os.open(out / sid, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    try:
        _collect_into(dest, got, base_fd, sid, inner, max_file, max_total)
    finally:
        os.close(dest)
    return got


def _collect_into(dest: int, got: Collected, base_fd: int, sid: str, inner: list[str], max_file: int,
                  max_total: int) -> None:
    try:
        space = open_dir(base_fd, sid)
    except (FileNotFoundError, UnsafePath) as exc:
        got.notes.append(f"no space to collect from ({exc if isinstance(exc, UnsafePath) else 'missing'})")
        return
    uid = os.fstat(space).st_uid
    owner_uid = uid if uid != os.geteuid() else None
    try:
        wfd = open_path(space, inner)
    except (FileNotFoundError, UnsafePath) as exc:
        got.notes.append(f"{'/'.join(inner)} refused: {exc}" if isinstance(exc, UnsafePath)
                         else f"no {'/'.join(inner)} folder")
        os.close(space)
        return
    os.close(space)
    try:
        try:
            raw = read_at(wfd, results.DEFAULT_PATH, MAX_RESULTS, owner_uid=owner_uid)
        except FileNotFoundError:
            got.notes.append("no results.json (no lesson exported)")
            return
        except UnsafePath as exc:
            got.notes.append(f"results.json refused: {exc}")
            return
        write_new(dest, results.DEFAULT_PATH, raw, mode=0o600)
        got.files.append(results.DEFAULT_PATH)
        try:
            doc = results.parse(raw.decode("utf-8"), source=f"{sid}/results.json")
        except (DataFileError, UnicodeDecodeError) as exc:
            got.notes.append(f"results.json unusable, copied as it is for the grader: {exc}")
            return
        if doc.get("student_id") not in (None, sid):
            got.notes.append(f"results.json says student_id {doc.get('student_id')!r:.80}")
        total = len(raw)
        for rel in _named_files(doc):
            try:
                parts = relative_parts(rel)
                dfd = open_path(wfd, parts[:-1])
                try:
                    data = read_at(dfd, parts[-1], min(max_file, max_total - total), owner_uid=owner_uid,
                                   what="data file")
                finally:
                    os.close(dfd)
            except FileNotFoundError:
                got.notes.append(f"data file {rel!r:.200} is missing")
                continue
            except UnsafePath as exc:
                got.notes.append(f"data file {rel!r:.200} refused: {exc}")
                continue
            total += len(data)
            tfd = open_path(dest, parts[:-1], create=True)
            try:
                write_new(tfd, parts[-1], data, mode=0o600)
            except FileExistsError:
                pass           # named twice (two spellings of one path)
            finally:
                os.close(tfd)
            got.files.append("/".join(parts))
    finally:
        os.close(wfd)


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
