"""What the command-line scripts share (train.py, walk.py): argparse value types that reject bad
input in one line, a parser that exits with status 2 on it, result folders named from the flags, and
never overwriting a result folder."""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import sys
from importlib import metadata
from pathlib import Path

from leakyrnn.checkpoint import FolderLock, is_temporary


INT_LIMIT = 2 ** 63  # every integer flag is below it (an int64: what torch and numpy take)


def number(kind, low=0.0, low_inclusive=False, high=math.inf, none_words=()):
    """An argparse type: a finite ``kind`` in the interval, or None for one of ``none_words``; an
    integer is also below :data:`INT_LIMIT`.  Every number flag of every tool goes through it."""
    if kind is int:
        high = min(high, INT_LIMIT)
    interval = f"{'[' if low_inclusive else '('}{_shown(low)}, {_shown(high)})"

    def parse(text: str):
        if text.lower() in none_words:
            return None
        try:
            value = kind(text)
        except ValueError:
            shown = repr(text) if len(text) <= 40 else repr(text[:40]) + "…"
            raise argparse.ArgumentTypeError(f"expected {'an' if kind is int else 'a'} {kind.__name__}, "
                                             f"got {shown}") from None
        inside = (value >= low if low_inclusive else value > low) and value < high  # exact for ints of any size
        if not ((kind is int or math.isfinite(value)) and inside):
            allowed = f"a finite number in {interval}" + (f" or {'/'.join(none_words)}" if none_words else "")
            shown = text if len(text) <= 40 else text[:40] + "…"
            raise argparse.ArgumentTypeError(f"must be {allowed}, got {shown!r}")
        return value

    parse.__name__ = kind.__name__
    return parse


def _shown(bound) -> str:
    """A bound as the message gives it: a large power of two as 2^k."""
    if isinstance(bound, int) and bound >= 2 ** 20 and bound & (bound - 1) == 0:
        return f"2^{bound.bit_length() - 1}"
    return f"{bound:g}"


def error_exit(prog: str, error: BaseException, writing=None) -> int:
    """Say ``error`` in one line on stderr, an ``OSError`` as the file it could not write (``writing``
    where it names none); return exit status 2."""
    if isinstance(error, OSError):
        message = f"cannot write {error.filename or writing}: {error.strerror or error}"
    else:
        message = str(error)
    print(f"{prog}: error: {message}", file=sys.stderr)
    return 2


def choice(names):
    """An argparse type: one of ``names``."""
    def parse(text: str):
        if text not in names:
            raise argparse.ArgumentTypeError(f"invalid choice {text!r} (choose from {', '.join(names)})")
        return text
    return parse


def listing(parse):
    """A LIST flag: comma-separated values, each parsed by ``parse``."""
    def parse_list(text: str):
        items = text.split(",")
        if any(not item.strip() for item in items):
            raise argparse.ArgumentTypeError(f"malformed list {text!r}: empty item")
        return [parse(item.strip()) for item in items]
    return parse_list


def program_name(script: str, command: str) -> str:
    """The name this tool was started by: its console script ``command`` (leakyrnn-train), else the
    checkout's ``script`` (train.py), which is also its name inside another program (a test)."""
    return command if Path(sys.argv[0]).name == command else script


def add_version(parser: argparse.ArgumentParser) -> None:
    """``--version``: the installed package's version (a checkout not installed says so)."""
    try:
        version = metadata.version("leakyrnn")
    except metadata.PackageNotFoundError:
        version = "(not installed)"
    parser.add_argument("--version", action="version", version=f"%(prog)s {version}",
                        help="print the version and exit")


def invocation(program: str) -> list[str]:
    """The words that start ``program`` again: the console script itself, or ``python`` and the script."""
    return [program] if program.startswith("leakyrnn-") else ["python", program]


class OneLineParser(argparse.ArgumentParser):
    """Bad flags get one line on stderr and exit status 2, never a usage dump or a traceback."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def refuse_repeats(parser: argparse.ArgumentParser, flag: str, values: list) -> None:
    """``parser.error`` (one line, status 2) if ``values`` of ``flag`` hold one value twice."""
    repeated = [value for k, value in enumerate(values) if value in values[:k]]
    if repeated:
        parser.error(f"argument {flag}: {repeated[0]} is given twice; give each once")


def path_labels(paths: list[Path]) -> list[str]:
    """A short distinct label per file: its name without the suffix, with its folder where two names
    agree, or the whole path where even those agree."""
    for label in (lambda p: p.stem, lambda p: f"{p.parent.name}/{p.stem}"):
        labels = [label(path) for path in paths]
        if len(set(labels)) == len(labels):
            return labels
    return [str(path) for path in paths]


def fresh_directory(path: Path) -> Path:
    """``path``, or ``path-2``, ``path-3`` … if it already holds a run (never overwrite one); a folder
    holding only a lock no process holds, or temporaries of processes gone, holds none."""
    if not path.name:  # ".", "..": name the folder
        path = Path(os.path.abspath(path))
    candidate, n = path, 1
    while candidate.exists() and holds_results(candidate):
        n += 1
        candidate = path.with_name(f"{path.name}-{n}")
    return candidate


def holds_results(folder: Path) -> bool:
    """Whether ``folder`` holds anything but a lock no process holds (:meth:`FolderLock.stale`) and temporaries."""
    return any(not is_temporary(entry.name) and (entry.name != FolderLock.name or not FolderLock.stale(folder))
               for entry in folder.iterdir())


def format_value(value) -> str:
    """A setting as text: a float in ``%g`` where that reads back as the same float, else its
    ``repr`` (0.1 and 0.1000001 stay two names)."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    return str(value)


def shortened(name: str, limit: int = 120) -> str:
    """``name``, or if longer than ``limit`` bytes its head and a hash of the whole (a file name may
    hold at most 255 bytes; distinct names stay distinct)."""
    if len(name.encode()) <= limit:
        return name
    digest = hashlib.sha256(name.encode()).hexdigest()[:16]
    head = name.encode()[:limit - len(digest) - 1].decode(errors="ignore")
    return f"{head}-{digest}"
