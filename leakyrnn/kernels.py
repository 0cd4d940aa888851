"""Compiled CPU time loops for :mod:`leakyrnn.functional`.

The Euler recursion (2.12)-(2.14) and the adjoint recursion (2.19) are short
sequential loops over T steps of tiny (B, N) matrix products: written as torch
ops every step costs several microseconds of dispatch while the arithmetic is a
fraction of one.  Here the two loops run as numba-compiled functions over
numpy views of the (contiguous, CPU) torch tensors.

- :func:`supports` says whether the kernels can take a call: numba importable,
  CPU tensors of dtype float32/float64, a built-in activation (matched by
  ``activation.name``, with ``activation.scale`` the gain or slope), and the
  kernels not switched off.  Otherwise :mod:`leakyrnn.functional` runs its torch
  loops, which compute the same numbers.
- ``LEAKYRNN_DISABLE_KERNEL=1`` in the environment switches the kernels off;
  :func:`set_enabled` and the context manager :func:`disabled` do it in code.
- Nothing is compiled at import, not even numba imported: the first call
  compiles (seconds), and ``cache=True`` keeps the machine code on disk for
  later processes.

The loops are arranged so that LLVM vectorises the inner loops (axpy form over
contiguous rows, x = W y accumulated from the rows of Wᵀ), without fastmath, so
the round-off stays that of ordinary float arithmetic: float64 results agree with
the torch loops to ~1e-15 relative.
"""

from __future__ import annotations

import contextlib
import math
import os

import numpy as np
import torch

__all__ = ["supports", "euler_forward", "adjoint_recursion", "available", "enabled",
           "set_enabled", "disabled"]

# Activation codes inside the kernels.
_SIGMOID, _LINEAR, _RELU = 0, 1, 2
_CODES = {"sigmoid": _SIGMOID, "scaled_sigmoid": _SIGMOID, "linear": _LINEAR, "relu": _RELU}
_DTYPES = (torch.float32, torch.float64)

_state = {"compiled": None, "import_failed": False, "enabled": True}


# --------------------------------------------------------------------------- switches

def available() -> bool:
    """True when numba imports (the kernels can be compiled at all)."""
    return _kernels() is not None


def enabled() -> bool:
    """True unless switched off by ``LEAKYRNN_DISABLE_KERNEL=1`` or :func:`set_enabled`."""
    if os.environ.get("LEAKYRNN_DISABLE_KERNEL", "").strip().lower() in ("1", "true", "yes", "on"):
        return False
    return _state["enabled"]


def set_enabled(flag: bool) -> bool:
    """Switch the kernels on or off for this process; returns the previous setting."""
    previous = _state["enabled"]
    _state["enabled"] = bool(flag)
    return previous


@contextlib.contextmanager
def disabled():
    """``with kernels.disabled(): ...`` runs the torch loops of :mod:`leakyrnn.functional`."""
    previous = set_enabled(False)
    try:
        yield
    finally:
        set_enabled(previous)


def supports(weight, activation) -> bool:
    """Whether :func:`euler_forward` / :func:`adjoint_recursion` can run this network."""
    if not enabled():
        return False
    if getattr(activation, "name", None) not in _CODES:
        return False
    if not isinstance(weight, torch.Tensor) or weight.device.type != "cpu" or weight.dtype not in _DTYPES:
        return False
    if weight.dim() != 2 or weight.shape[0] != weight.shape[1]:
        return False
    scale = getattr(activation, "scale", 1.0)
    if not isinstance(scale, (int, float)) or not math.isfinite(scale):
        return False
    return _kernels() is not None


# --------------------------------------------------------------------------- the loops
# Plain Python functions, compiled on first use by _kernels().  Every array is C-contiguous.

def _forward_loop(weight_t, a, inputs, states, pre_activations, code, scale):
    """states[0] holds y(0); fill x(k) = W y(k) and y(k+1) = lerp(y(k), σ(x(k)) + I(k), a)."""
    steps, batch, n_input = inputs.shape
    n = weight_t.shape[0]
    for k in range(steps):
        for b in range(batch):
            y = states[k, b]
            x = pre_activations[k, b]
            for i in range(n):
                x[i] = 0.0
            for j in range(n):  # x += y_j (row j of Wᵀ): contiguous axpy
                yj = y[j]
                wj = weight_t[j]
                for i in range(n):
                    x[i] += yj * wj[i]
            y_next = states[k + 1, b]
            for i in range(n):
                xi = x[i]
                if code == _SIGMOID:
                    d = scale * (1.0 / (1.0 + math.exp(-xi)))
                elif code == _LINEAR:
                    d = scale * xi
                else:
                    d = 0.0 if xi <= 0.0 else xi  # NaN propagates, as torch.relu
                if i < n_input:
                    d += inputs[k, b, i]
                # torch.lerp's two-sided formula, for identical rounding
                ai = a[i]
                yi = y[i]
                diff = d - yi
                if abs(ai) < 0.5:
                    y_next[i] = yi + ai * diff
                else:
                    y_next[i] = d - diff * (1.0 - ai)


def _normalise(z, threshold):
    """(4.9) on one pattern: z ← z · min(threshold / ‖z‖, 1) (NaN propagates as in torch.clamp)."""
    n = z.shape[0]
    total = 0.0
    for i in range(n):
        total += z[i] * z[i]
    factor = threshold / math.sqrt(total)
    if not factor >= 1.0:
        for i in range(n):
            z[i] *= factor


def _adjoint_loop(weight, one_minus_a, a_sigma_prime, grad_states, threshold, use_threshold,
                  z, deltas, adjoints):
    """z holds e(T) on entry and z(0) on exit; fill δ(k) and z(k+1) for k = T-1 .. 0."""
    steps, batch, n = grad_states.shape
    z_new = np.empty(n, dtype=z.dtype)
    for k in range(steps - 1, -1, -1):
        for b in range(batch):
            zb = z[b]
            if use_threshold:
                _normalise(zb, threshold)
            adjoint = adjoints[k, b]
            delta = deltas[k, b]
            asp = a_sigma_prime[k, b]
            for i in range(n):
                adjoint[i] = zb[i]
                delta[i] = zb[i] * asp[i]
            if k > 0:
                e = grad_states[k - 1, b]
                for i in range(n):
                    z_new[i] = e[i] + one_minus_a[i] * zb[i]
            else:
                for i in range(n):
                    z_new[i] = one_minus_a[i] * zb[i]
            for i in range(n):  # z_new += δ_i (row i of W): contiguous axpy
                di = delta[i]
                wi = weight[i]
                for j in range(n):
                    z_new[j] += di * wi[j]
            for i in range(n):
                zb[i] = z_new[i]
    if use_threshold:
        for b in range(batch):
            _normalise(z[b], threshold)


def _kernels():
    """The compiled loops, or None where numba is missing (compiled lazily, once)."""
    compiled = _state["compiled"]
    if compiled is not None or _state["import_failed"]:
        return compiled
    try:
        import numba
    except Exception:  # numba missing or broken: the torch loops take over
        _state["import_failed"] = True
        return None
    options = dict(cache=True, nogil=True, error_model="numpy", fastmath=False)
    normalise = numba.njit(inline="always", **options)(_normalise)
    globals()["_normalise"] = normalise  # the adjoint loop resolves it as a global
    compiled = {
        "forward": numba.njit(**options)(_forward_loop),
        "adjoint": numba.njit(**options)(_adjoint_loop),
    }
    _state["compiled"] = compiled
    return compiled


# --------------------------------------------------------------------------- wrappers

def _array(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().contiguous().numpy()


def _vector(value, n: int, like: torch.Tensor) -> np.ndarray:
    value = torch.as_tensor(value, dtype=like.dtype)
    return _array(torch.broadcast_to(value.detach(), (n,)))


def _same_kind(*tensors) -> bool:
    first = tensors[0]
    return all(t.device.type == "cpu" and t.dtype == first.dtype for t in tensors)


def euler_forward(weight, a, inputs, y0, activation):
    """The kernel version of :func:`leakyrnn.functional.euler_forward` (same arguments and results)."""
    from . import functional

    a_tensor = torch.as_tensor(a)
    if not _same_kind(weight, inputs, y0, a_tensor) or torch.is_grad_enabled() and any(
            t.requires_grad for t in (weight, a_tensor, inputs, y0)):
        return functional.euler_forward(weight, a, inputs, y0, activation)
    compiled = _kernels()
    steps, batch = inputs.shape[0], inputs.shape[1]
    n = weight.shape[0]
    states = inputs.new_empty(steps + 1, batch, n)
    pre_activations = inputs.new_empty(steps, batch, n)
    states[0] = y0
    compiled["forward"](_array(weight.t()), _vector(a_tensor, n, weight), _array(inputs),
                        states.numpy(), pre_activations.numpy(),
                        _CODES[activation.name], float(activation.scale))
    return states, pre_activations


def adjoint_recursion(weight, a, a_sigma_prime, grad_states, threshold):
    """The kernel version of :func:`leakyrnn.functional.adjoint_recursion` (same arguments and results)."""
    from . import functional

    a_tensor = torch.as_tensor(a)
    # A backward with create_graph needs the differentiable torch loop.
    if not _same_kind(weight, a_sigma_prime, grad_states, a_tensor) or torch.is_grad_enabled() and any(
            t.requires_grad for t in (weight, a_tensor, a_sigma_prime, grad_states)):
        return functional.adjoint_recursion(weight, a, a_sigma_prime, grad_states, threshold)
    compiled = _kernels()
    steps = grad_states.shape[0]
    n = weight.shape[0]
    deltas = torch.empty_like(grad_states, memory_format=torch.contiguous_format)
    adjoints = torch.empty_like(grad_states, memory_format=torch.contiguous_format)
    z = grad_states[steps - 1].clone(memory_format=torch.contiguous_format)
    one_minus_a = 1 - a_tensor.detach()
    compiled["adjoint"](_array(weight), _vector(one_minus_a, n, weight), _array(a_sigma_prime),
                        _array(grad_states), 0.0 if threshold is None else float(threshold),
                        threshold is not None, z.numpy(), deltas.numpy(), adjoints.numpy())
    return z, deltas, adjoints
