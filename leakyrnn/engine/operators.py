"""The compiled loops as PyTorch custom operators: ``torch.ops.leakyrnn.states``, ``.forward``, ``.backward``.

What :class:`~leakyrnn.engine.kernel_loops.KernelLoops` calls wherever torch must see
the call: torch.compile (one opaque node in the graph, no graph break), torch.export,
torch.jit.trace (recorded, so a traced module computes its outputs anew), fake and
meta tensors (the fake implementations give shapes and strides), and torch.func's
vmap (a vmapped dimension is folded into the network axis K: the V·K networks run as
one batched call, each exactly as it would alone).  The operators take the activation
as its name and scale; they have no autograd formula of their own, as
:class:`~leakyrnn.functional.LeakyIntegratorBPTT` calls them only inside its forward
and backward.

Trajectories come back in the kernels' layout: (T(+1), K, B, N) views of (K, T(+1), B, N)
buffers; the fake implementations promise those strides, and the implementations keep
them when the torch loops stand in.
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..activations import get_activation
from . import kernel_loops
from .backend import Trajectory


def _activation(name: str, scale: float):
    return get_activation(name, None if name in ("sigmoid", "relu") else scale)


def _trajectory_layout(tensor: Tensor) -> Tensor:
    """``tensor`` (T, K, ...) with the strides of a view of a (K, T, ...) buffer, as the kernels give it."""
    return tensor.transpose(0, 1).contiguous().transpose(0, 1)


def _empty_trajectory(like: Tensor, steps: int, count: int, batch: int, n: int) -> Tensor:
    return like.new_empty(count, steps, batch, n).transpose(0, 1)


@torch.library.custom_op("leakyrnn::states", mutates_args=())
def states(weight: Tensor, a: Tensor, inputs: Tensor, y0: Tensor, activation: str, scale: float) -> Tensor:
    """y(0..T) (T+1, K, B, N) of the Euler loop (2.12)-(2.14), for a forward no backward follows."""
    return _trajectory_layout(kernel_loops.states(weight, a, inputs, y0, _activation(activation, scale)))


@states.register_fake
def _(weight, a, inputs, y0, activation, scale):
    return _empty_trajectory(y0, inputs.shape[0] + 1, *y0.shape)


@torch.library.custom_op("leakyrnn::forward", mutates_args=())
def forward(weight: Tensor, a: Tensor, inputs: Tensor, y0: Tensor, activation: str, scale: float,
            keep_sigmoid: bool) -> tuple[Tensor, Tensor]:
    """y(0..T) and what the backward reuses: s(x(0..T-1)) with ``keep_sigmoid``, else x(0..T-1)."""
    trajectory = kernel_loops.forward(weight, a, inputs, y0, _activation(activation, scale))
    if keep_sigmoid:
        saved = trajectory.sigmoid
        if saved is None:  # the torch loops stood in
            saved = torch.sigmoid(trajectory.pre_activations)
    else:
        saved = trajectory.pre_activations
        if saved is None:
            saved = trajectory.states[:-1] @ weight.transpose(-1, -2)
    return _trajectory_layout(trajectory.states), _trajectory_layout(saved)


@forward.register_fake
def _(weight, a, inputs, y0, activation, scale, keep_sigmoid):
    steps = inputs.shape[0]
    return _empty_trajectory(y0, steps + 1, *y0.shape), _empty_trajectory(y0, steps, *y0.shape)


@torch.library.custom_op("leakyrnn::backward", mutates_args=())
def backward(weight: Tensor, a: Tensor, inputs: Tensor, states: Tensor, saved: Tensor, saved_is_sigmoid: bool,
             grad_outputs: Tensor | None, grad_final: Tensor | None, output_start: int, activation: str,
             scale: float, threshold: float | None, normalise_initial: bool
             ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(∂L/∂W, ∂L/∂a, ∂L/∂I, ∂L/∂y(0)) by (2.19)-(2.21), from :func:`forward`'s trajectory."""
    trajectory = Trajectory(states, None, saved) if saved_is_sigmoid else Trajectory(states, saved, None)
    grads = kernel_loops.backward(weight, a, inputs, trajectory, grad_outputs, grad_final, output_start,
                                  _activation(activation, scale), threshold, normalise_initial)
    return tuple(grad.contiguous() for grad in grads)


@backward.register_fake
def _(weight, a, inputs, states, saved, saved_is_sigmoid, grad_outputs, grad_final, output_start, activation,
      scale, threshold, normalise_initial):
    return (torch.empty_like(weight, memory_format=torch.contiguous_format),
            torch.empty_like(a, memory_format=torch.contiguous_format),
            torch.empty_like(inputs, memory_format=torch.contiguous_format),
            states.new_empty(states.shape[1:]))


# vmap: the vmapped dimension (size V) becomes part of the network axis (K → V·K).
# The network axis of every tensor argument and result (None: not a tensor).
_AXES = {
    "states": ((0, 0, 1, 0, None, None), 1),
    "forward": ((0, 0, 1, 0, None, None, None), (1, 1)),
    "backward": ((0, 0, 1, 1, 1, None, 1, 0, None, None, None, None, None), (0, 0, 1, 0)),
}


def _fold(tensor, in_dim, axis, size):
    """``tensor`` with its vmapped dimension ``in_dim`` (None: unbatched, copied V times) merged into
    its network axis ``axis``, V first."""
    if tensor is None:
        return None
    tensor = tensor.unsqueeze(0).expand(size, *tensor.shape) if in_dim is None else tensor.movedim(in_dim, 0)
    tensor = tensor.movedim(0, axis)  # (..., V, K, ...)
    return tensor.reshape(*tensor.shape[:axis], -1, *tensor.shape[axis + 2:])


def _unfold(tensor, axis, size):
    return tensor.reshape(*tensor.shape[:axis], size, -1, *tensor.shape[axis + 1:])


def _vmap_rule(name, operator):
    arguments, results = _AXES[name]

    def rule(info, in_dims, *args):
        folded = [arg if axis is None else _fold(arg, in_dim, axis, info.batch_size)
                  for arg, in_dim, axis in zip(args, in_dims, arguments)]
        output = operator(*folded)
        if isinstance(results, int):
            return _unfold(output, results, info.batch_size), results
        return tuple(_unfold(t, axis, info.batch_size) for t, axis in zip(output, results)), results

    return rule


for _name, _operator in (("states", states), ("forward", forward), ("backward", backward)):
    torch.library.register_vmap(f"leakyrnn::{_name}", _vmap_rule(_name, _operator))
