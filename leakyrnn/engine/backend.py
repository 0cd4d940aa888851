"""What every backend of the engine provides, and the two formulas they share.

A backend runs the two time loops of K networks (weight (K, N, N), rates a = dt/τ
(K, N), inputs (T, K, B, n_input), y0 (K, B, N)):

- ``states(weight, a, inputs, y0, activation)`` → y(0..T) (T+1, K, B, N), for a forward
  no backward follows;
- ``forward(weight, a, inputs, y0, activation)`` → a :class:`Trajectory`, what the
  backward reuses;
- ``backward(weight, a, inputs, trajectory, grad_outputs, grad_final, output_start,
  activation, threshold, normalise_initial=True)`` → (∂L/∂W, ∂L/∂a, ∂L/∂I, ∂L/∂y(0)) by
  (2.19)-(2.21): ``grad_outputs`` (T, K, B, N - output_start) is ∂L/∂y(1..T) of the
  neurons ``output_start:``, ``grad_final`` (K, B, N) is ∂L/∂y(T) (either may be None),
  ``threshold`` the error-gradient normalisation (4.9) or None, and with
  ``normalise_initial`` false z(0) comes back before (4.9) (a segment's start, whose own
  errors come from the caller).

:class:`~leakyrnn.engine.torch_loops.TorchLoops` (torch ops, any device, differentiable)
and :class:`~leakyrnn.engine.kernel_loops.KernelLoops` (the compiled loops of
:mod:`leakyrnn.kernels`) implement it; both compute the same numbers to float64 round-off.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import torch


class Trajectory(NamedTuple):
    """y(0..T) (T+1, K, B, N) and x(0..T-1) (T, K, B, N), or instead of x the s(x) = 1 / (1 + e^-x)
    of a sigmoid (from which the kernels' backward forms σ and σ' without an exp)."""

    states: torch.Tensor
    pre_activations: torch.Tensor | None
    sigmoid: torch.Tensor | None


class Backend(Protocol):
    def states(self, weight, a, inputs, y0, activation) -> torch.Tensor: ...

    def forward(self, weight, a, inputs, y0, activation) -> Trajectory: ...

    def backward(self, weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation,
                 threshold, normalise_initial=True) -> tuple: ...


def rates(dt: float, tau: torch.Tensor) -> torch.Tensor:
    """a = dt / τ of (2.14), per network and neuron."""
    return dt / tau


def tau_gradient(grad_a: torch.Tensor, dt: float, tau: torch.Tensor) -> torch.Tensor:
    """(2.21): ∂L/∂τ = -∂L/∂a · dt / τ², from ∂L/∂a of a = dt / τ."""
    return -grad_a * dt / tau**2
