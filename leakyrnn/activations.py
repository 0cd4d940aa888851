"""Activation functions σ and their derivatives σ' for the leaky-integrator network.

The thesis compares four (chapter 3 and §4.3):

- ``"sigmoid"``         σ(x) = 1 / (1 + e^-x)                        (3.3)
- ``"scaled_sigmoid"``  σ(x) = gain / (1 + e^-x), gain 3 by default  (4.5)
- ``"linear"``          σ(x) = k x, k = 1 by default                 (4.6)
- ``"relu"``            σ(x) = max(x, 0), with σ'(0) = 0             (4.7)-(4.8)

Any callable pair ``(σ, σ')`` of elementwise torch functions works too.

The built-in σ and σ' are module-level functions (with their gain or slope bound by
``functools.partial``), so a network pickles with its activation: ``torch.save`` of a
whole module, DataLoader workers, spawned processes.  A user's pair pickles when its
two callables do (module-level functions, not lambdas or local closures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial
from typing import Callable

import torch

Elementwise = Callable[[torch.Tensor], torch.Tensor]


@dataclass(frozen=True)
class Activation:
    """An elementwise activation σ with its derivative σ'.

    ``name`` and ``scale`` identify the built-in ones (the fused kernels know
    them by name); a user-supplied pair has ``name=None`` and runs through the
    plain torch loop.  ``output_range`` is the open interval σ maps into; the
    cross-entropy cost (3.13) needs it inside (0, 1).
    """

    function: Elementwise
    derivative: Elementwise
    name: str | None = None
    scale: float = 1.0
    output_range: tuple[float, float] = (-math.inf, math.inf)

    def __repr__(self) -> str:
        if self.name is None:
            return f"Activation({self.function!r}, {self.derivative!r})"
        return f"Activation({self.name!r}, scale={self.scale:g})"


def _sigmoid(gain: float, x: torch.Tensor) -> torch.Tensor:
    return gain * torch.sigmoid(x)


def _sigmoid_derivative(gain: float, x: torch.Tensor) -> torch.Tensor:
    s = torch.sigmoid(x)
    return gain * s * (1 - s)


def _linear(slope: float, x: torch.Tensor) -> torch.Tensor:
    return slope * x


def _linear_derivative(slope: float, x: torch.Tensor) -> torch.Tensor:
    return torch.full_like(x, slope)


def _sigmoid_activation(gain: float) -> Activation:
    name = "sigmoid" if gain == 1.0 else "scaled_sigmoid"
    return Activation(partial(_sigmoid, gain), partial(_sigmoid_derivative, gain), name, gain, (0.0, gain))


def _relu(x: torch.Tensor) -> torch.Tensor:
    return torch.relu(x)


def _relu_derivative(x: torch.Tensor) -> torch.Tensor:
    return (x > 0).to(x.dtype)


ACTIVATION_NAMES = ("sigmoid", "scaled_sigmoid", "linear", "relu")


def get_activation(spec: str | Activation | tuple, scale: float | None = None) -> Activation:
    """Resolve ``spec`` (a name, an :class:`Activation`, or a pair ``(σ, σ')``).

    ``scale`` is the gain of ``"scaled_sigmoid"`` (default 3) or the slope k of
    ``"linear"`` (default 1); other activations refuse it.
    """
    if isinstance(spec, Activation):
        return spec
    if isinstance(spec, tuple):
        if len(spec) != 2 or not all(callable(f) for f in spec):
            raise TypeError(
                "activation as a tuple must be a pair of callables (sigma, sigma_prime), "
                f"got {spec!r}"
            )
        return Activation(spec[0], spec[1])
    if not isinstance(spec, str):
        raise TypeError(
            f"activation must be one of {ACTIVATION_NAMES}, an Activation or a pair "
            f"(sigma, sigma_prime) of callables, got {type(spec).__name__}"
        )
    if scale is not None and (not math.isfinite(scale) or scale <= 0):
        raise ValueError(f"activation scale must be a finite positive number, got {scale}")
    if spec == "sigmoid":
        if scale not in (None, 1.0):
            raise ValueError("activation 'sigmoid' has gain 1; use 'scaled_sigmoid' for another gain")
        return _sigmoid_activation(1.0)
    if spec == "scaled_sigmoid":
        return _sigmoid_activation(3.0 if scale is None else float(scale))
    if spec == "linear":
        slope = 1.0 if scale is None else float(scale)
        return Activation(partial(_linear, slope), partial(_linear_derivative, slope), "linear", slope)
    if spec == "relu":
        if scale is not None:
            raise ValueError("activation 'relu' takes no scale")
        return Activation(_relu, _relu_derivative, "relu", 1.0, (0.0, math.inf))
    raise ValueError(f"unknown activation {spec!r}; choose one of {', '.join(ACTIVATION_NAMES)}")
