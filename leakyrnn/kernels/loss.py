"""The error (2.16) of :func:`leakyrnn.loss.pattern_errors` and its derivative, by the compiled loss loops.

Both return None where they cannot run (then :mod:`leakyrnn.loss` uses torch ops).
"""

from __future__ import annotations

from .buffers import DTYPES, usable
from .compiler import compiled_loops
from .switches import enabled
from .workers import run


def _loss_usable(outputs, targets) -> bool:
    return (enabled() and outputs.dim() == 4 and targets.dim() == 4 and outputs.dtype in DTYPES
            and usable((outputs, targets), outputs.dtype) and compiled_loops() is not None)



def squared_errors(outputs, targets, dt):
    """(2.16) per pattern (K, B) of ``outputs`` (T, K, B, n) against ``targets`` (T, K or 1, B, n)."""
    if not _loss_usable(outputs, targets):
        return None
    errors = outputs.new_empty(outputs.shape[1:3])
    ok = run("_squared_errors_loop", outputs.detach().numpy(), targets.detach().numpy(), float(dt),
             errors.numpy())
    return errors if ok else None


def error_gradients(outputs, targets, dt, grad_errors):
    """∂L/∂outputs (T, K, B, n) of L with ∂L/∂E = ``grad_errors`` (K, B), E of :func:`squared_errors`."""
    if not (_loss_usable(outputs, targets) and usable((grad_errors,), outputs.dtype)):
        return None
    grad_outputs = outputs.new_empty(outputs.shape)
    ok = run("_error_gradients_loop", outputs.detach().numpy(), targets.detach().numpy(), float(dt),
             grad_errors.detach().numpy(), grad_outputs.numpy())
    return grad_outputs if ok else None
