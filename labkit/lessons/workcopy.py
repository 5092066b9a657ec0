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

from labkit.errors import DataFileError, ParameterError

MANIFEST = ".labkit-lessons.json"
MANIFEST_SCHEMA = "labkit-workcopy/1"
NOTES = "LESSON-UPDATES.txt"
#: names in the course folder that are never handed out (outputs of running the lessons in place)
SKIP_NAMES = {"results.json", "runs", ".ipynb_checkpoints", "__pycache__", MANIFEST, NOTES}


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 16), b""):
            h.update(chunk)
    return h.hexdigest()


def source_sha256(path: Path) -> str | None:
    """SHA-256 of a notebook's cells as the student wrote them: each cell's type, source and
    attachments, without outputs, execution counts, ids or metadata (saved widget state, the
    kernel, collapsed cells). Running a lesson and saving it leaves this unchanged; editing a
    cell changes it. None for a file that is not a readable notebook."""
    if path.suffix != ".ipynb":
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        cells = [[c.get("cell_type"),
                  "".join(c["source"]) if isinstance(c.get("source"), list) else c.get("source", ""),
                  c.get("attachments") or {}] for c in doc["cells"]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, AttributeError):
        return None
    return hashlib.sha256(json.dumps(cells, sort_keys=True, ensure_ascii=False).encode("utf-8")).hexdigest()


def _entry(sha: str, src_sha: str | None) -> dict:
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
    if not p.exists():
        return {"schema": MANIFEST_SCHEMA, "files": {}}
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFileError(f"the working-copy manifest {str(p)!r} is damaged ({exc}); delete it and run "
                            "the update again (changed lessons then arrive as new copies, nothing is lost).") from None
    if not isinstance(doc, dict) or doc.get("schema") != MANIFEST_SCHEMA or not isinstance(doc.get("files"), dict):
        raise DataFileError(f"{str(p)!r} is not a labkit working-copy manifest ({MANIFEST_SCHEMA!r}); delete it "
                            "and run the update again.")
    return doc


def _write_atomic(src: Path, dst: Path) -> None:
    """Copy ``src``'s bytes to ``dst`` (a new file, the student's umask): never writes through a link."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.labkit-tmp")
    with open(src, "rb") as fi, open(tmp, "wb") as fo:
        for chunk in iter(lambda: fi.read(1 << 16), b""):
            fo.write(chunk)
    os.replace(tmp, dst)


def _is_plain_file(p: Path) -> bool:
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
    report.created = not (work / MANIFEST).exists() and not any(
        _is_plain_file(work / n) for n in names)
    work.mkdir(parents=True, exist_ok=True)
    manifest = _load_manifest(work)
    files: dict = manifest["files"]
    for rel in names:
        src, dst = course / rel, work / rel
        new, new_src = _sha256(src), source_sha256(src)
        entry = files.get(rel)
        if not os.path.lexists(dst):
            _write_atomic(src, dst)
            (report.restored if entry else report.added).append(rel)
            files[rel] = _entry(new, new_src)
            continue
        if not _is_plain_file(dst):
            continue          # the student put a folder or a link there: theirs, left alone
        cur = _sha256(dst)
        handed = entry["sha256"] if entry else None
        handed_src = entry.get("source_sha256") if entry else None
        cur_src = source_sha256(dst) if handed_src else None
        if cur == new:
            files[rel] = _entry(new, new_src)         # same bytes as the course version
        elif new == handed:
            continue                                  # course unchanged; the student's work stands
        elif cur == handed:
            _write_atomic(src, dst)                   # never modified: updated silently
            report.updated.append(rel)
            files[rel] = _entry(new, new_src)
        elif cur_src is not None and cur_src in (handed_src, new_src):
            _write_atomic(src, dst)                   # run and saved, not edited: updated, and said so
            report.updated_run.append(rel)
            files[rel] = _entry(new, new_src)
        else:
            offered = entry.get("offered") if entry else None
            if offered and offered.get("sha256") == new and _is_plain_file(work / offered["path"]):
                report.pending.append((rel, offered["path"]))
                continue
            copy = _updated_name(rel, today, lambda r: os.path.lexists(work / r))
            _write_atomic(src, work / copy)
            # with the handed-out cells' hash, a difference in them is an edit; without it (a
            # file that is not a notebook, or an old manifest) the bytes differ for either reason
            how = "edited" if handed_src or not rel.endswith(".ipynb") else "edited or ran"
            report.arrived.append((rel, copy, how))
            files[rel] = {**_entry(handed or "", handed_src), "offered": {"sha256": new, "path": copy}}
    tmp = work / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, work / MANIFEST)
    if report.arrived:
        with open(work / NOTES, "a", encoding="utf-8") as f:
            f.write(f"--- {today.isoformat()}\n{report.message()}\n")
    return report
