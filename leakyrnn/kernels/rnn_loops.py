"""The compiled RNN loops: the Euler recursion (2.12)-(2.14) and the adjoint pass (2.19)-(2.21).

Plain Python functions, compiled on first use by :mod:`leakyrnn.kernels.compiler`.
One BLAS call (:func:`~leakyrnn.kernels.blas._gemm`) for the (B, N) x (N, N) product
of each step, and the elementwise work (σ, σ', the Euler update, the adjoint update)
in flat loops over the B·N entries of a step, which LLVM vectorises.  Every array is
C-contiguous.  The loops take K networks in "kernel layout": y, x and s(x) as
(K, T(+1), B, N), so that each network's trajectory is one block (the dW product of a
block of steps reads it in place); inputs and errors stay in the callers' (T, K, B, ·)
layout and are read entry by entry.  The K networks run one after the other, each
exactly as it would run alone (``prange``: in parallel where compiled so).
"""

from __future__ import annotations

import numpy as np

from .blas import _gemm, _gemm_args
from .elementwise import _exp_neg, _normalise_rows, _sigma, _tile

prange = range  # numba.prange once compiled: a plain range but where compiled parallel

_CACHE_LINE = 64  # bytes


def _prefetch(address):
    """Ask for the cache line at ``address`` ahead of its use (compiled: LLVM's prefetch, see
    :mod:`leakyrnn.kernels.compiler`; in Python there is nothing to ask)."""


def _prefetch_rows(array, row, length):
    """Ask for row ``row`` of ``array`` ((T, ...) with any strides): its first ``length`` bytes."""
    start = array.ctypes.data + row * array.strides[0]
    for offset in range(0, length, _CACHE_LINE):
        _prefetch(start + offset)


def _forward_network(weight_t, a, inputs, states, pre_activations, store_pre, sigmoid,
                     store_sigmoid, code, scale):
    """One network: states[0] holds y(0); fill x(k) = W y(k) and y(k+1) = lerp(y(k), σ(x(k)) + I(k), a).

    x(k) goes to ``pre_activations[k]``, or with ``store_pre`` false to the scratch
    ``pre_activations[0]``.  With ``store_sigmoid`` (sigmoid activations) ``sigmoid[k]``
    gets s = 1 / (1 + e^-x(k)), from which the backward forms σ = gain · s and
    σ' = gain · s · (1 - s) without an exp.
    """
    steps, batch, n_input = inputs.shape
    n = weight_t.shape[0]
    size = batch * n
    real = states.dtype.type  # every number in the loop is of this type
    one, half, gain = real(1.0), real(0.5), real(scale)
    drive = np.empty(size, dtype=states.dtype)
    scratch = np.empty((2, size), dtype=states.dtype)
    a_flat = _tile(a, batch, states.dtype)
    external = np.zeros(size, dtype=states.dtype)  # I(k) on the input neurons, 0 elsewhere
    states_flat = states.reshape((steps + 1, size))
    sigmoid_flat = sigmoid.reshape((sigmoid.shape[0], size))
    pre_flat = pre_activations.reshape((pre_activations.shape[0], size))
    dims, scalars = _gemm_args(batch, n, n, False, False, states.dtype)
    step_bytes = size * states.itemsize
    for k in range(steps):
        row = k if store_pre else 0
        _gemm(dims, scalars, states.ctypes.data + k * step_bytes, weight_t.ctypes.data,
              pre_activations.ctypes.data + row * step_bytes)  # x(k) = y(k) Wᵀ
        for b in range(batch):
            for i in range(n_input):
                external[b * n + i] = inputs[k, b, i]
        if store_sigmoid:
            _exp_neg(pre_flat[row], drive, scratch)
            for m in range(size):
                s = one / (one + drive[m])
                sigmoid_flat[k, m] = s
                drive[m] = gain * s
        else:
            _sigma(pre_flat[row], drive, drive, code, gain, scratch, False)
        for m in range(size):
            d = drive[m] + external[m]  # + 0.0 is exact off the input neurons
            am = a_flat[m]
            ym = states_flat[k, m]
            diff = d - ym
            if abs(am) < half:  # torch.lerp's two-sided formula
                states_flat[k + 1, m] = ym + am * diff
            else:
                states_flat[k + 1, m] = d - diff * (one - am)


def _forward_loop(weight_t, a, inputs, states, pre_activations, store_pre, sigmoid,
                  store_sigmoid, code, scale):
    """K networks, one after the other: ``weight_t[j]`` = W_jᵀ, ``inputs[:, j]``, ``states[j]`` ..."""
    for j in prange(weight_t.shape[0]):
        _forward_network(weight_t[j], a[j], inputs[:, j], states[j], pre_activations[j], store_pre,
                         sigmoid[j], store_sigmoid, code, scale)


def _backward_network(weight, a, inputs, states, pre_activations, sigmoid, have_sigmoid,
                      grad_outputs, have_outputs, output_start, code, scale, threshold,
                      use_threshold, normalise_initial, chunk, z, grad_weight, grad_a, grad_inputs):
    """The whole adjoint pass (2.19)-(2.21) of one network with rates ``a`` = dt / τ.

    z holds ∂L/∂y(T) from the final state on entry and z(0) on exit (before (4.9) unless
    ``normalise_initial``); with
    ``have_outputs``, ``grad_outputs[k]`` is e(k+1) on the neurons ``output_start:``.
    Fills ∂L/∂W = Σ_k δ(k) y(k)ᵀ (BLAS, over blocks of ``chunk`` steps whose δ stay
    in cache), ∂L/∂I(k) = a ⊙ z(k+1), and ∂L/∂a = Σ_k z(k+1) ⊙ (σ(x(k)) + I(k) - y(k))
    (∂L/∂τ follows from it outside, :func:`leakyrnn.engine.rates.tau_gradient`).  With ``have_sigmoid``,
    ``sigmoid`` holds s(x(k)) from the forward.
    """
    steps, batch, n_input = inputs.shape
    n = weight.shape[0]
    size = batch * n
    real = z.dtype.type  # every number in the loop is of this type
    one, gain, limit = real(1.0), real(scale), real(threshold)  # limit: (4.9)'s threshold
    a_flat = _tile(a, batch, z.dtype)
    one_minus_a_flat = _tile(one - a, batch, z.dtype)
    grad_a_flat = np.zeros(size, dtype=z.dtype)
    external = np.zeros(size, dtype=z.dtype)  # I(k) on the input neurons, 0 elsewhere
    sig = np.empty(size, dtype=z.dtype)
    dsig = np.empty(size, dtype=z.dtype)
    scratch = np.empty((2, size), dtype=z.dtype)
    norms = np.empty(batch, dtype=z.dtype)  # of (4.9)
    z_flat = z.reshape(size)
    block = np.empty((chunk, batch, n), dtype=z.dtype)  # δ of the current block of steps
    block_flat = block.reshape((chunk, size))
    states_flat = states.reshape((steps + 1, size))
    sigmoid_flat = sigmoid.reshape((sigmoid.shape[0], size))
    pre_flat = pre_activations.reshape((pre_activations.shape[0], size))
    step_bytes = size * z.itemsize
    # The BLAS arguments, made before the loop: an array whose address a call takes must
    # stay alive past the call, as these do (the loop uses them again).
    adjoint_dims, adjoint_scalars = _gemm_args(batch, n, n, False, True, z.dtype)
    block_dims, block_scalars = _gemm_args(n, n, chunk * batch, True, True, z.dtype)
    last_rows = (steps - (steps - 1) // chunk * chunk) * batch  # the last block, k = 0 .. chunk - 1
    last_dims, last_scalars = _gemm_args(n, n, last_rows, True, True, z.dtype)
    for i in range(n):
        for j in range(n):
            grad_weight[i, j] = 0.0
    # Step k - 1's rows of the arrays read step by step, asked for one step ahead: the
    # backward walks them downwards in memory, which the hardware's prefetchers follow
    # late (at the chapter-4 size each step waited for them, a third of its time).
    output_bytes = (batch - 1) * grad_outputs.strides[1] + grad_outputs.shape[2] * z.itemsize
    input_bytes = (batch - 1) * inputs.strides[1] + n_input * z.itemsize
    for k in range(steps - 1, -1, -1):
        if k > 0:
            _prefetch_rows(states_flat, k - 1, step_bytes)
            _prefetch_rows(sigmoid_flat if have_sigmoid else pre_flat, k - 1, step_bytes)
            if have_outputs:
                _prefetch_rows(grad_outputs, k - 1, output_bytes)
            _prefetch_rows(inputs, k - 1, input_bytes)
            _prefetch_rows(grad_inputs, k - 1, input_bytes)
        if have_outputs:  # z(k+1) gets e(k+1)
            for b in range(batch):
                for i in range(output_start, n):
                    z[b, i] += grad_outputs[k, b, i - output_start]
        if use_threshold:
            _normalise_rows(z, limit, norms)
        for b in range(batch):
            for i in range(n_input):
                external[b * n + i] = inputs[k, b, i]
                grad_inputs[k, b, i] = a_flat[i] * z[b, i]
        y = states_flat[k]
        first = (k // chunk) * chunk
        delta = block_flat[k - first]
        # One loop per result: LLVM vectorises a loop only while it can check the arrays
        # it writes against those it reads, which a single loop over all of them exceeds.
        if have_sigmoid:  # σ = gain · s, σ' = gain · s (1 - s)
            s_in = sigmoid_flat[k]
            for m in range(size):
                sig[m] = gain * s_in[m]
            for m in range(size):
                dsig[m] = sig[m] * (one - s_in[m])
        else:
            _sigma(pre_flat[k], sig, dsig, code, gain, scratch, True)
        for m in range(size):  # δ(k) = a ⊙ σ'(x(k)) ⊙ z(k+1)
            delta[m] = z_flat[m] * (a_flat[m] * dsig[m])
        for m in range(size):  # ∂L/∂a += z(k+1) ⊙ (σ(x(k)) + I(k) - y(k))
            grad_a_flat[m] += z_flat[m] * ((sig[m] + external[m]) - y[m])
        for m in range(size):
            z_flat[m] = one_minus_a_flat[m] * z_flat[m]
        # z(k) = (1 - a) z(k+1) + Wᵀ δ(k): z += δ(k) W, one BLAS call
        _gemm(adjoint_dims, adjoint_scalars, block.ctypes.data + (k - first) * step_bytes,
              weight.ctypes.data, z.ctypes.data)
        if k == first:  # (2.20) for the block: ∂L/∂W += Σ_k δ(k) y(k)ᵀ, one BLAS call
            full = first + chunk <= steps
            _gemm(block_dims if full else last_dims, block_scalars if full else last_scalars,
                  block.ctypes.data, states.ctypes.data + first * step_bytes, grad_weight.ctypes.data)
    if use_threshold and normalise_initial:
        _normalise_rows(z, limit, norms)
    for i in range(n):  # (2.21)
        total = real(0.0)
        for b in range(batch):
            total += grad_a_flat[b * n + i]
        grad_a[i] = total


def _backward_loop(weight, a, inputs, states, pre_activations, sigmoid, have_sigmoid,
                   grad_outputs, have_outputs, output_start, code, scale, threshold,
                   use_threshold, normalise_initial, chunk, z, grad_weight, grad_a, grad_inputs):
    """K networks, one after the other (each exactly as it would run alone)."""
    for j in prange(weight.shape[0]):
        _backward_network(weight[j], a[j], inputs[:, j], states[j], pre_activations[j],
                          sigmoid[j], have_sigmoid, grad_outputs[:, j], have_outputs, output_start,
                          code, scale, threshold, use_threshold, normalise_initial, chunk, z[j],
                          grad_weight[j], grad_a[j], grad_inputs[:, j])


# The network axis of every argument of the batched loops (None: shared by all networks).
# K networks are independent, so a call splits them over up to get_num_threads() threads
# (the loops release the GIL); each network runs exactly as it would alone.  Not torch's
# thread count: torch's OpenMP threads spin after each op and would compete with these.
NETWORK_AXES = {
    "_forward_loop": (0, 0, 1, 0, 0, None, 0, None, None, None),
    "_backward_loop": (0, 0, 1, 0, 0, 0, None, 1, None, None, None, None, None, None, None, None,
                       0, 0, 0, 1),
}

# The helpers these loops call, compiled first (see leakyrnn.kernels.compiler).
HELPERS = ("_prefetch_rows", "_forward_network", "_backward_network")
LOOPS = ("_forward_loop", "_backward_loop")
