"""The backend (:mod:`leakyrnn.engine.backend`) of the compiled loops (:mod:`leakyrnn.kernels`).

On plain eager CPU tensors the loops are called straight (a call of a custom operator
costs ~0.1 ms of dispatch, a few percent of a figure-8 forward).  Wherever something
else would see the call — torch.compile, torch.export, torch.jit.trace, torch.func's
transforms, fake tensors or a dispatch mode — they run as the custom operators of
:mod:`leakyrnn.engine.operators` (``torch.ops.leakyrnn.*``), whose implementations
are the functions below.  Where the kernels cannot take a call after all (tensors of
mixed dtypes, numba failing to build), the torch loops compute the same numbers.
"""

from __future__ import annotations

import torch

from .. import kernels
from .backend import Trajectory
from .torch_loops import TORCH_LOOPS

_PLAIN = (torch.Tensor, torch.nn.Parameter)


def direct(*tensors) -> bool:
    """Whether the compiled loops may be called straight on ``tensors``: plain eager tensors that no
    tracer, transform, dispatch mode or tensor subclass would have to see."""
    if torch.jit.is_tracing() or torch.compiler.is_compiling() or torch._C._len_torch_dispatch_stack():
        return False
    return all(type(t) in _PLAIN and not torch._C._functorch.is_functorch_wrapped_tensor(t)
               and not torch._is_functional_tensor(t) for t in tensors if t is not None)


def states(weight, a, inputs, y0, activation):
    result = kernels.euler_states(weight, a, inputs, y0, activation)
    return TORCH_LOOPS.states(weight, a, inputs, y0, activation) if result is None else result


def forward(weight, a, inputs, y0, activation):
    result = kernels.bptt_forward(weight, a, inputs, y0, activation)
    return TORCH_LOOPS.forward(weight, a, inputs, y0, activation) if result is None else Trajectory(*result)


def backward(weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation, threshold,
             normalise_initial=True):
    result = kernels.bptt_backward(weight, a, inputs, *trajectory, grad_outputs, grad_final, output_start,
                                   activation, threshold, normalise_initial)
    if result is None:
        return TORCH_LOOPS.backward(weight, a, inputs, trajectory, grad_outputs, grad_final, output_start,
                                    activation, threshold, normalise_initial)
    return result


class KernelLoops:
    """The compiled loops, straight or as ``torch.ops.leakyrnn.*`` (see the module's docstring)."""

    def states(self, weight, a, inputs, y0, activation):
        if direct(weight, a, inputs, y0):
            return states(weight, a, inputs, y0, activation)
        return torch.ops.leakyrnn.states(weight, a, inputs, y0, activation.name, float(activation.scale))

    def forward(self, weight, a, inputs, y0, activation):
        if direct(weight, a, inputs, y0):
            return forward(weight, a, inputs, y0, activation)
        kept_sigmoid = kernels.keeps_sigmoid(activation.name, (inputs.shape[0], *y0.shape), weight.dtype)
        states, saved = torch.ops.leakyrnn.forward(weight, a, inputs, y0, activation.name,
                                                   float(activation.scale), kept_sigmoid)
        return Trajectory(states, None, saved) if kept_sigmoid else Trajectory(states, saved, None)

    def backward(self, weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation,
                 threshold, normalise_initial=True):
        if direct(weight, a, inputs, *trajectory, grad_outputs, grad_final):
            return backward(weight, a, inputs, trajectory, grad_outputs, grad_final, output_start, activation,
                            threshold, normalise_initial)
        kept_sigmoid = trajectory.pre_activations is None
        saved = trajectory.sigmoid if kept_sigmoid else trajectory.pre_activations
        return torch.ops.leakyrnn.backward(weight, a, inputs, trajectory.states, saved, kept_sigmoid,
                                           grad_outputs, grad_final, output_start, activation.name,
                                           float(activation.scale), threshold, normalise_initial)


KERNEL_LOOPS = KernelLoops()
