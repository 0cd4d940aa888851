"""The chapter-4 training task: walking angles θ1..θ4 from the CPG, as a :class:`SequenceTask`.

Inputs (4.3): two input neurons held at (u0, 0.5); targets (4.4): the four angles at
100 Hz (dt = 0.01 s); the output neurons start at the first sample, the robot's
initial posture (docs/biped.md#training-data).
"""

from __future__ import annotations

from leakyrnn.tasks import SequenceTask, TaskShape

from .control import N_INPUT, network_inputs
from .data import TEST_U0, TRAIN_U0, walking_data
from .simulate import count_steps

ANGLE_NAMES = ("theta1 (right thigh)", "theta2 (left thigh)", "theta3 (right shank)", "theta4 (left shank)")


def biped_shape(seconds: float = 10.0, sample_hz: float = 100.0, dt: float = 1e-4) -> TaskShape:
    """The shape of ``biped_task(seconds, sample_hz=sample_hz, dt=dt)``: 2 inputs (4.3), 4 angles (4.4), and the
    steps between the samples that ``walking_data`` keeps of a walk of ``seconds`` at body step ``dt``."""
    body_steps, _ = count_steps(seconds, dt, 1 / dt)
    samples = -(-body_steps // round(1 / (dt * sample_hz)))  # every factor-th body step, from the first
    return TaskShape(n_input=N_INPUT, n_output=len(ANGLE_NAMES), steps=samples - 1,
                     train_patterns=len(TRAIN_U0), test_patterns=len(TEST_U0))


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
