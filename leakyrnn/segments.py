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

A backward asked to build a graph (``create_graph=True``) computes the unsegmented
gradients as differentiable torch ops instead (that pass keeps the whole trajectory).
"""

from __future__ import annotations

import torch

from .engine import network_axis, rates, tau_gradient
from .engine.positional_function import PositionalFunction
from .engine.torch_loops import builds_graph, differentiable_gradients


class SegmentedLeakyIntegratorBPTT(PositionalFunction):
    """The Function of :class:`~leakyrnn.functional.LeakyIntegratorBPTT` for K networks
    (weight (K, N, N), tau (K, N), inputs (T, K, B, n_input), y0 (K, B, N); or one network
    without the K axis, :mod:`leakyrnn.engine.network_axis`), storing y only
    every ``segment_length`` steps (two segments at least).  Returns outputs
    (T, K, B, N - output_start) and y(T), then (not differentiable) a = dt/τ and y at the
    start of every segment after the first.  Both passes run in
    the ``backend`` the caller picked (:func:`leakyrnn.engine.backend_for`)."""

    generate_vmap_rule = True

    @staticmethod
    def forward(weight, tau, inputs, y0, dt, activation, grad_threshold, output_start, segment_length, backend):
        single = weight.dim() == 2
        weight, tau, inputs, y0 = network_axis.added(weight, tau, inputs, y0)
        a = rates(dt, tau)
        outputs, starts = [], []  # the outputs and y at the start of every segment
        y = y0
        for first in range(0, inputs.shape[0], segment_length):
            starts.append(y)
            states = backend.states(weight, a, inputs[first:first + segment_length], y, activation)
            outputs.append(states[1:, ..., output_start:].clone())  # no segment's whole trajectory stays alive
            y = states[-1].clone()
        return *network_axis.removed(single, torch.cat(outputs), y), a, torch.stack(starts[1:])  # starts[0]: y0

    @staticmethod
    def setup_context(ctx, inputs, output):
        weight, tau, inputs, y0, ctx.dt, ctx.activation, ctx.grad_threshold, ctx.output_start, \
            ctx.segment_length, ctx.backend = inputs
        ctx.mark_non_differentiable(*output[2:])
        ctx.save_for_backward(weight, tau, inputs, y0, *output[2:])
        ctx.set_materialize_grads(False)

    @staticmethod
    def backward(ctx, grad_outputs, grad_final, *_):
        weight, tau, inputs, y0, a, later_starts = ctx.saved_tensors
        single, (weight, tau, inputs, y0, grad_outputs, grad_final) = network_axis.added_for_backward(
            weight, tau, inputs, y0, grad_outputs, grad_final)
        unused = (None,) * 6
        if builds_graph(weight, tau, inputs, y0, grad_outputs, grad_final):  # the unsegmented gradients
            grads = differentiable_gradients(weight, tau, inputs, y0, ctx.dt, ctx.activation, grad_outputs,
                                             grad_final, ctx.output_start, ctx.grad_threshold)
            return *network_axis.removed_from_gradients(single, *grads), *unused
        length, backend = ctx.segment_length, ctx.backend
        grad_weight = grad_tau = None
        grad_inputs = []  # the segments' ∂L/∂I, last segment first
        z = grad_final  # ∂L/∂y at the end of the segment, from the later segments
        for segment in range(len(later_starts), -1, -1):
            first = segment * length
            segment_inputs = inputs[first:first + length]
            start = later_starts[segment - 1] if segment else y0
            trajectory = backend.forward(weight, a, segment_inputs, start, ctx.activation)
            segment_weight, segment_a, segment_grad_inputs, z = backend.backward(
                weight, a, segment_inputs, trajectory,
                None if grad_outputs is None else grad_outputs[first:first + length], z, ctx.output_start,
                ctx.activation, ctx.grad_threshold, normalise_initial=segment == 0)
            segment_tau = tau_gradient(segment_a, ctx.dt, tau)
            grad_weight = segment_weight if grad_weight is None else grad_weight + segment_weight
            grad_tau = segment_tau if grad_tau is None else grad_tau + segment_tau
            grad_inputs.append(segment_grad_inputs)
        grads = grad_weight, grad_tau, torch.cat(grad_inputs[::-1]), z
        return *network_axis.removed_from_gradients(single, *grads), *unused


