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
set, every z(k) whose norm over neurons exceeds it (per pattern) is rescaled to
that norm before it propagates further.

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
    """(4.9): rescale each pattern's z (a row of ``z``) to norm ``threshold`` if it exceeds it."""
    norm = torch.linalg.vector_norm(z, dim=1, keepdim=True)
    z.mul_(torch.clamp(threshold / norm, max=1.0))


def euler_forward(weight, a, inputs, y0, activation):
    """Run (2.12)-(2.14) for T steps; return states y(0..T) (T+1, B, N) and x(0..T-1) (T, B, N)."""
    steps, batch = inputs.shape[0], inputs.shape[1]
    n_input = inputs.shape[2]
    states = inputs.new_empty(steps + 1, batch, weight.shape[0])
    pre_activations = inputs.new_empty(steps, batch, weight.shape[0])
    states[0] = y0
    weight_t = weight.t()
    for k in range(steps):
        torch.mm(states[k], weight_t, out=pre_activations[k])
        drive = activation.function(pre_activations[k])
        drive[:, :n_input] += inputs[k]
        torch.lerp(states[k], drive, a, out=states[k + 1])
    return states, pre_activations


def adjoint_recursion(weight, a, a_sigma_prime, grad_states, threshold):
    """Run (2.19) backwards; return z(0) and δ(0..T-1), z(1..T) stacked as (T, B, N).

    ``a_sigma_prime[k]`` is a ⊙ σ'(x(k)); ``grad_states[k]`` is e(k+1).
    """
    steps = grad_states.shape[0]
    deltas = torch.empty_like(grad_states)
    adjoints = torch.empty_like(grad_states)  # adjoints[k] = z(k+1)
    one_minus_a = 1 - a
    z = grad_states[steps - 1].clone()
    for k in range(steps - 1, -1, -1):
        if threshold is not None:
            _normalise_error_gradient_(z, threshold)
        adjoints[k] = z
        torch.mul(z, a_sigma_prime[k], out=deltas[k])
        direct = grad_states[k - 1] if k > 0 else torch.zeros_like(z)
        z = torch.addmm(torch.addcmul(direct, one_minus_a, z), deltas[k], weight)
    if threshold is not None:
        _normalise_error_gradient_(z, threshold)
    return z, deltas, adjoints


class LeakyIntegratorBPTT(torch.autograd.Function):
    """Autograd Function for (2.11)-(2.14) with the hand-written adjoint (2.19)-(2.21).

    Inputs: ``weight`` (N, N), ``tau`` (N,), ``inputs`` (T, B, n_input) — the external
    input of the first n_input neurons during each step — ``y0`` (B, N), the step
    ``dt``, an :class:`Activation`, and ``grad_threshold`` (None: no normalisation).
    Output: the states y(1..T) of every neuron, (T, B, N).
    """

    @staticmethod
    def forward(ctx, weight, tau, inputs, y0, dt, activation, grad_threshold):
        a = dt / tau
        use_kernel = kernels.supports(weight, activation)
        if use_kernel:  # also keeps what the fused backward reuses (s(x) of a sigmoid)
            states, pre_activations, ctx.kernel_saved = kernels.bptt_forward(
                weight, a, inputs, y0, activation)
        else:
            states, pre_activations = euler_forward(weight, a, inputs, y0, activation)
        ctx.save_for_backward(weight, tau, inputs, states, pre_activations)
        ctx.dt, ctx.activation, ctx.grad_threshold = dt, activation, grad_threshold
        ctx.use_kernel = use_kernel
        return states[1:]

    @staticmethod
    def backward(ctx, grad_states):
        weight, tau, inputs, states, pre_activations = ctx.saved_tensors
        activation, n_input = ctx.activation, inputs.shape[2]
        grad_states = grad_states.contiguous()
        if ctx.use_kernel:  # the same numbers in one compiled pass (σ, σ' inside the loop)
            grads = kernels.bptt_backward(weight, tau, inputs, states, pre_activations,
                                          ctx.kernel_saved, grad_states, ctx.dt, activation,
                                          ctx.grad_threshold)
            if grads is not None:
                return (*grads, None, None, None)
        a = ctx.dt / tau
        if pre_activations is None:  # the kernels kept s(x) of a sigmoid instead of x
            pre_activations = states[:-1] @ weight.t()
        a_sigma_prime = a * activation.derivative(pre_activations)
        if ctx.use_kernel:
            z0, deltas, adjoints = kernels.adjoint_recursion(
                weight, a, a_sigma_prime, grad_states, ctx.grad_threshold)
        else:
            z0, deltas, adjoints = adjoint_recursion(
                weight, a, a_sigma_prime, grad_states, ctx.grad_threshold)
        n = weight.shape[0]
        previous_states = states[:-1]
        grad_weight = deltas.reshape(-1, n).t() @ previous_states.reshape(-1, n)  # (2.20)
        drive = activation.function(pre_activations)
        drive[..., :n_input] += inputs
        grad_a = (adjoints * (drive - previous_states)).sum(dim=(0, 1))
        grad_tau = -grad_a * ctx.dt / tau**2  # (2.21)
        grad_inputs = a[:n_input] * adjoints[..., :n_input]
        return grad_weight, grad_tau, grad_inputs, z0, None, None, None


def leaky_integrator(weight, tau, inputs, y0, dt, activation: Activation, grad_threshold=None):
    """States y(1..T) of the network (2.11)-(2.14), differentiable by the exact adjoint.

    See :class:`LeakyIntegratorBPTT` for the arguments.
    """
    if grad_threshold is not None and not (grad_threshold > 0 and not math.isnan(grad_threshold)):
        raise ValueError(f"grad_threshold must be positive or None, got {grad_threshold}")
    if grad_threshold == math.inf:
        grad_threshold = None
    return LeakyIntegratorBPTT.apply(weight, tau, inputs, y0, float(dt), activation, grad_threshold)
