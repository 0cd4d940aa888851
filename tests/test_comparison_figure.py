"""The comparison figure's seeds: a mean only where every seed has a value, the survivors beyond."""

import math

import numpy as np

from thesis.comparison_figure import draw_band, draw_configurations, seed_band


def _curve(epochs, values):
    return {"epoch": list(epochs), "train_error": list(values), "test_error": list(values)}


def test_the_mean_ends_where_the_first_seed_ends_and_the_survivors_go_on():
    long = _curve([0, 10, 20, 30, 40], [4.0, 3.0, 2.0, 1.0, 0.5])
    short = _curve([0, 10, 20], [6.0, 5.0, 4.0])  # stopped early at epoch 20
    band = seed_band([long, short], "train_error")
    assert band.epochs == [0, 10, 20]
    assert band.mean == [5.0, 4.0, 3.0] and band.low == [4.0, 3.0, 2.0] and band.high == [6.0, 5.0, 4.0]
    assert band.tails == [([20, 30, 40], [2.0, 1.0, 0.5])]  # joins the mean's last epoch


def test_seeds_that_end_together_have_no_tails_and_a_non_finite_value_ends_a_seed():
    band = seed_band([_curve([10, 20], [1.0, 2.0]), _curve([10, 20], [3.0, 4.0])], "train_error")
    assert band.epochs == [10, 20] and band.tails == []
    blown = seed_band([_curve([10, 20, 30], [1.0, 2.0, math.nan]), _curve([10, 20, 30], [3.0, 4.0, 5.0])],
                      "train_error")
    assert blown.epochs == [10, 20] and blown.tails == [([20, 30], [4.0, 5.0])]


def test_epoch_zero_counts_only_where_every_seed_logged_it():
    band = seed_band([_curve([0, 10], [9.0, 1.0]), _curve([10], [3.0])], "train_error")
    assert band.epochs == [10] and band.tails == []


def test_the_drawn_axes_hold_the_mean_and_thin_survivors(tmp_path):
    from matplotlib.figure import Figure

    axis = Figure().subplots()
    draw_band(axis, [_curve([0, 10, 20, 30], [4.0, 3.0, 2.0, 1.0]), _curve([0, 10], [6.0, 5.0])],
              "train_error", "C0", "c = 1")
    mean, tail = axis.get_lines()
    np.testing.assert_array_equal(mean.get_xydata(), [[0, 5.0], [10, 4.0]])
    np.testing.assert_array_equal(tail.get_xydata(), [[10, 3.0], [20, 2.0], [30, 1.0]])
    assert mean.get_label() == "c = 1" and tail.get_linewidth() < mean.get_linewidth()
    assert draw_configurations([("c = 1", [_curve([0, 10], [2.0, 1.0])])], "t", tmp_path / "a.png").stat().st_size
