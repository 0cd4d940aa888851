"""BLAS ?gemm called by address from inside the compiled loops.

scipy's cython_blas (the BLAS numba's np.dot calls too), by address: np.dot inside a
time loop costs a view, shape checks and reference counts per call, which at N = 16 is
as much as the product itself.  :func:`bind` registers the addresses as the symbols
below and declares them as numba external functions (the compiler calls it first).
"""

from __future__ import annotations

import sys

import numpy as np

_blas_dgemm = _blas_sgemm = None  # numba ExternalFunctions, set by bind()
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



def bind() -> None:
    """Declare scipy's dgemm and sgemm as the numba external functions ``_blas_dgemm``, ``_blas_sgemm``."""
    import llvmlite.binding
    import numba
    import scipy.linalg.cython_blas  # noqa: F401  (the BLAS of _gemm)
    from numba.extending import get_cython_function_address

    if sys.byteorder != "little":  # _gemm_args packs characters into an int32
        raise ImportError("the compiled loops assume a little-endian machine")
    module = globals()
    for name, routine in (("_blas_dgemm", "dgemm"), ("_blas_sgemm", "sgemm")):
        symbol = "leakyrnn_" + routine  # resolved by name, so the cached machine code stays valid
        llvmlite.binding.add_symbol(symbol, get_cython_function_address("scipy.linalg.cython_blas", routine))
        module[name] = numba.types.ExternalFunction(symbol, numba.types.void(*[numba.types.voidptr] * 13))
