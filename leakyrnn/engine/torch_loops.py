"""The two time loops as torch ops: any device, any activation, and differentiable themselves.

Forward, for every neuron i and step k = 0 .. T-1 (Euler form (2.14) of (2.11)-(2.12)):

    x(k)   = W y(k)                                            (2.12)
    y(k+1) = (1 - a) y(k) + a (σ(x(k)) + I(k)),  a = dt / τ    (2.14)

Backward, with e(k) = ∂L/∂y(k) arriving directly from the loss and z(k) the total
derivative ∂L/∂y(k) (the thesis's z̃, recursion (2.19)):

    δ(k)  = a ⊙ σ'(x(k)) ⊙ z(k+1)
    z(k)  = e(k) + (1 - a) ⊙ z(k+1) + Wᵀ δ(k),          z(T) = e(T)       (2.19)
    ∂L/∂W = Σ_k δ(k) y(k)ᵀ                                                  (2.20)
    ∂L/∂a = Σ_k z(k+1) ⊙ (σ(x(k)) + I(k) - y(k))                            (2.21)
    ∂L/∂I(k) = a ⊙ z(k+1),   ∂L/∂y(0) = z(0)

Error-gradient normalisation (4.9): with a threshold, every z(k) whose norm over neurons
exceeds it (per pattern and network) is rescaled to that norm before it propagates.

Every step is out of place (no ``out=``, no writes into a tensor an earlier step read),
so autograd can differentiate the loops (a double backward runs the adjoint through
them) and torch.func can transform them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from .backend import Trajectory, rates, tau_gradient


def _normalised(z: torch.Tensor, threshold: float) -> torch.Tensor:
    """(4.9): each pattern's z (``z[..., :]`` over neurons) rescaled to norm ``threshold`` if it exceeds it."""
    norm = torch.linalg.vector_norm(z, dim=-1, keepdim=True)
    return z * torch.clamp(threshold / norm, max=1.0)


def _external(inputs: torch.Tensor, n: int) -> torch.Tensor:
    """I(k) (T, K, B, n_input) on the first n_input of N neurons, 0 on the others: (T, K, B, N)."""
    return F.pad(inputs, (0, n - inputs.shape[-1]))


def euler_forward(weight, a, inputs, y0, activation):
    """Run (2.12)-(2.14) for T steps of K networks.

    ``weight`` (K, N, N), ``a`` (K, N), ``inputs`` (T, K, B, n_input), ``y0`` (K, B, N);
    returns the states y(0..T) (T+1, K, B, N) and x(0..T-1) (T, K, B, N).
    """
    external = _external(inputs, weight.shape[-1])
    weight_t = weight.transpose(-1, -2)
    a = torch.as_tensor(a).unsqueeze(-2)  # (K, 1, N) against (K, B, N)
    states, pre_activations = [y0], []
    for k in range(inputs.shape[0]):
        pre_activations.append(torch.bmm(states[k], weight_t))
        states.append(torch.lerp(states[k], activation.function(pre_activations[k]) + external[k], a))
    if not pre_activations:
        return y0.unsqueeze(0), y0.new_empty(0, *y0.shape)
    return torch.stack(states), torch.stack(pre_activations)


def adjoint_recursion(weight, a, a_sigma_prime, grad_outputs, grad_final, output_start, threshold,
                      normalise_initial=True):
    """Run (2.19) backwards for K networks; return z(0) (K, B, N) and δ(0..T-1), z(1..T) as (T, K, B, N).

    ``a_sigma_prime[k]`` is a ⊙ σ'(x(k)) (T, K, B, N).  The direct errors: ``grad_outputs[k]``
    (T, K, B, N - output_start) is e(k+1) on the neurons ``output_start:``, and ``grad_final``
    (K, B, N) adds to e(T); either may be None (no error).  With ``normalise_initial`` false,
    z(0) is returned before (4.9).
    """
    steps = a_sigma_prime.shape[0]
    errors = None if grad_outputs is None else F.pad(grad_outputs, (output_start, 0))
    one_minus_a = (1 - a).unsqueeze(-2)
    z = a_sigma_prime.new_zeros(a_sigma_prime.shape[1:]) if grad_final is None else grad_final
    deltas, adjoints = [None] * steps, [None] * steps  # adjoints[k] = z(k+1)
    for k in range(steps - 1, -1, -1):
        if errors is not None:
            z = z + errors[k]  # z(k+1) gets e(k+1)
        if threshold is not None:
            z = _normalised(z, threshold)
        adjoints[k] = z
        deltas[k] = z * a_sigma_prime[k]
        z = torch.baddbmm(one_minus_a * z, deltas[k], weight)
    if threshold is not None and normalise_initial:
        z = _normalised(z, threshold)
    if steps == 0:
        return z, a_sigma_prime, a_sigma_prime
    return z, torch.stack(deltas), torch.stack(adjoints)


class TorchLoops:
    """The backend (:mod:`leakyrnn.engine.backend`) of torch ops."""

    def states(self, weight, a, inputs, y0, activation):
        return euler_forward(weight, a, inputs, y0, activation)[0]

    def forward(self, weight, a, inputs, y0, activation):
        return Trajectory(*euler_forward(weight, a, inputs, y0, activation), None)

    def backward(self, weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation,
                 threshold, normalise_initial=True):
        previous_states = trajectory.states[:-1]
        pre_activations = trajectory.pre_activations
        if pre_activations is None:  # the kernels kept s(x) of a sigmoid instead of x
            pre_activations = previous_states @ weight.transpose(-1, -2)
        a_sigma_prime = a.unsqueeze(-2) * activation.derivative(pre_activations)
        z0, deltas, adjoints = adjoint_recursion(weight, a, a_sigma_prime, grad_outputs, grad_final,
                                                 output_start, threshold, normalise_initial)
        grad_weight = torch.einsum("tkbi,tkbj->kij", deltas, previous_states)  # (2.20)
        drive = activation.function(pre_activations) + _external(inputs, weight.shape[-1])
        grad_a = (adjoints * (drive - previous_states)).sum(dim=(0, 2))  # (2.21)
        n_input = inputs.shape[-1]
        grad_inputs = a[:, :n_input].unsqueeze(-2) * adjoints[..., :n_input]
        return grad_weight, grad_a, grad_inputs, z0


TORCH_LOOPS = TorchLoops()


def builds_graph(*tensors) -> bool:
    """Whether a backward is asked to build a graph of its own (``create_graph=True`` with any of
    ``tensors`` requiring grad): then it must run as :func:`differentiable_gradients`."""
    return torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in tensors)


def differentiable_gradients(weight, tau, inputs, y0, dt, activation, grad_outputs, grad_final, output_start,
                             threshold):
    """(∂L/∂W, ∂L/∂τ, ∂L/∂I, ∂L/∂y(0)) as differentiable torch ops: the trajectory recomputed with its
    graph, then the same adjoint, so that autograd can take higher derivatives."""
    a = rates(dt, tau)
    trajectory = TORCH_LOOPS.forward(weight, a, inputs, y0, activation)
    grad_weight, grad_a, grad_inputs, grad_y0 = TORCH_LOOPS.backward(
        weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation, threshold)
    return grad_weight, tau_gradient(grad_a, dt, tau), grad_inputs, grad_y0
