"""Elementwise helpers of the compiled loops: a vectorisable exp, σ and σ', the normalisation (4.9).

Plain Python functions, compiled (and inlined into the loops) by
:mod:`leakyrnn.kernels.compiler`.  "Flat" arrays are the B·N entries of one step.
IEEE arithmetic with one liberty, fastmath's ``contract`` (FMA); the exp is within
1 ulp of the exact value (Cody-Waite reduction and a degree-13 Taylor polynomial).
"""

from __future__ import annotations

import math

import numpy as np

# Activation codes inside the kernels.
SIGMOID, LINEAR, RELU = 0, 1, 2
CODES = {"sigmoid": SIGMOID, "scaled_sigmoid": SIGMOID, "linear": LINEAR, "relu": RELU}

# Constants of the exp below (fdlibm's split of ln 2: n * _LN2_HI is exact for |n| < 2^20).
_LOG2E = 1.4426950408889634
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_EXP_MAX = 709.782712893384   # exp overflows above
_EXP_MIN = -745.1332191019412  # exp underflows to 0 below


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

