"""The leaky-integrator network's Euler recursion and its exact discrete adjoint.

Forward, for every neuron i and step k = 0 .. T-1 (Euler form (2.14) of (2.11)-(2.12)):

    x(k)   = W y(k)                                            (2.12)
    y(k+1) = (1 - a) y(k) + a (σ(x(k)) + I(k)),  a = dt / τ    (2.14)

Backward, with e(k) = ∂L/∂y(k) arriving directly from the loss and z(k) the total
derivative ∂L/∂y(k) (the thesis's z̃, recursion (2.19)):

    δ(k)  = a ⊙ σ'(x(k)) ⊙ z(k+1)
    z(k)  = e(k) + (1 - a) ⊙ z(k+1) + Wᵀ δ(k),          z(T) = e(T)       (2.19)
    ∂L/∂W = Σ_k δ(k) y(k)ᵀ                                                  (2.20)
    ∂L/∂a = Σ_k z(k+1) ⊙ (σ(x(k)) + I(k) - y(k)),  ∂L/∂τ = -∂L/∂a · dt/τ²   (2.21)
    ∂L/∂I(k) = a ⊙ z(k+1),   ∂L/∂y(0) = z(0)

This is the exact gradient of the discrete forward (SPEC §1), not a discretised
continuous adjoint.  Error-gradient normalisation (4.9): when ``grad_threshold`` is
set, every z(k) whose norm over neurons exceeds it (per pattern and network) is
rescaled to that norm before it propagates further.

The caller sees only what it asks for: the states of the neurons ``output_start:``
after every step, and the final state y(T).  So e(k) is nonzero only on those
neurons for k < T (plus ∂L/∂y(T) on every neuron), and the backward injects it
there, without a (T, B, N) gradient buffer.

K networks of the same size, activation, dt and threshold run in one call when the
arguments carry a leading network axis (weight (K, N, N)); each gets exactly the
gradient it would get alone.  A single network (weight (N, N)) is the case K = 1.
The loops below work on the batched form: y and x as (T+1 or T, K, B, N).

The two time loops run in a compiled kernel where one is available
(:mod:`leakyrnn.kernels`), else in the torch loops below; both compute the same
numbers to float64 round-off.
"""

from __future__ import annotations

import math

import torch

from . import kernels
from .activations import Activation


def _normalise_error_gradient_(z: torch.Tensor, threshold: float) -> None:
    """(4.9): rescale each pattern's z (``z[..., :]`` over neurons) to norm ``threshold`` if it exceeds it."""
    norm = torch.linalg.vector_norm(z, dim=-1, keepdim=True)
    z.mul_(torch.clamp(threshold / norm, max=1.0))


def euler_forward(weight, a, inputs, y0, activation):
    """Run (2.12)-(2.14) for T steps of K networks.

    ``weight`` (K, N, N), ``a`` (K, N), ``inputs`` (T, K, B, n_input), ``y0`` (K, B, N);
    returns the states y(0..T) (T+1, K, B, N) and x(0..T-1) (T, K, B, N).
    """
    steps, count, batch, n_input = inputs.shape
    n = weight.shape[-1]
    states = inputs.new_empty(steps + 1, count, batch, n)
    pre_activations = inputs.new_empty(steps, count, batch, n)
    states[0] = y0
    weight_t = weight.transpose(1, 2)
    a = torch.as_tensor(a).unsqueeze(-2)  # (K, 1, N) against (K, B, N)
    for k in range(steps):
        torch.bmm(states[k], weight_t, out=pre_activations[k])
        drive = activation.function(pre_activations[k])
        drive[..., :n_input] += inputs[k]
        torch.lerp(states[k], drive, a, out=states[k + 1])
    return states, pre_activations


def adjoint_recursion(weight, a, a_sigma_prime, grad_outputs, grad_final, output_start, threshold,
                      normalise_initial=True):
    """Run (2.19) backwards for K networks; return z(0) (K, B, N) and δ(0..T-1), z(1..T) as (T, K, B, N).

    ``a_sigma_prime[k]`` is a ⊙ σ'(x(k)) (T, K, B, N).  The direct errors: ``grad_outputs[k]``
    (T, K, B, N - output_start) is e(k+1) on the neurons ``output_start:``, and ``grad_final``
    (K, B, N) adds to e(T); either may be None (no error).  With ``normalise_initial`` false,
    z(0) is returned before (4.9) (a segment's start, whose own errors come from the caller).
    """
    steps = a_sigma_prime.shape[0]
    deltas = torch.empty_like(a_sigma_prime)
    adjoints = torch.empty_like(a_sigma_prime)  # adjoints[k] = z(k+1)
    one_minus_a = (1 - a).unsqueeze(-2)
    z = a_sigma_prime.new_zeros(a_sigma_prime.shape[1:]) if grad_final is None else grad_final.clone()
    for k in range(steps - 1, -1, -1):
        if grad_outputs is not None:
            z[..., output_start:] += grad_outputs[k]  # z(k+1) gets e(k+1)
        if threshold is not None:
            _normalise_error_gradient_(z, threshold)
        adjoints[k] = z
        torch.mul(z, a_sigma_prime[k], out=deltas[k])
        z = torch.baddbmm(one_minus_a * z, deltas[k], weight)
    if threshold is not None and normalise_initial:
        _normalise_error_gradient_(z, threshold)
    return z, deltas, adjoints


class LeakyIntegratorBPTT(torch.autograd.Function):
    """Autograd Function for (2.11)-(2.14) with the hand-written adjoint (2.19)-(2.21).

    Inputs: ``weight`` (N, N), ``tau`` (N,), ``inputs`` (T, B, n_input) — the external
    input of the first n_input neurons during each step — ``y0`` (B, N), the step
    ``dt``, an :class:`Activation`, ``grad_threshold`` (None: no normalisation (4.9))
    and ``output_start``.  K networks at once: weight (K, N, N), tau (K, N), inputs
    (T, K, B, n_input), y0 (K, B, N).
    Outputs: the states y(1..T) of the neurons ``output_start:`` (T, B, N - output_start),
    and the final state y(T) of every neuron (B, N); batched: (T, K, B, ·) and (K, B, N).
    """

    @staticmethod
    def forward(ctx, weight, tau, inputs, y0, dt, activation, grad_threshold, output_start):
        ctx.single = weight.dim() == 2
        weight, tau, inputs, y0 = _with_network_axis(weight, tau, inputs, y0)
        states, pre_activations, ctx.kernel_saved, ctx.use_kernel = trajectories(
            weight, dt / tau, inputs, y0, activation)
        ctx.save_for_backward(weight, tau, inputs, states, pre_activations)
        ctx.dt, ctx.activation, ctx.grad_threshold = dt, activation, grad_threshold
        ctx.output_start = output_start
        ctx.set_materialize_grads(False)  # an unused output's gradient stays None
        return _seen_states(states, output_start, ctx.single)

    @staticmethod
    def backward(ctx, grad_outputs, grad_final):
        weight, tau, inputs, states, pre_activations = ctx.saved_tensors
        if ctx.single:
            grad_outputs = None if grad_outputs is None else grad_outputs.unsqueeze(1)
            grad_final = None if grad_final is None else grad_final.unsqueeze(0)
        grads = adjoint_gradients(weight, tau, inputs, states, pre_activations, ctx.kernel_saved,
                                  ctx.use_kernel, grad_outputs, grad_final, ctx.output_start, ctx.dt,
                                  ctx.activation, ctx.grad_threshold)
        if ctx.single:
            grads = [g.squeeze(dim) for g, dim in zip(grads, (0, 0, 1, 0))]
        return (*grads, None, None, None, None)


def _with_network_axis(weight, tau, inputs, y0):
    """A single network's arguments as the case K = 1 of the batched form (K networks pass as they are)."""
    if weight.dim() == 2:
        return weight.unsqueeze(0), tau.unsqueeze(0), inputs.unsqueeze(1), y0.unsqueeze(0)
    return weight, tau, inputs, y0


def _seen_states(states, output_start, single):
    """What the caller sees of y(0..T): y(1..T) of the neurons ``output_start:``, and y(T)."""
    outputs, final = states[1:, ..., output_start:], states[-1]
    return (outputs.squeeze(1), final.squeeze(0)) if single else (outputs, final)


def _forward_only(weight, tau, inputs, y0, dt, activation, output_start):
    """:class:`LeakyIntegratorBPTT`'s outputs where no backward can follow: the Euler loop
    alone, keeping nothing for the adjoint (no x(k), no s(x(k)), no graph)."""
    single = weight.dim() == 2
    weight, tau, inputs, y0 = _with_network_axis(weight, tau, inputs, y0)
    return _seen_states(euler_states(weight, dt / tau, inputs, y0, activation), output_start, single)


def euler_states(weight, a, inputs, y0, activation):
    """Only the states y(0..T) of :func:`euler_forward`, for a forward no backward reads:
    the compiled loop's where it can run (keeping no x(k)), else the torch loop's."""
    states = kernels.euler_states(weight, a, inputs, y0, activation)
    return euler_forward(weight, a, inputs, y0, activation)[0] if states is None else states


def trajectories(weight, a, inputs, y0, activation):
    """y(0..T) of K networks and what :func:`adjoint_gradients` reuses.

    Returns ``(states, pre_activations, saved, use_kernel)``: the compiled loop's where it
    can run (``saved``: s(x) of a sigmoid, see :func:`leakyrnn.kernels.bptt_forward`), else
    the torch loop's (``saved`` None).
    """
    result = kernels.bptt_forward(weight, a, inputs, y0, activation)
    if result is not None:
        return (*result, True)
    return (*euler_forward(weight, a, inputs, y0, activation), None, False)


def adjoint_gradients(weight, tau, inputs, states, pre_activations, saved, use_kernel, grad_outputs,
                      grad_final, output_start, dt, activation, threshold, normalise_initial=True):
    """(∂L/∂W, ∂L/∂τ, ∂L/∂I, ∂L/∂y(0)) of K networks by (2.19)-(2.21), from :func:`trajectories`.

    ``normalise_initial``: see :func:`adjoint_recursion`.
    """
    if use_kernel:  # the same numbers in one compiled pass (σ, σ' inside the loop)
        grads = kernels.bptt_backward(weight, tau, inputs, states, pre_activations, saved, grad_outputs,
                                      grad_final, output_start, dt, activation, threshold,
                                      normalise_initial)
        if grads is not None:
            return grads
    a = dt / tau
    previous_states = states[:-1]
    if pre_activations is None:  # the kernels kept s(x) of a sigmoid instead of x
        pre_activations = previous_states @ weight.transpose(1, 2)
    a_sigma_prime = a.unsqueeze(-2) * activation.derivative(pre_activations)
    z0, deltas, adjoints = adjoint_recursion(weight, a, a_sigma_prime, grad_outputs, grad_final,
                                             output_start, threshold, normalise_initial)
    grad_weight = torch.einsum("tkbi,tkbj->kij", deltas, previous_states)  # (2.20)
    drive = activation.function(pre_activations)
    n_input = inputs.shape[-1]
    drive[..., :n_input] += inputs
    grad_a = (adjoints * (drive - previous_states)).sum(dim=(0, 2))
    grad_tau = -grad_a * dt / tau**2  # (2.21)
    grad_inputs = a[:, :n_input].unsqueeze(-2) * adjoints[..., :n_input]
    return grad_weight, grad_tau, grad_inputs, z0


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
    the Euler loop runs: the same outputs, without what the adjoint would reuse.
    """
    if grad_threshold is not None and not (grad_threshold > 0 and not math.isnan(grad_threshold)):
        raise ValueError(f"grad_threshold must be positive or None, got {grad_threshold}")
    if grad_threshold == math.inf:
        grad_threshold = None
    if segment_length is not None and (isinstance(segment_length, bool) or not isinstance(segment_length, int)
                                       or segment_length < 1):
        raise ValueError(f"segment_length must be a positive integer or None, got {segment_length!r}")
    _check_shapes(weight, tau, inputs, y0, output_start)
    if not (torch.is_grad_enabled() and any(t.requires_grad for t in (weight, tau, inputs, y0))):
        outputs, final = _forward_only(weight, tau, inputs, y0, float(dt), activation, output_start)
    elif segment_length is not None and segment_length < inputs.shape[0]:
        from .segments import segmented_leaky_integrator  # it builds on this module

        outputs, final = segmented_leaky_integrator(weight, tau, inputs, y0, float(dt), activation,
                                                    grad_threshold, output_start, segment_length)
    else:
        outputs, final = LeakyIntegratorBPTT.apply(weight, tau, inputs, y0, float(dt), activation,
                                                   grad_threshold, output_start)
    return (outputs, final) if return_final else outputs
