"""Fixtures shared by several test modules."""

import pytest
import torch

from leakyrnn import kernels


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for the module: the biped's torch reference is made of tiny batched ops
    (B <= 3 walkers, 8 x 8 Cholesky solves) that run 2-3 times faster on one thread than split over
    the cores, to the same bits."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(params=[True, False], ids=["kernel", "torch loop"])
def kernel(request):
    """Each test twice: through the compiled kernels and through the plain torch loops."""
    previous = kernels.set_enabled(request.param)
    yield request.param
    kernels.set_enabled(previous)
