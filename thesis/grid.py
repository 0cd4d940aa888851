"""Comparison grids: many runs that differ in a few settings, and their report.

A grid is the Cartesian product of the values given for each setting
(``{"lr": [0.1, 1.0], "activation": ["sigmoid"]}`` → 2 runs).  Its report is the
thesis's "performance comparison" figure — every run's training and test error
curves overlaid — and a markdown table of final and best errors, with a ``*``
on runs that diverged (as the thesis marks its unstable runs).  summary.json is
standard JSON, so an error that was NaN or infinite reads back as None ("—").
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace
from pathlib import Path

from leakyrnn.checkpoint import atomic_writer
from .cli import format_value
from .comparison_figure import draw_configurations
from leakyrnn.training import TrainConfig, read_curves


def expand_grid(base: TrainConfig, values: dict[str, list]) -> list[tuple[dict, TrainConfig]]:
    """Every combination of ``values`` applied to ``base``: a list of (varied settings, config)."""
    names = list(values)
    runs = []
    for combination in itertools.product(*(values[name] for name in names)):
        varied = dict(zip(names, combination))
        runs.append((varied, replace(base, **varied)))
    return runs


def label_of(varied: dict) -> str:
    return ", ".join(f"{name}={format_value(value)}" for name, value in varied.items()) or "run"


# summary.json's verdict → the table's mark (a run without early stop: its whole curve's, docs/judging.md#curves)
MARKS = {"diverged": "*", "too short to judge": "?", "blew up": "†", "rose after learning": "†", "oscillates": "~"}


def _format(value: float | None, mark: str) -> str:
    text = "—" if value is None or not math.isfinite(value) else f"{value:.4f}"
    return text + mark


def run_result(label: str, run_dir: Path) -> dict:
    """What the report needs of a finished run: its label, summary and curves (picklable)."""
    return {"label": label, "summary": json.loads((run_dir / "summary.json").read_text()),
            "curves": read_curves(run_dir / "curves.csv")}


def configuration_of(label: str) -> str:
    """A run's label without its seed: the configuration the seeds repeat."""
    return ", ".join(part for part in label.split(", ") if not part.startswith("seed=")) or "run"


def write_report(results: list[dict], out_dir: Path, title: str) -> tuple[Path, Path]:
    """Draw the runs' curves in ``comparison.png`` (one colour per configuration, its seeds as a
    band: :mod:`thesis.comparison_figure`) and tabulate every run in ``table.md``.

    ``results`` are :func:`run_result` dicts, in the order the table lists them.
    """
    configurations: dict[str, list[dict]] = {}
    rows = ["| run | final train | best train | final test | best test (epoch) | epochs |",
            "|---|---|---|---|---|---|"]
    for result in results:
        label, summary = result["label"], result["summary"]
        configurations.setdefault(configuration_of(label), []).append(result["curves"])
        mark = MARKS.get(summary.get("verdict"), "*" if summary["diverged"] else "")  # older runs: no verdict
        rows.append(f"| {label} | {_format(summary['final_train_error'], mark)} "
                    f"| {_format(summary['best_train_error'], mark)} "
                    f"| {_format(summary['final_test_error'], mark)} "
                    f"| {_format(summary['best_test_error'], mark)} ({summary['best_test_epoch']}) "
                    f"| {summary['epochs_run']} |")
    picture, table = out_dir / "comparison.png", out_dir / "table.md"
    draw_configurations(list(configurations.items()), title, picture, dpi=110)
    verdicts = {result["summary"].get("verdict") for result in results}
    note = "\n\n"
    if "diverged" in verdicts or any(result["summary"]["diverged"] for result in results):
        note += "`*`: the run diverged (stopped early); its best errors are from before it did.\n"
    if verdicts & {"blew up", "rose after learning"}:
        note += "`†`: by its whole curve the run blew up or rose after learning (docs/judging.md#curves).\n"
    if "oscillates" in verdicts:
        note += "`~`: by its whole curve the run oscillates (docs/judging.md#curves).\n"
    if any(result["summary"].get("verdict") == "too short to judge" for result in results):
        note += ("`?`: the run ends above its untrained error, too short for the divergence rule to judge "
                 "(it needs half of --divergence-window).\n")
    with atomic_writer(table) as file:
        file.write((f"# {title}\n\n" + "\n".join(rows) + note).encode())
    return picture, table
