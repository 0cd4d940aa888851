"""One optimizer step for K networks of one shape at once (a population's runs).

A population (:class:`leakyrnn.population.Population`) keeps its networks' W in one
(K, N, N) tensor and τ in one (K, N) tensor, each network's parameters being views of
one row.  Stepping K optimizers one after another costs about 25-35 µs of framework
overhead each, more than the update itself at N = 35; a stacked rule takes all K steps
in one pass of batched ops, with each network's hyperparameters as a (K, 1, …) tensor,
and gives bitwise the optimizers' own steps (tests/test_stacked_optim.py).

An optimizer class offers a stacked rule through two static methods:

- ``initial_state(parameter, group) -> dict``: its state of a parameter before the first step;
- ``stacked_update_(params, grads, states, groups, errors)``: ``params[i]``, ``grads[i]``
  and every tensor of ``states[i]`` stack the K networks' i-th parameter along dim 0;
  ``groups[k]`` is network k's parameter group and ``errors[k]`` its error.

:class:`~leakyrnn.optim.Momentum` and :class:`~leakyrnn.optim.DeltaBarDelta` have them;
:class:`PlainSGD` is :class:`torch.optim.SGD` without momentum, weight decay or Nesterov.
"""

from __future__ import annotations

import torch


def per_network(values: list[float], like: torch.Tensor) -> torch.Tensor:
    """One value per network as a (K, 1, …, 1) tensor that broadcasts against the stack ``like``."""
    return torch.tensor(values, dtype=like.dtype, device=like.device).view(-1, *[1] * (like.dim() - 1))


class PlainSGD:
    """:class:`torch.optim.SGD`'s step p ← p - c g (2.22)-(2.23), stacked.

    SGD computes ``p.add_(g, alpha=-c)``, one fused multiply-add per element;
    ``addcmul_`` with the tensor -c fuses the same product into the same sum.
    """

    @staticmethod
    def initial_state(parameter: torch.Tensor, group: dict) -> dict:
        return {}

    @staticmethod
    def stacked_update_(params, grads, states, groups, errors) -> None:
        for parameter, grad in zip(params, grads):
            parameter.addcmul_(grad, per_network([-group["lr"] for group in groups], parameter))


def stacked_rule(optimizer: torch.optim.Optimizer, params: list[torch.Tensor]):
    """The class whose stacked rule takes ``optimizer``'s steps, or None where they must be its own.

    ``optimizer`` must hold exactly ``params``, in that order, in one parameter group
    with plain-number hyperparameters.
    """
    if len(optimizer.param_groups) != 1:
        return None
    group = optimizer.param_groups[0]
    if len(group["params"]) != len(params) or any(p is not q for p, q in zip(group["params"], params)):
        return None
    if any(isinstance(value, torch.Tensor) for key, value in group.items() if key != "params"):
        return None
    if type(optimizer) is torch.optim.SGD:
        plain = (group["momentum"] == 0 and group["weight_decay"] == 0 and not group["nesterov"]
                 and not group["maximize"])
        return PlainSGD if plain else None
    rule = type(optimizer)
    return rule if hasattr(rule, "stacked_update_") and hasattr(rule, "initial_state") else None
