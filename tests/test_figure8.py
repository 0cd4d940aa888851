"""The figure-8 data of (3.1)-(3.2) and the error (2.16)."""

import math

import torch

from leakyrnn.loss import pattern_errors
from leakyrnn.tasks import figure8_shape, figure8_task


def test_shapes_and_values_by_hand():
    task = figure8_task()
    assert task.train_inputs.shape == (64, 8, 3) and task.train_targets.shape == (64, 8, 2)
    theta = math.pi / 4  # pattern 1, t = 3
    t = 3.0
    x, y = math.sin(math.pi * t / 16), math.sin(math.pi * t / 8)
    expected = [0.4 * (math.cos(theta) * x - math.sin(theta) * y) + 0.5,
                0.4 * (math.sin(theta) * x + math.cos(theta) * y) + 0.5]
    torch.testing.assert_close(task.train_targets[2, 1], torch.tensor(expected, dtype=torch.float64))
    torch.testing.assert_close(task.train_inputs[10, 1],
                               torch.tensor([math.sin(theta), math.cos(theta), 0.5], dtype=torch.float64))
    test_theta = math.pi / 4 + math.pi / 8
    assert task.test_inputs[0, 1, 0].item() == math.sin(test_theta)


def test_targets_repeat_after_one_period():
    task = figure8_task()
    torch.testing.assert_close(task.train_targets[:32], task.train_targets[32:])


def test_untrained_network_at_one_half_scores_about_five():
    """docs/model.md#error: outputs stuck at 0.5 give E ≈ 5.1 per pattern over 64 time units."""
    task = figure8_task()
    errors = pattern_errors(torch.full_like(task.train_targets, 0.5), task.train_targets, task.dt)
    torch.testing.assert_close(errors, torch.full((8,), 5.12, dtype=torch.float64))


def test_other_dt_keeps_the_time_axis():
    task = figure8_task(dt=0.5)
    assert task.train_targets.shape[0] == 128
    torch.testing.assert_close(task.train_targets[1::2], figure8_task().train_targets)


def test_figure8_shape_is_the_shape_of_the_task():
    """train.py sizes a run by ``figure8_shape`` before it builds the task: it must be what the task holds."""
    for dt, count in [(1.0, 8), (0.5, 8), (0.3, 1), (3.0, 4)]:
        assert figure8_task(dt, count).shape == figure8_shape(dt, count)
    assert figure8_shape().neurons(30) == 35
