"""Checkpoints and results written so that nothing already on disk is ever lost.

A checkpoint (or summary) is written to a temporary file beside its destination,
flushed to disk, and renamed over it; a crash at any moment leaves either the old
file or the new one, never a torn one (a temporary file left by a crash is removed
by :func:`remove_stale_temporaries`).  No file is written through a symbolic link: the
rename replaces a link itself, :func:`append_to` and :class:`FolderLock` refuse one, and
:func:`refuse_links` names one among a run's files.  One process at a time writes a run's
folder: :class:`FolderLock`.  Checkpoints load without running code: :func:`load_checkpoint`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

import torch


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, keep_suffix: bool = False):
    """A temporary file name beside ``path`` (ending as ``path`` does with ``keep_suffix``, for writers
    that pick the format by it, such as matplotlib's); the file written there is flushed to disk and
    replaces ``path`` only when complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp" + path.suffix * keep_suffix,
                                         dir=path.parent)
    os.close(handle)
    try:
        yield Path(temporary)
        with open(temporary, "rb") as file:
            os.fsync(file.fileno())
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike):
    """A binary file to write ``path``'s new contents to; it replaces ``path`` only when complete."""
    with atomic_path(path) as temporary, open(temporary, "wb") as file:
        yield file


def save_atomically(payload, path: str | os.PathLike) -> None:
    """``torch.save`` ``payload`` to ``path`` through a temporary file and a rename.

    A tensor that views part of a larger one (a network of a population, whose
    parameters are rows of stacked tensors) is saved as a copy of that part:
    ``torch.save`` would write the whole storage.
    """
    payload = _compact(payload)
    with atomic_writer(path) as file:
        torch.save({**payload, "digest": digest(payload)}, file)


def digest(payload) -> str:
    """sha256 of ``payload``: its keys, every tensor's dtype, shape and bytes and every other value's
    repr, in the payload's order; a changed byte inside a tensor's data unpickles fine, and is found
    by this on load."""
    hasher = hashlib.sha256()

    def add(value):
        if isinstance(value, torch.Tensor):
            data = value.detach().cpu().contiguous().reshape(-1)
            hasher.update(f"{value.dtype}{tuple(value.shape)}".encode())
            hasher.update(data.view(torch.uint8).numpy().tobytes())
        elif isinstance(value, dict):
            for key, item in value.items():
                if key != "digest":
                    hasher.update(repr(key).encode())
                    add(item)
        elif isinstance(value, (list, tuple)):
            for item in value:
                add(item)
        else:
            hasher.update(repr(value).encode())
    add(payload)
    return hasher.hexdigest()


def append_to(path: str | os.PathLike):
    """``path`` opened to append text, refused (``OSError`` ELOOP) where it is a symbolic link."""
    handle = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW)
    return os.fdopen(handle, "a", newline="")


def refuse_links(folder: str | os.PathLike, names) -> None:
    """Refuse the folder whose entry ``names`` holds a symbolic link: a run's files are written in
    place, and a link would send the writes to a file of the link's choosing."""
    folder = Path(folder)
    for name in names:
        if (folder / name).is_symlink():
            raise CheckpointError(f"{folder / name} is a symbolic link; a run's files must be regular "
                                  f"files (remove the link, or choose another folder)")


def remove_stale_temporaries(path: str | os.PathLike) -> None:
    """Delete the temporary files a crash during :func:`atomic_writer` left beside ``path``."""
    path = Path(path)
    for temporary in path.parent.glob(path.name + ".*.tmp"):
        temporary.unlink(missing_ok=True)


def plain_json(value):
    """``value`` with every NaN or ±Infinity float replaced by None (JSON has no such numbers)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: plain_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_json(item) for item in value]
    return value


def write_json(value, path: str | os.PathLike) -> None:
    """Write ``value`` as standard JSON (NaN and Infinity as null) through a temporary file and a rename."""
    with atomic_writer(path) as file:
        file.write((json.dumps(plain_json(value), indent=2, allow_nan=False) + "\n").encode())


class FolderLock:
    """An exclusive lock on the folder ``path`` (``fcntl.flock`` on its file ``train.lock``), so one
    process at a time writes it; the operating system releases it when the process ends, however it
    ends.  A second process is refused with a ``FolderInUse``."""

    name = "train.lock"

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path) / self.name
        refuse_links(self.path.parent, [self.name])
        handle = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW, 0o644)
        self.file = os.fdopen(handle, "a")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise FolderInUse(f"{self.path.parent} is being written by another process (it holds "
                              f"{self.path}); wait for it to end or choose another folder") from None

    def release(self) -> None:
        if not self.file.closed:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.file.close()


class FolderInUse(RuntimeError):
    """Another process holds a folder's :class:`FolderLock`."""


def _compact(value):
    if isinstance(value, torch.Tensor):
        return value.clone() if value.untyped_storage().nbytes() > value.nbytes else value
    if isinstance(value, dict):
        return {key: _compact(item) for key, item in value.items()}
    if isinstance(value, list):
        return [_compact(item) for item in value]
    return value


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable, or not what the caller needs."""


def load_checkpoint(path: str | os.PathLike, kind: str | None = None,
                    keys: tuple[str, ...] = ("config", "model")) -> dict:
    """Load a checkpoint written by this package; ``kind`` checks what it holds (e.g. its task).

    The file is unpickled with ``torch.load(weights_only=True)``: only tensors and plain
    containers and numbers (dict, list, str, float, int, bool, None) are rebuilt, so a
    foreign or malicious pickle is refused before any of its code can run.  ``keys`` are the
    entries the caller needs; ``config`` must be a dict.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {path} does not exist")
    if path.is_dir():
        raise CheckpointError(f"checkpoint {path} is a directory, not a checkpoint file")
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} is not a regular file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a corrupt or foreign file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a leakyrnn checkpoint "
                              f"({type(error).__name__})") from None
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {path} is not a leakyrnn checkpoint (it holds a "
                              f"{type(payload).__name__}, not a dict)")
    missing = [key for key in keys if key not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {path} is not a leakyrnn training checkpoint "
                              f"(no {', '.join(map(repr, missing))})")
    if not isinstance(payload["config"], dict):
        raise CheckpointError(f"checkpoint {path} is not a leakyrnn training checkpoint (its config is a "
                              f"{type(payload['config']).__name__}, not a dict)")
    if kind is not None and payload["config"].get("task") != kind:
        raise CheckpointError(f"checkpoint {path} holds a {payload['config'].get('task')!r} network, "
                              f"but a {kind!r} network is needed")
    if "digest" in payload and payload["digest"] != digest(payload):  # older checkpoints have none
        raise CheckpointError(f"checkpoint {path} is corrupt: its tensors do not match the digest they were "
                              f"saved with")
    return payload
