"""One Euler step (2.14) of a :class:`~leakyrnn.LeakyRNN` as a module with ``nn.RNNCell``'s face.

A loop whose next input depends on the last output (feedback control, reinforcement
learning, generation from the network's own output) cannot hand LeakyRNN the whole input
sequence up front; it steps a :class:`LeakyRNNCell`::

    cell = LeakyRNNCell.from_network(network)   # shares the network's W, τ and input τ
    y = network.initial_state(1)
    for k in range(T):
        y = cell(next_input(y), y)       # y(k+1) from I(k) and y(k)

The cell's gradient is plain autograd through each step; a loop of it over T steps gives
LeakyRNN.forward's outputs, final state and gradients to round-off.  (4.9) and segments
belong to LeakyRNN's sequence backward; the cell has neither.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .network import LeakyRNN, effective_tau


def euler_step(weight: torch.Tensor, tau: torch.Tensor, input_tau: torch.Tensor, external: torch.Tensor,
               y: torch.Tensor, dt: float, activation) -> torch.Tensor:
    """(2.12)-(2.14): y(k+1) = (1 - a) y(k) + a (σ(W y(k)) + I(k)), a = dt/τ, for a LeakyRNN's ``weight``
    (N - n_input, N), ``tau`` and ``input_tau``; ``external`` I(k) (B, n_input) drives the first n_input
    neurons, whose x is 0 (no incoming weights); ``y`` (B, N)."""
    n_input, n = input_tau.shape[-1], y.shape[-1]
    x = F.pad(y @ weight.t(), (n_input, 0))
    drive = activation.function(x) + F.pad(external, (0, n - n_input))
    return torch.lerp(y, drive, dt / effective_tau(tau, input_tau))


class LeakyRNNCell(nn.Module):
    """One step of a LeakyRNN: ``cell(input, y) -> y_next``, as ``nn.RNNCell(input, hx)``.

    ``LeakyRNNCell(n_input, n_hidden, n_output, dt=..., **options)`` takes LeakyRNN's arguments
    and builds one; ``LeakyRNNCell.from_network(network)`` steps an existing
    one.  Either way the cell's only submodule is that :attr:`network`: its parameters
    (``network.W``, ``network.tau``), fixed input τ, activation, τ floor, dtype and device are
    the cell's, and ``cell.network`` runs whole sequences with them.

    Args of :meth:`forward`: ``input`` (B, n_input) or unbatched (n_input,), the external input
    during the step; ``y`` (B, N) or (N,), the state y(k) of every neuron (None: zeros).
    Returns y(k+1), batched as ``input``.  The output neurons are ``y[..., network.output_slice]``.
    """

    def __init__(self, n_input: int, n_hidden: int, n_output: int, **options):
        super().__init__()
        self.network = LeakyRNN(n_input, n_hidden, n_output, **options)

    @classmethod
    def from_network(cls, network: LeakyRNN) -> "LeakyRNNCell":
        """A cell that steps ``network`` (its parameters, not copies)."""
        if not isinstance(network, LeakyRNN):
            raise TypeError(f"from_network needs a LeakyRNN, got {type(network).__name__}")
        cell = cls.__new__(cls)
        nn.Module.__init__(cell)
        cell.network = network
        return cell

    def _checked(self, name: str, tensor: torch.Tensor, size: int) -> torch.Tensor:
        network = self.network
        if not isinstance(tensor, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(tensor).__name__}")
        tensor = network._autocast(tensor)
        if tensor.dtype != network.W.dtype or tensor.device != network.W.device:
            raise ValueError(f"{name} must be a {network.W.dtype} tensor on {network.W.device}, "
                             f"got {tensor.dtype} on {tensor.device}")
        if tensor.dim() not in (1, 2) or tensor.shape[-1] != size:
            raise ValueError(f"{name} must have shape (B, {size}) or unbatched ({size},), got {tuple(tensor.shape)}")
        return tensor

    def forward(self, input: torch.Tensor, y: torch.Tensor | None = None) -> torch.Tensor:  # noqa: A002 (as nn.RNNCell)
        network = self.network
        input = self._checked("input", input, network.n_input)  # noqa: A001
        if y is None:
            y = network.W.new_zeros(*input.shape[:-1], network.n_neurons)
        y = self._checked("y", y, network.n_neurons)
        if y.shape[:-1] != input.shape[:-1]:
            raise ValueError(f"input {tuple(input.shape)} and y {tuple(y.shape)} must both be batched "
                             f"with one batch size, or both unbatched")
        unbatched = input.dim() == 1
        y_next = euler_step(network.W, network.tau, network.input_tau, input.reshape(-1, network.n_input),
                            y.reshape(-1, network.n_neurons), network.dt, network.activation)
        return y_next.squeeze(0) if unbatched else y_next
