"""The kernels' switches: on or off, and how many threads a batched call splits its networks over.

- ``LEAKYRNN_DISABLE_KERNEL=1`` in the environment when leakyrnn is imported switches the
  kernels off; :func:`set_enabled` and the context manager :func:`disabled` do it in code.
- :func:`set_num_threads` (default 1, or ``LEAKYRNN_THREADS``) splits the K networks of
  a batched call over that many threads, with the same results.

``state`` also records what the compiler found (``compiled``, ``import_failed``), and
``lock`` guards the compiler, the worker pool and the buffer pool.
"""

from __future__ import annotations

import contextlib
import os
import threading
import warnings

lock = threading.Lock()


def _threads_from_environment() -> int:
    text = os.environ.get("LEAKYRNN_THREADS", "").strip()
    if not text:
        return 1
    if text.isdigit() and int(text) >= 1:
        return int(text)
    warnings.warn(f"LEAKYRNN_THREADS must be an integer >= 1, got {text!r}; using 1", RuntimeWarning)
    return 1


def _disabled_by_environment() -> bool:
    return os.environ.get("LEAKYRNN_DISABLE_KERNEL", "").strip().lower() in ("1", "true", "yes", "on")


# Read once: every call of the network asks several times, and a lookup in os.environ
# costs microseconds (a tenth of a small network's call in all).
state = {"compiled": None, "import_failed": False, "enabled": not _disabled_by_environment(), "save_sigmoid": True,
         "threads": _threads_from_environment(), "numba_threads": True,
         "fused_epoch": True}  # populations may train by leakyrnn.fused_epoch


def enabled() -> bool:
    """True unless switched off by ``LEAKYRNN_DISABLE_KERNEL=1`` at import or :func:`set_enabled`."""
    return state["enabled"]


def set_enabled(flag: bool) -> bool:
    """Switch the kernels on or off for this process; returns the previous setting."""
    previous = state["enabled"]
    state["enabled"] = bool(flag)
    return previous


def set_num_threads(threads: int) -> int:
    """Split the K networks of a batched call over up to ``threads`` threads; returns the previous count.

    The default is 1, or ``LEAKYRNN_THREADS`` from the environment.  The results do not
    depend on it: every network runs exactly as it would alone.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    previous = state["threads"]
    state["threads"] = threads
    return previous


def get_num_threads() -> int:
    """The threads a batched call splits its networks over (see :func:`set_num_threads`)."""
    return state["threads"]


@contextlib.contextmanager
def disabled():
    """``with kernels.disabled(): ...`` runs the torch loops (:mod:`leakyrnn.engine.torch_loops`)."""
    previous = set_enabled(False)
    try:
        yield
    finally:
        set_enabled(previous)
