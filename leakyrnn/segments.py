"""Segment checkpointing: exact BPTT over long sequences in O(T/S + S) stored states.

:class:`~leakyrnn.functional.LeakyIntegratorBPTT` keeps y(k) (and x(k) or s(x(k))) of
every step for the adjoint pass (2.19)-(2.21): 2 (T+1) B N numbers per network.  Here
the forward keeps only y at the start of each segment of S steps (plus the outputs the
caller asked for), and the backward walks the segments from the last to the first:
it runs the segment forward again from its stored start, then the segment's adjoint
with z at the segment's end handed over from the later segment.  One more forward pass
in all, for memory that no longer grows with T·N.

The gradients are those of the unsegmented Function to float64 round-off, with the
error-gradient normalisation (4.9) too: a segment hands back z at its start *before*
(4.9), because in the unbroken recursion that z(k) is normalised only after the
earlier segment has added its own direct error e(k).
"""

from __future__ import annotations

import torch

from .engine import rates, tau_gradient


class SegmentedLeakyIntegratorBPTT(torch.autograd.Function):
    """The Function of :class:`~leakyrnn.functional.LeakyIntegratorBPTT` for K networks
    (weight (K, N, N), tau (K, N), inputs (T, K, B, n_input), y0 (K, B, N)), storing y only
    every ``segment_length`` steps.  Returns outputs (T, K, B, N - output_start) and y(T).
    Both passes run in the ``backend`` the caller picked (:func:`leakyrnn.engine.backend_for`)."""

    @staticmethod
    def forward(ctx, weight, tau, inputs, y0, dt, activation, grad_threshold, output_start, segment_length,
                backend):
        steps = inputs.shape[0]
        a = rates(dt, tau)
        outputs = inputs.new_empty(steps, *y0.shape[:-1], y0.shape[-1] - output_start)
        starts = []  # y at the start of every segment
        y = y0
        for first in range(0, steps, segment_length):
            last = min(first + segment_length, steps)
            starts.append(y)
            states = backend.states(weight, a, inputs[first:last], y, activation)
            outputs[first:last] = states[1:, ..., output_start:]
            y = states[-1].clone()
        ctx.save_for_backward(weight, tau, a, inputs, torch.stack(starts))
        ctx.dt, ctx.activation, ctx.grad_threshold = dt, activation, grad_threshold
        ctx.output_start, ctx.segment_length, ctx.backend = output_start, segment_length, backend
        ctx.set_materialize_grads(False)
        return outputs, y

    @staticmethod
    def backward(ctx, grad_outputs, grad_final):
        weight, tau, a, inputs, starts = ctx.saved_tensors
        steps, length, backend = inputs.shape[0], ctx.segment_length, ctx.backend
        grad_weight, grad_tau = torch.zeros_like(weight), torch.zeros_like(tau)
        grad_inputs = torch.empty_like(inputs)
        z = grad_final  # ∂L/∂y at the end of the segment, from the later segments
        for segment in range(len(starts) - 1, -1, -1):
            first = segment * length
            last = min(first + length, steps)
            segment_inputs = inputs[first:last]
            trajectory = backend.forward(weight, a, segment_inputs, starts[segment], ctx.activation)
            segment_weight, segment_a, grad_inputs[first:last], z = backend.backward(
                weight, a, segment_inputs, trajectory, None if grad_outputs is None else grad_outputs[first:last],
                z, ctx.output_start, ctx.activation, ctx.grad_threshold, normalise_initial=segment == 0)
            grad_weight += segment_weight
            grad_tau += tau_gradient(segment_a, ctx.dt, tau)
        return grad_weight, grad_tau, grad_inputs, z, None, None, None, None, None, None
