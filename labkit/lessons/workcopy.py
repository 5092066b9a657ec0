"""The student's working copy of the lessons: made once, updated without ever overwriting their work.

The committed lessons (``notebooks/``, or the read-only course folder on a class hub)
are never opened by the student. :func:`sync` copies them into a working copy
(``work/``, ignored by git) the first time, and afterwards brings new lesson
versions in by these rules, per file:

* a lesson the working copy does not have yet is **added**;
* a lesson the student never changed (its bytes still hash to the version handed
  out) is **updated** in place, silently;
* a lesson the student only **ran** (a notebook whose cells, compared without outputs,
  execution counts and metadata, are still those handed out) is updated in place too, and
  the student is told that its saved outputs were replaced by the new version;
* a lesson the student **edited**, whose course version changed too, is left alone:
  the new version **arrives next to it** as ``NAME (updated YYYY-MM-DD).ipynb`` and
  the student is told (printed, and appended to ``LESSON-UPDATES.txt``);
* the student's own files (``results.json``, ``runs/``, anything not in the course)
  are never touched; a lesson the student deleted is put back.

The SHA-256 of the version handed out is kept per file in a small manifest,
``.labkit-lessons.json`` in the working copy, for a notebook also the SHA-256 of its cells'
sources (:func:`source_sha256`). A manifest written before that (no ``source_sha256``) cannot
tell running from editing: such a lesson is treated as edited, and the message says "edited or ran". The working copy sits at the same
depth as ``notebooks/`` (``work/`` beside it; ``~/work`` beside ``~/data`` on the
hub), so the lessons' ``../data`` paths keep working, and results and runs are
written inside the working copy.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path

from labkit import safefiles
from labkit.errors import DataFileError, ParameterError

MANIFEST = ".labkit-lessons.json"
MANIFEST_SCHEMA = "labkit-workcopy/1"
NOTES = "LESSON-UPDATES.txt"
#: names in the course folder that are never handed out (outputs of running the lessons in place)
SKIP_NAMES = {"results.json", "runs", ".ipynb_checkpoints", "__pycache__", MANIFEST, NOTES}
#: Largest lesson file handed out or compared [bytes] (a lesson without outputs is well under 1 MB;
#: the data files beside them are a few MB).
MAX_LESSON_BYTES = safefiles.DATA_MAX_BYTES
#: What the manifest must hold (it is read back like any input: a student can edit it).
MANIFEST_TYPES = {"schema": str, "files": {...: {"sha256": str, "source_sha256?": str, "offered?": {"sha256": str, "path": str}}}}


def _read(path: Path, what: str = "lesson file") -> bytes:
    return safefiles.read_regular(path, max_bytes=MAX_LESSON_BYTES, what=what)


def _sha256(path: Path) -> str:
    return hashlib.sha256(_read(path)).hexdigest()


def source_sha256(path: Path) -> str | None:
    """SHA-256 of a notebook's cells as the student wrote them: each cell's type, source and
    attachments, without outputs, execution counts, ids or metadata (saved widget state, the
    kernel, collapsed cells). Running a lesson and saving it leaves this unchanged; editing a
    cell changes it. None for a file that is not a readable notebook."""
    if path.suffix != ".ipynb":
        return None
    try:
        doc = json.loads(_read(path).decode("utf-8"))
        cells = [[c.get("cell_type"),
                  "".join(c["source"]) if isinstance(c.get("source"), list) else c.get("source", ""),
                  c.get("attachments") or {}] for c in doc["cells"]]
    except (DataFileError, OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        return None
    return hashlib.sha256(json.dumps(cells, sort_keys=True, ensure_ascii=False).encode("utf-8")).hexdigest()


def _record(sha: str, src_sha: str | None) -> dict:
    return {"sha256": sha, **({"source_sha256": src_sha} if src_sha else {})}


def course_files(course_dir: Path) -> list[str]:
    """The lesson files of ``course_dir`` (relative POSIX paths, sorted): regular files only,
    hidden names, symbolic links and lesson outputs (:data:`SKIP_NAMES`) left out."""
    out = []
    for root, dirs, files in os.walk(course_dir):
        dirs[:] = sorted(d for d in dirs if not d.startswith(".") and d not in SKIP_NAMES
                         and not os.path.islink(os.path.join(root, d)))
        for name in files:
            p = Path(root) / name
            if name.startswith(".") or name in SKIP_NAMES or p.is_symlink() or not p.is_file():
                continue
            out.append(p.relative_to(course_dir).as_posix())
    return sorted(out)


@dataclass
class SyncReport:
    """What :func:`sync` did. Paths are relative to the working copy."""

    work_dir: Path
    created: bool = False
    added: list[str] = field(default_factory=list)
    updated: list[str] = field(default_factory=list)
    #: lessons the student had run (not edited): updated in place, their saved outputs replaced
    updated_run: list[str] = field(default_factory=list)
    restored: list[str] = field(default_factory=list)
    #: (the student's file, the new version written next to it, "edited" or "edited or ran")
    arrived: list[tuple[str, str, str]] = field(default_factory=list)
    #: lessons with a new version already offered before (the copy is still there)
    pending: list[tuple[str, str]] = field(default_factory=list)

    @property
    def changed(self) -> bool:
        return bool(self.added or self.updated or self.updated_run or self.restored or self.arrived)

    def message(self) -> str:
        """What the student is told, a few lines."""
        where = str(self.work_dir)
        if self.created:
            lines = [f"working copy created in {where!r} ({len(self.added)} lesson files); "
                     "open the lessons there, the course folder stays untouched."]
        else:
            lines = []
            if self.added:
                lines.append(f"new lesson file(s): {', '.join(self.added)}")
            if self.updated:
                lines.append(f"updated (you had not changed them): {', '.join(self.updated)}")
            if self.updated_run:
                lines.append(f"updated (you had run them, not edited them; their saved outputs are replaced, "
                             f"run them again): {', '.join(self.updated_run)}")
            if self.restored:
                lines.append(f"put back (you had deleted them): {', '.join(self.restored)}")
            for yours, new, how in self.arrived:
                lines.append(f"a new version of {yours!r} arrived next to it as {new!r}; you {how} {yours!r}, "
                             "so it stays as you left it: compare the two and copy over what you need.")
            if not lines:
                lines.append(f"lessons in {where!r} are up to date.")
        for yours, new in self.pending:
            lines.append(f"reminder: the newer version of {yours!r} is in {new!r}.")
        return "\n".join(lines)


def _load_manifest(work: Path) -> dict:
    p = work / MANIFEST
    hint = ("delete it and run the update again (changed lessons then arrive as new copies, nothing is lost)")
    st = _entry(work, MANIFEST)
    if st is None:
        return {"schema": MANIFEST_SCHEMA, "files": {}}
    if st == "link" or not stat.S_ISREG(st.st_mode):
        raise DataFileError(f"the working-copy manifest {str(p)!r} is not a regular file (a link, folder or FIFO?); "
                            f"{hint}.")
    doc = safefiles.load_json(p, max_bytes=safefiles.STATE_MAX_BYTES, what="the working-copy manifest",
                              schema=MANIFEST_TYPES, hint=f"the manifest is damaged: {hint}")
    if doc.get("schema") != MANIFEST_SCHEMA:
        raise DataFileError(f"{str(p)!r} is not a labkit working-copy manifest ({MANIFEST_SCHEMA!r}); {hint}.")
    for rel, entry in doc["files"].items():
        offered = entry.get("offered")
        try:
            safefiles.relative_parts(rel, "the working copy")
            if offered:
                safefiles.relative_parts(offered["path"], "the working copy")
        except safefiles.UnsafePath as exc:
            raise DataFileError(f"the working-copy manifest {str(p)!r} names {exc}; {hint}.") from None
    return doc


def _entry(work: Path, rel: str):
    """``lstat`` of ``work/rel`` found without following a link on the way; ``"link"`` when a folder on
    the way is a link (or not a folder), ``None`` when it does not exist."""
    parts = safefiles.relative_parts(rel, "the working copy")
    try:
        root = os.open(work, os.O_RDONLY | os.O_DIRECTORY)
    except FileNotFoundError:
        return None
    try:
        fd = safefiles.open_path(root, parts[:-1])
    except FileNotFoundError:
        return None
    except safefiles.UnsafePath:
        return "link"
    finally:
        os.close(root)
    try:
        return os.stat(parts[-1], dir_fd=fd, follow_symlinks=False)
    except FileNotFoundError:
        return None
    finally:
        os.close(fd)


def _write_atomic(src: Path, dst: Path, work: Path) -> None:
    """Copy ``src``'s bytes to ``dst`` inside ``work``: a new file renamed into place, never written through a
    link (at ``dst`` or at a folder on the way)."""
    safefiles.write_bytes(dst, _read(src), force=True, what="lesson file", named=False, root=work)


def _is_plain_file(p: Path, work: Path | None = None) -> bool:
    if work is not None:
        st = _entry(work, p.relative_to(work).as_posix())
        return st is not None and st != "link" and stat.S_ISREG(st.st_mode)
    try:
        return stat.S_ISREG(os.lstat(p).st_mode)
    except FileNotFoundError:
        return False


def _updated_name(rel: str, today: _dt.date, taken) -> str:
    """``03-step-test (updated 2026-12-16).ipynb``; `` 2``, `` 3`` ... if that name is taken."""
    p = Path(rel)
    k = 1
    while True:
        name = p.with_name(f"{p.stem} (updated {today.isoformat()}{f' {k}' if k > 1 else ''}){p.suffix}").as_posix()
        if not taken(name):
            return name
        k += 1


def sync(course_dir: str | os.PathLike, work_dir: str | os.PathLike, *,
         today: _dt.date | None = None) -> SyncReport:
    """Create or update the student's working copy of the lessons.

    Parameters
    ----------
    course_dir : path
        The committed lessons (``notebooks/``); only read.
    work_dir : path
        The student's working copy (created if missing, e.g. ``work/``).
    today : datetime.date, optional
        Date in the name of a new version that arrives next to the student's file
        (default: today).

    Returns
    -------
    SyncReport
        What was added, updated, put back or arrived next to the student's file;
        :meth:`SyncReport.message` is what to tell the student.

    Raises
    ------
    ParameterError
        ``course_dir`` does not exist or holds no lesson, or ``work_dir`` is the course folder
        or inside it.
    DataFileError
        The manifest in ``work_dir`` is damaged.
    """
    course = Path(course_dir)
    work = Path(work_dir)
    if not course.is_dir():
        raise ParameterError(f"course folder {str(course)!r} does not exist; pass the folder of the "
                             "lessons (notebooks/ of the course).")
    c_res, w_res = course.resolve(), work.resolve()
    if w_res == c_res or w_res.is_relative_to(c_res):
        raise ParameterError(f"working copy {str(work)!r} is the course folder {str(course)!r} or inside it; "
                             "use a folder beside it (e.g. work/), so the lessons stay clean.")
    names = course_files(course)
    if not names:
        raise ParameterError(f"course folder {str(course)!r} holds no lesson files.")
    today = today or _dt.date.today()
    report = SyncReport(work)
    report.created = _entry(work, MANIFEST) is None and not any(_is_plain_file(work / n, work) for n in names)
    work.mkdir(parents=True, exist_ok=True)
    manifest = _load_manifest(work)
    files: dict = manifest["files"]
    for rel in names:
        src, dst = course / rel, work / rel
        new, new_src = _sha256(src), source_sha256(src)
        entry = files.get(rel)
        found = _entry(work, rel)
        if found is None:
            _write_atomic(src, dst, work)
            (report.restored if entry else report.added).append(rel)
            files[rel] = _record(new, new_src)
            continue
        if found == "link" or not stat.S_ISREG(found.st_mode):
            continue          # the student put a folder or a link there (or on the way): theirs, left alone
        cur = _sha256(dst)
        handed = entry["sha256"] if entry else None
        handed_src = entry.get("source_sha256") if entry else None
        cur_src = source_sha256(dst) if handed_src else None
        if cur == new:
            files[rel] = _record(new, new_src)         # same bytes as the course version
        elif new == handed:
            continue                                  # course unchanged; the student's work stands
        elif cur == handed:
            _write_atomic(src, dst, work)             # never modified: updated silently
            report.updated.append(rel)
            files[rel] = _record(new, new_src)
        elif cur_src is not None and cur_src in (handed_src, new_src):
            _write_atomic(src, dst, work)             # run and saved, not edited: updated, and said so
            report.updated_run.append(rel)
            files[rel] = _record(new, new_src)
        else:
            offered = entry.get("offered") if entry else None
            if offered and offered.get("sha256") == new and _is_plain_file(work / offered["path"], work):
                report.pending.append((rel, offered["path"]))
                continue
            copy = _updated_name(rel, today, lambda r: _entry(work, r) is not None)
            _write_atomic(src, work / copy, work)
            # with the handed-out cells' hash, a difference in them is an edit; without it (a
            # file that is not a notebook, or an old manifest) the bytes differ for either reason
            how = "edited" if handed_src or not rel.endswith(".ipynb") else "edited or ran"
            report.arrived.append((rel, copy, how))
            files[rel] = {**_record(handed or "", handed_src), "offered": {"sha256": new, "path": copy}}
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    safefiles.write_bytes(work / MANIFEST, text.encode(), force=True, what="working-copy manifest", named=False,
                          root=work)
    if report.arrived:
        notes = work / NOTES
        st = _entry(work, NOTES)
        regular = st is not None and st != "link" and stat.S_ISREG(st.st_mode)
        if st is None or regular:   # a link or FIFO planted there is left alone (the message is printed anyway)
            old = _read(notes, "lesson-update notes") if regular else b""
            text = f"--- {today.isoformat()}\n{report.message()}\n"
            safefiles.write_bytes(notes, old + text.encode(), force=True, what="lesson-update notes", named=False,
                                  root=work)
    return report
