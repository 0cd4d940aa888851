"""Gradient descent with momentum, equations (3.11)-(3.12) of the thesis."""

from __future__ import annotations

import math

import torch
from torch.optim.optimizer import Optimizer, ParamsT

from .stacked import per_network


class Momentum(Optimizer):
    r"""Gradient descent with the thesis's momentum rule (3.11)-(3.12).

    For every parameter p (the weights w_ij and the time constants τ_i alike)
    with gradient g(t) = ∂E/∂p:

    .. math::
        Δ(t) = -(1 - a)\, c\, g(t) + a\, Δ(t-1), \qquad Δ(0) = 0, \qquad p ← p + Δ(t)

    with learning constant ``c = lr`` and momentum constant ``a = momentum``.
    ``momentum = 0`` is plain gradient descent (2.22)-(2.23).

    Relation to :class:`torch.optim.SGD`: ``Momentum(params, lr=c, momentum=a)``
    takes exactly the same steps as ``SGD(params, lr=(1 - a) * c, momentum=a)``
    (dampening 0, no Nesterov), from the first step on.  SGD's buffer is
    b(t) = a b(t-1) + g(t) with b(1) = g(1), and Δ(t) = -(1 - a) c b(t).
    The look-alike ``SGD(lr=c, momentum=a, dampening=a)`` is *not* the same rule:
    SGD does not dampen its first buffer (b(1) = g(1)), so its first step is
    -c g(1) instead of -(1 - a) c g(1), and the difference -a^t c g(1) in Δ(t)
    decays but never vanishes.

    Args:
        params: iterable of parameters or dicts defining parameter groups.
        lr: the learning constant c ≥ 0.
        momentum: the momentum constant a, 0 ≤ a < 1.

    State per parameter: ``state[p]["delta"]``, the last step Δ(t).

    :meth:`stacked_update_` takes the steps of K optimizers of K networks of one
    shape at once (:mod:`leakyrnn.optim.stacked`).
    """

    def __init__(self, params: ParamsT, lr: float, momentum: float) -> None:
        if not (lr >= 0.0 and math.isfinite(lr)):
            raise ValueError(f"lr (the learning constant c) must be a finite number >= 0, got {lr}")
        if not 0.0 <= momentum < 1.0:
            raise ValueError(f"momentum (the constant a) must satisfy 0 <= a < 1, got {momentum}")
        super().__init__(params, {"lr": lr, "momentum": momentum})

    @torch.no_grad()
    def step(self, closure=None):
        """Take one step (3.11)-(3.12); return the closure's loss, if a closure is given."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            learning_constant, momentum = group["lr"], group["momentum"]
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("Momentum does not support sparse gradients")
                state = self.state[p]
                if not state:
                    state.update(self.initial_state(p, group))
                momentum_update_(p, p.grad, state["delta"], momentum, -(1.0 - momentum) * learning_constant)
        return loss

    @staticmethod
    def initial_state(parameter: torch.Tensor, group: dict) -> dict:
        return {"delta": torch.zeros_like(parameter, memory_format=torch.preserve_format)}  # Δ(0) = 0

    @staticmethod
    def stacked_update_(params, grads, states, groups, errors) -> None:
        """The steps of K optimizers at once: ``params[i]`` stacks the K networks' i-th parameter."""
        for parameter, grad, state in zip(params, grads, states):
            momentum = per_network([group["momentum"] for group in groups], parameter)
            factor = per_network([-(1.0 - group["momentum"]) * group["lr"] for group in groups], parameter)
            momentum_update_(parameter, grad, state["delta"], momentum, factor)


def momentum_update_(parameter, grad, delta, momentum, step_factor) -> None:
    """(3.11)-(3.12) in place: Δ ← a Δ + f g with f = -(1 - a) c, then p ← p + Δ.

    ``momentum`` (a) and ``step_factor`` (f) are numbers, or tensors that broadcast
    against ``parameter`` (a stack of networks, one value each); either way the
    product f g is fused into the sum, as ``add_(g, alpha=f)`` fuses it.
    """
    delta.mul_(momentum).addcmul_(grad, torch.as_tensor(step_factor, dtype=grad.dtype, device=grad.device))
    parameter.add_(delta)
