"""Time-constant limitation (3.9): τ ← max(τ, τ_min) after every parameter update.

A neuron whose τ falls below dt/2 makes the Euler step (2.14) unstable, so the
thesis projects τ back to a floor after each update.  Forgetting the projection
is the classic silent failure, so every :class:`~leakyrnn.LeakyRNN` enrols here
and a global ``torch.optim`` step post-hook projects the τ of every enrolled
network that the stepping optimizer holds.  It works for any ``torch.optim``
optimizer, ours or PyTorch's, with nothing for the user to call.
"""

from __future__ import annotations

import weakref

import torch
from torch.optim.optimizer import register_optimizer_step_post_hook

_network_of_tau: weakref.WeakValueDictionary = weakref.WeakValueDictionary()  # id(τ) → network
_hook_handle = None


def _project_after_step(optimizer: torch.optim.Optimizer, args, kwargs) -> None:
    for group in optimizer.param_groups:
        for parameter in group["params"]:
            network = _network_of_tau.get(id(parameter))
            if network is not None and network.tau is parameter:
                network.project_tau_()


def enrol(network) -> None:
    """Project ``network.tau`` after every step of any optimizer that holds it."""
    global _hook_handle
    if _hook_handle is None:
        _hook_handle = register_optimizer_step_post_hook(_project_after_step)
    _network_of_tau[id(network.tau)] = network
