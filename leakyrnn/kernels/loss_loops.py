"""The compiled loss loops: the error (2.16) per pattern and its derivative.

One compiled pass each over the (T, K, B, n) outputs instead of half a dozen torch
passes (a tenth of a training epoch at the chapter-4 size).  Compiled on first use by
:mod:`leakyrnn.kernels.compiler`.
"""

from __future__ import annotations


def _squared_errors_loop(outputs, targets, dt, errors):
    """(2.16): errors[j, b] = dt/2 Σ_k Σ_i (y_i(k) - d_i(k))², outputs (T, K, B, n), targets (T, K or 1, B, n)."""
    steps, count, batch, n = outputs.shape
    shared = targets.shape[1] == 1
    for j in range(count):
        for b in range(batch):
            total = 0.0
            for k in range(steps):
                row = 0.0
                for i in range(n):
                    difference = outputs[k, j, b, i] - targets[k, 0 if shared else j, b, i]
                    row += difference * difference
                total += row
            errors[j, b] = (0.5 * dt) * total


def _error_gradients_loop(outputs, targets, dt, grad_errors, grad_outputs):
    """The derivative of (2.16): grad_outputs[k, j, b] = dt · grad_errors[j, b] · (y(k) - d(k))."""
    steps, count, batch, n = outputs.shape
    shared = targets.shape[1] == 1
    for k in range(steps):
        for j in range(count):
            for b in range(batch):
                weight = dt * grad_errors[j, b]
                for i in range(n):
                    grad_outputs[k, j, b, i] = weight * (outputs[k, j, b, i] - targets[k, 0 if shared else j, b, i])


LOOPS = ("_squared_errors_loop", "_error_gradients_loop")
