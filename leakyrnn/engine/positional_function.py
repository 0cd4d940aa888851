"""An autograd Function whose arguments are always passed positionally, called without Function.apply's binding.

``torch.autograd.Function.apply`` of a Function with ``setup_context`` first binds the
call's arguments to ``forward``'s signature (``inspect.Signature.bind``, for keyword
arguments and defaults), ~50 µs a call: a tenth of a small network's forward and
backward at one step.  The Functions of the engine are called with every argument
positional, so the binding changes nothing; :class:`PositionalFunction` skips it and
goes on as ``Function.apply`` does (dead torch.func wrappers unwrapped, then the C++
apply, which runs ``forward`` and ``setup_context``).  Under torch.func transforms it
is ``Function.apply`` as it is.
"""

from __future__ import annotations

import torch
from torch._functorch.utils import unwrap_dead_wrappers


class PositionalFunction(torch.autograd.Function):
    """Base of a Function called as ``apply(*args)``, every argument positional, nothing defaulted."""

    @classmethod
    def apply(cls, *args):
        if torch._C._are_functorch_transforms_active():
            return super().apply(*args)
        return super(torch.autograd.Function, cls).apply(*unwrap_dead_wrappers(args))
