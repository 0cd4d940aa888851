"""The leaky-integrator network's Euler recursion (2.11)-(2.14), differentiable by its exact discrete adjoint.

:func:`leaky_integrator` is the front door; :class:`LeakyIntegratorBPTT` the autograd
Function behind it, with the hand-written adjoint (2.19)-(2.21) of
:mod:`leakyrnn.engine.torch_loops` (where the recursions are written out).  This is the
exact gradient of the discrete forward (docs/model.md#exact-adjoint), not a discretised continuous adjoint.
Error-gradient normalisation (4.9): when ``grad_threshold`` is set, every z(k) whose
norm over neurons exceeds it (per pattern and network) is rescaled to that norm before
it propagates further.

The caller sees only what it asks for: the states of the neurons ``output_start:``
after every step, and the final state y(T).  So e(k) is nonzero only on those
neurons for k < T (plus ∂L/∂y(T) on every neuron), and the backward injects it
there.

K networks of the same size, activation, dt and threshold run in one call when the
arguments carry a leading network axis (weight (K, N, N)); each gets exactly the
gradient it would get alone.  A single network (weight (N, N)) is the case K = 1.

The time loops run in the backend :func:`leakyrnn.engine.backend_for` picks once per
call: the compiled loops where they can run, else the torch loops; both compute the
same numbers to float64 round-off.  A backward asked to build a graph itself
(``create_graph=True`` with inputs that require grad) runs the forward and the adjoint
again as differentiable torch loops, so higher derivatives come out exact (for the
normalised gradient (4.9) too).  The Function has a vmap rule (``generate_vmap_rule``),
and the compiled loops are custom operators (:mod:`leakyrnn.engine.operators`), so
torch.func, torch.compile (fullgraph), torch.export and torch.jit.trace see every step.
"""

from __future__ import annotations

import math

import torch

from . import engine
from .activations import Activation
from .engine import Trajectory, network_axis, rates, tau_gradient
from .engine.positional_function import PositionalFunction
from .engine.torch_loops import builds_graph, differentiable_gradients
from .engine.torch_loops import adjoint_recursion, euler_forward  # noqa: F401  (tests use them from here)
from .segments import SegmentedLeakyIntegratorBPTT


class LeakyIntegratorBPTT(PositionalFunction):
    """Autograd Function for (2.11)-(2.14) with the hand-written adjoint (2.19)-(2.21).

    Inputs, for K networks: ``weight`` (K, N, N), ``tau`` (K, N), ``inputs`` (T, K, B, n_input)
    — the external input of the first n_input neurons during each step — ``y0`` (K, B, N)
    (one network: (N, N), (N,), (T, B, n_input), (B, N), and outputs without the K axis),
    the step ``dt``, an :class:`Activation`, ``grad_threshold`` (None: no normalisation
    (4.9)), ``output_start`` and the ``backend`` (:func:`leakyrnn.engine.backend_for`).
    Outputs: the states y(1..T) of the neurons ``output_start:`` (T, K, B, N - output_start),
    the final state y(T) of every neuron (K, B, N), and, not differentiable, what the
    backward reuses: a = dt/τ and the :class:`~leakyrnn.engine.Trajectory`.
    """

    generate_vmap_rule = True

    @staticmethod
    def forward(weight, tau, inputs, y0, dt, activation, grad_threshold, output_start, backend):
        single = weight.dim() == 2
        weight, tau, inputs, y0 = network_axis.added(weight, tau, inputs, y0)
        a = rates(dt, tau)
        trajectory = backend.forward(weight, a, inputs, y0, activation)
        states = trajectory.states
        return (*network_axis.removed(single, states[1:, ..., output_start:], states[-1]), a, *trajectory)

    @staticmethod
    def setup_context(ctx, inputs, output):
        weight, tau, inputs, y0, ctx.dt, ctx.activation, ctx.grad_threshold, ctx.output_start, ctx.backend = inputs
        kept = output[2:]
        ctx.mark_non_differentiable(*(t for t in kept if t is not None))
        ctx.save_for_backward(weight, tau, inputs, y0, *kept)
        ctx.set_materialize_grads(False)  # an unused output's gradient stays None

    @staticmethod
    def backward(ctx, grad_outputs, grad_final, *_):
        weight, tau, inputs, y0, a, *trajectory = ctx.saved_tensors
        single, (weight, tau, inputs, y0, grad_outputs, grad_final) = network_axis.added_for_backward(
            weight, tau, inputs, y0, grad_outputs, grad_final)
        if builds_graph(weight, tau, inputs, y0, grad_outputs, grad_final):
            grads = differentiable_gradients(weight, tau, inputs, y0, ctx.dt, ctx.activation, grad_outputs,
                                             grad_final, ctx.output_start, ctx.grad_threshold)
        else:
            grad_weight, grad_a, grad_inputs, grad_y0 = ctx.backend.backward(
                weight, a, inputs, Trajectory(*trajectory), grad_outputs, grad_final, ctx.output_start,
                ctx.activation, ctx.grad_threshold)
            grads = grad_weight, tau_gradient(grad_a, ctx.dt, tau), grad_inputs, grad_y0
        return *network_axis.removed_from_gradients(single, *grads), None, None, None, None, None


def _check_shapes(weight, tau, inputs, y0, output_start):
    """Refuse arguments that form neither one network nor K of them (see :func:`leaky_integrator`)."""
    lead = tuple(weight.shape[:1]) if weight.dim() == 3 else ()  # () or (K,)
    n = weight.shape[-1]
    if not (weight.dim() in (2, 3) and weight.shape[-2] == n and tuple(tau.shape) == lead + (n,)
            and y0.dim() == len(lead) + 2 and tuple(y0.shape[:-2]) == lead and y0.shape[-1] == n
            and inputs.dim() == len(lead) + 3 and tuple(inputs.shape[1:-1]) == tuple(y0.shape[:-1])
            and inputs.shape[-1] <= n):
        form = ("(K, N, N), (K, N), (T, K, B, n_input), (K, B, N)" if lead
                else "(N, N), (N,), (T, B, n_input), (B, N)")
        shapes = ", ".join(str(tuple(t.shape)) for t in (weight, tau, inputs, y0))
        raise ValueError(f"weight, tau, inputs, y0 must have shapes {form} (n_input <= N), got {shapes}")
    if isinstance(output_start, bool) or not isinstance(output_start, int) or not 0 <= output_start < n:
        raise ValueError(f"output_start must be an integer in [0, {n}), got {output_start!r}")


def leaky_integrator(weight, tau, inputs, y0, dt, activation: Activation, grad_threshold=None, *,
                     output_start=0, return_final=False, segment_length=None):
    """States of the network (2.11)-(2.14) after every step, differentiable by the exact adjoint.

    Returns y(1..T) of the neurons ``output_start:`` — (T, B, N - output_start), or
    (T, K, B, N - output_start) for K networks at once (weight (K, N, N), tau (K, N),
    inputs (T, K, B, n_input), y0 (K, B, N)) — and with ``return_final`` the pair
    ``(outputs, final_state)``, final_state y(T) of every neuron ((B, N) or (K, B, N)).
    ``grad_threshold`` is the error-gradient normalisation (4.9), per pattern and network
    (None or ∞: off).  See :class:`LeakyIntegratorBPTT`.

    ``segment_length`` S: keep the trajectory only every S steps and recompute it segment
    by segment in the backward (:mod:`leakyrnn.segments`): the same gradients for one
    more forward pass, with memory O(T/S + S) instead of O(T) states.  None: keep it all.

    Where no backward can follow (``torch.no_grad()``, or no argument requires grad) only
    the Euler loop runs: the same outputs, without what the adjoint would reuse (but under
    torch.jit.trace, whose graph serves later calls with and without gradients, the Function
    runs always).
    """
    if grad_threshold is not None and not (grad_threshold > 0 and not math.isnan(grad_threshold)):
        raise ValueError(f"grad_threshold must be positive or None, got {grad_threshold}")
    if grad_threshold == math.inf:
        grad_threshold = None
    if segment_length is not None and (isinstance(segment_length, bool) or not isinstance(segment_length, int)
                                       or segment_length < 1):
        raise ValueError(f"segment_length must be a positive integer or None, got {segment_length!r}")
    _check_shapes(weight, tau, inputs, y0, output_start)
    dt = float(dt)
    backend = engine.backend_for(weight, activation)
    differentiable = torch.is_grad_enabled() and any(t.requires_grad for t in (weight, tau, inputs, y0))
    if not differentiable and not torch.jit.is_tracing():  # a trace keeps one path for every later call
        weight_k, tau_k, inputs_k, y0_k = network_axis.added(weight, tau, inputs, y0)
        states = backend.states(weight_k, rates(dt, tau_k), inputs_k, y0_k, activation)
        outputs, final = network_axis.removed(weight.dim() == 2, states[1:, ..., output_start:], states[-1])
    elif segment_length is not None and segment_length < inputs.shape[0]:
        outputs, final = SegmentedLeakyIntegratorBPTT.apply(weight, tau, inputs, y0, dt, activation,
                                                            grad_threshold, output_start, segment_length,
                                                            backend)[:2]
    else:
        outputs, final = LeakyIntegratorBPTT.apply(weight, tau, inputs, y0, dt, activation, grad_threshold,
                                                   output_start, backend)[:2]
    return (outputs, final) if return_final else outputs
