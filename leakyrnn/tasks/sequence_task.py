"""A supervised trajectory task: inputs, targets and labels for a training and a test set."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .shape import TaskShape


@dataclass(frozen=True)
class SequenceTask:
    """Time-major tensors ready for :class:`~leakyrnn.LeakyRNN`.

    ``*_inputs[k]`` is the external input during step k, (T, B, n_input);
    ``*_targets[k]`` is the desired output after step k, (T, B, n_output).
    ``*_initial_outputs`` (B, n_output), when given, is where the output neurons
    start (the biped's first posture); None starts every neuron at 0.
    """

    name: str
    dt: float
    train_inputs: torch.Tensor
    train_targets: torch.Tensor
    test_inputs: torch.Tensor
    test_targets: torch.Tensor
    train_labels: tuple[str, ...]
    test_labels: tuple[str, ...]
    output_names: tuple[str, ...]
    train_initial_outputs: torch.Tensor | None = None
    test_initial_outputs: torch.Tensor | None = None

    @property
    def n_input(self) -> int:
        return self.train_inputs.shape[2]

    @property
    def n_output(self) -> int:
        return self.train_targets.shape[2]

    @property
    def shape(self) -> TaskShape:
        return TaskShape(self.n_input, self.n_output, self.train_inputs.shape[0],
                         self.train_inputs.shape[1], self.test_inputs.shape[1])

    def to(self, device=None, dtype=None) -> "SequenceTask":
        def move(tensor):
            return None if tensor is None else tensor.to(device=device, dtype=dtype)

        return SequenceTask(
            self.name, self.dt, move(self.train_inputs), move(self.train_targets),
            move(self.test_inputs), move(self.test_targets), self.train_labels,
            self.test_labels, self.output_names, move(self.train_initial_outputs),
            move(self.test_initial_outputs))
