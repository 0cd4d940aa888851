"""Compiled CPU time loops for :mod:`leakyrnn.functional`.

The Euler recursion (2.12)-(2.14) and the adjoint recursion (2.19) are sequential
loops over T steps of tiny (B, N) matrix products.  As torch ops every step costs
several microseconds of dispatch while its arithmetic is a fraction of one.  Here
the loops run as numba-compiled functions on numpy views of the (contiguous, CPU)
torch tensors: one BLAS call (scipy's OpenBLAS ?gemm, called by address: see
:func:`_gemm`) for the (B, N) x (N, N) product of each step, and the elementwise work (σ, σ', the Euler
update, the adjoint update) in flat loops over the B·N entries of a step, which
LLVM vectorises.  One thread per network; every BLAS call stays below OpenBLAS's
threading threshold at the thesis's sizes.

- :func:`supports` says whether the kernels can take a call: numba (and scipy's
  BLAS) importable, CPU tensors of dtype float32/float64, a built-in activation
  (matched by ``activation.name``, with ``activation.scale`` the gain or slope),
  and the kernels not switched off.  Otherwise :mod:`leakyrnn.functional` runs its
  torch loops, which compute the same numbers.
- ``LEAKYRNN_DISABLE_KERNEL=1`` in the environment switches the kernels off;
  :func:`set_enabled` and the context manager :func:`disabled` do it in code.
- Nothing is compiled at import, and numba is not even imported: the first call
  compiles (a few seconds), and ``cache=True`` keeps the machine code on disk for
  later processes.
- :func:`euler_forward` is a drop-in replacement of the torch loop of the same name
  in :mod:`leakyrnn.functional`.  :func:`bptt_forward` and :func:`bptt_backward` are
  what :class:`~leakyrnn.functional.LeakyIntegratorBPTT` uses: the forward also keeps
  s(x) = 1 / (1 + e^-x) of a sigmoid, and the backward is one pass that injects the
  direct errors e(k) of the output neurons, forms σ and σ' from s, and accumulates
  ∂L/∂W (BLAS over blocks of steps), ∂L/∂τ and ∂L/∂I, instead of the half-dozen
  full-size torch passes of the generic backward.
- All of them take K networks at once (weight (K, N, N), the layout of
  :mod:`leakyrnn.functional`'s loops) and run them one after the other inside the
  compiled loop, each exactly as it would run alone; a single network is K = 1.
  :func:`set_num_threads` (default 1, or ``LEAKYRNN_THREADS``) splits the K networks
  over that many threads, with the same results: numba's own threads (``parallel=True``,
  OpenMP or TBB) where its threading layer is safe to enter from several threads,
  else plain threads of ours.  GNU OpenMP does not survive a ``fork``: a process that
  split its networks must not fork children that do it again (torchrun's processes
  are not forks).
- The forward's trajectories come from a small pool of buffers (:func:`_empty`), reused
  once no tensor refers to them: a training loop does not page-fault fresh memory every
  epoch.  The pool keeps up to ``_POOL_SIZE`` buffers alive between calls.
- A backward that has to build a graph (``create_graph=True``) is left to the torch
  code, as are tensors of mixed dtypes or devices.

IEEE arithmetic, in the torch loops' order except inside the BLAS products and the
sums (where torch's own order is its BLAS's too), with one liberty: fastmath's
``contract`` flag lets LLVM fuse a multiply and an add into one FMA (one rounding
instead of two; it takes a third off the exp below).  No reassociation, no
assumptions about NaN or infinity.  The sigmoid uses an exp of our own (Cody-Waite
reduction and a degree-13 Taylor polynomial, within 1 ulp of the exact value, but
vectorisable).  float64 results agree with the torch loops to ~1e-15 relative.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import sys
import threading
import types
import warnings
import weakref

import numpy as np
import torch

__all__ = ["supports", "euler_forward", "euler_states", "bptt_forward", "bptt_backward", "squared_errors",
           "error_gradients", "available", "enabled", "set_enabled", "disabled", "set_num_threads",
           "get_num_threads"]

# Activation codes inside the kernels.
_SIGMOID, _LINEAR, _RELU = 0, 1, 2
_CODES = {"sigmoid": _SIGMOID, "scaled_sigmoid": _SIGMOID, "linear": _LINEAR, "relu": _RELU}
_DTYPES = (torch.float32, torch.float64)

_lock = threading.Lock()


def _threads_from_environment() -> int:
    text = os.environ.get("LEAKYRNN_THREADS", "").strip()
    if not text:
        return 1
    if text.isdigit() and int(text) >= 1:
        return int(text)
    warnings.warn(f"LEAKYRNN_THREADS must be an integer >= 1, got {text!r}; using 1", RuntimeWarning)
    return 1


_state = {"compiled": None, "import_failed": False, "enabled": True, "save_sigmoid": True,
          "threads": _threads_from_environment(), "numba_threads": True}

# Constants of the exp below (fdlibm's split of ln 2: n * _LN2_HI is exact for |n| < 2^20).
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_EXP_MAX = 709.782712893384   # exp overflows above
_EXP_MIN = -745.1332191019412  # exp underflows to 0 below


# --------------------------------------------------------------------------- switches

def available() -> bool:
    """True when numba (with its BLAS) imports, i.e. the kernels can be compiled at all."""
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


def set_num_threads(threads: int) -> int:
    """Split the K networks of a batched call over up to ``threads`` threads; returns the previous count.

    The default is 1, or ``LEAKYRNN_THREADS`` from the environment.  The results do not
    depend on it: every network runs exactly as it would alone.
    """
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    previous = _state["threads"]
    _state["threads"] = threads
    return previous


def get_num_threads() -> int:
    """The threads a batched call splits its networks over (see :func:`set_num_threads`)."""
    return _state["threads"]


@contextlib.contextmanager
def disabled():
    """``with kernels.disabled(): ...`` runs the torch loops of :mod:`leakyrnn.functional`."""
    previous = set_enabled(False)
    try:
        yield
    finally:
        set_enabled(previous)


def supports(weight, activation) -> bool:
    """Whether the kernels can run networks with this weight ((N, N) or (K, N, N)) and activation."""
    if not enabled():
        return False
    if getattr(activation, "name", None) not in _CODES:
        return False
    if not isinstance(weight, torch.Tensor) or weight.device.type != "cpu" or weight.dtype not in _DTYPES:
        return False
    if weight.dim() not in (2, 3) or weight.shape[-1] != weight.shape[-2] or weight.shape[-1] == 0:
        return False
    scale = getattr(activation, "scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not math.isfinite(scale):
        return False
    return _kernels() is not None


# --------------------------------------------------------------------------- the loops
# Plain Python functions, compiled on first use by _kernels() (the helpers first, so
# that the loops calling them as globals see the compiled versions).  Every array is
# C-contiguous; "flat" arrays are the B·N entries of one step.

def _exp_neg(x, out, bits):
    """out[m] = exp(-x[m]) (float64 ``out``, int64 scratch ``bits`` of shape (2, size)).

    Vectorisable, within ~1 ulp over the whole range (subnormal results included):
    -x = n ln 2 + t, |t| <= ln 2 / 2, exp(t) by a degree-13 Taylor polynomial, and
    2^n = 2^n1 · 2^n2 built from exponent bits (two factors keep each one normal).
    """
    size = x.shape[0]
    for m in range(size):
        v = -x[m]
        w = v
        if w > 710.0:
            w = 710.0
        if w < -746.0:
            w = -746.0
        if w != w:
            w = 0.0  # NaN: any n will do, t carries the NaN
        n = math.floor(w * _LOG2E + 0.5)
        fn = float(n)
        t = (v - fn * _LN2_HI) - fn * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * t + 1.0 / 479001600.0
        p = p * t + 1.0 / 39916800.0
        p = p * t + 1.0 / 3628800.0
        p = p * t + 1.0 / 362880.0
        p = p * t + 1.0 / 40320.0
        p = p * t + 1.0 / 5040.0
        p = p * t + 1.0 / 720.0
        p = p * t + 1.0 / 120.0
        p = p * t + 1.0 / 24.0
        p = p * t + 1.0 / 6.0
        p = p * t + 0.5
        p = p * t + 1.0
        p = p * t + 1.0
        out[m] = p
        half = n >> 1
        bits[0, m] = (half + 1023) << 52  # the bits of 2^n1, n1 = floor(n / 2)
        bits[1, m] = (n - half + 1023) << 52  # the bits of 2^n2, n2 = n - n1
    scale = bits.view(np.float64)
    first = scale[0]
    second = scale[1]
    for m in range(size):
        v = -x[m]
        e = (out[m] * first[m]) * second[m]
        if v > _EXP_MAX:
            e = math.inf
        if v < _EXP_MIN:
            e = 0.0
        out[m] = e


def _sigma(x, sig, dsig, code, scale, bits, derivative):
    """sig = σ(x) and, if ``derivative``, dsig = σ'(x), as the torch activations compute them."""
    size = x.shape[0]
    if code == 0:  # sigmoid: gain · s, gain · s · (1 - s), s = 1 / (1 + e^-x)
        _exp_neg(x, sig, bits)
        if derivative:
            for m in range(size):
                s = 1.0 / (1.0 + sig[m])
                sig[m] = scale * s
                dsig[m] = scale * s * (1.0 - s)
        else:
            for m in range(size):
                sig[m] = scale * (1.0 / (1.0 + sig[m]))
    elif code == 1:  # linear
        for m in range(size):
            sig[m] = scale * x[m]
        if derivative:
            for m in range(size):
                dsig[m] = scale
    else:  # relu, σ'(0) = 0; NaN propagates as in torch.relu
        for m in range(size):
            xm = x[m]
            sig[m] = 0.0 if xm <= 0.0 else xm
        if derivative:
            for m in range(size):
                dsig[m] = 1.0 if x[m] > 0.0 else 0.0


def _normalise(z, threshold):
    """(4.9) on one pattern: z ← z · min(threshold / ‖z‖, 1) (NaN propagates as in torch.clamp)."""
    size = z.shape[0]
    total = 0.0
    for i in range(size):
        total += z[i] * z[i]
    factor = threshold / math.sqrt(total)
    if not factor >= 1.0:
        for i in range(size):
            z[i] *= factor


def _normalise_rows(z, threshold):
    for b in range(z.shape[0]):
        _normalise(z[b], threshold)


def _tile(vector, batch, dtype):
    """(B·N,) copies of the (N,) ``vector`` for every pattern, matching a flat (B, N) step."""
    n = vector.shape[0]
    flat = np.empty(batch * n, dtype=dtype)
    for b in range(batch):
        for i in range(n):
            flat[b * n + i] = vector[i]
    return flat


# BLAS ?gemm straight from scipy's cython_blas (the BLAS numba's np.dot calls too), by
# address: np.dot inside a time loop costs a view, shape checks and reference counts per
# call, which at N = 16 is as much as the product itself.  _compile_lazily registers the
# addresses as the symbols below and declares them as numba external functions.
_blas_dgemm = _blas_sgemm = None  # numba ExternalFunctions, set by _compile_lazily
_NO_TRANSPOSE, _TRANSPOSE = 78, 84  # ord("N"), ord("T")


def _gemm_args(m, n, k, transpose_a, accumulate, dtype):
    """The arguments of ?gemm for the row-major product C (m × n) = op(A) (m × k) · B (k × n) [+ C].

    op(A) = Aᵀ with ``transpose_a`` (A stored k × m), else A.  Column-major BLAS sees the
    same memory as Cᵀ = Bᵀ · op(A)ᵀ: dims = int32 [M, N, K, LDB, LDA, LDC] of that call,
    then the two transpose characters as the bytes of dims[6]; scalars = [alpha, beta].
    """
    dims = np.empty(8, dtype=np.int32)
    dims[0], dims[1], dims[2] = n, m, k
    dims[3] = n  # the leading dimension of Bᵀ: the length of B's rows
    dims[4] = m if transpose_a else k  # of A as stored: the length of its rows
    dims[5] = n  # of Cᵀ: the length of C's rows
    dims[6] = _NO_TRANSPOSE | ((_TRANSPOSE if transpose_a else _NO_TRANSPOSE) << 8)  # little-endian
    dims[7] = 0
    scalars = np.empty(2, dtype=dtype)
    scalars[0] = 1.0
    scalars[1] = 1.0 if accumulate else 0.0
    return dims, scalars


def _gemm(dims, scalars, a, b, c):
    """C = op(A) B [+ C] with the arguments of :func:`_gemm_args`; a, b, c are the addresses
    (``array.ctypes.data`` + byte offset) of the row-major A, B and C."""
    d = dims.ctypes.data
    alpha = scalars.ctypes.data
    beta = alpha + scalars.itemsize
    if scalars.itemsize == 8:
        _blas_dgemm(d + 24, d + 25, d, d + 4, d + 8, alpha, b, d + 12, a, d + 16, beta, c, d + 20)
    else:
        _blas_sgemm(d + 24, d + 25, d, d + 4, d + 8, alpha, b, d + 12, a, d + 16, beta, c, d + 20)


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
    drive = np.empty(size, dtype=np.float64)
    bits = np.empty((2, size), dtype=np.int64)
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
            _exp_neg(pre_flat[row], drive, bits)
            for m in range(size):
                s = 1.0 / (1.0 + drive[m])
                sigmoid_flat[k, m] = s
                drive[m] = scale * s
        else:
            _sigma(pre_flat[row], drive, drive, code, scale, bits, False)
        for m in range(size):
            d = drive[m] + external[m]  # + 0.0 is exact off the input neurons
            am = a_flat[m]
            ym = states_flat[k, m]
            diff = d - ym
            if abs(am) < 0.5:  # torch.lerp's two-sided formula
                states_flat[k + 1, m] = ym + am * diff
            else:
                states_flat[k + 1, m] = d - diff * (1.0 - am)


prange = range  # numba.prange once numba is imported: a plain range but where compiled parallel


def _forward_loop(weight_t, a, inputs, states, pre_activations, store_pre, sigmoid,
                  store_sigmoid, code, scale):
    """K networks, one after the other: ``weight_t[j]`` = W_jᵀ, ``inputs[:, j]``, ``states[j]`` ..."""
    for j in prange(weight_t.shape[0]):
        _forward_network(weight_t[j], a[j], inputs[:, j], states[j], pre_activations[j], store_pre,
                         sigmoid[j], store_sigmoid, code, scale)


def _backward_network(weight, tau, dt, inputs, states, pre_activations, sigmoid, have_sigmoid,
                      grad_outputs, have_outputs, output_start, code, scale, threshold,
                      use_threshold, normalise_initial, chunk, z, grad_weight, grad_tau, grad_inputs):
    """The whole adjoint pass (2.19)-(2.21) of one network, a = dt / τ.

    z holds ∂L/∂y(T) from the final state on entry and z(0) on exit (before (4.9) unless
    ``normalise_initial``); with
    ``have_outputs``, ``grad_outputs[k]`` is e(k+1) on the neurons ``output_start:``.
    Fills ∂L/∂W = Σ_k δ(k) y(k)ᵀ (BLAS, over blocks of ``chunk`` steps whose δ stay
    in cache), ∂L/∂I(k) = a ⊙ z(k+1), and ∂L/∂τ = -∂L/∂a · dt / τ² with
    ∂L/∂a = Σ_k z(k+1) ⊙ (σ(x(k)) + I(k) - y(k)).  With ``have_sigmoid``,
    ``sigmoid`` holds s(x(k)) from the forward.
    """
    steps, batch, n_input = inputs.shape
    n = weight.shape[0]
    size = batch * n
    a = np.empty(n, dtype=z.dtype)
    for i in range(n):
        a[i] = (1.0 / tau[i]) * dt  # as torch evaluates dt / tau
    a_flat = _tile(a, batch, z.dtype)
    one_minus_a_flat = _tile(1.0 - a, batch, z.dtype)
    grad_a_flat = np.zeros(size, dtype=np.float64)
    external = np.zeros(size, dtype=z.dtype)  # I(k) on the input neurons, 0 elsewhere
    sig = np.empty(size, dtype=np.float64)
    dsig = np.empty(size, dtype=np.float64)
    bits = np.empty((2, size), dtype=np.int64)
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
    for k in range(steps - 1, -1, -1):
        if have_outputs:  # z(k+1) gets e(k+1)
            for b in range(batch):
                for i in range(output_start, n):
                    z[b, i] += grad_outputs[k, b, i - output_start]
        if use_threshold:
            _normalise_rows(z, threshold)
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
                sig[m] = scale * s_in[m]
            for m in range(size):
                dsig[m] = sig[m] * (1.0 - s_in[m])
        else:
            _sigma(pre_flat[k], sig, dsig, code, scale, bits, True)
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
        _normalise_rows(z, threshold)
    for i in range(n):  # (2.21)
        grad_a = 0.0
        for b in range(batch):
            grad_a += grad_a_flat[b * n + i]
        grad_tau[i] = -grad_a * dt / (tau[i] * tau[i])


def _backward_loop(weight, tau, dt, inputs, states, pre_activations, sigmoid, have_sigmoid,
                   grad_outputs, have_outputs, output_start, code, scale, threshold,
                   use_threshold, normalise_initial, chunk, z, grad_weight, grad_tau, grad_inputs):
    """K networks, one after the other (each exactly as it would run alone)."""
    for j in prange(weight.shape[0]):
        _backward_network(weight[j], tau[j], dt, inputs[:, j], states[j], pre_activations[j],
                          sigmoid[j], have_sigmoid, grad_outputs[:, j], have_outputs, output_start,
                          code, scale, threshold, use_threshold, normalise_initial, chunk, z[j],
                          grad_weight[j], grad_tau[j], grad_inputs[:, j])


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


# Helpers inlined into their callers (numba IR level), so that the arrays they take cost
# no reference counting per call inside the time loops.
_INLINE = ("_exp_neg", "_sigma", "_normalise", "_normalise_rows", "_gemm")


def _kernels():
    """The compiled loops, or None where numba or its BLAS is missing (compiled lazily, once)."""
    compiled = _state["compiled"]
    if compiled is not None or _state["import_failed"]:
        return compiled
    with _lock:
        if _state["compiled"] is None and not _state["import_failed"]:
            _load()
    return _state["compiled"]


def _load():
    try:
        _compile_lazily()
    except Exception:  # numba or scipy missing or broken: the torch loops take over
        _state["compiled"], _state["import_failed"] = None, True


def _compile_lazily():
    import llvmlite.binding
    import numba
    import scipy.linalg.cython_blas  # noqa: F401  (the BLAS of _gemm)
    from numba.extending import get_cython_function_address

    if sys.byteorder != "little":  # _gemm_args packs characters into an int32
        raise ImportError("the compiled loops assume a little-endian machine")
    module = globals()
    module["prange"] = numba.prange
    for name, routine in (("_blas_dgemm", "dgemm"), ("_blas_sgemm", "sgemm")):
        symbol = "leakyrnn_" + routine  # resolved by name, so the cached machine code stays valid
        llvmlite.binding.add_symbol(symbol, get_cython_function_address("scipy.linalg.cython_blas", routine))
        module[name] = numba.types.ExternalFunction(symbol, numba.types.void(*[numba.types.voidptr] * 13))
    options = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
    for name in ("_exp_neg", "_sigma", "_normalise", "_normalise_rows", "_tile", "_gemm_args", "_gemm",
                 "_forward_network", "_backward_network"):
        function = module[name]
        if not isinstance(function, numba.core.registry.CPUDispatcher):
            inline = {"inline": "always"} if name in _INLINE else {}
            module[name] = numba.njit(**options, **inline)(function)
    compiled = {name: numba.njit(**options)(module[name])
                for name in ("_forward_loop", "_backward_loop", "_squared_errors_loop",
                             "_error_gradients_loop")}
    _state["compiled"] = compiled


def _probe(out):
    for j in prange(out.shape[0]):
        out[j] = j


def _parallel_loops():
    """The batched loops compiled with ``parallel=True``, splitting the networks over numba's
    threads, or None where numba's threading layer is not safe to enter from several
    threads at once (its "workqueue" layer, without OpenMP or TBB); compiled on first use."""
    if "loops" not in _parallel:
        with _lock:
            if "loops" not in _parallel:
                import numba

                numba.njit(parallel=True)(_probe)(np.zeros(2))  # picks numba's threading layer
                loops = None
                if numba.threading_layer() in ("omp", "tbb"):
                    options = dict(parallel=True, cache=True, nogil=True, error_model="numpy",
                                   fastmath={"contract"})
                    loops = {name: numba.njit(**options)(_renamed(globals()[name], name + "_parallel"))
                             for name in _NETWORK_AXES}
                _parallel["loops"] = loops
    return _parallel["loops"]


_parallel: dict = {}


def _renamed(function, name: str):
    """``function`` under another name: numba's on-disk cache tells functions apart by name
    (and line), so the parallel compilation of a loop must not carry the serial one's."""
    copy = types.FunctionType(function.__code__, function.__globals__, name, function.__defaults__,
                              function.__closure__)
    copy.__qualname__ = name
    return copy


# The network axis of every argument of the batched loops (None: shared by all networks).
# K networks are independent, so a call splits them over up to get_num_threads() threads
# (the loops release the GIL); each network runs exactly as it would alone.  Not torch's
# thread count: torch's OpenMP threads spin after each op and would compete with these.
_NETWORK_AXES = {
    "_forward_loop": (0, 0, 1, 0, 0, None, 0, None, None, None),
    "_backward_loop": (0, 0, None, 1, 0, 0, 0, None, 1, None, None, None, None, None, None, None, None,
                       0, 0, 0, 1),
}


class _Workers:
    """``count`` daemon threads running the shares they are handed (the calling thread takes one too).

    Plain threads and ``queue.SimpleQueue`` (a hand-over costs ~5 µs) rather than a
    ``ThreadPoolExecutor``, whose futures cost ~85 µs per round trip here — at K = 24
    figure-8 networks a tenth of a whole batched forward.
    """

    def __init__(self, count: int):
        self.count = count
        self.tasks = queue.SimpleQueue()
        for index in range(count):
            threading.Thread(target=self._serve, name=f"leakyrnn-kernels-{index}", daemon=True).start()

    def _serve(self) -> None:
        while (task := self.tasks.get()) is not None:
            function, args, replies = task
            try:
                function(*args)
                replies.put(None)
            except BaseException as error:  # handed to the caller, which raises it
                replies.put(error)

    def run(self, function, shares) -> None:
        """``function(*share)`` for every share, the first on this thread; raise what any raised."""
        replies = queue.SimpleQueue()
        for share in shares[1:]:
            self.tasks.put((function, share, replies))
        errors = []
        try:
            function(*shares[0])
        except BaseException as error:
            errors.append(error)
        errors += [error for error in (replies.get() for _ in shares[1:]) if error is not None]
        if errors:
            raise errors[0]

    def stop(self) -> None:
        for _ in range(self.count):
            self.tasks.put(None)


_workers: dict[int, _Workers] = {}  # at most one entry: threads → its workers


def _workers_for(threads: int) -> _Workers:
    if threads not in _workers:
        for old in _workers.values():
            old.stop()
        _workers.clear()
        _workers[threads] = _Workers(threads - 1)
    return _workers[threads]


def _networks(array, axis, first, last):
    if axis is None:
        return array
    return array[first:last] if axis == 0 else array[:, first:last]


def _call(function, name, args) -> None:
    """``function(*args)``, its K networks split over up to :func:`get_num_threads` threads.

    The split runs on numba's own threads (OpenMP or TBB; a hand-over costs a few µs)
    where its threading layer allows, else on :class:`_Workers`.
    """
    axes = _NETWORK_AXES.get(name)
    count = args[0].shape[0]  # K: every batched loop takes the weights first
    threads = min(count, _state["threads"]) if axes else 1
    if threads <= 1:
        function(*args)
        return
    parallel = _parallel_loops() if _state["numba_threads"] else None
    if parallel is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        parallel[name](*args)
        return
    bounds = [count * share // threads for share in range(threads + 1)]
    shares = [[_networks(arg, axis, bounds[t], bounds[t + 1]) for arg, axis in zip(args, axes)]
              for t in range(threads)]
    with _lock:
        workers = _workers_for(threads)
    workers.run(function, shares)


def _run(name, *args) -> bool:
    """Run compiled loop ``name``; False (and the kernels off for good) if numba fails to compile it."""
    compiled = _kernels()
    if compiled is None:
        return False
    try:
        _call(compiled[name], name, args)
    except Exception as error:
        from numba.core.errors import NumbaError

        if not isinstance(error, NumbaError):
            raise
        warnings.warn(f"leakyrnn: the compiled loops failed to build ({type(error).__name__}); "
                      "using the torch loops instead", RuntimeWarning, stacklevel=3)
        _state["compiled"], _state["import_failed"] = None, True
        return False
    return True


# --------------------------------------------------------------------------- wrappers
# The loops take K networks with their data in "kernel layout": y, x and s(x) as
# (K, T(+1), B, N), C-contiguous, so that each network's trajectory is one block (the
# dW product of a block of steps reads it in place); inputs and errors stay in the
# callers' (T, K, B, ·) layout and are read entry by entry.  The wrappers hand the
# (K, T(+1), B, N) tensors back as (T(+1), K, B, N) views, the layout of the torch loops.

def _array(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().contiguous().numpy()


def _kernel_layout(tensor: torch.Tensor) -> np.ndarray:
    """A (T, K, B, N) tensor as the (K, T, B, N) C-contiguous array (no copy for the wrappers' own)."""
    return _array(tensor.transpose(0, 1))


def _per_network(values, shape, dtype) -> np.ndarray:
    """``values`` (a tensor or number, broadcastable to ``shape`` = (K, N)) as a contiguous array."""
    values = torch.as_tensor(values).detach()
    if values.dtype != dtype:
        values = values.to(dtype)
    if tuple(values.shape) != shape:
        values = torch.broadcast_to(values, shape)
    return values.contiguous().numpy()


def _usable(tensors, dtype) -> bool:
    """All on CPU with ``dtype``, and no graph to build (as in a backward with create_graph)."""
    if not all(t.device.type == "cpu" and t.dtype == dtype for t in tensors):
        return False
    return not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))


# The trajectories (K, T+1, B, N) and s(x) or x of a forward live in buffers that are
# reused once no tensor refers to them any more.  A fresh buffer of that size costs a
# page fault on its first touch of every page (and the kernel's zeroing of it), which
# for a batch of K networks is as much as the loop's arithmetic.  numpy allocates them,
# with transparent huge pages where the system offers them.
_POOL_SIZE = 6
_pool: list = []  # [buffer, weak reference to the array handed out of it, or None]


def _empty(shape, dtype: torch.dtype) -> torch.Tensor:
    """An uninitialised C-contiguous tensor, from a pooled buffer nobody uses any more if one fits."""
    np_dtype = np.float64 if dtype == torch.float64 else np.float32
    nbytes = math.prod(shape) * np.dtype(np_dtype).itemsize
    with _lock:
        free = [index for index, entry in enumerate(_pool) if entry[1] is None or entry[1]() is None]
        fits = [index for index in free if _pool[index][0].nbytes == nbytes]
        if fits:
            entry = _pool[fits[0]]
        else:
            if len(_pool) >= _POOL_SIZE and free:
                del _pool[free[0]]
            entry = [np.empty(nbytes, dtype=np.uint8), None]
            if len(_pool) < _POOL_SIZE:
                _pool.append(entry)
        array = entry[0].view(np_dtype).reshape(shape)
        entry[1] = weakref.ref(array)  # dies with the last tensor on it (torch.from_numpy holds it)
    return torch.from_numpy(array)


# The forward keeps s(x) of a sigmoid for the backward up to this size (beyond it, the
# backward evaluates the exp again rather than hold another (T, K, B, N) tensor).
_SAVE_MAX_BYTES = 256 << 20


def _forward(weight, a, inputs, y0, activation, keep):
    """(states, pre_activations, saved) from the compiled loop, or None if it cannot run.

    ``keep``: "pre" keeps every x(k); "sigmoid" keeps s(x(k)) of a sigmoid instead (x(k)
    for the other activations, or past ``_SAVE_MAX_BYTES``); None keeps neither.
    """
    a = torch.as_tensor(a)
    if (not supports(weight, activation) or weight.dim() != 3 or inputs.dim() != 4 or y0.dim() != 3
            or not _usable((weight, a, inputs, y0), weight.dtype)):
        return None
    steps, count, batch = inputs.shape[:3]
    n = weight.shape[-1]
    code = _CODES[activation.name]
    keep_sigmoid = (keep == "sigmoid" and code == _SIGMOID and _state["save_sigmoid"]
                    and steps * count * batch * n * weight.element_size() <= _SAVE_MAX_BYTES)
    keep_pre = keep == "pre" or (keep == "sigmoid" and not keep_sigmoid)
    states = _empty((count, steps + 1, batch, n), weight.dtype)
    # x(k) not kept goes to a one-step scratch.
    pre_activations = (_empty((count, steps, batch, n), weight.dtype) if keep_pre
                       else inputs.new_empty(count, 1, batch, n))
    saved = _empty((count, steps, batch, n), weight.dtype) if keep_sigmoid else None
    states[:, 0] = y0
    if steps > 0 and batch > 0 and not _run(
            "_forward_loop", _array(weight.transpose(1, 2)),
            _per_network(a, (count, n), weight.dtype), _array(inputs), states.numpy(),
            pre_activations.numpy(), keep_pre,
            (pre_activations if saved is None else saved).numpy(), keep_sigmoid, code,
            float(activation.scale)):
        return None
    pre_activations = pre_activations.transpose(0, 1) if keep_pre else None
    return states.transpose(0, 1), pre_activations, None if saved is None else saved.transpose(0, 1)


def euler_forward(weight, a, inputs, y0, activation):
    """The kernel version of :func:`leakyrnn.functional.euler_forward` (same arguments and results)."""
    result = _forward(weight, a, inputs, y0, activation, keep="pre")
    if result is None:
        from . import functional

        return functional.euler_forward(weight, a, inputs, y0, activation)
    return result[:2]


def euler_states(weight, a, inputs, y0, activation):
    """Only the states y(0..T) (T+1, K, B, N) of :func:`euler_forward` (a forward that no backward
    follows), or None when the kernels cannot take the call."""
    result = _forward(weight, a, inputs, y0, activation, keep=None)
    return None if result is None else result[0]


def bptt_forward(weight, a, inputs, y0, activation):
    """:func:`euler_forward` plus what :func:`bptt_backward` reuses: ``(states, pre_activations, saved)``.

    ``saved`` is s(x(k)) = 1 / (1 + e^-x(k)) (T, K, B, N) for the sigmoids (the backward
    then needs no exp), None otherwise.  With ``saved``, ``pre_activations`` is None (it
    would be a third (T, K, B, N) tensor the backward never reads); a backward that needs
    it after all (:mod:`leakyrnn.functional`'s generic one) recomputes x(k) = W y(k) from
    the states.  Returns None when the kernels cannot take the call (see :func:`supports`).
    """
    return _forward(weight, a, inputs, y0, activation, keep="sigmoid")


# Steps per dW block: the block's GEMM (N x rows x N) stays under OpenBLAS's threading
# threshold (M·N·K <= 65536 · 4), so the BLAS never wakes threads for it (which costs far
# more than it saves at these sizes), and the block's δ stay in cache.  Measured at the
# figure-8 width, 10 steps a block (10^5) beat 20 (2·10^5) by 6 % and 5 by 2 %.
_BLOCK_MNK = 100_000


def bptt_backward(weight, tau, inputs, states, pre_activations, saved, grad_outputs, grad_final,
                  output_start, dt, activation, threshold, normalise_initial=True):
    """The whole backward of :class:`~leakyrnn.functional.LeakyIntegratorBPTT` in one kernel pass.

    K networks: ``weight`` (K, N, N), ``tau`` (K, N), ``inputs`` (T, K, B, n_input), and
    ``states``, ``pre_activations``, ``saved`` as :func:`bptt_forward` returned them.
    ``grad_outputs`` (T, K, B, N - output_start) is ∂L/∂y(1..T) of the neurons
    ``output_start:``, ``grad_final`` (K, B, N) is ∂L/∂y(T); either may be None.  With
    ``normalise_initial`` false, grad_y0 is z(0) before (4.9).  Returns
    ``(grad_weight, grad_tau, grad_inputs, grad_y0)``, equal to what the generic backward
    computes, or None when the kernels cannot take the call (then the caller runs the
    generic backward).
    """
    steps, count, batch = inputs.shape[:3]
    n = weight.shape[-1]
    errors = [t for t in (grad_outputs, grad_final) if t is not None]
    if (not supports(weight, activation) or weight.dim() != 3 or steps == 0
            or not _usable((weight, tau, inputs, states, *errors), weight.dtype)):
        return None
    dtype = weight.dtype
    have_saved = saved is not None and _usable((saved,), dtype)
    if pre_activations is None:
        if not have_saved:
            return None
        pre_activations = saved  # not read: s(x) is all the backward needs
    elif not _usable((pre_activations,), dtype):
        return None
    grad_weight = weight.new_empty(count, n, n)
    grad_tau = weight.new_empty(count, n)
    grad_inputs = inputs.new_empty(inputs.shape)
    if grad_final is None:
        z = weight.new_zeros(count, batch, n)
    else:
        z = grad_final.clone(memory_format=torch.contiguous_format)
    if batch == 0:
        return weight.new_zeros(count, n, n), weight.new_zeros(count, n), grad_inputs, z
    chunk = max(1, min(steps, _BLOCK_MNK // (batch * n * n)))
    pre_activations = _kernel_layout(pre_activations)
    if not _run("_backward_loop", _array(weight), _per_network(tau, (count, n), dtype), float(dt),
                _array(inputs), _kernel_layout(states), pre_activations,
                _kernel_layout(saved) if have_saved else pre_activations, have_saved,
                _array(inputs if grad_outputs is None else grad_outputs), grad_outputs is not None,
                output_start, _CODES[activation.name], float(activation.scale),
                0.0 if threshold is None else float(threshold), threshold is not None,
                bool(normalise_initial), chunk,
                z.numpy(), grad_weight.numpy(), grad_tau.numpy(), grad_inputs.numpy()):
        return None
    return grad_weight, grad_tau, grad_inputs, z


# The error (2.16) of :func:`leakyrnn.loss.pattern_errors` and its derivative: one compiled
# pass each over the (T, K, B, n) outputs instead of half a dozen torch passes (a tenth
# of a training epoch at the chapter-4 size).  Both return None where they cannot run.

def _loss_usable(outputs, targets) -> bool:
    return (enabled() and outputs.dim() == 4 and targets.dim() == 4 and outputs.dtype in _DTYPES
            and _usable((outputs, targets), outputs.dtype) and _kernels() is not None)


def squared_errors(outputs, targets, dt):
    """(2.16) per pattern (K, B) of ``outputs`` (T, K, B, n) against ``targets`` (T, K or 1, B, n)."""
    if not _loss_usable(outputs, targets):
        return None
    errors = outputs.new_empty(outputs.shape[1:3])
    ok = _run("_squared_errors_loop", outputs.detach().numpy(), targets.detach().numpy(), float(dt),
              errors.numpy())
    return errors if ok else None


def error_gradients(outputs, targets, dt, grad_errors):
    """∂L/∂outputs (T, K, B, n) of L with ∂L/∂E = ``grad_errors`` (K, B), E of :func:`squared_errors`."""
    if not (_loss_usable(outputs, targets) and _usable((grad_errors,), outputs.dtype)):
        return None
    grad_outputs = outputs.new_empty(outputs.shape)
    ok = _run("_error_gradients_loop", outputs.detach().numpy(), targets.detach().numpy(), float(dt),
              grad_errors.detach().numpy(), grad_outputs.numpy())
    return grad_outputs if ok else None
