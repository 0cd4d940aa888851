"""The compiled RNN loops on torch tensors: what :class:`leakyrnn.engine.KernelLoops` calls.

All of them take K networks at once in the layout of the torch loops (weight (K, N, N),
rates a = dt/τ (K, N), inputs (T, K, B, n_input), y0 (K, B, N)) and hand trajectories
back as (T(+1), K, B, N) views of the loops' own (K, T(+1), B, N) buffers.  Each returns
None when the kernels cannot take the call (see :func:`supports`); then the caller runs
the torch loops, which compute the same numbers.
"""

from __future__ import annotations

import math

import torch

from .buffers import DTYPES, as_array, empty, kernel_layout, per_network, usable
from .compiler import compiled_loops
from .elementwise import CODES, SIGMOID
from .switches import enabled, state
from .workers import run


def supports(weight, activation) -> bool:
    """Whether the kernels can run networks with this weight ((N, N) or (K, N, N)) and activation.

    numba (and scipy's BLAS) importable, a CPU tensor of dtype float32/float64, a built-in
    activation (matched by ``activation.name``, with ``activation.scale`` the gain or
    slope), and the kernels not switched off.
    """
    if not isinstance(weight, torch.Tensor):
        return False
    return takes(weight.device.type, weight.dtype, tuple(weight.shape), getattr(activation, "name", None),
                 getattr(activation, "scale", 1.0))


def takes(device: str, dtype: torch.dtype, shape: tuple, activation_name, scale) -> bool:
    """:func:`supports` from the weight's device type, dtype and shape, the activation's name and scale."""
    if not enabled() or activation_name not in CODES or device != "cpu" or dtype not in DTYPES:
        return False
    if len(shape) not in (2, 3) or shape[-1] != shape[-2] or shape[-1] == 0:
        return False
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale):
        return False
    return compiled_loops() is not None


# The forward keeps s(x) of a sigmoid for the backward up to this size (beyond it, the
# backward evaluates the exp again rather than hold another (T, K, B, N) tensor).
_SAVE_MAX_BYTES = 256 << 20


def keeps_sigmoid(activation_name, shape, dtype) -> bool:
    """Whether :func:`bptt_forward` keeps s(x) instead of x for a trajectory of ``shape`` (T, K, B, N)."""
    return (CODES.get(activation_name) == SIGMOID and state["save_sigmoid"]
            and math.prod(shape) * dtype.itemsize <= _SAVE_MAX_BYTES)


def _forward(weight, a, inputs, y0, activation, keep):
    """(states, pre_activations, saved) from the compiled loop, or None if it cannot run.

    ``keep``: "pre" keeps every x(k); "sigmoid" keeps s(x(k)) of a sigmoid instead (x(k)
    for the other activations, or past ``_SAVE_MAX_BYTES``); None keeps neither.
    """
    a = torch.as_tensor(a)
    if (not supports(weight, activation) or weight.dim() != 3 or inputs.dim() != 4 or y0.dim() != 3
            or not usable((weight, a, inputs, y0), weight.dtype)):
        return None
    steps, count, batch = inputs.shape[:3]
    n = weight.shape[-1]
    keep_sigmoid = keep == "sigmoid" and keeps_sigmoid(activation.name, (steps, count, batch, n), weight.dtype)
    keep_pre = keep == "pre" or (keep == "sigmoid" and not keep_sigmoid)
    states = empty((count, steps + 1, batch, n), weight.dtype)
    # x(k) not kept goes to a one-step scratch.
    pre_activations = (empty((count, steps, batch, n), weight.dtype) if keep_pre
                       else inputs.new_empty(count, 1, batch, n))
    saved = empty((count, steps, batch, n), weight.dtype) if keep_sigmoid else None
    states[:, 0] = y0
    if steps > 0 and batch > 0 and not run(
            "_forward_loop", as_array(weight.transpose(1, 2)),
            per_network(a, (count, n), weight.dtype), as_array(inputs), states.numpy(),
            pre_activations.numpy(), keep_pre,
            (pre_activations if saved is None else saved).numpy(), keep_sigmoid, CODES[activation.name],
            float(activation.scale)):
        return None
    pre_activations = pre_activations.transpose(0, 1) if keep_pre else None
    return states.transpose(0, 1), pre_activations, None if saved is None else saved.transpose(0, 1)


def euler_forward(weight, a, inputs, y0, activation):
    """The states y(0..T) and x(0..T-1) of :func:`leakyrnn.engine.torch_loops.euler_forward`,
    or None when the kernels cannot take the call."""
    result = _forward(weight, a, inputs, y0, activation, keep="pre")
    return None if result is None else result[:2]


def euler_states(weight, a, inputs, y0, activation):
    """Only the states y(0..T) (T+1, K, B, N) of :func:`euler_forward` (a forward that no backward
    follows), or None when the kernels cannot take the call."""
    result = _forward(weight, a, inputs, y0, activation, keep=None)
    return None if result is None else result[0]


def bptt_forward(weight, a, inputs, y0, activation):
    """:func:`euler_forward` plus what :func:`bptt_backward` reuses: ``(states, pre_activations, saved)``.

    ``saved`` is s(x(k)) = 1 / (1 + e^-x(k)) (T, K, B, N) for the sigmoids (the backward
    then needs no exp; see :func:`keeps_sigmoid`), None otherwise.  With ``saved``,
    ``pre_activations`` is None (it would be a third (T, K, B, N) tensor the backward
    never reads).  Returns None when the kernels cannot take the call.
    """
    return _forward(weight, a, inputs, y0, activation, keep="sigmoid")


# Steps per dW block: the block's GEMM (N x rows x N) stays under OpenBLAS's threading
# threshold (M·N·K <= 65536 · 4), so the BLAS never wakes threads for it (which costs far
# more than it saves at these sizes), and the block's δ stay in cache.  Measured at the
# figure-8 width, 10 steps a block (10^5) beat 20 (2·10^5) by 6 % and 5 by 2 %.
_BLOCK_MNK = 100_000


def bptt_backward(weight, a, inputs, states, pre_activations, saved, grad_outputs, grad_final,
                  output_start, activation, threshold, normalise_initial=True):
    """The whole adjoint pass (2.19)-(2.21) in one kernel pass.

    K networks: ``weight`` (K, N, N), ``a`` (K, N), ``inputs`` (T, K, B, n_input), and
    ``states``, ``pre_activations``, ``saved`` as :func:`bptt_forward` returned them.
    ``grad_outputs`` (T, K, B, N - output_start) is ∂L/∂y(1..T) of the neurons
    ``output_start:``, ``grad_final`` (K, B, N) is ∂L/∂y(T); either may be None.  With
    ``normalise_initial`` false, grad_y0 is z(0) before (4.9).  Returns
    ``(grad_weight, grad_a, grad_inputs, grad_y0)``, equal to what the torch loops
    compute, or None when the kernels cannot take the call.
    """
    steps, count, batch = inputs.shape[:3]
    n = weight.shape[-1]
    errors = [t for t in (grad_outputs, grad_final) if t is not None]
    if (not supports(weight, activation) or weight.dim() != 3 or steps == 0
            or not usable((weight, a, inputs, states, *errors), weight.dtype)):
        return None
    dtype = weight.dtype
    have_saved = saved is not None and usable((saved,), dtype)
    if pre_activations is None:
        if not have_saved:
            return None
        pre_activations = saved  # not read: s(x) is all the backward needs
    elif not usable((pre_activations,), dtype):
        return None
    grad_weight = weight.new_empty(count, n, n)
    grad_a = weight.new_empty(count, n)
    grad_inputs = inputs.new_empty(inputs.shape)
    if grad_final is None:
        z = weight.new_zeros(count, batch, n)
    else:
        z = grad_final.clone(memory_format=torch.contiguous_format)
    if batch == 0:
        return weight.new_zeros(count, n, n), weight.new_zeros(count, n), grad_inputs, z
    chunk = max(1, min(steps, _BLOCK_MNK // (batch * n * n)))
    pre_activations = kernel_layout(pre_activations)
    if not run("_backward_loop", as_array(weight), per_network(a, (count, n), dtype),
               as_array(inputs), kernel_layout(states), pre_activations,
               kernel_layout(saved) if have_saved else pre_activations, have_saved,
               as_array(inputs if grad_outputs is None else grad_outputs), grad_outputs is not None,
               output_start, CODES[activation.name], float(activation.scale),
               0.0 if threshold is None else float(threshold), threshold is not None,
               bool(normalise_initial), chunk,
               z.numpy(), grad_weight.numpy(), grad_a.numpy(), grad_inputs.numpy()):
        return None
    return grad_weight, grad_a, grad_inputs, z
