"""Reading and writing inside students' folders without following their links.

The instructor's commands (``labkit class handout`` / ``collect``) run with more
rights than a student (root on a class hub) inside folders the students own. A
careless or malicious student can put a symbolic link, a FIFO or a huge file
where a lesson file is expected; these helpers walk every path component with
``O_NOFOLLOW`` relative to an open folder, so a link is refused instead of
followed, only regular files are read, and reads stop at a size limit.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import PurePosixPath

from labkit.errors import DataFileError

_DIR_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)


class UnsafePath(DataFileError):
    """A path in a student's folder is a link, not a regular file/folder, too big, or leaves the folder."""


def relative_parts(rel: str) -> list[str]:
    """The components of a recorded relative path; raises :class:`UnsafePath` if it could leave its folder."""
    if not isinstance(rel, str) or not rel or "\\" in rel or "\x00" in rel:
        raise UnsafePath(f"path {rel!r} is not a plain relative path")
    p = PurePosixPath(rel)
    parts = [x for x in p.parts if x != "."]
    if p.is_absolute() or not parts or any(x == ".." for x in parts):
        raise UnsafePath(f"path {rel!r} leaves the submission folder")
    return parts


def open_dir(parent_fd: int | None, name: str, *, create: bool = False, owner: tuple[int, int] | None = None,
             mode: int = 0o700) -> int:
    """Open folder ``name`` (in ``parent_fd``, or an absolute/cwd path if ``None``) without following a link.

    ``create`` makes it (``mode``, then ``chown`` to ``owner`` = (uid, gid)) if missing.
    Returns a file descriptor; raises :class:`UnsafePath` if ``name`` is a link or not a folder.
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


def open_path(root_fd: int, parts: list[str]) -> int:
    """Open the folder ``root/parts[0]/...`` component by component, links refused. Caller closes it."""
    fd = os.dup(root_fd)
    for part in parts:
        try:
            nxt = open_dir(fd, part)
        finally:
            os.close(fd)
        fd = nxt
    return fd


def read_regular(dir_fd: int, name: str, limit: int, *, owner_uid: int | None = None) -> bytes:
    """The bytes of the regular file ``name`` in ``dir_fd`` (not a link, FIFO, device), at most ``limit``.

    ``owner_uid``: the file must belong to this user (a hard link to someone else's file is refused).
    Raises FileNotFoundError, or :class:`UnsafePath` saying why the file is refused.
    """
    try:
        fd = os.open(name, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0),
                     dir_fd=dir_fd)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UnsafePath(f"{name!r} is a symbolic link; links are not followed") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UnsafePath(f"{name!r} is not a regular file")
        if owner_uid is not None and st.st_uid != owner_uid:
            raise UnsafePath(f"{name!r} does not belong to the student (uid {st.st_uid}, expected {owner_uid})")
        if st.st_size > limit:
            raise UnsafePath(f"{name!r} is {st.st_size} bytes, over the {limit} byte limit")
        chunks, total = [], 0
        while True:
            b = os.read(fd, 1 << 16)
            if not b:
                break
            total += len(b)
            if total > limit:
                raise UnsafePath(f"{name!r} grew over the {limit} byte limit while being read")
            chunks.append(b)
        return b"".join(chunks)
    finally:
        os.close(fd)


def write_new(dir_fd: int, name: str, data: bytes, *, mode: int = 0o600,
              owner: tuple[int, int] | None = None) -> None:
    """Create the file ``name`` in ``dir_fd`` (it must not exist: nothing is overwritten, no link followed)."""
    fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0),
                 mode, dir_fd=dir_fd)
    try:
        if owner is not None and os.geteuid() == 0:
            os.fchown(fd, *owner)
        os.fchmod(fd, mode)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
