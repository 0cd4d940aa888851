"""Figures of a network's outputs against its targets (like Figures 3.5, 4.4 and 4.5)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import torch  # noqa: E402


def plot_outputs(outputs: torch.Tensor, targets: torch.Tensor, labels, output_names, dt: float,
                 title: str):
    """One panel per pattern: the network's outputs (solid) over its targets (dashed).

    Two outputs are drawn as a curve in the plane (the figure 8); more as time series.
    ``outputs`` and ``targets`` are (T, B, n_output).
    """
    outputs, targets = outputs.detach().cpu().double(), targets.detach().cpu().double()
    n_patterns = outputs.shape[1]
    columns = min(4, n_patterns)
    rows = -(-n_patterns // columns)
    planar = outputs.shape[2] == 2
    figure, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 2.8 * rows), squeeze=False)
    time = dt * torch.arange(1, outputs.shape[0] + 1)
    for b, axis in enumerate(axes.flat):
        if b >= n_patterns:
            axis.axis("off")
            continue
        if planar:
            axis.plot(targets[:, b, 0], targets[:, b, 1], "k--", lw=1, label="target")
            axis.plot(outputs[:, b, 0], outputs[:, b, 1], "C0", lw=1.5, label="network")
            axis.set_xlim(0, 1)
            axis.set_ylim(0, 1)
            axis.set_aspect("equal")
        else:
            for i, name in enumerate(output_names):
                axis.plot(time, targets[:, b, i], "--", color=f"C{i}", lw=1)
                axis.plot(time, outputs[:, b, i], color=f"C{i}", lw=1.5, label=name)
            axis.set_xlabel("t")
        axis.set_title(labels[b], fontsize=9)
    axes.flat[0].legend(fontsize=7, loc="best")
    figure.suptitle(title + "  (dashed: target)")
    figure.tight_layout()
    return figure
