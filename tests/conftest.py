"""Fixtures shared by several test modules, and where the tests keep their caches."""

import getpass
import os
import tempfile
from pathlib import Path

import pytest
import torch

from leakyrnn import kernels

# The walking data the tests record is cached in the system's temporary folder (one per user, kept
# between sessions: recording it takes minutes), never in the user's ~/.cache; CI sets its own.
os.environ.setdefault("LEAKYRNN_CACHE", str(Path(tempfile.gettempdir()) / f"leakyrnn-tests-{getpass.getuser()}"))

SLOW = {line.strip() for line in (Path(__file__).parent / "slow.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")}  # "tests/test_x.py::test_name", every parameter of it


def pytest_collection_modifyitems(items):
    """Mark the tests that tests/slow.txt lists slow."""
    for item in items:
        if item.nodeid.split("[")[0] in SLOW:
            item.add_marker(pytest.mark.slow)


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


@pytest.fixture(autouse=True)
def seeded_torch():
    """Each test starts from the same state of torch's global generator: its draws are the same in any
    order of tests, and in whichever worker of a split suite (pytest -n) runs it."""
    torch.manual_seed(0)
