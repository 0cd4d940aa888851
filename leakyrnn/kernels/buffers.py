"""Tensors as the compiled loops' arrays, and the pool of buffers the forward's trajectories live in.

The trajectories (K, T+1, B, N) and s(x) or x of a forward live in buffers that are
reused once no tensor refers to them any more.  A fresh buffer of that size costs a
page fault on its first touch of every page (and the kernel's zeroing of it), which
for a batch of K networks is as much as the loop's arithmetic.  numpy allocates them,
with transparent huge pages where the system offers them.  The pool keeps up to
``_POOL_SIZE`` buffers alive between calls.
"""

from __future__ import annotations

import math
import weakref

import numpy as np
import torch

from .switches import lock

DTYPES = (torch.float32, torch.float64)


def as_array(tensor: torch.Tensor) -> np.ndarray:
    return tensor.detach().contiguous().numpy()


def kernel_layout(tensor: torch.Tensor) -> np.ndarray:
    """A (T, K, B, N) tensor as the (K, T, B, N) C-contiguous array (no copy for the kernels' own)."""
    return as_array(tensor.transpose(0, 1))


def per_network(values, shape, dtype) -> np.ndarray:
    """``values`` (a tensor or number, broadcastable to ``shape`` = (K, N)) as a contiguous array."""
    values = torch.as_tensor(values).detach()
    if values.dtype != dtype:
        values = values.to(dtype)
    if tuple(values.shape) != shape:
        values = torch.broadcast_to(values, shape)
    return values.contiguous().numpy()


def usable(tensors, dtype) -> bool:
    """All on CPU with ``dtype``, and no graph to build (as in a backward with create_graph)."""
    if not all(t.device.type == "cpu" and t.dtype == dtype for t in tensors):
        return False
    return not (torch.is_grad_enabled() and any(t.requires_grad for t in tensors))


_POOL_SIZE = 6
_pool: list = []  # [buffer, weak reference to the array handed out of it, or None]


def empty(shape, dtype: torch.dtype) -> torch.Tensor:
    """An uninitialised C-contiguous tensor, from a pooled buffer nobody uses any more if one fits."""
    np_dtype = np.float64 if dtype == torch.float64 else np.float32
    nbytes = math.prod(shape) * np.dtype(np_dtype).itemsize
    with lock:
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
