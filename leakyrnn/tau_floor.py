"""Time-constant limitation (3.9): τ ← max(τ, τ_min) after every parameter update.

A neuron whose τ falls below dt/2 makes the Euler step (2.14) unstable, so the
thesis projects τ back to a floor after each update.  Forgetting the projection
is the classic silent failure, so the floor travels with τ itself:
:class:`TimeConstants` is an ``nn.Parameter`` that carries its ``floor``, and one
``torch.optim`` step post-hook, registered when this module is imported, projects
every :class:`TimeConstants` that the stepping optimizer holds.  It works for any
``torch.optim`` optimizer, ours or PyTorch's, created before or after a copy of
the network, with nothing for the user to call and no registry of networks.

The floor survives every copy of the parameter: ``copy.deepcopy``, pickle (and so
``torch.save`` of a whole module, multiprocessing and DataLoader workers); the
module that owns τ (:class:`~leakyrnn.LeakyRNN`) keeps it through the paths that
replace its parameter object (``to_empty``, ``load_state_dict(assign=True)``).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.optim.optimizer import register_optimizer_step_post_hook


def project_(tau: torch.Tensor, floor: float | torch.Tensor) -> None:
    """(3.9) in place: τ ← max(τ, τ_min); ``floor`` a number or a tensor broadcasting against τ."""
    tau.clamp_(min=floor)


class TimeConstants(nn.Parameter):
    """τ as a parameter that carries its floor τ_min (3.9).

    ``floor`` is a number, or a tensor that broadcasts against τ (a population's
    (K, 1) floors, one per network).  Any optimizer step that holds this parameter
    ends with :meth:`project_`.
    """

    def __new__(cls, data: torch.Tensor, floor: float | torch.Tensor, requires_grad: bool = True):
        tau = torch.Tensor._make_subclass(cls, data.detach(), requires_grad)
        tau.floor = floor
        return tau

    @torch.no_grad()
    def project_(self) -> None:
        project_(self, self.floor)

    def __deepcopy__(self, memo):
        if id(self) not in memo:
            floor = self.floor.clone() if isinstance(self.floor, torch.Tensor) else self.floor
            memo[id(self)] = TimeConstants(self.data.clone(memory_format=torch.preserve_format), floor,
                                           self.requires_grad)
        return memo[id(self)]

    def __reduce_ex__(self, protocol):
        return _rebuild_time_constants, (self.data, self.floor, self.requires_grad)

    def __repr__(self) -> str:
        return f"TimeConstants (floor {self.floor}) containing:\n{self.data!r}"


def _rebuild_time_constants(data: torch.Tensor, floor, requires_grad: bool) -> TimeConstants:
    return TimeConstants(data, floor, requires_grad)


def _project_after_step(optimizer: torch.optim.Optimizer, args, kwargs) -> None:
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            if isinstance(parameter, TimeConstants):
                parameter.project_()


register_optimizer_step_post_hook(_project_after_step)
