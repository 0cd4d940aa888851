"""Compiled CPU time loops (numba) for :mod:`leakyrnn.engine`.

The Euler recursion (2.12)-(2.14) and the adjoint recursion (2.19) are sequential
loops over T steps of tiny (B, N) matrix products.  As torch ops every step costs
several microseconds of dispatch while its arithmetic is a fraction of one.  Here
the loops run as numba-compiled functions on numpy views of the (contiguous, CPU)
torch tensors: one BLAS call per step for the (B, N) x (N, N) product, and the
elementwise work in flat loops that LLVM vectorises.  One thread per network; every
BLAS call stays below OpenBLAS's threading threshold at the thesis's sizes.

The package, one subject a module:

- :mod:`.switches` — on/off (``LEAKYRNN_DISABLE_KERNEL=1``, :func:`set_enabled`,
  :func:`disabled`) and the thread count (:func:`set_num_threads`, ``LEAKYRNN_THREADS``);
- :mod:`.compiler` — lazy compilation (nothing at import, numba not even imported;
  ``cache=True`` keeps the machine code on disk);
- :mod:`.workers` — running a loop with its K networks split over threads;
- :mod:`.buffers` — tensors as arrays, and the pool the forward's trajectories live in;
- :mod:`.blas` — ?gemm by address; :mod:`.elementwise` — exp, σ, σ', (4.9), per float type;
- :mod:`.rnn_loops`, :mod:`.rnn` — the RNN loops and their torch face;
- :mod:`.loss_loops`, :mod:`.loss` — the loss loops (2.16) and their torch face.

IEEE arithmetic, in the torch loops' order except inside the BLAS products and the
sums (where torch's own order is its BLAS's too), with one liberty: fastmath's
``contract`` flag lets LLVM fuse a multiply and an add into one FMA.  float64 results
agree with the torch loops to ~1e-15 relative.  A float32 call computes in float32
throughout (twice float64's SIMD lanes; its own exp), within a few float32 ulps of
float64 on the same numbers at the thesis's sizes (tests/test_float32.py).
"""

from .compiler import available
from .compiler import compiled_loops as _kernels  # noqa: F401  (the tests reach these internals)
from .compiler import parallel_loops as _parallel_loops  # noqa: F401
from .elementwise import _exp_neg  # noqa: F401
from .loss import error_gradients, squared_errors
from .rnn import bptt_backward, bptt_forward, euler_forward, euler_states, keeps_sigmoid, supports, takes
from .switches import disabled, enabled, get_num_threads, set_enabled, set_num_threads
from .switches import state as _state  # noqa: F401
from .workers import _workers, _workers_for  # noqa: F401

__all__ = ["supports", "takes", "keeps_sigmoid", "euler_forward", "euler_states", "bptt_forward", "bptt_backward",
           "squared_errors", "error_gradients", "available", "enabled", "set_enabled", "disabled",
           "set_num_threads", "get_num_threads"]
