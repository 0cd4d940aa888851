"""The engine behind :class:`~leakyrnn.functional.LeakyIntegratorBPTT`: one backend interface, two backends.

- :mod:`.backend` — the interface (states / forward → :class:`Trajectory` / backward),
  a = dt/τ and ∂L/∂τ from ∂L/∂a;
- :mod:`.torch_loops` — the loops as torch ops (any device or activation; differentiable);
- :mod:`.kernel_loops` — the compiled loops of :mod:`leakyrnn.kernels`;
- :mod:`.operators` — the compiled loops as custom operators ``torch.ops.leakyrnn.*``.

:func:`backend_for` picks the backend once per call.
"""

from __future__ import annotations

import torch

from .. import kernels
from . import operators  # noqa: F401  (registers torch.ops.leakyrnn.*)
from .backend import Backend, Trajectory, rates, tau_gradient
from .kernel_loops import KERNEL_LOOPS
from .torch_loops import TORCH_LOOPS

__all__ = ["Backend", "Trajectory", "rates", "tau_gradient", "backend_for", "KERNEL_LOOPS", "TORCH_LOOPS"]


def backend_for(weight: torch.Tensor, activation) -> Backend:
    """The compiled loops where they can run networks of this weight and activation
    (:func:`leakyrnn.kernels.supports`), else the torch loops."""
    takes = _kernels_take(weight.device.type, weight.dtype, tuple(weight.shape), activation.name,
                          activation.scale)
    return KERNEL_LOOPS if takes else TORCH_LOOPS


def _kernels_take(device, dtype, shape, name, scale) -> bool:
    """:func:`leakyrnn.kernels.takes`, which torch.compile takes as a constant of the graph rather
    than trace the kernels' switches and lazy compiler."""
    return kernels.takes(device, dtype, shape, name, scale)


# What torch.compiler.assume_constant_result(_kernels_take) does, without the import of
# torch._dynamo it makes (~3 s, a third of a command's start-up): mark the function.
# tests/test_torch_integration.py's fullgraph tests fail if the mark stops working.
_kernels_take._dynamo_marked_constant = True
