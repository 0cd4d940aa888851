"""Trajectory costs: the mean squared error (2.16) and the cross-entropy (3.13).

Both integrate over time with the Euler step dt and return one value per
pattern; the error reported for a set of patterns is the mean over the set
(docs/model.md#error).  ``outputs`` and ``targets`` are time-major (T, B, n_output), or
(T, K, B, n_output) for K networks (targets (T, 1, B, n_output) broadcast).
"""

from __future__ import annotations

import torch

from . import kernels
from .activations import Activation
from .engine.kernel_loops import direct
from .engine.positional_function import PositionalFunction


def pattern_errors(outputs: torch.Tensor, targets: torch.Tensor, dt: float) -> torch.Tensor:
    """(2.16) per pattern: E_p = dt Σ_k ½ Σ_i (y_i(k) - d_i(k))², shape (B,) (or (K, B)).

    The error and its derivative e = dt (y - d) are one compiled pass each on the CPU
    (:class:`SquaredErrors`); targets that need a gradient take the torch ops.  Targets must have
    the outputs' shape, or be shared by the K networks (a ``ValueError`` otherwise).
    """
    _check_shapes(outputs, targets)
    if torch.is_grad_enabled() and targets.requires_grad:
        return _squared_errors(outputs, targets, dt)
    if outputs.dim() == 4:
        return SquaredErrors.apply(outputs, targets, float(dt))
    return SquaredErrors.apply(outputs.unsqueeze(1), targets.unsqueeze(1), float(dt)).squeeze(0)


def _squared_errors(outputs, targets, dt):
    return 0.5 * dt * (outputs - targets).square().sum(dim=-1).sum(dim=0)


class SquaredErrors(PositionalFunction):
    """(2.16) of outputs (T, K, B, n) against targets (T, K or 1, B, n) → (K, B); targets get no gradient.

    The compiled loops of :mod:`leakyrnn.kernels` on plain eager CPU tensors, torch ops
    wherever a tracer or transform must see the computation (torch.compile, torch.func,
    a backward that builds a graph).
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(outputs, targets, dt):
        errors = kernels.squared_errors(outputs, targets, dt) if direct(outputs, targets) else None
        return _squared_errors(outputs, targets, dt) if errors is None else errors

    @staticmethod
    def setup_context(ctx, inputs, output):
        outputs, targets, ctx.dt = inputs
        ctx.save_for_backward(outputs, targets)

    @staticmethod
    def backward(ctx, grad_errors):
        outputs, targets = ctx.saved_tensors
        grad_outputs = None
        if direct(outputs, targets, grad_errors):
            grad_outputs = kernels.error_gradients(outputs, targets, ctx.dt, grad_errors)
        if grad_outputs is None:  # the derivative of (2.16), as torch ops (differentiable again)
            grad_outputs = (ctx.dt * grad_errors).unsqueeze(-1) * (outputs - targets)
        return grad_outputs, None, None


def pattern_cross_entropies(outputs: torch.Tensor, targets: torch.Tensor, dt: float) -> torch.Tensor:
    """(3.13) per pattern: -dt Σ_k Σ_i [d ln y + (1 - d) ln(1 - y)], shape (B,) (or (K, B)).

    Its derivative is (3.14), e = (y - d) / (y (1 - y)); autograd supplies it.
    """
    _check_shapes(outputs, targets)
    if not ((targets >= 0) & (targets <= 1)).all():
        raise ValueError("the cross-entropy cost (3.13) needs targets in [0, 1]")
    log_likelihood = targets * torch.log(outputs) + (1 - targets) * torch.log1p(-outputs)
    return -dt * log_likelihood.sum(dim=-1).sum(dim=0)


def check_cross_entropy_activation(activation: Activation) -> None:
    """The cross-entropy needs outputs in (0, 1); refuse any other activation."""
    low, high = activation.output_range
    if not (low >= 0.0 and high <= 1.0):
        raise ValueError(
            f"the cross-entropy cost (3.13) needs output activations that map into (0, 1), "
            f"but {activation!r} maps into ({low:g}, {high:g}); use activation 'sigmoid' or the MSE loss")


def _same_or_shared(outputs: torch.Tensor, targets: torch.Tensor) -> bool:
    """Targets of the outputs' own shape, or (T, 1, B, n) shared by K networks (T, K, B, n):
    the layouts :class:`SquaredErrors` takes."""
    shared = outputs.shape[:1] + (1,) + outputs.shape[2:] if outputs.dim() == 4 else outputs.shape
    return outputs.dim() in (3, 4) and targets.shape in (outputs.shape, shared)


def _check_shapes(outputs: torch.Tensor, targets: torch.Tensor) -> None:
    """Targets of the outputs' shape, or shared by K networks; nothing else broadcasts (targets of one
    output against two would be compared with both silently)."""
    if not _same_or_shared(outputs, targets):
        raise ValueError(f"outputs {tuple(outputs.shape)} and targets {tuple(targets.shape)} must have the "
                         f"same shape (T, B, n_output), or outputs (T, K, B, n_output) for K networks "
                         f"with targets (T, K or 1, B, n_output)")
