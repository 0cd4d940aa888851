"""The outputs figure: laid out and drawn once, its curves redrawn over that picture."""

import matplotlib.pyplot as plt
import numpy as np
import torch

from leakyrnn.plots import OutputsFigure


def _targets(n_output, patterns=3, steps=20):
    generator = torch.Generator().manual_seed(0)
    return torch.rand(steps, patterns, n_output, generator=generator, dtype=torch.float64)


def _figure(n_output):
    names = ["x", "y"] if n_output == 2 else [f"θ{i}" for i in range(1, n_output + 1)]
    return OutputsFigure(_targets(n_output), ["a", "b", "c"], names, dt=0.01)


def test_a_redrawn_figure_shows_only_the_new_curves():
    targets = _targets(2)
    first, fresh = _figure(2), _figure(2)
    old = first.image(targets, "epoch 1")
    new = first.image(0.5 + 0.3 * (targets - 0.5), "epoch 2")  # drawn over the kept background
    assert new.shape == old.shape and new.dtype == np.uint8 and new.shape[2] == 3
    assert not np.array_equal(new, old)
    assert np.array_equal(new, fresh.image(0.5 + 0.3 * (targets - 0.5), "epoch 2"))  # nothing left of epoch 1
    for b, lines in enumerate(first.lines):
        np.testing.assert_array_equal(lines[0].get_xydata(), (0.5 + 0.3 * (targets - 0.5))[:, b].numpy())


def test_time_series_rescale_to_outputs_beyond_the_targets():
    targets = _targets(4)
    figure, fresh = _figure(4), _figure(4)
    figure.image(targets, "epoch 1")
    image = figure.image(10 * targets, "epoch 2")
    assert figure.axes[0].get_ylim()[1] > 5  # not the targets' (0, 1)
    assert np.array_equal(image, fresh.image(10 * targets, "epoch 2"))


def test_figures_stay_out_of_pyplot():
    open_before = plt.get_fignums()
    _figure(2).image(_targets(2), "epoch 1")
    assert plt.get_fignums() == open_before
