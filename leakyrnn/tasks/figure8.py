"""The figure-8 pattern generation task of §3.1, (3.1)-(3.2), as fixed by docs/figure8.md.

Targets ``0.4 R(θ) [sin(πt/16), sin(πt/8)] + (0.5, 0.5)`` at t = 1 .. 64 (two periods
of 32 steps with dt = 1); constant inputs ``(sin θ, cos θ, 0.5)``.  Training θ = nπ/4,
test θ = nπ/4 + π/8, n = 0 .. 7.  The thesis's learning constants assume dt = 1;
another dt keeps the same time axis t = k·dt and so changes the step count.
"""

from __future__ import annotations

import math

import torch

from .sequence_task import SequenceTask
from .shape import TaskShape

PERIODS = 2
PERIOD = 32.0  # time units per figure 8


def figure8_steps(dt: float) -> int:
    """Time steps of a pattern: two periods on the time axis t = k·dt."""
    return round(PERIODS * PERIOD / dt)


def figure8_shape(dt: float = 1.0, count: int = 8) -> TaskShape:
    """The shape of ``figure8_task(dt, count)``: 3 inputs (3.2), 2 outputs (3.1), ``count`` patterns a set."""
    return TaskShape(n_input=3, n_output=2, steps=figure8_steps(dt), train_patterns=count, test_patterns=count)


def figure8_patterns(thetas: torch.Tensor, dt: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Inputs (T, B, 3) by (3.2) and targets (T, B, 2) by (3.1) for rotations ``thetas`` (B,)."""
    steps = figure8_steps(dt)
    t = dt * torch.arange(1, steps + 1, dtype=torch.float64).unsqueeze(1)  # (T, 1)
    shape = torch.stack([torch.sin(math.pi * t / 16), torch.sin(math.pi * t / 8)], dim=-1)  # (T, 1, 2)
    cos, sin = torch.cos(thetas), torch.sin(thetas)
    rotation = torch.stack([torch.stack([cos, -sin], -1), torch.stack([sin, cos], -1)], -2)  # (B, 2, 2)
    targets = 0.4 * torch.einsum("bij,tkj->tbi", rotation, shape) + 0.5
    inputs = torch.stack([sin, cos, torch.full_like(thetas, 0.5)], dim=-1).expand(steps, -1, -1)
    return inputs.contiguous(), targets


def figure8_task(dt: float = 1.0, count: int = 8) -> SequenceTask:
    """The first ``count`` of the 8 training and 8 test figure-8 patterns, float64 (Figure 3.6 trains
    on one: θ = 0, tested on θ = π/8)."""
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a finite positive number, got {dt}")
    if count not in range(1, 9):
        raise ValueError(f"count must be 1 to 8 patterns, got {count!r}")
    n = torch.arange(count, dtype=torch.float64)
    train_thetas, test_thetas = n * math.pi / 4, n * math.pi / 4 + math.pi / 8
    train_inputs, train_targets = figure8_patterns(train_thetas, dt)
    test_inputs, test_targets = figure8_patterns(test_thetas, dt)
    return SequenceTask(
        name="figure8", dt=dt,
        train_inputs=train_inputs, train_targets=train_targets,
        test_inputs=test_inputs, test_targets=test_targets,
        train_labels=tuple(f"theta={k}pi/4" for k in range(count)),
        test_labels=tuple(f"theta={2 * k + 1}pi/8" for k in range(count)),
        output_names=("x", "y"))
