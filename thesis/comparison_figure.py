"""The thesis's "performance comparison" figure: training and test error (2.16) against epochs.

One colour per configuration, its seeds as a band from the lowest to the highest seed around
their mean (one seed: its line), the legend outside the axes, so that a grid of 24
configurations over 4 seeds stays readable.  The mean and the band run only over the epochs where
every seed has a value; beyond, where a seed stopped early, each surviving seed is drawn thinly in
the configuration's colour (:class:`SeedBand`).  A grid's ``comparison.png`` (:mod:`thesis.grid`),
the report's study pictures (:mod:`thesis.report`) and the Tables 4.1-4.3 grid of panels
(:mod:`thesis.tables_figure`) are all drawn with :func:`draw_band`.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from pathlib import Path

from leakyrnn.checkpoint import atomic_writer

SPLITS = (("train_error", "training"), ("test_error", "test"))
SEEDS_NOTE = "seeds: mean, band min-max;\nthin: those that run on"  # the legend's title where seeds are pooled


def colours(count: int) -> list:
    """``count`` distinct colours: matplotlib's tab10 up to 10, tab20 up to 20, else evenly spaced hues."""
    from matplotlib import colormaps

    if count <= 10:
        return [colormaps["tab10"](i) for i in range(count)]
    if count <= 20:
        return [colormaps["tab20"](i) for i in range(count)]
    return [colormaps["hsv"](i / count) for i in range(count)]


@dataclass
class SeedBand:
    """A configuration's seeds on one error: over ``epochs``, where every seed has a value, their
    ``low``est, ``mean`` and ``high``est; ``tails`` the (epochs, values) of each seed that goes on
    after the first seed ends, from that epoch on (empty where all seeds end together)."""

    epochs: list
    low: list
    mean: list
    high: list
    tails: list


def seed_band(curves: list[dict], key: str) -> SeedBand:
    """The :class:`SeedBand` of the seeds' ``curves`` (curves.csv as read by
    :func:`leakyrnn.training.read_curves`) on ``key``.  A seed has a value at an epoch where its
    ``key`` is finite; it ends at its last one.  Epoch 0 (the untrained network, which runs written
    before it was logged lack) counts only where every seed has it."""
    untrained = all(curve["epoch"][:1] == [0] for curve in curves)
    seeds = [{int(epoch): value for epoch, value in zip(curve["epoch"], curve[key])
              if (epoch or untrained) and math.isfinite(value)} for curve in curves]
    seeds = [points for points in seeds if points]
    if not seeds:
        return SeedBand([], [], [], [], [])
    end = min(max(points) for points in seeds)
    epochs = sorted(epoch for epoch in seeds[0] if epoch <= end and all(epoch in points for points in seeds))
    values = [[points[epoch] for points in seeds] for epoch in epochs]
    tails = [([e for e in sorted(points) if e >= end], [points[e] for e in sorted(points) if e >= end])
             for points in seeds if max(points) > end]
    return SeedBand(epochs, [min(v) for v in values], [statistics.fmean(v) for v in values],
                    [max(v) for v in values], tails)


def draw_band(axis, curves: list[dict], key: str, colour, label: str) -> None:
    """Draw the seeds' ``curves`` on ``key`` into ``axis`` in ``colour``: the mean labelled
    ``label`` with the band from the lowest to the highest seed (one seed: its line), then each
    seed that outlives another as a thin line (:func:`seed_band`)."""
    band = seed_band(curves, key)
    axis.plot(band.epochs, band.mean, color=colour, linewidth=1.2, label=label)
    if len(curves) > 1:
        axis.fill_between(band.epochs, band.low, band.high, color=colour, alpha=0.18, linewidth=0)
    for epochs, values in band.tails:
        axis.plot(epochs, values, color=colour, linewidth=0.6, alpha=0.8)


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
        seeds = f" ({len(curves)} seeds)" if len(curves) > 1 else ""
        for axis, (key, _) in zip(axes, SPLITS):
            draw_band(axis, curves, key, colour, label + seeds)
    for axis, (_, name) in zip(axes, SPLITS):
        axis.set_title(f"{name} error (2.16)")
        axis.set_xlabel("epoch")
        axis.set_yscale("log")
        axis.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))  # 0.1, 1, 10, not 10⁻¹, …
        axis.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))  # a short range: 6, 20, not 6×10⁰, …
        axis.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("mean error per pattern")
    handles, labels = axes[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside right upper", fontsize=7, ncols=columns, title_fontsize=7,
                  title=SEEDS_NOTE if any(len(c) > 1 for _, c in configurations) else None)
    figure.suptitle(title)
    with atomic_writer(path) as file:  # a temporary file, then a rename: never a torn picture
        figure.savefig(file, dpi=dpi, format="png")
    return path
