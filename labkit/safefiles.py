"""Safe file handling for everything labkit writes or reads on someone else's behalf.

Ground floor (imports only :mod:`labkit.errors`). Bad input comes from people (a careless
student, a hurried instructor, a malicious submission), so:

* **no surprise overwrite**: :func:`check_output` refuses an existing output unless
  ``force``, naming the file and ``--force``; a missing output folder is named;
* **atomic outputs**: :func:`atomic_write` / :func:`atomic_path` write a temporary file in
  the same folder and :func:`os.replace` it into place, so an interrupted command leaves the
  old file or none, never a fragment;
* **spreadsheet-safe CSV** (OWASP "CSV injection"): :func:`sheet_cell` puts a ``'`` before
  text cells that start with ``=``, ``+``, ``-``, ``@``, tab or carriage return; numbers stay
  numbers;
* **bounded reading**: :func:`read_regular` opens regular files only (a FIFO, device or
  folder is refused without blocking: ``O_NONBLOCK`` + ``fstat``), at most ``max_bytes``,
  optionally only inside a ``root`` folder (symlinks resolved first);
  :func:`parse_json` limits nesting depth and number length before :mod:`json` sees the text.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from pathlib import Path

from labkit.errors import DataFileError, ParameterError

MB = 1024 * 1024
#: Size limits [bytes] of the files the grader reads (issue 10: results 5 MB, data 50 MB).
RESULTS_MAX_BYTES = 5 * MB
DATA_MAX_BYTES = 50 * MB
KEY_MAX_BYTES = 5 * MB
#: JSON limits: nesting depth (a results file needs about 5) and characters of one number.
JSON_MAX_DEPTH = 64
JSON_MAX_NUMBER_CHARS = 64

#: First characters that make a spreadsheet read a cell as a formula (OWASP CSV injection).
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
_PLAIN_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")


# ------------------------------------------------------------------ writing
def check_output(path, *, force: bool = False, what: str = "output") -> Path:
    """The output ``path`` as a Path, if it may be written.

    Raises
    ------
    ParameterError
        ``path`` exists and ``force`` is false (the message names the file and
        ``--force``), ``path`` is a folder, or its folder does not exist.
    """
    p = Path(os.fspath(path))
    if p.is_dir():
        raise ParameterError(f"{what} {str(p)!r} is a folder; give a file name inside it.")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ParameterError(f"the folder {str(parent)!r} for the {what} {str(p)!r} does not exist; "
                             "create it first (mkdir) or choose another path.")
    if (p.exists() or p.is_symlink()) and not force:
        raise ParameterError(f"{what} {str(p)!r} already exists; pass --force to replace it "
                             "(or choose another name).")
    return p


def _mode_for(p: Path) -> int:
    """Permissions of the file replaced, else the usual ones for a new file (0666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(p).st_mode)
    except OSError:
        mask = os.umask(0o022)
        os.umask(mask)
        return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path, *, force: bool = False, what: str = "output"):
    """Yield a temporary path in the folder of ``path``; on success rename it to ``path``.

    For writers that take a file name (``savefig``, ``write_measurement``). If the
    block raises (or is interrupted), the temporary file is removed and ``path`` is
    untouched. ``force`` as in :func:`check_output` (checked before and at the rename).
    """
    p = check_output(path, force=force, what=what)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent if str(p.parent) else ".")
    os.close(fd)
    try:
        yield Path(tmp)
        if not force and (p.exists() or p.is_symlink()):
            raise ParameterError(f"{what} {str(p)!r} appeared while it was being written; pass --force to "
                                 "replace it.")
        os.chmod(tmp, _mode_for(p))
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_write(path, *, force: bool = False, what: str = "output", binary: bool = False):
    """Open a temporary file beside ``path`` for writing; rename it into place on success.

    Yields the open file (text, UTF-8, ``newline=""``; or binary). See :func:`atomic_path`.
    """
    with atomic_path(path, force=force, what=what) as tmp:
        if binary:
            with open(tmp, "wb") as fh:
                yield fh
        else:
            with open(tmp, "w", encoding="utf-8", newline="") as fh:
                yield fh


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


# ------------------------------------------------------------------ reading
def inside(path, root) -> bool:
    """Whether ``path``, every symlink resolved, lies in the folder ``root`` (also resolved)."""
    try:
        return Path(os.path.realpath(path)).is_relative_to(Path(os.path.realpath(root)))
    except (OSError, ValueError):
        return False


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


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
        raise DataFileError(f"{what} {name!r} is {_kind(first.st_mode)}, not a regular file; it is not read.")
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(real, flags)
    except FileNotFoundError:
        raise DataFileError(f"{what} {name!r} does not exist.") from None
    except IsADirectoryError:
        raise DataFileError(f"{what} {name!r} is a folder, not a file.") from None
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be opened ({exc.strerror or exc}).") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise DataFileError(f"{what} {name!r} is {_kind(st.st_mode)}, not a regular file; it is not read.")
        if st.st_size > max_bytes:
            raise DataFileError(f"{what} {name!r} is {st.st_size / MB:.1f} MB, over the {max_bytes / MB:g} MB "
                                "limit; it is not read.")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise DataFileError(f"{what} {name!r} grew past the {max_bytes / MB:g} MB limit while read.")
        return b"".join(chunks)
    except OSError as exc:
        raise DataFileError(f"{what} {name!r} cannot be read ({exc.strerror or exc}).") from None
    finally:
        os.close(fd)


def read_text(path, *, max_bytes: int, what: str = "file", root=None, shown: str | None = None) -> str:
    """:func:`read_regular` decoded as UTF-8 (a BOM is dropped); binary data is refused."""
    data = read_regular(path, max_bytes=max_bytes, what=what, root=root, shown=shown)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataFileError(f"{what} {shown or str(path)!r} is not UTF-8 text.") from None


_STRINGS = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def json_depth(text: str) -> int:
    """Deepest nesting of ``[``/``{`` in JSON text (strings ignored)."""
    import numpy as np

    bare = _STRINGS.sub('""', text).encode("utf-8", "replace")
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(b, (0x5B, 0x7B)).astype(np.int64) - np.isin(b, (0x5D, 0x7D)).astype(np.int64)
    return int(np.cumsum(step).max(initial=0))


def parse_json(text: str, source: str = "JSON", *, max_depth: int = JSON_MAX_DEPTH,
               max_number_chars: int = JSON_MAX_NUMBER_CHARS, hint: str = ""):
    """``json.loads`` with limits: nesting deeper than ``max_depth`` or a number longer than
    ``max_number_chars`` characters is a :class:`DataFileError` (not a RecursionError or a
    5,000-digit int). Invalid JSON is a DataFileError naming the line and column; ``hint``
    (what to do) ends every message."""
    tail = f"; {hint}." if hint else "."
    depth = json_depth(text)
    if depth > max_depth:
        raise DataFileError(f"{source!r} nests {depth} levels deep (limit {max_depth}){tail}")

    def number(kind):
        def parse(s: str):
            if len(s) > max_number_chars:
                raise DataFileError(f"{source!r} has a {len(s)}-character number (limit {max_number_chars}){tail}")
            return kind(s)
        return parse

    try:
        return json.loads(text, parse_int=number(int), parse_float=number(float))
    except json.JSONDecodeError as exc:
        raise DataFileError(f"{source!r} is not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})"
                            f"{tail}") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise DataFileError(f"{source!r} nests too deeply{tail}") from None


def load_json(path, *, max_bytes: int, what: str = "JSON file", root=None, shown: str | None = None):
    """Read and parse a JSON file with :func:`read_text` and :func:`parse_json`."""
    name = shown or str(path)
    return parse_json(read_text(path, max_bytes=max_bytes, what=what, root=root, shown=name), name)
