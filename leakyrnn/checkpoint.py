"""Checkpoints and results written so that nothing already on disk is ever lost.

A checkpoint (or summary) is written to a temporary file beside its destination,
flushed to disk, and renamed over it; a crash at any moment leaves either the old
file or the new one, never a torn one (the temporary's name holds its process's id, and
the next writer of the folder removes those of processes gone: :func:`remove_stale_temporaries`).
Every file read or written must be a regular file, or absent, and not a symbolic link
(:mod:`leakyrnn.paths`); :func:`refuse_links` refuses a run folder that is a link.  One process
at a time writes a folder: :class:`FolderLock`.  Checkpoints load without running code:
:func:`load_checkpoint`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import io
import json
import math
import os
import re
import tempfile
from pathlib import Path

import torch

from .legacy import upgrade_checkpoint_
from .paths import NotAPlainFile, check_opened, check_plain, read_bytes


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, keep_suffix: bool = False):
    """A temporary file name beside ``path`` (ending as ``path`` does with ``keep_suffix``, for writers
    that pick the format by it, such as matplotlib's); the file written there is flushed to disk and
    replaces ``path`` only when complete.  ``path`` must be a regular file or absent
    (:func:`~leakyrnn.paths.check_plain`); the temporary's name holds this process's id, and the
    temporaries that processes no longer running left in the folder are removed first."""
    path = check_plain(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent)
    handle, temporary = tempfile.mkstemp(prefix=path.name + ".", suffix=f".{os.getpid()}.tmp" + path.suffix * keep_suffix,
                                         dir=path.parent)
    os.close(handle)
    try:
        yield Path(temporary)
        with open(temporary, "rb") as file:
            os.fsync(file.fileno())
        os.chmod(temporary, 0o644)
        check_plain(path)  # nothing else was put there meanwhile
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
    """``path`` opened to append text; refused (``NotAPlainFile``) where it is not a regular file."""
    handle = os.open(check_plain(path), os.O_WRONLY | os.O_APPEND | os.O_NOFOLLOW | os.O_NONBLOCK)
    try:
        check_opened(handle, path)
    except BaseException:
        os.close(handle)
        raise
    return os.fdopen(handle, "a", newline="")


def refuse_links(folder: str | os.PathLike, names) -> None:
    """Refuse the folder whose entries ``names`` (run folders) hold a symbolic link: a run's files are
    written in place, and a link would send the writes to a folder of the link's choosing."""
    folder = Path(folder)
    for name in names:
        if (folder / name).is_symlink():
            raise CheckpointError(f"{folder / name} is a symbolic link; a run's files must be regular "
                                  f"files (remove the link, or choose another folder)")


TEMPORARY = re.compile(r"\.[a-z0-9_]{8}\.(?P<pid>\d+)\.tmp(?:\.[A-Za-z0-9]+)?$")  # mkstemp's 8 characters, pid


def _earlier(name: str, files) -> bool:
    """Whether ``name`` is an earlier version's temporary (``FILE.RANDOM.tmp``, no process id) of one of ``files``."""
    return any(re.fullmatch(re.escape(file) + r"\.[a-z0-9_]+\.tmp", name) for file in files)


def is_temporary(name: str, earlier_of=()) -> bool:
    """Whether ``name`` is an :func:`atomic_path` temporary's, or an earlier version's of one of ``earlier_of``."""
    return TEMPORARY.search(name) is not None or _earlier(name, earlier_of)


def remove_stale_temporaries(folder: str | os.PathLike, earlier_of=()) -> None:
    """Delete the temporaries of :func:`atomic_path` in ``folder`` whose process no longer runs (left by a
    crash or SIGKILL), and an earlier version's, which carry no process id, of the files ``earlier_of``
    (a folder's own files, such as a run's, whose writer holds the folder's lock)."""
    with contextlib.suppress(OSError), os.scandir(folder) as entries:  # a folder that cannot be listed: kept
        for entry in entries:
            found = TEMPORARY.search(entry.name)
            stale = not _running(int(found["pid"])) if found else _earlier(entry.name, earlier_of)
            if stale and entry.is_file(follow_symlinks=False):
                Path(entry.path).unlink(missing_ok=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False
    except PermissionError:  # another user's
        return True
    return True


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
        self.path = check_plain(Path(path) / self.name)
        handle = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
        self.file = os.fdopen(handle, "a")
        try:
            check_opened(self.file.fileno(), self.path)
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise FolderInUse(f"{self.path.parent} is being written by another process (it holds "
                              f"{self.path}); wait for it to end or choose another folder") from None
        except BaseException:
            self.file.close()
            raise

    @classmethod
    def stale(cls, folder: str | os.PathLike) -> bool:
        """Whether ``folder``'s lock file is a regular file no process holds (left by one that ended)."""
        path = Path(folder) / cls.name
        try:
            handle = os.open(check_plain(path), os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
        except (OSError, NotAPlainFile):
            return False
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        finally:
            os.close(handle)
        return True

    def release(self) -> None:
        if not self.file.closed:
            fcntl.flock(self.file, fcntl.LOCK_UN)
            self.file.close()

    def remove(self) -> None:
        """Delete the lock file, then release: a folder of results that are not a run's keeps no lock."""
        if not self.file.closed:
            self.path.unlink(missing_ok=True)
        self.release()


@contextlib.contextmanager
def folder_locked(folder: str | os.PathLike):
    """``folder`` locked (:class:`FolderLock`) for the block, its lock file removed after."""
    lock = FolderLock(folder)
    try:
        yield lock
    finally:
        lock.remove()


class FolderInUse(RuntimeError):
    """Another process holds a folder's :class:`FolderLock`."""


def claim(folder: Path) -> FolderLock:
    """Lock the fresh folder ``folder`` for this process; refuse it where another process holds it or
    has written it meanwhile (both chose it at once)."""
    lock = FolderLock(folder)
    if any(path.name != FolderLock.name and not is_temporary(path.name) for path in Path(folder).iterdir()):
        lock.release()
        raise FolderInUse(f"{folder} was written by another process meanwhile; choose another --out")
    return lock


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
                    keys: tuple[str, ...] = ("config", "model"), require_digest: bool = False,
                    n_input: int | None = None) -> dict:
    """Load a checkpoint written by this package; ``kind`` checks what it holds (e.g. its task).

    The file is unpickled with ``torch.load(weights_only=True)``: only tensors and plain
    containers and numbers (dict, list, str, float, int, bool, None) are rebuilt, so a
    foreign or malicious pickle is refused before any of its code can run.  ``keys`` are the
    entries the caller needs; ``config`` must be a dict.  ``path`` must be a regular file
    (:func:`~leakyrnn.paths.read_bytes`); a digest, where the file has one, must match, and with
    ``require_digest`` (a shipped network's) the file must have one.  With ``n_input`` (the network's
    input neurons) a checkpoint of the earlier W/τ layout is returned in today's
    (:func:`~leakyrnn.legacy.upgrade_checkpoint_`).
    """
    path = Path(path)
    try:
        data = read_bytes(path)
    except NotAPlainFile as error:
        raise CheckpointError(f"checkpoint {error}") from None
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} does not exist") from None
    except OSError as error:
        raise CheckpointError(f"checkpoint {path} cannot be read: {error.strerror or error}") from None
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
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
    if require_digest and "digest" not in payload:
        raise CheckpointError(f"checkpoint {path} carries no digest; a shipped network must (it may have been "
                              f"altered)")
    if "digest" in payload and payload["digest"] != digest(payload):  # older checkpoints have none
        raise CheckpointError(f"checkpoint {path} is corrupt: its tensors do not match the digest they were "
                              f"saved with")
    if n_input is not None:
        try:
            upgrade_checkpoint_(payload, n_input)
        except (KeyError, TypeError, AttributeError, IndexError) as error:
            raise CheckpointError(f"checkpoint {path} holds no network of a known layout ({type(error).__name__})"
                                  ) from None
    return payload
