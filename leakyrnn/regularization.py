"""L1 and L2 weight regularisation, equations (3.15)-(3.18) of the thesis.

The thesis adds the penalties to the error,

    E_L1 = E + (Λ1/n) Σ_w |w|          (3.15)
    E_L2 = E + (Λ2/(2n)) Σ_w w²        (3.17)

with n the number of time steps of a pattern, which turns the gradient-descent
update (2.22) into

    new w = w - c ∂E/∂w - (c Λ1/n) sgn(w)    (3.16)
    new w = w - c ∂E/∂w - (c Λ2/n) w         (3.18)

Only the connection weights W are penalised, never the time constants τ.

:func:`add_weight_penalty_grad_` adds the penalty's gradient to ``weight.grad``
after the backward pass and before ``optimizer.step()``, so that
``torch.optim.SGD(lr=c)`` takes exactly the steps (3.16)/(3.18).  Any other
optimizer (Momentum, DeltaBarDelta, Adam, ...) then minimises the penalised
errors (3.15)/(3.17), treating the penalty like the rest of the gradient.
:func:`weight_penalty` is the penalty's value, for logging; the thesis reports
its curves in the unpenalised error (2.16).
"""

from __future__ import annotations

import numbers

import torch


def _check(l1: float, l2: float, n_steps: int) -> None:
    if not l1 >= 0.0:
        raise ValueError(f"l1 (Λ of (3.15)-(3.16)) must be >= 0, got {l1}")
    if not l2 >= 0.0:
        raise ValueError(f"l2 (Λ of (3.17)-(3.18)) must be >= 0, got {l2}")
    if not (isinstance(n_steps, numbers.Integral) and n_steps >= 1):
        raise ValueError(f"n_steps (n, the number of time steps of a pattern) must be a positive int, got {n_steps!r}")


def weight_penalty(weight: torch.Tensor, l1: float, l2: float, n_steps: int) -> torch.Tensor:
    """The penalty (Λ1/n) Σ|w| + (Λ2/(2n)) Σ w² of (3.15) and (3.17), as a scalar tensor."""
    _check(l1, l2, n_steps)
    return (l1 / n_steps) * weight.abs().sum() + (l2 / (2 * n_steps)) * weight.square().sum()


@torch.no_grad()
def add_weight_penalty_grad_(weight: torch.Tensor, l1: float, l2: float, n_steps: int) -> None:
    """Add the gradient of :func:`weight_penalty`, (Λ1/n) sgn(w) + (Λ2/n) w, to ``weight.grad``.

    Call it between ``loss.backward()`` and ``optimizer.step()``; a plain
    gradient-descent step with rate c then subtracts c Λ1/n sgn(w) (3.16) and
    c Λ2/n w (3.18).  sgn(0) = 0, so zero weights (the input neurons' rows of W)
    stay zero.  A weight without a gradient gets one holding the penalty alone.
    """
    _check(l1, l2, n_steps)
    if weight.grad is None:
        weight.grad = torch.zeros_like(weight)
    weight.grad.add_(torch.sign(weight), alpha=l1 / n_steps)  # (3.16)
    weight.grad.add_(weight, alpha=l2 / n_steps)  # (3.18)
