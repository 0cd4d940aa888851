"""Parameter-gradient norm clipping (Pascanu, Mikolov & Bengio, 2013).

Not to be confused with the thesis's error-gradient normalisation (4.9), which
rescales ∂E/∂y(k) inside the backward recursion at every time step (the
network's ``grad_threshold``).  This rescales the finished parameter gradients,
all together, once per update.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch


def clip_parameter_grad_norm_(parameters: Iterable[torch.Tensor] | torch.Tensor, max_norm: float) -> torch.Tensor:
    """Rescale the parameters' gradients so that their joint 2-norm is at most ``max_norm``.

    Call between ``loss.backward()`` and ``optimizer.step()``.  Returns the norm
    before clipping.  Same as :func:`torch.nn.utils.clip_grad_norm_` with the
    2-norm.  ``max_norm`` must be a finite positive number.
    """
    if isinstance(max_norm, bool) or not isinstance(max_norm, (int, float)) or not 0 < max_norm < math.inf:
        raise ValueError(f"max_norm must be a finite positive number, got {max_norm!r}")
    return torch.nn.utils.clip_grad_norm_(parameters, max_norm)
