"""One results file per student (``results.json``), filled by each lesson with one call.

Schema ``labkit-results/1`` (documented in ``docs/results-schema.md``)::

    {
      "schema": "labkit-results/1",
      "student_id": "s1234",
      "labkit_version": "0.1.0",
      "lessons": {
        "03-step-test": {
          "exported_at": "2026-12-13T18:30:00+00:00",
          "values": {"K": 1.87, "tau": 0.157},
          "data_files": [{"path": "runs/step.csv", "sha256": "..."}]
        }
      }
    }

Paths in ``data_files`` are relative to the folder holding ``results.json``, so
the folder (results file plus the files it names) is the submission.

An exercise placeholder ``...`` is exported as ``null`` (missing) with a printed
warning, so a notebook still runs top to bottom. Readers accept version 1 only
(:func:`parse` names an unknown version as such); adding lessons or values keeps
the version, renaming, removing or re-defining one changes it. :func:`lesson_entry`
and :func:`verify_data_files` check one lesson's entry and its files' SHA-256 for
the grader (:mod:`labkit.instructor.grading`).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
from pathlib import Path

from labkit.errors import DataFileError, ParameterError
from labkit.lessons.printing import say

SCHEMA_PREFIX = "labkit-results/"
SCHEMA_VERSION = 1
SCHEMA = f"{SCHEMA_PREFIX}{SCHEMA_VERSION}"
DEFAULT_PATH = "results.json"
STUDENT_ENV = "LABKIT_STUDENT_ID"


def sha256_file(path: str | os.PathLike) -> str:
    """SHA-256 hex digest of a (regular) file's bytes (:func:`labkit.safefiles.sha256_file`)."""
    from labkit.safefiles import sha256_file as digest

    return digest(path, what="data file")


def _json_value(name: str, v, missing: list | None = None):
    if v is Ellipsis:  # an exercise placeholder: exported as missing (null), the grader says so
        if missing is not None:
            missing.append(name)
        return None
    if isinstance(v, dict):
        return {str(k): _json_value(f"{name}.{k}", x, missing) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_value(name, x, missing) for x in v]
    if isinstance(v, str) or v is None or isinstance(v, bool):
        return v
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ParameterError(f"result {name!r} = {v!r} is not a number, text, list or dict; export numbers.") from None
    if not math.isfinite(f):
        raise ParameterError(f"result {name!r} = {v!r} is not finite; finish the exercise before exporting.")
    return f


def schema_version(schema) -> int | None:
    """The version number of a ``labkit-results/N`` schema string, else ``None``."""
    if not isinstance(schema, str) or not schema.startswith(SCHEMA_PREFIX):
        return None
    tail = schema[len(SCHEMA_PREFIX):]
    return int(tail) if tail.isdigit() and len(tail) <= 9 else None  # no 5,000-digit int()


def parse(text: str, source: str = "results.json") -> dict:
    """Parse the text of a results file; see :func:`load`.

    The JSON is parsed with :func:`labkit.safefiles.parse_json` (nesting depth and number
    length limited), so a hostile file is a :class:`DataFileError`, never a RecursionError.
    """
    from labkit.safefiles import parse_json

    doc = parse_json(text, source, hint="it was edited by hand or cut short: export the lessons again")
    if not isinstance(doc, dict):
        raise DataFileError(f"{source!r} holds a JSON {type(doc).__name__}, not a labkit results object.")
    schema = doc.get("schema")
    version = schema_version(schema)
    if version is None:
        raise DataFileError(
            f"{source!r} has schema {schema!r:.80}: not a labkit results file (expected {SCHEMA!r})."
        )
    if version != SCHEMA_VERSION:
        newer = "newer than" if version > SCHEMA_VERSION else "older than"
        raise DataFileError(
            f"{source!r} has unknown schema version {schema!r:.80}, {newer} the {SCHEMA!r} this labkit "
            "reads; grade it with the labkit version that wrote it, or export it again."
        )
    if not isinstance(doc.get("lessons"), dict):
        raise DataFileError(f"{source!r} has no 'lessons' object; export at least one lesson.")
    sid = doc.get("student_id")
    if sid is not None and not isinstance(sid, str):
        raise DataFileError(f"{source!r} has student_id {sid!r:.80}; it must be text.")
    if sid is not None and len(sid) > 200:
        raise DataFileError(f"{source!r} has a student_id of {len(sid)} characters (limit 200).")
    return doc


def load(path: str | os.PathLike = DEFAULT_PATH, *, root: str | os.PathLike | None = None) -> dict:
    """Read a results file; raises :class:`DataFileError` with the reason if it is unusable.

    Checked: a regular file (not a folder, FIFO or device) of at most
    :data:`labkit.safefiles.RESULTS_MAX_BYTES`, inside ``root`` once links are resolved
    (when given), valid JSON within the depth and number limits, an object, schema
    ``labkit-results/1`` (an unknown version is named as such), a ``lessons`` object,
    ``student_id`` text. Each lesson's entry is checked when it is used (:func:`lesson_entry`).
    """
    from labkit.safefiles import RESULTS_MAX_BYTES, read_text

    p = Path(path)
    if not os.path.lexists(p):
        raise DataFileError(f"no results file at {str(p)!r}; run the lessons' export cells first.")
    try:
        text = read_text(p, max_bytes=RESULTS_MAX_BYTES, what="results file", root=root)
    except DataFileError as exc:
        if "not UTF-8" in str(exc):
            raise DataFileError(f"{str(p)!r} is not UTF-8 text; it is not a labkit results file.") from None
        raise
    return parse(text, source=str(p))


def lesson_entry(doc: dict, lesson: str) -> dict:
    """One lesson's entry of a loaded results document, its shape checked.

    Returns ``{"values": dict, "data_files": [{"path": str, "sha256": str}, ...], ...}``.

    Raises
    ------
    KeyError
        The lesson was not exported.
    DataFileError
        The entry is malformed.
    """
    entry = doc["lessons"][lesson]
    if not isinstance(entry, dict) or not isinstance(entry.get("values"), dict):
        raise DataFileError(f"lesson {lesson!r} has no 'values' object; export the lesson again.")
    files = entry.get("data_files", [])
    if not isinstance(files, list) or not all(
        isinstance(f, dict) and isinstance(f.get("path"), str) and isinstance(f.get("sha256"), str) for f in files
    ):
        raise DataFileError(
            f"lesson {lesson!r} has a malformed 'data_files' list (each item needs 'path' and 'sha256'); "
            "export the lesson again."
        )
    return entry


def verify_data_files(entry: dict, base: str | os.PathLike, *, digests: dict | None = None) -> list[Path]:
    """Check a lesson's data files against their recorded SHA-256; return their paths.

    Parameters
    ----------
    entry : dict
        A lesson entry (see :func:`lesson_entry`).
    base : path
        The folder that holds the results file (paths are relative to it).
    digests : dict, optional
        Filled with ``str(path) -> sha256`` of each verified file (the grader's cache key).

    Raises
    ------
    DataFileError
        A path leaves the folder (also through a link), a file is missing, is not a
        regular file (folder, FIFO, device), is larger than
        :data:`labkit.safefiles.DATA_MAX_BYTES`, or its bytes changed after the export
        (hash mismatch).
    """
    from labkit.safefiles import DATA_MAX_BYTES, read_regular

    base = Path(base).resolve()
    out = []
    for f in entry.get("data_files", []):
        rel = f["path"]
        if "\x00" in rel:
            raise DataFileError(f"data file {rel!r:.80} is not a valid path.")
        fp = (base / rel).resolve()
        if Path(rel).is_absolute() or not fp.is_relative_to(base):
            raise DataFileError(f"data file {rel!r:.80} is outside the submission folder; it cannot be graded.")
        if not os.path.lexists(fp):
            raise DataFileError(f"data file {rel!r:.80} is missing from the submission.")
        data = read_regular(fp, max_bytes=DATA_MAX_BYTES, what="data file", root=base, shown=rel[:80])
        digest = hashlib.sha256(data).hexdigest()
        if digest != f["sha256"].lower():
            raise DataFileError(
                f"data file {rel!r:.80} was changed after export (sha256 mismatch: recorded "
                f"{f['sha256'][:12]!r}..., file has {digest[:12]!r}...)."
            )
        if digests is not None:
            digests[str(fp)] = digest
        out.append(fp)
    return out


def export(lesson: str, values: dict, data_files=(), *, path: str | os.PathLike | None = None,
           student_id: str | None = None, verbose: bool = True) -> Path:
    """Add (or replace) one lesson's results in the student's results file.

    Parameters
    ----------
    lesson : str
        The notebook's name, e.g. ``"03-step-test"``.
    values : dict
        The lesson's numbers (SI units, as named in the schema).
    data_files : sequence of paths
        The data the numbers were computed from; their SHA-256 is recorded so the
        grader can recompute the numbers from exactly these files.
    path : path, optional
        Results file; default ``results.json`` in the current folder (the notebooks' folder).
    student_id : str, optional
        Default: the one already in the file, else ``$LABKIT_STUDENT_ID``, else ``"anonymous"``.
    verbose : bool
        Print what was saved (default); ``False`` for scripts exporting many students.

    Returns
    -------
    Path of the results file.
    """
    from labkit import __version__

    if not isinstance(lesson, str) or not lesson:
        raise ParameterError(f"lesson must be the notebook's name, e.g. '03-step-test', got {lesson!r}.")
    if not isinstance(values, dict):
        raise ParameterError(f"values must be a dict of name -> number, got {values!r}.")
    p = Path(path if path is not None else DEFAULT_PATH)
    doc = load(p) if p.exists() else {"schema": SCHEMA, "lessons": {}}
    if student_id is not None:
        doc["student_id"] = str(student_id)
    doc.setdefault("student_id", os.environ.get(STUDENT_ENV, "anonymous"))
    doc["labkit_version"] = __version__
    base = p.resolve().parent
    missing: list[str] = []
    files = []
    for f in data_files:
        fp = Path(f)
        if not fp.is_file():
            raise DataFileError(f"data file {str(f)!r} does not exist; save the lesson's data before exporting.")
        try:
            rel = fp.resolve().relative_to(base)
        except ValueError:
            raise DataFileError(
                f"data file {str(f)!r} is outside the results folder {str(base)!r}; save it under that folder "
                "so the submission is complete."
            ) from None
        files.append({"path": rel.as_posix(), "sha256": sha256_file(fp)})
    doc["lessons"][lesson] = {
        "exported_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "values": _json_value(lesson, values, missing),
        "data_files": files,
    }
    from labkit.safefiles import atomic_write

    with atomic_write(p, force=True, what="results file") as fh:   # a new file renamed into place
        fh.write(json.dumps(doc, indent=2, sort_keys=False) + "\n")
    if verbose:
        print(f"saved {lesson} results to {str(p)!r} ({len(files)} data file(s))")
    for name in missing:
        say(f"✗ {name} has no value yet (still ...): saved as missing. Fill it in and run this cell again.",
            hang=2)
    return p
