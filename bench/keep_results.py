"""Copy what a study's runs showed into the repository, so that the report regenerates anywhere.

    python bench/keep_results.py SOURCE DEST [--checkpoints]

Every run folder under SOURCE (a folder holding curves.csv) is copied to the same relative
place under DEST: its summary.json and curves.csv, and with ``--checkpoints`` its checkpoint.pt
(what ``train.py --resume --logdir DEST/...`` continues from, for runs still training).
TensorBoard event files, figures and locks stay behind.  A grid's table.md is kept beside its
runs.  Each file is written through a temporary file and a rename; nothing else under DEST is
touched.  A symbolic link, FIFO or device in a run folder is refused, not followed (nothing is
copied then); DEST must lie outside SOURCE; one process at a time writes DEST.

    python bench/keep_results.py ~/leakyrnn-runs/ch3 docs/results
    python -m thesis.report docs/results --out docs/reproduction.md
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from leakyrnn.checkpoint import FolderInUse, atomic_writer, folder_locked  # noqa: E402
from thesis.cli import error_exit  # noqa: E402
from leakyrnn.interrupts import run_tool  # noqa: E402
from leakyrnn.paths import check_plain, read_bytes  # noqa: E402

RESULTS = ("summary.json", "curves.csv")


def run_folders(source: Path) -> list[Path]:
    """The folders under ``source`` holding a curves.csv, without following a symbolic link to a folder."""
    return sorted(Path(folder) for folder, _, files in os.walk(source) if "curves.csv" in files)


def kept_files(source: Path, checkpoints: bool) -> list[Path]:
    """Every file to copy from ``source``, each checked to be a regular file (a link is refused, not followed)."""
    names = RESULTS + (("checkpoint.pt",) if checkpoints else ())
    files = [folder / name for folder in run_folders(source) for name in names if os.path.lexists(folder / name)]
    files += sorted(Path(folder) / "table.md" for folder, _, names in os.walk(source) if "table.md" in names)
    return [check_plain(path) for path in files]


def check_destination(source: Path, dest: Path) -> None:
    """DEST must be a folder (or absent) outside SOURCE: one inside would be copied into itself again."""
    if os.path.lexists(dest) and (dest.is_symlink() or not dest.is_dir()):
        raise ValueError(f"DEST {dest} is not a folder")
    if dest.resolve().is_relative_to(source.resolve()):
        raise ValueError(f"DEST {dest} lies inside SOURCE {source}; choose a DEST outside it")


def keep(source: Path, dest: Path, checkpoints: bool) -> int:
    """Copy the results of every run under ``source``; return how many runs."""
    check_destination(source, dest)
    files = kept_files(source, checkpoints)  # all checked before anything is written
    dest.mkdir(parents=True, exist_ok=True)
    with folder_locked(dest):
        for path in files:
            with atomic_writer(dest / path.relative_to(source)) as file:
                file.write(read_bytes(path))
    return len(run_folders(source))


def main(argv=None) -> int:
    return run_tool("keep_results.py", _main, argv)


def _main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("dest", type=Path)
    parser.add_argument("--checkpoints", action="store_true", help="keep checkpoint.pt too (runs to carry on)")
    args = parser.parse_args(argv)
    if not args.source.is_dir():
        parser.error(f"{args.source} is not a folder")
    try:
        count = keep(args.source, args.dest, args.checkpoints)
    except (ValueError, FolderInUse, OSError) as error:  # ValueError: a file that is not a regular one
        return error_exit("keep_results.py", error, args.dest)
    print(f"kept {count} runs from {args.source} in {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
