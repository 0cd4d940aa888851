"""The check every reader and writer of a file makes before it uses the path: the path names a
regular file, or nothing yet, and is not a symbolic link.

A writer told to write a device (``--out /dev/null``), a FIFO or a folder, and a reader given one
(a FIFO blocks a reader, ``/dev/zero`` never ends), is refused in one line, before anything is
read or written; a link is never followed, since a folder received from someone else could point
it at any file.  :func:`read_bytes` opens without following a link and without blocking, and checks
what it opened (so a path swapped after the check is refused too), up to a stated size.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

READ_LIMIT = 1 << 30  # the largest file a tool reads whole: 1 GiB


class NotAPlainFile(ValueError):
    """A path that names a link, a folder, a device, a FIFO or a socket where a file is needed."""


def _kind(mode: int) -> str | None:
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    if stat.S_ISDIR(mode):
        return "a folder"
    return "a device, FIFO or socket"


def _refusal(path: Path, kind: str) -> NotAPlainFile:
    remedy = "remove the link, or choose another path" if kind == "a symbolic link" else "choose another path"
    return NotAPlainFile(f"{path} is {kind}, not a regular file ({remedy})")


def check_plain(path: str | os.PathLike) -> Path:
    """``path`` if it names a regular file, or nothing; else ``NotAPlainFile``."""
    path = Path(path)
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return path
    kind = _kind(mode)
    if kind is not None:
        raise _refusal(path, kind)
    return path


def check_opened(handle: int, path: str | os.PathLike) -> os.stat_result:
    """The status of the file ``handle``, opened from ``path``; ``NotAPlainFile`` where it is not a
    regular file (what was opened is checked, whatever the path names by now)."""
    info = os.fstat(handle)
    kind = _kind(info.st_mode)
    if kind is not None:
        raise _refusal(Path(path), kind)
    return info


def read_bytes(path: str | os.PathLike, limit: int = READ_LIMIT) -> bytes:
    """The contents of the regular file ``path``, at most ``limit`` bytes (``NotAPlainFile`` otherwise;
    ``FileNotFoundError`` where there is none)."""
    path = check_plain(path)
    try:
        handle = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as error:
        if error.errno == errno.ELOOP:  # a link put there since the check
            raise _refusal(path, "a symbolic link") from None
        raise
    with os.fdopen(handle, "rb") as file:
        info = check_opened(file.fileno(), path)
        if info.st_size > limit:
            raise NotAPlainFile(f"{path} holds {info.st_size} bytes, more than the {limit} a file read here may")
        data = file.read(limit + 1)
    if len(data) > limit:  # grown since the fstat
        raise NotAPlainFile(f"{path} holds more than the {limit} bytes a file read here may")
    return data


def read_text(path: str | os.PathLike, limit: int = READ_LIMIT) -> str:
    """:func:`read_bytes` decoded as UTF-8."""
    return read_bytes(path, limit).decode()
