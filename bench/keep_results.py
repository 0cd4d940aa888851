"""Copy what a study's runs showed into the repository, so that the report regenerates anywhere.

    python bench/keep_results.py SOURCE DEST [--checkpoints]

Every run folder under SOURCE (a folder holding curves.csv) is copied to the same relative
place under DEST: its summary.json and curves.csv, and with ``--checkpoints`` its checkpoint.pt
(what ``train.py --resume --logdir DEST/...`` continues from, for runs still training).
TensorBoard event files, figures and locks stay behind.  A grid's table.md is kept beside its
runs.  Each file is written through a temporary file and a rename; nothing else under DEST is
touched.

    python bench/keep_results.py ~/leakyrnn-runs/ch3 docs/results
    python -m thesis.report docs/results --out docs/reproduction.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from leakyrnn.checkpoint import atomic_writer  # noqa: E402

RESULTS = ("summary.json", "curves.csv")


def kept_files(run_dir: Path, checkpoints: bool) -> list[Path]:
    names = RESULTS + (("checkpoint.pt",) if checkpoints else ())
    return [run_dir / name for name in names if (run_dir / name).is_file()]


def copy(source: Path, destination: Path) -> None:
    with atomic_writer(destination) as file:
        file.write(source.read_bytes())


def keep(source: Path, dest: Path, checkpoints: bool) -> int:
    """Copy the results of every run under ``source``; return how many runs."""
    runs = sorted(path.parent for path in source.rglob("curves.csv"))
    for run_dir in runs:
        for path in kept_files(run_dir, checkpoints):
            copy(path, dest / path.relative_to(source))
    for table in source.rglob("table.md"):
        copy(table, dest / table.relative_to(source))
    return len(runs)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("source", type=Path)
    parser.add_argument("dest", type=Path)
    parser.add_argument("--checkpoints", action="store_true", help="keep checkpoint.pt too (runs to carry on)")
    args = parser.parse_args(argv)
    if not args.source.is_dir():
        parser.error(f"{args.source} is not a folder")
    count = keep(args.source, args.dest, args.checkpoints)
    print(f"kept {count} runs from {args.source} in {args.dest}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
