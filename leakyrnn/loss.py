"""Trajectory costs: the mean squared error (2.16) and the cross-entropy (3.13).

Both integrate over time with the Euler step dt and return one value per
pattern; the error reported for a set of patterns is the mean over the set
(SPEC §1).  ``outputs`` and ``targets`` are time-major (T, B, n_output), or
(T, K, B, n_output) for K networks (targets (T, 1, B, n_output) broadcast).
"""

from __future__ import annotations

import torch

from .activations import Activation


def pattern_errors(outputs: torch.Tensor, targets: torch.Tensor, dt: float) -> torch.Tensor:
    """(2.16) per pattern: E_p = dt Σ_k ½ Σ_i (y_i(k) - d_i(k))², shape (B,) (or (K, B))."""
    _check_shapes(outputs, targets)
    return 0.5 * dt * (outputs - targets).square().sum(dim=-1).sum(dim=0)


def pattern_cross_entropies(outputs: torch.Tensor, targets: torch.Tensor, dt: float) -> torch.Tensor:
    """(3.13) per pattern: -dt Σ_k Σ_i [d ln y + (1 - d) ln(1 - y)], shape (B,) (or (K, B)).

    Its derivative is (3.14), e = (y - d) / (y (1 - y)); autograd supplies it.
    """
    _check_shapes(outputs, targets)
    log_likelihood = targets * torch.log(outputs) + (1 - targets) * torch.log1p(-outputs)
    return -dt * log_likelihood.sum(dim=-1).sum(dim=0)


def check_cross_entropy_activation(activation: Activation) -> None:
    """The cross-entropy needs outputs in (0, 1); refuse any other activation."""
    low, high = activation.output_range
    if not (low >= 0.0 and high <= 1.0):
        raise ValueError(
            f"the cross-entropy cost (3.13) needs output activations that map into (0, 1), "
            f"but {activation!r} maps into ({low:g}, {high:g}); use activation 'sigmoid' or the MSE loss")


def _check_shapes(outputs: torch.Tensor, targets: torch.Tensor) -> None:
    try:
        fits = outputs.dim() in (3, 4) and torch.broadcast_shapes(outputs.shape, targets.shape) == outputs.shape
    except RuntimeError:
        fits = False
    if not fits:
        raise ValueError(f"outputs {tuple(outputs.shape)} and targets {tuple(targets.shape)} must have the "
                         f"same shape (T, B, n_output), or outputs (T, K, B, n_output) for K networks "
                         f"with targets that broadcast, such as (T, 1, B, n_output)")
