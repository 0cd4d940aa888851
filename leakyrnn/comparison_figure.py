"""The thesis's "performance comparison" figure: training and test error (2.16) against epochs.

One colour per configuration, its seeds as a band from the lowest to the highest seed around
their mean (one seed: its line), the legend outside the axes, so that a grid of 24
configurations over 4 seeds stays readable.  A grid's ``comparison.png`` (:mod:`leakyrnn.grid`)
and the report's study pictures (:mod:`leakyrnn.report`) are both drawn here.
"""

from __future__ import annotations

import statistics
from pathlib import Path

from .checkpoint import atomic_writer

SPLITS = (("train_error", "training"), ("test_error", "test"))


def colours(count: int) -> list:
    """``count`` distinct colours: matplotlib's tab10 up to 10, tab20 up to 20, else evenly spaced hues."""
    from matplotlib import colormaps

    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    if count <= 20:
        return [colormaps["tab20"](i) for i in range(count)]
    return [colormaps["hsv"](i / count) for i in range(count)]


def seed_band(curves: list[dict], key: str) -> tuple[list, list, list, list]:
    """(epochs, lowest, mean, highest) over the seeds' ``curves`` (curves.csv as read by
    :func:`leakyrnn.training.read_curves`) at every evaluated epoch; a seed that stopped early
    leaves the band there and the others carry it on.  Epoch 0 (the untrained network, which
    runs written before it was logged lack) only where every seed has it."""
    by_epoch: dict[int, list[float]] = {}
    untrained = all(curve["epoch"][:1] == [0] for curve in curves)
    for curve in curves:
        for epoch, value in zip(curve["epoch"], curve[key]):
            if epoch or untrained:
                by_epoch.setdefault(int(epoch), []).append(value)
    epochs = sorted(by_epoch)
    return (epochs, [min(by_epoch[e]) for e in epochs], [statistics.fmean(by_epoch[e]) for e in epochs],
            [max(by_epoch[e]) for e in epochs])


def draw_configurations(configurations: list[tuple[str, list[dict]]], title: str, path: Path,
                        dpi: int = 100) -> Path:
    """Draw ``configurations`` — (label, the curves of its seeds) — into ``path`` (PNG)."""
    from matplotlib.figure import Figure  # here, not at import: it costs a second of every command's start-up
    from matplotlib.ticker import FuncFormatter, LogFormatter

    columns = 1 if len(configurations) <= 16 else 2
    rows = -(-len(configurations) // columns)
    figure = Figure(figsize=(11 + 2.5 * columns, max(4.8, 1.5 + 0.17 * rows)), layout="constrained")
    axes = figure.subplots(1, 2, sharey=True)
    for colour, (label, curves) in zip(colours(len(configurations)), configurations):
        for axis, (key, _) in zip(axes, SPLITS):
            epochs, low, mean, high = seed_band(curves, key)
            seeds = f" ({len(curves)} seeds)" if len(curves) > 1 else ""
            axis.plot(epochs, mean, color=colour, linewidth=1.2, label=label + seeds)
            if len(curves) > 1:
                axis.fill_between(epochs, low, high, color=colour, alpha=0.18, linewidth=0)
    for axis, (_, name) in zip(axes, SPLITS):
        axis.set_title(f"{name} error (2.16)")
        axis.set_xlabel("epoch")
        axis.set_yscale("log")
        axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))  # 0.1, 1, 10, not 10⁻¹, …
        axis.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))  # a short range: 6, 20, not 6×10⁰, …
        axis.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("mean error per pattern" + (" (seeds: mean, band min-max)"
                                                   if any(len(c) > 1 for _, c in configurations) else ""))
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside right upper", fontsize=7, ncols=columns)
    figure.suptitle(title)
    with atomic_writer(path) as file:  # a temporary file, then a rename: never a torn picture
        figure.savefig(file, dpi=dpi, format="png")
    return path
