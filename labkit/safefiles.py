"""The one way labkit reads and writes files on someone else's behalf.

Ground floor (imports only :mod:`labkit.errors`). Bad input comes from people (a careless
student, a hurried instructor, a malicious submission), so every file labkit reads, its own
state files included (working-copy manifests, ``handout.json``, answer keys), and every file
it writes goes through this module.

Reading
    * :func:`read_regular` / :func:`read_text`: regular files only (a FIFO, device or folder
      is refused without blocking: ``O_NONBLOCK`` + ``fstat``), at most ``max_bytes``,
      optionally only inside a ``root`` folder (links resolved first);
      :func:`read_at` does the same relative to an open folder, links refused outright
      (``O_NOFOLLOW``), for folders a student controls; :func:`open_dir` / :func:`open_path`
      walk such folders one component at a time, never through a link.
    * :func:`parse_json` / :func:`load_json`: nesting depth and number length limited before
      :mod:`json` sees the text; with ``schema``, the types checked (:func:`check_schema`).
    * :func:`csv_rows`: CSV rows with limits on a cell's length, the rows and the columns.
    * :func:`hard_linked_outside`: a file whose inode has a name outside a folder.
    Every refusal is one :class:`~labkit.errors.DataFileError` naming the file and the limit.

Writing
    * :func:`check_output`: an existing output is refused unless ``force``; a FIFO, device,
      socket or folder is refused even with ``force``; a symbolic link is replaced only with
      ``force``, only when it leads to a regular file, and only when the user named it
      (``named=True``; labkit never writes through a link planted at a name it chose).
    * :func:`atomic_write` / :func:`atomic_path`: a temporary file created beside the target
      with ``O_CREAT | O_EXCL | O_NOFOLLOW``, renamed into place on success, removed on
      failure; with ``root``, the folders below ``root`` are walked without following a link,
      so nothing is written through a linked subfolder.
    * :func:`atomic_folder`: a folder written whole: built under a hidden temporary name,
      marked ``# status: incomplete`` (:data:`STATUS_FILE`) until it is renamed into place.
    * :func:`sheet_cell` / :func:`sheet_row`: spreadsheet-safe CSV cells (OWASP "CSV
      injection"): text starting with ``=``, ``+``, ``-``, ``@``, tab or CR gets a ``'``.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import json
import os
import re
import secrets
import shutil
import stat
from pathlib import Path, PurePosixPath

from labkit.errors import DataFileError, ParameterError

MB = 1024 * 1024
#: Size limits [bytes] of the files the grader reads (issue 10: results 5 MB, data 50 MB).
RESULTS_MAX_BYTES = 5 * MB
DATA_MAX_BYTES = 50 * MB
KEY_MAX_BYTES = 5 * MB
#: labkit's own small state files (manifests, rosters, motor files, status marks) [bytes].
STATE_MAX_BYTES = 2 * MB
#: JSON limits: nesting depth (a results file needs about 5) and characters of one number.
JSON_MAX_DEPTH = 64
JSON_MAX_NUMBER_CHARS = 64
#: Longest CSV cell [characters] (Python's csv default; a question text or an id is far shorter).
CSV_FIELD_MAX = 128 * 1024

#: First characters that make a spreadsheet read a cell as a formula (OWASP CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
_PLAIN_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIR_FLAGS = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _NOFOLLOW | _CLOEXEC
_READ_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0) | _CLOEXEC
#: The mark of a folder that is not written whole yet (:func:`atomic_folder`).
STATUS_FILE = ".labkit-status"
STATUS_INCOMPLETE = "# status: incomplete"
STATUS_COMPLETE = "# status: complete"


class UnsafePath(DataFileError):
    """A path in a folder someone else controls is a link, not a regular file/folder, too big, or leaves it."""


def _mb(n: int) -> str:
    return f"{n / MB:g} MB" if n >= MB else f"{n:,} bytes"


def kind(mode: int) -> str:
    """What an ``st_mode`` is, in words ("a FIFO (named pipe)", "a device", ...)."""
    if stat.S_ISREG(mode):
        return "a regular file"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


_kind = kind  # the older private name


# ------------------------------------------------------------------ reading
def inside(path, root) -> bool:
    """Whether ``path``, every symlink resolved, lies in the folder ``root`` (also resolved)."""
    try:
        return Path(os.path.realpath(path)).is_relative_to(Path(os.path.realpath(root)))
    except (OSError, ValueError):
        return False


def _read_fd(fd: int, name: str, what: str, max_bytes: int, exc=DataFileError) -> bytes:
    """The bytes of the open regular file ``fd`` (``fstat``-checked), at most ``max_bytes``, in one buffer."""
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        raise exc(f"{what} {name!r} is {kind(st.st_mode)}, not a regular file; it is not read.")
    if st.st_size > max_bytes:
        raise exc(f"{what} {name!r} is {_mb(st.st_size)}, over the {_mb(max_bytes)} limit; it is not read.")
    data = os.read(fd, st.st_size + 1) if st.st_size else b""
    parts = [data]
    total = len(data)
    while True:       # a file that grows while read (or a short read): go on, within the limit
        more = os.read(fd, min(1 << 20, max_bytes + 1 - total))
        if not more:
            break
        parts.append(more)
        total += len(more)
        if total > max_bytes:
            raise exc(f"{what} {name!r} grew past the {_mb(max_bytes)} limit while read; it is not read.")
    return parts[0] if len(parts) == 1 else b"".join(parts)


def read_regular(path, *, max_bytes: int, what: str = "file", root=None, shown: str | None = None) -> bytes:
    """The bytes of the regular file ``path``, refusing anything else.

    Parameters
    ----------
    path : path
    max_bytes : int
        Largest accepted size [bytes]; a larger file is refused (not read).
    what : str
        What the file is, for messages ("results file", "data file", ...).
    root : path, optional
        The folder the file must be in once every symlink is resolved.
    shown : str, optional
        The name used in messages (default ``str(path)``).

    Raises
    ------
    DataFileError
        Missing, outside ``root``, not a regular file (folder, FIFO, device, socket),
        larger than ``max_bytes`` or unreadable. Never blocks on a FIFO.
    """
    name = shown or str(path)
    real = os.path.realpath(path)
    if root is not None and not Path(real).is_relative_to(os.path.realpath(root)):
        raise DataFileError(f"{what} {name!r} leads outside {str(root)!r} (a link?); it is not read.")
    try:  # refuse a device, FIFO or folder before opening it at all (opening some devices acts)
        first = os.stat(real)
    except FileNotFoundError:
        raise DataFileError(f"{what} {name!r} does not exist.") from None
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be read ({exc.strerror or exc}).") from None
    if not stat.S_ISREG(first.st_mode):
        raise DataFileError(f"{what} {name!r} is {kind(first.st_mode)}, not a regular file; it is not read.")
    try:
        fd = os.open(real, _READ_FLAGS | _NOFOLLOW)
    except FileNotFoundError:
        raise DataFileError(f"{what} {name!r} does not exist.") from None
    except IsADirectoryError:
        raise DataFileError(f"{what} {name!r} is a folder, not a file.") from None
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be opened ({exc.strerror or exc}).") from None
    try:
        return _read_fd(fd, name, what, max_bytes)
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be read ({exc.strerror or exc}).") from None
    finally:
        os.close(fd)


def sha256_file(path, *, what: str = "file", max_bytes: int | None = None) -> str:
    """SHA-256 hex digest of the regular file ``path``, read in chunks (a FIFO or device is refused without
    blocking, as by :func:`read_regular`; ``max_bytes`` bounds the size when given)."""
    import hashlib

    name = str(path)
    try:
        fd = os.open(path, _READ_FLAGS)
    except FileNotFoundError:
        raise DataFileError(f"{what} {name!r} does not exist.") from None
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be opened ({exc.strerror or exc}).") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise DataFileError(f"{what} {name!r} is {kind(st.st_mode)}, not a regular file; it is not read.")
        if max_bytes is not None and st.st_size > max_bytes:
            raise DataFileError(f"{what} {name!r} is {_mb(st.st_size)}, over the {_mb(max_bytes)} limit.")
        h = hashlib.sha256()
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                return h.hexdigest()
            h.update(chunk)
    finally:
        os.close(fd)


def decode_text(data: bytes, name: str, what: str = "file") -> str:
    """UTF-8 text of ``data`` (a BOM dropped); binary data is a :class:`DataFileError` naming the byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DataFileError(f"{what} {name!r} is not UTF-8 text (byte {exc.start}); save it as UTF-8 "
                            "(a spreadsheet's 'CSV UTF-8').") from None


def read_text(path, *, max_bytes: int, what: str = "file", root=None, shown: str | None = None) -> str:
    """:func:`read_regular` decoded as UTF-8 (a BOM is dropped); binary data is refused."""
    data = read_regular(path, max_bytes=max_bytes, what=what, root=root, shown=shown)
    return decode_text(data, shown or str(path), what)


# ---- folders someone else controls: one component at a time, links refused
def relative_parts(rel: str, folder: str = "the submission folder") -> list[str]:
    """The components of a recorded relative path; raises :class:`UnsafePath` if it could leave ``folder``."""
    if not isinstance(rel, str) or not rel or "\\" in rel or "\x00" in rel:
        raise UnsafePath(f"path {rel!r:.80} is not a plain relative path")
    p = PurePosixPath(rel)
    parts = [x for x in p.parts if x != "."]
    if p.is_absolute() or not parts or any(x == ".." for x in parts):
        raise UnsafePath(f"path {rel!r:.80} leaves {folder}")
    return parts


def open_dir(parent_fd: int | None, name: str, *, create: bool = False, owner: tuple[int, int] | None = None,
             mode: int = 0o700) -> int:
    """Open folder ``name`` (in ``parent_fd``, or an absolute/cwd path if ``None``) without following a link.

    ``create`` makes it (``mode``, then ``chown`` to ``owner`` = (uid, gid)) if missing.
    Returns a file descriptor; raises :class:`UnsafePath` if ``name`` is a link or not a folder,
    ``FileNotFoundError`` if it is missing and not created.
    """
    kw = {} if parent_fd is None else {"dir_fd": parent_fd}
    try:
        return os.open(name, _DIR_FLAGS, **kw)
    except FileNotFoundError:
        if not create:
            raise
    except OSError as exc:
        if exc.errno in (errno.ELOOP, errno.ENOTDIR):
            raise UnsafePath(f"{name!r} is a link or not a folder; it was not followed") from None
        raise
    try:
        os.mkdir(name, mode, **kw)
    except FileExistsError:
        pass
    fd = open_dir(parent_fd, name)
    if owner is not None and os.geteuid() == 0:
        os.fchown(fd, *owner)
    os.fchmod(fd, mode)
    return fd


def open_path(root_fd: int, parts: list[str], *, create: bool = False, mode: int = 0o700) -> int:
    """Open the folder ``root/parts[0]/...`` component by component, links refused. Caller closes it.

    ``create`` makes missing folders (``mode``, the process's umask applied; no chown).
    """
    fd = os.dup(root_fd)
    for part in parts:
        try:
            if create:
                try:
                    os.mkdir(part, mode, dir_fd=fd)
                except FileExistsError:
                    pass
            nxt = open_dir(fd, part)
        finally:
            os.close(fd)
        fd = nxt
    return fd


def read_at(dir_fd: int, name: str, limit: int, *, owner_uid: int | None = None, what: str = "file") -> bytes:
    """The bytes of the regular file ``name`` in ``dir_fd`` (not a link, FIFO, device), at most ``limit``.

    ``owner_uid``: the file must belong to this user (a hard link to someone else's file is refused).
    Raises FileNotFoundError, or :class:`UnsafePath` saying why the file is refused.
    """
    try:
        fd = os.open(name, _READ_FLAGS | _NOFOLLOW, dir_fd=dir_fd)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafePath(f"{what} {name!r} is a symbolic link; links are not followed") from None
        raise
    try:
        if owner_uid is not None:
            st = os.fstat(fd)
            if st.st_uid != owner_uid:
                raise UnsafePath(f"{what} {name!r} does not belong to the student (uid {st.st_uid}, "
                                 f"expected {owner_uid})")
        return _read_fd(fd, name, what, limit, exc=UnsafePath)
    finally:
        os.close(fd)


def hard_linked_outside(path, root) -> bool:
    """Whether the regular file ``path`` has a name (a hard link) outside the folder ``root``.

    Counts the names of its inode under ``root`` (links not followed); fewer than the
    inode's link count means another name exists elsewhere (another student's file, a key).
    """
    st = os.stat(path)
    if st.st_nlink <= 1:
        return False
    found = 0
    for dirpath, _dirs, filenames in os.walk(root, followlinks=False):
        for n in filenames:
            try:
                s = os.lstat(os.path.join(dirpath, n))
            except OSError:
                continue
            if s.st_ino == st.st_ino and s.st_dev == st.st_dev:
                found += 1
    return found < st.st_nlink


# ---- JSON
_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def json_depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` in JSON text (strings ignored)."""
    import numpy as np

    bare = _STRINGS.sub('""', text).encode("utf-8", "replace")
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(b, (0x5B, 0x7B)).astype(np.int64) - np.isin(b, (0x5D, 0x7D)).astype(np.int64)
    return int(np.cumsum(step).max(initial=0))


_TYPE_WORDS = {dict: "an object", list: "a list", str: "text", int: "a whole number", float: "a number",
               bool: "true or false", type(None): "null"}


def _words(t) -> str:
    ts = t if isinstance(t, tuple) else (t,)
    if float in ts:
        ts = tuple(x for x in ts if x is not int)   # "a number" covers the whole ones
    return " or ".join(_TYPE_WORDS.get(x, x.__name__) for x in ts)


def check_schema(doc, schema, source: str, *, hint: str = "", where: str = "") -> None:
    """Check parsed JSON ``doc`` against a small ``schema``; raise one :class:`DataFileError` naming the place.

    A schema is a type or a tuple of types (``str``, ``int``, ``float``: a number, ``bool``,
    ``list``, ``dict``, ``type(None)``); a ``dict`` of key -> schema (an object; a key ending
    in ``?`` is optional; the key ``...`` gives the schema of every other key, else other
    keys are allowed and not checked); or a one-item ``list`` (a list of that schema).
    ``int`` never accepts ``true``/``false``; ``float`` accepts whole numbers too.
    """
    tail = f"; {hint}." if hint else "."
    at = where or "the top level"

    def fail(expected: str):
        got = type(doc).__name__ if not isinstance(doc, bool) else "true/false"
        raise DataFileError(f"{source!r}: {at} must be {expected}, got {got} {_short(doc)}{tail}")

    if isinstance(schema, dict):
        if not isinstance(doc, dict):
            fail("an object")
        for key, sub in schema.items():
            if key is Ellipsis:
                continue
            name = key.rstrip("?")
            if name not in doc:
                if key.endswith("?"):
                    continue
                raise DataFileError(f"{source!r}: {at} has no {name!r}{tail}")
            check_schema(doc[name], sub, source, hint=hint, where=f"{where}.{name}" if where else repr(name))
        if Ellipsis in schema:
            known = {k.rstrip("?") for k in schema if k is not Ellipsis}
            for key, value in doc.items():
                if key not in known:
                    check_schema(value, schema[Ellipsis], source, hint=hint,
                                 where=f"{where}[{key!r:.40}]" if where else f"[{key!r:.40}]")
        return
    if isinstance(schema, list):
        if not isinstance(doc, list):
            fail("a list")
        for k, item in enumerate(doc):
            check_schema(item, schema[0], source, hint=hint, where=f"{where}[{k}]")
        return
    types = schema if isinstance(schema, tuple) else (schema,)
    ok = any((isinstance(doc, t) and not (isinstance(doc, bool) and t in (int, float)))
             or (t is float and isinstance(doc, int) and not isinstance(doc, bool)) for t in types)
    if not ok:
        fail(_words(schema))


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def parse_json(text: str, source: str = "JSON", *, max_depth: int = JSON_MAX_DEPTH,
               max_number_chars: int = JSON_MAX_NUMBER_CHARS, hint: str = "", schema=None):
    """``json.loads`` with limits: nesting deeper than ``max_depth`` or a number longer than
    ``max_number_chars`` characters is a :class:`DataFileError` (not a RecursionError or a
    5,000-digit int). Invalid JSON is a DataFileError naming the line and column; ``hint``
    (what to do) ends every message. ``schema``: the types the document must have
    (:func:`check_schema`)."""
    tail = f"; {hint}." if hint else "."
    depth = json_depth(text)
    if depth > max_depth:
        raise DataFileError(f"{source!r} nests {depth} levels deep (limit {max_depth}){tail}")

    def number(kind_):
        def parse(s: str):
            if len(s) > max_number_chars:
                raise DataFileError(f"{source!r} has a {len(s)}-character number (limit {max_number_chars}){tail}")
            return kind_(s)
        return parse

    try:
        doc = json.loads(text, parse_int=number(int), parse_float=number(float))
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{source!r} is not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})"
                            f"{tail}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise DataFileError(f"{source!r} nests too deeply{tail}") from None
    if schema is not None:
        check_schema(doc, schema, source, hint=hint)
    return doc


def load_json(path, *, max_bytes: int, what: str = "JSON file", root=None, shown: str | None = None,
              schema=None, hint: str = ""):
    """Read and parse a JSON file with :func:`read_text` and :func:`parse_json` (``schema`` checked)."""
    name = shown or str(path)
    return parse_json(read_text(path, max_bytes=max_bytes, what=what, root=root, shown=name), name,
                      schema=schema, hint=hint)


# ---- CSV
def csv_rows(text: str, source: str, *, what: str = "CSV file", delimiter: str = ",", first_line: int = 1,
             max_field: int = CSV_FIELD_MAX, max_rows: int | None = None, max_cols: int | None = None):
    """Yield ``(line number, cells)`` of CSV ``text``; refuse, naming the line and the limit, a cell
    over ``max_field`` characters, more than ``max_rows`` rows or more than ``max_cols`` cells in a row.

    (Python's own limit gives ``_csv.Error: field larger than field limit``, not a line to fix.)
    """
    import io

    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)
    rows = 0
    while True:
        try:
            cells = next(reader)
        except StopIteration:
            return
        except csv.Error as exc:
            line = first_line + reader.line_num - 1
            if "field larger" in str(exc):
                raise DataFileError(f"{what} {source!r} line {line}: a cell is longer than {max_field:,} "
                                    "characters (the limit); is this the right file?") from None
            raise DataFileError(f"{what} {source!r} line {line} is not valid CSV ({exc}).") from None
        line = first_line + reader.line_num - 1
        if any(len(c) > max_field for c in cells):
            raise DataFileError(f"{what} {source!r} line {line}: a cell is longer than {max_field:,} characters "
                                "(the limit); is this the right file?")
        if max_cols is not None and len(cells) > max_cols:
            raise DataFileError(f"{what} {source!r} line {line} has {len(cells):,} cells, over the limit of "
                                f"{max_cols:,}.")
        rows += 1
        if max_rows is not None and rows > max_rows:
            raise DataFileError(f"{what} {source!r} has more than {max_rows:,} rows (the limit); split it.")
        yield line, cells


# ------------------------------------------------------------------ writing
def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _lstat(name, dir_fd=None):
    try:
        return os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
    except FileNotFoundError:
        return None


def _target(p: Path, st, *, force: bool, what: str, named: bool) -> Path:
    """The file to replace for the existing entry ``p`` (lstat ``st``), or a ParameterError."""
    shown = str(p)
    if stat.S_ISDIR(st.st_mode):
        raise ParameterError(f"{what} {shown!r} is a folder; give a file name inside it.")
    if stat.S_ISLNK(st.st_mode):
        if not force:
            raise ParameterError(f"{what} {shown!r} already exists (a symbolic link); pass --force to replace "
                                 "the file it leads to (or choose another name).")
        if not named:
            raise ParameterError(f"{what} {shown!r} is a symbolic link planted where labkit writes; labkit does "
                                 "not write through a link it did not get from you: remove it.")
        try:
            real_st = os.stat(p)
        except (FileNotFoundError, OSError):
            raise ParameterError(f"{what} {shown!r} is a symbolic link to nothing "
                                 f"({os.readlink(p)!r:.80}); it is not replaced, even with --force: remove it "
                                 "or choose another name.") from None
        if not stat.S_ISREG(real_st.st_mode):
            raise ParameterError(f"{what} {shown!r} is a symbolic link to {kind(real_st.st_mode)}; labkit replaces "
                                 "only regular files, even with --force: choose another name.")
        return Path(os.path.realpath(p))
    if not stat.S_ISREG(st.st_mode):
        raise ParameterError(f"{what} {shown!r} already exists and is {kind(st.st_mode)}, not a regular file; "
                             "labkit never replaces one, even with --force: choose another name.")
    if not force:
        raise ParameterError(f"{what} {shown!r} already exists; pass --force to replace it "
                             "(or choose another name).")
    return p


def check_output(path, *, force: bool = False, what: str = "output", named: bool = True) -> Path:
    """The output ``path`` as a Path, if it may be written.

    Parameters
    ----------
    path : path
    force : bool
        Replace an existing regular file (``--force``).
    what : str
        What the output is, for messages ("--out file", "answer key", ...).
    named : bool
        The user named this path (on the command line or in a call). Only then is an existing
        link to a regular file replaced (the file it leads to, with ``force``); at a name labkit
        chose (a default, a derived name) a link is always refused.

    Raises
    ------
    ParameterError
        ``path`` exists and ``force`` is false (the message names the file and ``--force``),
        ``path`` is a folder, a FIFO, device or socket (even with ``force``), a link that is
        dangling, leads to something else than a regular file or was not named, or its folder
        does not exist.
    """
    p = Path(os.fspath(path))
    parent = p.parent if str(p.parent) else Path(".")
    st = _lstat(p)
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise ParameterError(f"{what} {str(p)!r} is a folder; give a file name inside it.")
    if not parent.is_dir():
        raise ParameterError(f"the folder {str(parent)!r} for the {what} {str(p)!r} does not exist; "
                             "create it first (mkdir) or choose another path.")
    if st is not None:
        _target(p, st, force=force, what=what, named=named)
    return p


def _new_temp(dir_fd: int, base: str, mode: int = 0o600, tag: str = "") -> tuple[int, str]:
    """A new file ``.<base>.<tag><random>.tmp`` in ``dir_fd``, created with ``O_EXCL | O_NOFOLLOW``: (fd, name)."""
    for _ in range(100):
        name = f".{base[:80]}.{tag}{secrets.token_hex(6)}.tmp"
        try:
            return os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, mode,
                           dir_fd=dir_fd), name
        except FileExistsError:
            continue
    raise ParameterError(f"cannot create a temporary file beside {base!r}.")  # pragma: no cover


def _anonymous_temp(dir_fd: int) -> int | None:
    """A new file without a name in ``dir_fd`` (Linux ``O_TMPFILE``), or None where the system or file
    system has none. Killed before it is linked into place (SIGKILL, power), it leaves nothing behind."""
    flag = getattr(os, "O_TMPFILE", 0)
    if not flag:
        return None
    try:
        return os.open(".", flag | os.O_WRONLY | _CLOEXEC, 0o600, dir_fd=dir_fd)
    except OSError:          # EOPNOTSUPP, EISDIR or EINVAL: a file system without unnamed files
        return None


def _link_temp(fd: int, dir_fd: int, base: str) -> str:
    """Give the unnamed file ``fd`` a fresh temporary name in ``dir_fd`` (to rename into place at once)."""
    for _ in range(100):
        name = f".{base[:80]}.{secrets.token_hex(6)}.tmp"
        try:
            os.link(f"/proc/self/fd/{fd}", name, dst_dir_fd=dir_fd, follow_symlinks=True)
            return name
        except FileExistsError:
            continue
    raise ParameterError(f"cannot create a temporary file beside {base!r}.")  # pragma: no cover


def _open_parent(p: Path, root) -> tuple[int, str]:
    """(fd of the folder ``p`` goes in, ``p``'s name). With ``root``: walked from ``root`` without
    following a link (a linked subfolder is refused), missing folders created."""
    if root is None:
        parent = p.parent if str(p.parent) else Path(".")
        return os.open(parent, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _CLOEXEC), p.name
    root = Path(os.fspath(root))
    try:
        rel = Path(os.path.abspath(p)).relative_to(os.path.abspath(root))
    except ValueError:
        raise ParameterError(f"{str(p)!r} is not inside {str(root)!r}; it is not written.") from None
    parts = list(rel.parts)
    if not parts:
        raise ParameterError(f"{str(p)!r} is the folder {str(root)!r} itself, not a file in it.")
    root_fd = os.open(root, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _CLOEXEC)
    try:
        return open_path(root_fd, parts[:-1], create=True, mode=0o777), parts[-1]
    except UnsafePath:
        raise ParameterError(f"{str(p)!r}: a folder on the way from {str(root)!r} is a link or not a folder; "
                             "labkit does not write through a linked subfolder.") from None
    finally:
        os.close(root_fd)


@contextlib.contextmanager
def _atomic(path, *, force: bool, what: str, named: bool, root, unnamed: bool = False):
    """Yield ``(folder, temp name, fd)``; on success rename the temporary file onto the target.

    ``unnamed``: for a writer that takes the open file, not a name (:func:`atomic_write`), the
    temporary file has no name while it is written (``O_TMPFILE`` where the system has it; the
    temp name is then its ``/proc/self/fd`` path): a process killed meanwhile leaves nothing behind."""
    p = Path(os.fspath(path))
    if root is None:
        check_output(p, force=force, what=what, named=named)
    folder = p.parent if str(p.parent) else Path(".")
    dir_fd, name = _open_parent(p, root)
    try:
        st = _lstat(name, dir_fd)
        if st is not None:     # the file to replace: the entry itself, or the one a named link leads to
            target = _target(p, st, force=force, what=what, named=named and root is None)
            if target != p:
                os.close(dir_fd)
                dir_fd, name = _open_parent(target, None)
                folder = target.parent
        old = _lstat(name, dir_fd)
        mode = stat.S_IMODE(old.st_mode) if old is not None else 0o666 & ~_umask()
        # an unnamed file where the system has them (nothing is left if the process is killed), else a
        # named one (always for writers that take a name: they may open it through labkit's writers again)
        fd = _anonymous_temp(dir_fd) if unnamed else None
        tmp = None if fd is None else f"/proc/self/fd/{fd}"
        if fd is None:
            fd, tmp = _new_temp(dir_fd, name)
        anonymous = tmp.startswith("/proc/")
        try:
            yield folder, tmp, fd
            now = _lstat(name, dir_fd)
            if now is not None and old is None and not force:
                raise ParameterError(f"{what} {str(p)!r} appeared while it was being written; pass --force to "
                                     "replace it.")
            if now is not None and not stat.S_ISREG(now.st_mode):
                raise ParameterError(f"{what} {str(p)!r} became {kind(now.st_mode)} while it was being written; "
                                     "it is not replaced.")
            os.fchmod(fd, mode)
            if anonymous:
                tmp = _link_temp(fd, dir_fd, name)
                anonymous = False
            os.close(fd)
            fd = -1
            os.rename(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        except BaseException:
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
            if not anonymous:
                with contextlib.suppress(OSError):
                    os.unlink(tmp, dir_fd=dir_fd)
            raise
    finally:
        os.close(dir_fd)


@contextlib.contextmanager
def atomic_write(path, *, force: bool = False, what: str = "output", binary: bool = False, named: bool = True,
                 root=None):
    """Open a new temporary file beside ``path`` for writing; rename it into place on success.

    Yields the open file (text, UTF-8, ``newline=""``; or binary). If the block raises (or is
    interrupted) the temporary file is removed and ``path`` is untouched. ``force`` and
    ``named`` as in :func:`check_output`. ``root``: ``path`` lies in this folder and every
    folder on the way is opened without following a link (missing ones are made); an
    existing link or non-regular file at ``path`` is refused.
    """
    with _atomic(path, force=force, what=what, named=named, root=root, unnamed=True) as (folder, tmp, fd):
        kw = {} if binary else {"encoding": "utf-8", "newline": ""}
        with os.fdopen(os.dup(fd), "wb" if binary else "w", **kw) as fh:
            yield fh


@contextlib.contextmanager
def atomic_path(path, *, force: bool = False, what: str = "output", named: bool = True):
    """Yield the path of a new temporary file beside ``path``; on success rename it to ``path``.

    For writers that take a file name (``savefig``). See :func:`atomic_write`.
    """
    with _atomic(path, force=force, what=what, named=named, root=None) as (folder, tmp, fd):
        yield folder / tmp


def write_bytes(path, data: bytes, *, force: bool = False, what: str = "output", named: bool = True,
                root=None) -> Path:
    """Write ``data`` to ``path`` through :func:`atomic_write` (binary)."""
    with atomic_write(path, force=force, what=what, binary=True, named=named, root=root) as fh:
        fh.write(data)
    return Path(os.fspath(path))


def write_new(dir_fd: int, name: str, data: bytes, *, mode: int = 0o600,
              owner: tuple[int, int] | None = None) -> None:
    """Create the file ``name`` in ``dir_fd`` whole: written to a temporary file (``O_EXCL | O_NOFOLLOW``),
    then linked into place only if ``name`` still does not exist (nothing is overwritten, no link followed).

    Raises ``FileExistsError`` if ``name`` exists.
    """
    fd, tmp = _new_temp(dir_fd, name, mode)
    try:
        if owner is not None and os.geteuid() == 0:
            os.fchown(fd, *owner)
        os.fchmod(fd, mode)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
        os.close(fd)
        fd = -1
        os.link(tmp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd, follow_symlinks=False)
    finally:
        if fd >= 0:
            os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp, dir_fd=dir_fd)


def open_recording(path, *, force: bool = False, what: str = "recording", named: bool = True):
    """A file written line by line as samples arrive: ``(file, temp path or None)``.

    A new ``path`` is created with ``O_CREAT | O_EXCL | O_NOFOLLOW`` and written in place (every
    line is on disk as it comes). An existing one (only with ``force``; the rules of
    :func:`check_output`) is replaced when the recording closes: the samples go to a temporary
    file beside it, which :func:`finish_recording` renames onto it.
    """
    p = Path(os.fspath(path))
    check_output(p, force=force, what=what, named=named)
    st = _lstat(p)
    if st is None:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC, 0o666)
        return os.fdopen(fd, "w", encoding="utf-8", newline=""), None
    target = _target(p, st, force=force, what=what, named=named)
    dir_fd, name = _open_parent(target, None)
    try:
        fd, tmp = _new_temp(dir_fd, name, tag="recording-")
    finally:
        os.close(dir_fd)
    folder = target.parent if str(target.parent) else Path(".")
    return os.fdopen(fd, "w", encoding="utf-8", newline=""), (folder / tmp, target)


def finish_recording(pending, *, what: str = "recording") -> None:
    """Rename the temporary file of :func:`open_recording` onto the file it replaces (a regular file
    still, or it is left where it is and named)."""
    if pending is None:
        return
    tmp, target = pending
    st = _lstat(target)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise DataFileError(f"the {what} {str(target)!r} became {kind(st.st_mode)} during the run; it is not "
                            f"replaced: the samples are in {str(tmp)!r}.")
    mode = stat.S_IMODE(st.st_mode) if st is not None else 0o666 & ~_umask()
    try:
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except OSError as exc:
        raise DataFileError(f"the {what} could not replace {str(target)!r} ({exc.strerror or exc}); the samples "
                            f"are in {str(tmp)!r}.") from None


# ---- folders written whole
def folder_status(folder) -> str | None:
    """``"incomplete"`` / ``"complete"`` from a folder's :data:`STATUS_FILE` mark, or ``None`` without one."""
    p = Path(folder) / STATUS_FILE
    if not os.path.lexists(p):
        return None
    text = read_text(p, max_bytes=64 * 1024, what="status mark", shown=str(p))
    for line in text.splitlines():
        if line.strip().startswith("# status:"):
            return line.split(":", 1)[1].strip()
    return "incomplete"


def _write_status(folder_fd: int, status: str, what: str) -> None:
    fd, tmp = _new_temp(folder_fd, STATUS_FILE, 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"# status: {status}\n# written by: {what}\n")
    os.rename(tmp, STATUS_FILE, src_dir_fd=folder_fd, dst_dir_fd=folder_fd)


@contextlib.contextmanager
def atomic_folder(out, *, what: str = "output folder", mode: int = 0o700):
    """Build the folder ``out`` whole: yield a new hidden folder beside it, marked ``# status:
    incomplete``; on success mark it complete and rename it to ``out`` (which must not exist, or
    be an empty folder). On an exception the temporary folder is removed; if the process is
    killed it stays, hidden and marked incomplete, and ``out`` does not appear.

    Raises
    ------
    ParameterError
        ``out`` exists and is not an empty folder, is a link, or its folder does not exist.
    """
    p = Path(os.fspath(out))
    st = _lstat(p)
    if st is not None and (not stat.S_ISDIR(st.st_mode) or any(os.scandir(p))):
        raise ParameterError(f"{what} {str(p)!r} exists and is not an empty folder; write into a new folder "
                             "(e.g. submissions-DATE) so nothing earlier is mixed in or replaced.")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"the folder {str(parent)!r} for the {what} {str(p)!r} does not exist; create it "
                             "first.")
    tmp = parent / f".{p.name}.incomplete-{secrets.token_hex(4)}"
    os.mkdir(tmp, mode)
    try:
        fd = os.open(tmp, _DIR_FLAGS)
        try:
            _write_status(fd, "incomplete", what)
        finally:
            os.close(fd)
        yield tmp
        fd = os.open(tmp, _DIR_FLAGS)
        try:
            _write_status(fd, "complete", what)
        finally:
            os.close(fd)
        if _lstat(p) is not None:
            os.rmdir(p)            # the empty folder the user made for it (refused above if not empty)
        os.rename(tmp, p)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


# ------------------------------------------------------------------ spreadsheet-safe cells
def sheet_cell(value):
    """A CSV cell a spreadsheet will not run: text starting with ``= + - @``, tab or CR gets a
    leading ``'`` (OWASP); numbers, and text that is a plain number (``-1.5``), stay as they are."""
    if value is None or isinstance(value, (bool, int, float)):
        return value
    text = str(value)
    if text.startswith(FORMULA_STARTS) and not _PLAIN_NUMBER.fullmatch(text):
        return "'" + text
    return text


def sheet_row(row):
    """:func:`sheet_cell` of every value of a dict (or a sequence)."""
    if isinstance(row, dict):
        return {sheet_cell(k): sheet_cell(v) for k, v in row.items()}
    return [sheet_cell(v) for v in row]
