"""Elementwise helpers of the compiled loops: a vectorisable exp, σ and σ', the normalisation (4.9).

Plain Python functions, compiled (and inlined into the loops) by
:mod:`leakyrnn.kernels.compiler`.  "Flat" arrays are the B·N entries of one step.
Each compiles once per float type and computes in that type (no float64 constant or
scratch in a float32 loop, so float32 fills twice the SIMD lanes).  IEEE arithmetic
with one liberty, fastmath's ``contract`` (FMA); the exp is within 1 ulp of the exact
value (Cody-Waite reduction and a Taylor polynomial of degree 13 in float64, 7 in float32).
"""

from __future__ import annotations

import math

import numpy as np

# Activation codes inside the kernels.
SIGMOID, LINEAR, RELU = 0, 1, 2
CODES = {"sigmoid": SIGMOID, "scaled_sigmoid": SIGMOID, "linear": LINEAR, "relu": RELU}

# The constants of the exp below, per float type: (log2 e, ln 2 split in a high and a low
# part, the clamp of the argument that keeps 2^n of two normal factors, the arguments
# above which exp overflows and below which it underflows to 0, the mantissa bits and
# exponent bias of the format), and the Taylor coefficients 1/d!, ..., 1/2, 1, 1 (Horner).
# float64: fdlibm's split of ln 2 (n · high is exact for |n| < 2^20), degree 13;
# float32: Cephes's split, degree 7 (its remainder, 0.35^8 / 8!, is 0.1 ulp).
_EXP_CONSTANTS = {
    np.dtype(np.float64): ((1.4426950408889634, 6.93147180369123816490e-01, 1.90821492927058770002e-10,
                            710.0, -746.0, 709.782712893384, -745.1332191019412, 52, 1023),
                           tuple(1.0 / math.factorial(d) for d in range(13, 1, -1)) + (1.0, 1.0)),
    np.dtype(np.float32): (tuple(np.float32(c) for c in (1.4426950408889634, 0.693359375, -2.12194440e-4,
                                                          89.0, -105.0, 88.72284, -103.97208))
                           + (np.int32(23), np.int32(127)),
                           tuple(np.float32(1.0 / math.factorial(d)) for d in range(7, 1, -1))
                           + (np.float32(1.0), np.float32(1.0))),
}
_INTEGERS = {np.dtype(np.float64): np.int64, np.dtype(np.float32): np.int32}


def _exp_constants(like):
    """The constants of :func:`_exp_neg` for the dtype of the array ``like`` (compiled, a
    constant chosen by the type; see :mod:`leakyrnn.kernels.compiler`)."""
    return _EXP_CONSTANTS[like.dtype]


def _as_integers(array):
    """``array``'s memory as the signed integers of its width: float64 as int64, float32 as int32."""
    return array.view(_INTEGERS[array.dtype])


def _exp_neg(x, out, scratch):
    """out[m] = exp(-x[m]), in the dtype of ``out`` (float32 or float64; ``scratch`` of that dtype, (2, size)).

    Vectorisable, within ~1 ulp over the whole range (subnormal results included):
    -x = n ln 2 + t, |t| <= ln 2 / 2, exp(t) by a Taylor polynomial, and
    2^n = 2^n1 · 2^n2 built from exponent bits (two factors keep each one normal).
    """
    (log2e, ln2_hi, ln2_lo, clamp_high, clamp_low, exp_max, exp_min, mantissa, bias), taylor = _exp_constants(out)
    real = out.dtype.type
    zero, half, infinity = real(0.0), real(0.5), real(math.inf)
    bits = _as_integers(scratch)
    integer = bits.dtype.type
    size = x.shape[0]
    for m in range(size):
        v = -x[m]
        w = v
        if w > clamp_high:
            w = clamp_high
        if w < clamp_low:
            w = clamp_low
        if w != w:
            w = zero  # NaN: any n will do, t carries the NaN
        fn = np.floor(w * log2e + half)
        t = (v - fn * ln2_hi) - fn * ln2_lo
        p = taylor[0]
        for c in taylor[1:]:
            p = p * t + c
        out[m] = p
        n = integer(fn)
        n1 = n >> 1
        bits[0, m] = (n1 + bias) << mantissa  # the bits of 2^n1, n1 = floor(n / 2)
        bits[1, m] = (n - n1 + bias) << mantissa  # the bits of 2^n2, n2 = n - n1
    first = scratch[0]
    second = scratch[1]
    for m in range(size):
        v = -x[m]
        e = (out[m] * first[m]) * second[m]
        if v > exp_max:
            e = infinity
        if v < exp_min:
            e = zero
        out[m] = e


def _sigma(x, sig, dsig, code, scale, scratch, derivative):
    """sig = σ(x) and, if ``derivative``, dsig = σ'(x), as the torch activations compute them
    (in the dtype of ``sig``; ``scale`` already of that dtype)."""
    size = x.shape[0]
    real = sig.dtype.type
    zero, one = real(0.0), real(1.0)
    if code == 0:  # sigmoid: gain · s, gain · s · (1 - s), s = 1 / (1 + e^-x)
        _exp_neg(x, sig, scratch)
        if derivative:
            for m in range(size):
                s = one / (one + sig[m])
                sig[m] = scale * s
                dsig[m] = scale * s * (one - s)
        else:
            for m in range(size):
                sig[m] = scale * (one / (one + sig[m]))
    elif code == 1:  # linear
        for m in range(size):
            sig[m] = scale * x[m]
        if derivative:
            for m in range(size):
                dsig[m] = scale
    else:  # relu, σ'(0) = 0; NaN propagates as in torch.relu
        for m in range(size):
            xm = x[m]
            sig[m] = zero if xm <= zero else xm
        if derivative:
            for m in range(size):
                dsig[m] = one if x[m] > zero else zero


def _normalise_rows(z, threshold, norms):
    """(4.9) on every pattern (row) of z (B, N): z_b ← z_b · min(threshold / ‖z_b‖, 1), NaN
    propagating as in torch.clamp; ``threshold`` of z's dtype, ``norms`` a (B,) scratch of it.

    The B sums of squares run side by side (independent chains the CPU overlaps), each
    in its row's order i = 0 .. N-1, as one row alone would sum them.
    """
    batch, size = z.shape
    for b in range(batch):
        norms[b] = 0.0
    for i in range(size):
        for b in range(batch):
            norms[b] += z[b, i] * z[b, i]
    for b in range(batch):
        factor = threshold / math.sqrt(norms[b])
        if not factor >= 1.0:
            for i in range(size):
                z[b, i] *= factor


def _tile(vector, batch, dtype):
    """(B·N,) copies of the (N,) ``vector`` for every pattern, matching a flat (B, N) step."""
    n = vector.shape[0]
    flat = np.empty(batch * n, dtype=dtype)
    for b in range(batch):
        for i in range(n):
            flat[b * n + i] = vector[i]
    return flat

