"""Compiling the loops: numba, lazily, once per process (``cache=True`` keeps the machine code on disk).

Nothing is compiled at import, and numba is not even imported: the first call compiles
(a few seconds).  The helpers are compiled first and bound in every module of
:mod:`leakyrnn.kernels` that holds them, so that the loops calling them as globals see
the compiled versions.  Options: ``nogil`` (the loops run on several threads),
``error_model="numpy"`` and fastmath's ``contract`` flag only (FMA; no reassociation,
no assumptions about NaN or infinity).

numba keys each cached loop on its own file's timestamp, not on the helpers inlined into
it from the package's other files: :func:`drop_stale_cache` drops the cache index where
any kernel source changed since it was written, so an edited helper never runs as its
old machine code.
"""

from __future__ import annotations

import hashlib
import sys
import types
from pathlib import Path

import numpy as np

from ..checkpoint import atomic_writer
from . import blas, elementwise, epoch_loops, loss_loops, rnn_loops
from .switches import lock, state

# Helpers inlined into their callers (numba IR level), so that the arrays they take cost
# no reference counting per call inside the time loops.
_INLINE = ("_exp_neg", "_sigma", "_normalise_rows", "_gemm", "_prefetch_rows")
_HELPERS = ((elementwise, ("_exp_neg", "_sigma", "_normalise_rows", "_tile")),
            (blas, ("_gemm_args", "_gemm")),
            (rnn_loops, rnn_loops.HELPERS), (epoch_loops, epoch_loops.HELPERS))
_LOOPS = ((rnn_loops, rnn_loops.LOOPS), (loss_loops, loss_loops.LOOPS), (epoch_loops, epoch_loops.LOOPS))
_BATCHED = (rnn_loops, epoch_loops)  # the modules whose loops split their networks over threads (NETWORK_AXES)
_OPTIONS = dict(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})

prange = range  # numba.prange once imported (for _probe)

# The modules whose code the compiled loops carry, and the file beside numba's cache that
# records their sources' digest.
_SOURCES = (blas, elementwise, epoch_loops, loss_loops, rnn_loops, sys.modules[__name__])
_STAMP = "leakyrnn-kernels.sha256"


def available() -> bool:
    """True when numba (with its BLAS) imports, i.e. the kernels can be compiled at all."""
    return compiled_loops() is not None


def compiled_loops():
    """name → compiled loop, or None where numba or its BLAS is missing (compiled lazily, once)."""
    compiled = state["compiled"]
    if compiled is not None or state["import_failed"]:
        return compiled
    with lock:
        if state["compiled"] is None and not state["import_failed"]:
            try:
                _compile()
            except Exception:  # numba or scipy missing or broken: the torch loops take over
                state["compiled"], state["import_failed"] = None, True
    return state["compiled"]


def _bind_everywhere(function, compiled) -> None:
    """Put ``compiled`` in place of ``function`` in every module of the package that holds it."""
    for name, module in list(sys.modules.items()):
        if module is not None and (name == __package__ or name.startswith(__package__ + ".")):
            for attribute, value in list(vars(module).items()):
                if value is function:
                    setattr(module, attribute, compiled)


def _typed_by_dtype() -> None:
    """The helpers that pick by the float type at compile time: :func:`~.elementwise._exp_constants`
    (the constants of that type, as one constant of the machine code) and
    :func:`~.elementwise._as_integers` (the view as the integers of that width)."""
    from numba.extending import overload
    from numba.np.numpy_support import as_dtype

    @overload(elementwise._exp_constants)
    def _exp_constants(like):
        constants = elementwise._EXP_CONSTANTS[as_dtype(like.dtype)]
        return lambda like: constants

    @overload(elementwise._as_integers)
    def _as_integers(array):
        integer = elementwise._INTEGERS[as_dtype(array.dtype)]
        return lambda array: array.view(integer)


def _prefetch() -> None:
    """:func:`~.rnn_loops._prefetch` as LLVM's ``llvm.prefetch`` (a read, kept in every cache level)."""
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic, overload

    @intrinsic
    def llvm_prefetch(typingctx, address):
        def codegen(context, builder, signature, args):
            pointer = builder.inttoptr(args[0], ir.IntType(8).as_pointer())
            flag = ir.IntType(32)
            function = cgutils.get_or_insert_function(
                builder.module, ir.FunctionType(ir.VoidType(), [pointer.type, flag, flag, flag]), "llvm.prefetch.p0")
            builder.call(function, [pointer, flag(0), flag(3), flag(1)])  # read, high locality, data
            return context.get_dummy_value()
        return types.void(types.intp), codegen

    @overload(rnn_loops._prefetch)
    def _prefetch(address):
        return lambda address: llvm_prefetch(address)


def sources_digest() -> str:
    """sha256 of the kernel sources (the files of ``_SOURCES``), the key of the cached machine code."""
    digest = hashlib.sha256()
    for module in _SOURCES:
        digest.update(Path(module.__file__).read_bytes())
    return digest.hexdigest()


def drop_stale_cache(directory: Path, digest: str) -> None:
    """Remove the kernels' numba cache index files in ``directory`` unless its stamp says they were
    written from sources with ``digest``; then stamp it with ``digest``.

    Without an index numba compiles afresh and writes a new one.  Nothing else in the
    directory is touched; a directory that cannot be written is left as it is.
    """
    stamp = directory / _STAMP
    prefixes = {Path(module.__file__).stem for module in _SOURCES}
    try:
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for index in directory.glob("*.nbi"):
            if index.name.split(".")[0] in prefixes:
                index.unlink(missing_ok=True)
        with atomic_writer(stamp) as file:
            file.write(digest.encode())
    except OSError:
        pass


def _cache_directory() -> Path:
    """Where numba keeps the loops' machine code (its own choice: beside the sources, or user-wide)."""
    from numba.core.caching import CompileResultCacheImpl

    return Path(CompileResultCacheImpl(rnn_loops._forward_loop).locator.get_cache_path())


def _compile() -> None:
    import numba

    drop_stale_cache(_cache_directory(), sources_digest())
    blas.bind()
    _typed_by_dtype()
    _prefetch()
    for module in (*_BATCHED, sys.modules[__name__]):
        module.prange = numba.prange
    for module, names in _HELPERS:
        for name in names:
            function = getattr(module, name)
            if not isinstance(function, numba.core.registry.CPUDispatcher):
                inline = {"inline": "always"} if name in _INLINE else {}
                _bind_everywhere(function, numba.njit(**_OPTIONS, **inline)(function))
    state["compiled"] = {name: numba.njit(**_OPTIONS)(getattr(module, name))
                         for module, names in _LOOPS for name in names}


def _probe(out):
    for j in prange(out.shape[0]):
        out[j] = j


_parallel: dict = {}


def parallel_loops():
    """The batched RNN loops compiled with ``parallel=True``, splitting the networks over numba's
    threads, or None where numba's threading layer is not safe to enter from several
    threads at once (its "workqueue" layer, without OpenMP or TBB); compiled on first use."""
    if "loops" not in _parallel:
        with lock:
            if "loops" not in _parallel:
                import numba

                numba.njit(parallel=True)(_probe)(np.zeros(2))  # picks numba's threading layer
                loops = None
                if numba.threading_layer() in ("omp", "tbb"):
                    options = dict(_OPTIONS, parallel=True)
                    loops = {name: numba.njit(**options)(_renamed(getattr(module, name), name + "_parallel"))
                             for module in _BATCHED for name in module.NETWORK_AXES}
                _parallel["loops"] = loops
    return _parallel["loops"]


def _renamed(function, name: str):
    """``function`` under another name: numba's on-disk cache tells functions apart by name
    (and line), so the parallel compilation of a loop must not carry the serial one's."""
    copy = types.FunctionType(function.__code__, function.__globals__, name, function.__defaults__,
                              function.__closure__)
    copy.__qualname__ = name
    return copy
