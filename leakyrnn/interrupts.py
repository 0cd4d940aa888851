"""How every tool ends when it is stopped: Ctrl-C and SIGTERM give one line and a clean exit, a
closed pipe a quiet one.

:func:`run_tool` runs a tool's main.  SIGTERM raises ``KeyboardInterrupt`` as Ctrl-C does, so a
tool's own handling of an interrupt (train.py's line with the command that resumes) serves both;
an interrupt the tool does not handle ends with ``PROG: interrupted`` on stderr.  The exit status
is the shell's for the signal: 130 for SIGINT, 143 for SIGTERM.  A closed standard output
(``walk.py | head -1``) ends the tool quietly with status 141 (128 + SIGPIPE, as a tool killed by
SIGPIPE).  Standard output and error write a character their encoding lacks as an escape
(``LC_ALL=C PYTHONIOENCODING=ascii`` with a non-ASCII folder name), not as an error after the work
is done.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

INTERRUPTED, TERMINATED, CLOSED_PIPE = 128 + signal.SIGINT, 128 + signal.SIGTERM, 128 + signal.SIGPIPE
SIGNALS = {"received": None}  # the signal that interrupted the tool, if any


def _terminated(signum, frame):
    SIGNALS["received"] = signum
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM in the block is a Ctrl-C (outside the main thread, where no handler can be set, nothing changes)."""
    SIGNALS["received"] = None
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _escape_unencodable() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")


def _silence_stdout() -> None:
    """After a closed pipe: what is still buffered for stdout goes nowhere (not to a traceback at exit)."""
    with contextlib.suppress(AttributeError, ValueError, OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def run_tool(prog: str, main, argv=None) -> int:
    """``main(argv)``'s exit status, with the module's endings for interrupts and a closed pipe."""
    _escape_unencodable()
    try:
        with sigterm_as_interrupt():
            status = main(argv)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        status = INTERRUPTED
    except BrokenPipeError:
        _silence_stdout()
        return CLOSED_PIPE
    if status == INTERRUPTED and SIGNALS["received"] == signal.SIGTERM:
        return TERMINATED
    return status
