"""Figures of a network's outputs against its targets (like Figures 3.5, 4.4 and 4.5)."""

from __future__ import annotations

import numpy as np
import torch
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


class OutputsFigure:
    """One panel per pattern: the network's outputs (solid) over its targets (dashed).

    Two outputs are drawn as a curve in the plane (the figure 8); more as time series.
    The figure is laid out and drawn once for a set of ``targets`` (T, B, n_output);
    :meth:`image` then redraws only the network's curves and the title over that
    picture (matplotlib's blitting), unless the time series' axes must rescale.  A
    fresh figure of eight panels costs ~0.3 s to lay out and draw, a redraw of its
    curves a few ms, and training draws two figures per run every ``plot_every`` epochs.
    A plain :class:`~matplotlib.figure.Figure`, outside pyplot's registry of open figures.
    """

    def __init__(self, targets: torch.Tensor, labels, output_names, dt: float):
        targets = targets.detach().cpu().double()
        n_patterns = targets.shape[1]
        columns = min(4, n_patterns)
        rows = -(-n_patterns // columns)
        self.planar = targets.shape[2] == 2
        self.time = dt * torch.arange(1, targets.shape[0] + 1)
        self.figure = Figure(figsize=(3.2 * columns, 2.8 * rows))
        self.canvas = FigureCanvasAgg(self.figure)
        axes = self.figure.subplots(rows, columns, squeeze=False)
        self.axes, self.lines = list(axes.flat)[:n_patterns], []  # lines[b]: pattern b's network curves
        for axis in list(axes.flat)[n_patterns:]:
            axis.axis("off")
        for b, axis in enumerate(self.axes):
            if self.planar:
                axis.plot(targets[:, b, 0], targets[:, b, 1], "k--", lw=1, label="target")
                self.lines.append(axis.plot(targets[:, b, 0], targets[:, b, 1], "C0", lw=1.5, label="network",
                                            animated=True))
                axis.set_xlim(0, 1)
                axis.set_ylim(0, 1)
                axis.set_xticks([0, 0.5, 1])
                axis.set_yticks([0, 0.5, 1])
                axis.set_aspect("equal")
            else:
                self.lines.append([])
                for i, name in enumerate(output_names):
                    axis.plot(self.time, targets[:, b, i], "--", color=f"C{i}", lw=1)
                    self.lines[b] += axis.plot(self.time, targets[:, b, i], color=f"C{i}", lw=1.5, label=name,
                                               animated=True)
                axis.set_xlabel("t")
            axis.set_title(labels[b], fontsize=9)
        self.axes[0].legend(fontsize=7, loc="upper right")
        self.title = self.figure.suptitle("(dashed: target)", animated=True)
        self.figure.tight_layout()
        self.background = None  # the drawn figure without the animated curves and title

    def image(self, outputs: torch.Tensor, title: str) -> np.ndarray:
        """The figure with the curves of ``outputs`` (T, B, n_output) and ``title``: (H, W, 3) uint8."""
        outputs = outputs.detach().cpu().double()
        rescaled = False
        for b, (axis, lines) in enumerate(zip(self.axes, self.lines)):
            if self.planar:
                lines[0].set_data(outputs[:, b, 0], outputs[:, b, 1])
                continue
            for i, line in enumerate(lines):
                line.set_data(self.time, outputs[:, b, i])
            limits = axis.get_ylim()
            axis.relim()
            axis.autoscale_view()
            rescaled |= axis.get_ylim() != limits
        if self.background is None or rescaled:
            self.canvas.draw()
            self.background = self.canvas.copy_from_bbox(self.figure.bbox)
        self.canvas.restore_region(self.background)
        for axis, lines in zip(self.axes, self.lines):
            for line in lines:
                axis.draw_artist(line)
        self.title.set_text(title + "  (dashed: target)")
        self.figure.draw_artist(self.title)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()
