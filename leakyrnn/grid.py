"""Comparison grids: many runs that differ in a few settings, and their report.

A grid is the Cartesian product of the values given for each setting
(``{"lr": [0.1, 1.0], "activation": ["sigmoid"]}`` → 2 runs).  Its report is the
thesis's "performance comparison" figure — every run's training and test error
curves overlaid — and a markdown table of final and best errors, with a ``*``
on runs that diverged (as the thesis marks its unstable runs).  summary.json is
standard JSON, so an error that was NaN or infinite reads back as None ("—").
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

from .checkpoint import atomic_writer
from .training import TrainConfig, read_curves


def expand_grid(base: TrainConfig, values: dict[str, list]) -> list[tuple[dict, TrainConfig]]:
    """Every combination of ``values`` applied to ``base``: a list of (varied settings, config)."""
    names = list(values)
    runs = []
    for combination in itertools.product(*(values[name] for name in names)):
        varied = dict(zip(names, combination))
        runs.append((varied, replace(base, **varied)))
    return runs


def format_value(value) -> str:
    """A setting as text: a float in ``%g`` where that reads back as the same float, else its
    ``repr`` (0.1 and 0.1000001 stay two names)."""
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    return str(value)


def label_of(varied: dict) -> str:
    return ", ".join(f"{name}={format_value(value)}" for name, value in varied.items()) or "run"


def shortened(name: str, limit: int = 120) -> str:
    """``name``, or if longer than ``limit`` bytes its head and a hash of the whole (a file name may
    hold at most 255 bytes; distinct names stay distinct)."""
    if len(name.encode()) <= limit:
        return name
    digest = hashlib.sha256(name.encode()).hexdigest()[:16]
    head = name.encode()[:limit - len(digest) - 1].decode(errors="ignore")
    return f"{head}-{digest}"


MARKS = {"diverged": "*", "too short to judge": "?"}  # summary.json's verdict → the table's mark


def _format(value: float | None, mark: str) -> str:
    text = "—" if value is None or not math.isfinite(value) else f"{value:.4f}"
    return text + mark


def run_result(label: str, run_dir: Path) -> dict:
    """What the report needs of a finished run: its label, summary and curves (picklable)."""
    return {"label": label, "summary": json.loads((run_dir / "summary.json").read_text()),
            "curves": read_curves(run_dir / "curves.csv")}


def write_report(results: list[dict], out_dir: Path, title: str) -> tuple[Path, Path]:
    """Overlay the runs' curves in ``comparison.png`` and tabulate them in ``table.md``.

    ``results`` are :func:`run_result` dicts, in the order the table lists them.
    """
    from matplotlib.figure import Figure  # here, not at import: it costs a second of every command's start-up

    figure = Figure(figsize=(12, 4.5))
    train_axis, test_axis = figure.subplots(1, 2, sharey=True)
    rows = ["| run | final train | best train | final test | best test (epoch) | epochs |",
            "|---|---|---|---|---|---|"]
    for index, result in enumerate(results):
        label, summary, curves = result["label"], result["summary"], result["curves"]
        color = f"C{index % 10}"
        train_axis.plot(curves["epoch"], curves["train_error"], color=color, label=label)
        test_axis.plot(curves["epoch"], curves["test_error"], color=color, label=label)
        mark = MARKS.get(summary.get("verdict"), "*" if summary["diverged"] else "")  # older runs: no verdict
        rows.append(f"| {label} | {_format(summary['final_train_error'], mark)} "
                    f"| {_format(summary['best_train_error'], mark)} "
                    f"| {_format(summary['final_test_error'], mark)} "
                    f"| {_format(summary['best_test_error'], mark)} ({summary['best_test_epoch']}) "
                    f"| {summary['epochs_run']} |")
    for axis, name in ((train_axis, "training"), (test_axis, "test")):
        axis.set_title(f"{name} error (2.16)")
        axis.set_xlabel("epoch")
        axis.set_yscale("log")
        axis.grid(True, which="both", alpha=0.3)
    train_axis.set_ylabel("mean error per pattern")
    test_axis.legend(fontsize=8)
    figure.suptitle(title)
    figure.tight_layout()
    picture, table = out_dir / "comparison.png", out_dir / "table.md"
    with atomic_writer(picture) as file:
        figure.savefig(file, dpi=110, format="png")
    note = "\n\n`*`: the run diverged (stopped early); its best errors are from before it did.\n"
    if any(result["summary"].get("verdict") == "too short to judge" for result in results):
        note += ("`?`: the run ends above its untrained error, too short for the divergence rule to judge "
                 "(it needs half of --divergence-window).\n")
    with atomic_writer(table) as file:
        file.write((f"# {title}\n\n" + "\n".join(rows) + note).encode())
    return picture, table
