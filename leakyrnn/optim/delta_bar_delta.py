"""The modified delta-bar-delta rule, equations (3.4)-(3.10) of the thesis."""

from __future__ import annotations

import math

import torch
from torch.optim.optimizer import Optimizer, ParamsT

from .stacked import per_network


class DeltaBarDelta(Optimizer):
    r"""Per-parameter learning rates adapted by the modified delta-bar-delta rule (3.4)-(3.10).

    Every element of every parameter has its own learning rate c, starting at
    ``lr``.  Each step, with g(t) = ∂E/∂p and E the error returned by the closure:

    .. math::
        K &= Λ \min(E, E_{cap})                                              &(3.10)\\
        c(t) &= c(t-1) + K            \quad\text{if } \bar g(t-1)\, g(t) > 0  &(3.6)-(3.9)\\
        c(t) &= c(t-1) - φ\, c(t-1)   \quad\text{if } \bar g(t-1)\, g(t) < 0 \\
        c(t) &= c(t-1)                \quad\text{otherwise}                  \\
        p(t) &= p(t-1) - c(t)\, g(t)                                         &(3.4)-(3.5)\\
        \bar g(t) &= (1 - θ)\, g(t) + θ\, \bar g(t-1), \qquad \bar g(0) = 0

    With ``theta = 0`` (the default) ḡ(t-1) = g(t-1) and this is the thesis's rule;
    ``theta > 0`` is Jacobs' (1988) delta-bar-delta, comparing g(t) with an
    exponential average of the past gradients.  Since ḡ(0) = 0, the first step
    leaves the rates at ``lr``.  The thesis writes the decrease as -φ c(t), which
    is circular; it is read, as in Jacobs' rule, as -φ c(t-1).

    The rates follow their group's ``lr``: when it changes from l to l′ between two
    steps (an ``lr_scheduler``, or by hand), every rate c of the group is multiplied
    by l′/l before the next step, so c stays the adapted multiple of the current lr
    (a rate of a group whose lr was 0 starts again at l′, as every rate starts at
    lr).  K stays an absolute increase.  While lr never changes this is a no-op and
    the steps are the rule above, bit for bit.  The group's ``lr_of_rates`` records
    the lr the rates were last scaled to (it travels in ``state_dict``).

    For the thesis's runs E is the error (2.16) averaged over the patterns.
    ``error_cap`` is the thesis's min(E, 5) guard against error spikes (§3.3);
    ``error_cap=None`` uses K = Λ E.  E is global (one number per step), so every
    parameter group computes its own K from its own ``lam`` and ``error_cap``.

    Args:
        params: iterable of parameters or dicts defining parameter groups.
        lr: the initial learning rate of every element, ≥ 0; the rates scale with it later.
        lam: Λ ≥ 0, the factor turning the error into the additive increase K.
        phi: φ, the multiplicative decrease, 0 ≤ φ ≤ 1.
        error_cap: E_cap > 0, or None for no cap.
        theta: θ, the bar-average constant, 0 ≤ θ < 1.

    :meth:`step` needs a closure returning E (a float or a one-element tensor,
    ≥ 0): it recomputes the gradients and the error of the current parameters::

        def closure():
            optimizer.zero_grad()
            outputs, _ = model(inputs)
            error = mean_pattern_error(outputs, targets)
            error.backward()
            return error

        optimizer.step(closure)

    State per parameter: ``state[p]["lr"]``, the current rates c (same shape as
    p, for logging); ``state[p]["bar_grad"]``, ḡ of the last step.

    :meth:`stacked_update_` takes the steps of K optimizers of K networks of one
    shape at once (:mod:`leakyrnn.optim.stacked`).
    """

    def __init__(
        self,
        params: ParamsT,
        lr: float,
        lam: float,
        phi: float = 0.5,
        error_cap: float | None = 5.0,
        theta: float = 0.0,
    ) -> None:
        if not (lr >= 0.0 and math.isfinite(lr)):
            raise ValueError(f"lr (the initial learning rate) must be a finite number >= 0, got {lr}")
        if not (lam >= 0.0 and math.isfinite(lam)):
            raise ValueError(f"lam (Λ, the error-to-increase factor) must be a finite number >= 0, got {lam}")
        if not 0.0 <= phi <= 1.0:
            raise ValueError(f"phi (φ, the multiplicative decrease) must satisfy 0 <= φ <= 1, got {phi}")
        if error_cap is not None and not error_cap > 0.0:
            raise ValueError(f"error_cap must be > 0 or None (no cap), got {error_cap}")
        if not 0.0 <= theta < 1.0:
            raise ValueError(f"theta (θ, the bar-average constant) must satisfy 0 <= θ < 1, got {theta}")
        defaults = {"lr": lr, "lam": lam, "phi": phi, "error_cap": error_cap, "theta": theta}
        super().__init__(params, defaults)

    @torch.no_grad()
    def step(self, closure=None):
        """Adapt the rates and take one step (3.4)-(3.10); return the closure's error E."""
        if closure is None:
            raise RuntimeError(
                "DeltaBarDelta.step needs a closure that recomputes the gradients and returns "
                "the error E: the additive increase K = Λ min(E, E_cap) (3.10) depends on it"
            )
        with torch.enable_grad():
            loss = closure()
        if loss is None:
            raise RuntimeError("DeltaBarDelta.step: the closure returned None; it must return the error E")
        error = float(loss)
        for group in self.param_groups:
            increase = group["lam"] * _checked_error(error, group["error_cap"])  # K (3.10)
            phi, theta = group["phi"], group["theta"]
            follow_group_lr_([self.state[p]["lr"] for p in group["params"] if "lr" in self.state.get(p, {})], group)
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise RuntimeError("DeltaBarDelta does not support sparse gradients")
                state = self.state[p]
                if not state:
                    state.update(self.initial_state(p, group))
                delta_bar_delta_update_(p, p.grad, state["lr"], state["bar_grad"], increase, phi, 1.0 - theta)
        return loss

    @staticmethod
    def initial_state(parameter: torch.Tensor, group: dict) -> dict:
        group.setdefault("lr_of_rates", group["lr"])
        return {"lr": torch.full_like(parameter, group["lr"], memory_format=torch.preserve_format),
                "bar_grad": torch.zeros_like(parameter, memory_format=torch.preserve_format)}  # ḡ(0) = 0

    @staticmethod
    def stacked_update_(params, grads, states, groups, errors) -> None:
        """The steps of K optimizers at once: ``params[i]`` stacks the K networks' i-th parameter,
        ``errors[k]`` is network k's error E."""
        increases = [group["lam"] * _checked_error(error, group["error_cap"]) for group, error in zip(groups, errors)]
        for k, group in enumerate(groups):
            follow_group_lr_([state["lr"][k] for state in states], group)
        for parameter, grad, state in zip(params, grads, states):
            delta_bar_delta_update_(parameter, grad, state["lr"], state["bar_grad"],
                                    per_network(increases, parameter),
                                    per_network([group["phi"] for group in groups], parameter),
                                    per_network([1.0 - group["theta"] for group in groups], parameter))


def _checked_error(error: float, error_cap: float | None) -> float:
    """min(E, E_cap) (3.10), after checking that E is a number >= 0."""
    if not error >= 0.0:
        raise ValueError(f"DeltaBarDelta.step: the error E returned by the closure must be >= 0, got {error}")
    return error if error_cap is None else min(error, error_cap)


def follow_group_lr_(rates: list[torch.Tensor], group: dict) -> None:
    """Scale a group's ``rates`` (in place) by l′/l if its lr changed from l (``lr_of_rates``) to l′."""
    lr, previous = group["lr"], group.get("lr_of_rates", group["lr"])
    if lr != previous:
        for rate in rates:
            if previous > 0:
                rate.mul_(lr / previous)
            else:
                rate.fill_(lr)
    group["lr_of_rates"] = lr


def delta_bar_delta_update_(parameter, grad, rates, bar_grad, increase, phi, grad_weight) -> None:
    """(3.4)-(3.9) in place, with K = ``increase``, φ = ``phi`` and 1 - θ = ``grad_weight``: numbers, or
    tensors that broadcast against ``parameter`` (a stack of networks, one value each)."""
    agreement = bar_grad * grad  # ḡ(t-1) g(t), the sign test of (3.8)-(3.9)
    rates.copy_(torch.where(agreement > 0, rates + increase,  # c += K
                            torch.where(agreement < 0, rates - phi * rates, rates)))  # c -= φ c
    parameter.addcmul_(rates, grad, value=-1.0)  # (3.4)-(3.5)
    bar_grad.lerp_(grad, grad_weight)  # ḡ(t) = (1 - θ) g(t) + θ ḡ(t-1)
