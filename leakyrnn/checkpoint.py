"""Checkpoints written so that nothing already on disk is ever lost.

A checkpoint is written to a temporary file beside its destination, flushed to
disk, and renamed over it; a crash at any moment leaves either the old file or
the new one, never a torn one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

import torch


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike):
    """A binary file to write ``path``'s new contents to; it replaces ``path`` only when complete."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(handle, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def save_atomically(payload, path: str | os.PathLike) -> None:
    """``torch.save`` ``payload`` to ``path`` through a temporary file and a rename.

    A tensor that views part of a larger one (a network of a population, whose
    parameters are rows of stacked tensors) is saved as a copy of that part:
    ``torch.save`` would write the whole storage.
    """
    with atomic_writer(path) as file:
        torch.save(_compact(payload), file)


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


def load_checkpoint(path: str | os.PathLike, kind: str | None = None) -> dict:
    """Load a checkpoint written by this package; ``kind`` checks what it holds (e.g. its task)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as error:  # torch raises many types for a corrupt file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a leakyrnn checkpoint "
                              f"({type(error).__name__})") from None
    if not isinstance(payload, dict) or "config" not in payload or "model" not in payload:
        raise CheckpointError(f"checkpoint {path} is not a leakyrnn training checkpoint")
    if kind is not None and payload["config"].get("task") != kind:
        raise CheckpointError(f"checkpoint {path} holds a {payload['config'].get('task')!r} network, "
                              f"but a {kind!r} network is needed")
    return payload
