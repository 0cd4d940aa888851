"""The chapter-4 training task: walking angles θ1..θ4 from the CPG, as a :class:`SequenceTask`.

Inputs (4.3): two input neurons held at (u0, 0.5); targets (4.4): the four angles at
100 Hz (dt = 0.01 s); the output neurons start at the first sample, the robot's
initial posture (docs/biped.md#training-data).
"""

from __future__ import annotations

import torch

from leakyrnn.tasks import SequenceTask

from .data import walking_data

ANGLE_NAMES = ("theta1 (right thigh)", "theta2 (left thigh)", "theta3 (right shank)", "theta4 (left shank)")


def network_inputs(u0: torch.Tensor, steps: int) -> torch.Tensor:
    """(4.3): the constant inputs (u0, 0.5) for ``steps`` steps, (T, B, 2)."""
    u0 = torch.as_tensor(u0, dtype=torch.float64).reshape(-1)
    return torch.stack([u0, torch.full_like(u0, 0.5)], dim=-1).expand(steps, -1, -1).contiguous()


def biped_task(seconds: float = 10.0, **data_options) -> SequenceTask:
    """The 8 training and 8 test walking patterns of docs/biped.md#training-data (``seconds`` of walking each)."""
    data = walking_data(seconds, **data_options)
    steps = data.train_angles.shape[0] - 1
    return SequenceTask(
        name="biped", dt=1.0 / data.sample_hz,
        train_inputs=network_inputs(data.train_u0, steps), train_targets=data.train_angles[1:],
        test_inputs=network_inputs(data.test_u0, steps), test_targets=data.test_angles[1:],
        train_labels=tuple(f"u0={u:g}" for u in data.train_u0.tolist()),
        test_labels=tuple(f"u0={u:g}" for u in data.test_u0.tolist()),
        output_names=ANGLE_NAMES,
        train_initial_outputs=data.train_angles[0], test_initial_outputs=data.test_angles[0])
