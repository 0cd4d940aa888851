"""The same Euler loop as :mod:`leakyrnn.functional`, differentiated by plain autograd.

This is what a user would write by hand.  It is the yardstick the hand-written
adjoint is tested against (to float64 round-off) and benchmarked against.
Error-gradient normalisation (4.9) is applied with a hook on every state, which
rescales ∂L/∂y(k) before autograd propagates it further.
"""

from __future__ import annotations

import torch

from .activations import Activation


def leaky_integrator_autograd(weight, tau, inputs, y0, dt, activation: Activation, grad_threshold=None):
    """States y(1..T) (T, B, N) of (2.11)-(2.14), built step by step for autograd."""
    a = dt / tau
    n_input = inputs.shape[2]
    padding = inputs.new_zeros(inputs.shape[1], weight.shape[0] - n_input)

    def normalise(grad):
        norm = torch.linalg.vector_norm(grad, dim=1, keepdim=True)
        return grad * torch.clamp(grad_threshold / norm, max=1.0)

    y = y0.clone()  # a node of our own, so the hook does not stick to the caller's y0
    if grad_threshold is not None and y.requires_grad:
        y.register_hook(normalise)
    states = []
    for k in range(inputs.shape[0]):
        x = y @ weight.t()
        external = torch.cat([inputs[k], padding], dim=1)
        y = (1 - a) * y + a * (activation.function(x) + external)
        if grad_threshold is not None:
            y.register_hook(normalise)
        states.append(y)
    return torch.stack(states)
