"""What the test files share, as torchdiffeq's ``tests/problems.py`` does: the dtype gradients are
checked in, and the built-in activations read from the library's own list, each with a scale where
it takes one, so that a new activation is tested wherever these are."""

import torch

from leakyrnn.activations import ACTIVATION_NAMES, get_activation

DOUBLE = torch.float64


def takes_scale(name: str) -> bool:
    """Whether the built-in activation ``name`` takes a scale (a gain or a slope)."""
    try:
        get_activation(name, 0.5)
    except ValueError:
        return False
    return True


ACTIVATIONS = [(name, 0.5 if takes_scale(name) else None) for name in ACTIVATION_NAMES]  # (name, scale)
