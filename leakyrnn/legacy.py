"""Checkpoints of the earlier parameter layout, read into today's (docs/model.md#fixed-input-neurons)
by :func:`~leakyrnn.checkpoint.load_checkpoint` (:func:`upgrade_checkpoint_`), not by the network.

A LeakyRNN used to hold W as the whole (N, N) matrix, whose input rows were zero and masked,
and τ as all N time constants, the input neurons' never trained.  Now the input neurons'
entries are no parameters: W is (N - n_input, N), τ is (N - n_input,) and the input neurons'
τ is the buffer ``input_tau``.  A state dict of the earlier layout has no ``input_tau``; its
W's input rows (zero) are dropped and its τ split.  The network then runs with the same
(N, N) W and (N,) τ as before, so its outputs are the same bit for bit.
"""

from __future__ import annotations

import torch


def is_legacy(state: dict, prefix: str = "") -> bool:
    """Whether ``state`` holds a network's W and τ in the earlier layout (no ``input_tau``)."""
    return prefix + "W" in state and prefix + "tau" in state and prefix + "input_tau" not in state


def upgrade_state_dict_(state: dict, n_input: int, prefix: str = "") -> None:
    """A LeakyRNN state dict (its keys under ``prefix``) of the earlier layout, in place, in today's;
    one of today's layout, or not a network's, is left as it is."""
    if not is_legacy(state, prefix):
        return
    weight, tau = state[prefix + "W"], state[prefix + "tau"]
    if weight.dim() == 2 and weight.shape[0] == weight.shape[1] == tau.shape[-1]:
        state[prefix + "W"], state[prefix + "tau"] = weight[n_input:], tau[n_input:]
        state[prefix + "input_tau"] = tau[:n_input]


def upgrade_checkpoint_(payload: dict, n_input: int) -> None:
    """A checkpoint's networks (``model``, ``best_model``) and optimizer state of the earlier layout, in
    place, in today's; a checkpoint of today's layout is left as it is."""
    if not is_legacy(payload["model"]):
        return
    n_neurons = payload["model"]["W"].shape[-1]
    for key in ("model", "best_model"):
        if key in payload:
            upgrade_state_dict_(payload[key], n_input)
    if "optimizer" in payload:
        upgrade_optimizer_state_(payload["optimizer"], n_input, n_neurons)


def upgrade_optimizer_state_(state: dict, n_input: int, n_neurons: int) -> None:
    """An optimizer's ``state_dict`` for (W, τ) of the earlier layout, in place, in today's: every
    per-parameter tensor shaped as the old W (N, N) or τ (N,) loses the input neurons' leading entries."""
    for parameter_state in state.get("state", {}).values():
        for name, value in parameter_state.items():
            if torch.is_tensor(value) and value.dim() in (1, 2) and value.shape == (n_neurons,) * value.dim():
                parameter_state[name] = value[n_input:]
