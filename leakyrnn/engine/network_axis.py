"""A single network as the case K = 1 of the engine's batched form, and its results back.

The engine's loops take K networks: weight (K, N, N), tau (K, N), inputs (T, K, B, n_input),
y0 (K, B, N).  One network — weight (N, N), tau (N,), inputs (T, B, n_input), y0 (B, N) —
passes through them with a network axis of length 1 added inside the autograd Functions
(so that no view of it enters the caller's graph) and taken off their results.
"""

from __future__ import annotations


def added(weight, tau, inputs, y0):
    """The arguments of one network (weight (N, N)) with a network axis; K networks as they are."""
    if weight.dim() == 2:
        return weight.unsqueeze(0), tau.unsqueeze(0), inputs.unsqueeze(1), y0.unsqueeze(0)
    return weight, tau, inputs, y0


def added_for_backward(weight, tau, inputs, y0, grad_outputs, grad_final):
    """What a backward gets (the saved arguments, ∂L/∂outputs (T, B, ·) and ∂L/∂y(T) (B, N), either of the
    last two possibly None), with the axis: ``(single, (weight, tau, inputs, y0, grad_outputs, grad_final))``."""
    single = weight.dim() == 2
    if single:
        grad_outputs = None if grad_outputs is None else grad_outputs.unsqueeze(1)
        grad_final = None if grad_final is None else grad_final.unsqueeze(0)
    return single, (*added(weight, tau, inputs, y0), grad_outputs, grad_final)


def removed(single, outputs, final):
    """outputs (T, 1, B, ·) and y(T) (1, B, N) of one network without the axis."""
    return (outputs.squeeze(1), final.squeeze(0)) if single else (outputs, final)


def removed_from_gradients(single, grad_weight, grad_tau, grad_inputs, grad_y0):
    """(∂L/∂W, ∂L/∂τ, ∂L/∂I, ∂L/∂y(0)) of one network without the axis."""
    if not single:
        return grad_weight, grad_tau, grad_inputs, grad_y0
    return grad_weight.squeeze(0), grad_tau.squeeze(0), grad_inputs.squeeze(1), grad_y0.squeeze(0)
