"""The Tables 4.1-4.3 picture: the training error (2.16) over epochs as a 2 × 3 grid of panels.

Rows are (4.9)'s threshold (‖z‖ < ∞, ‖z‖ < 10), columns the activation (scaled sigmoid, linear,
rectifier: Tables 4.1, 4.2, 4.3); in each panel one colour per learning rate c with its seeds as a
band (:func:`thesis.comparison_figure.draw_band`), the c legend beside the panels, a log error axis
shared by all six panels.
"""

from __future__ import annotations

from pathlib import Path

from leakyrnn.checkpoint import atomic_writer
from .comparison_figure import SEEDS_NOTE, colours, draw_band

THRESHOLDS = ((None, "‖z‖ < ∞"), (10.0, "‖z‖ < 10"))
ACTIVATIONS = (("scaled_sigmoid", "scaled sigmoid (Table 4.1)"), ("linear", "linear (Table 4.2)"),
               ("relu", "rectifier (Table 4.3)"))


def draw_tables(groups: list, path: Path, title: str, dpi: int = 90) -> Path:
    """Draw ``groups`` (:class:`thesis.report.Group`: ``settings`` with "activation", "lr" and
    "grad_threshold" (None or 10.0), ``runs`` with their ``curves``) into ``path`` (PNG): panel
    (threshold, activation), colour c, the training error of the seeds.  A panel no group falls
    in stays empty."""
    from matplotlib.figure import Figure  # here, not at import: it costs a second of every command's start-up

    rates = sorted({group.settings["lr"] for group in groups})
    colour, name = dict(zip(rates, colours(len(rates)))), {c: f"c = {c:g}" for c in rates}
    figure = Figure(figsize=(12.5, 6.2), layout="constrained")
    axes = figure.subplots(len(THRESHOLDS), len(ACTIVATIONS), sharex=True, sharey=True)
    for group in groups:
        row = [t for t, _ in THRESHOLDS].index(group.settings["grad_threshold"])
        column = [a for a, _ in ACTIVATIONS].index(group.settings["activation"])
        c = group.settings["lr"]
        draw_band(axes[row][column], [run.curves for run in group.runs], "train_error", colour[c], name[c])
    for row, (_, threshold) in enumerate(THRESHOLDS):
        axes[row][0].set_ylabel(f"{threshold}\ntraining error (2.16)")
        for column, (_, activation) in enumerate(ACTIVATIONS):
            axis = axes[row][column]
            axis.set_yscale("log")
            axis.grid(True, which="both", alpha=0.3)
            if row == 0:
                axis.set_title(activation, fontsize=10)
            if row == len(THRESHOLDS) - 1:
                axis.set_xlabel("epoch")
    handles = {label: handle for axis in axes.flat for handle, label in zip(*axis.get_legend_handles_labels())}
    figure.legend([handles[name[c]] for c in rates], [name[c] for c in rates], loc="outside right upper", fontsize=8,
                  title=SEEDS_NOTE, title_fontsize=7)
    figure.suptitle(title)
    with atomic_writer(path) as file:  # a temporary file, then a rename: never a torn picture
        figure.savefig(file, dpi=dpi, format="png")
    return path
