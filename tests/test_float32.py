"""The float32 kernels (computed in float32 throughout) against float64 and against the float32 torch loops.

At the thesis's sizes: the figure-8 network (3-30-2 sigmoids, B = 8, T = 640, dt = 1)
and the chapter-4 network (2-10-4 rectifiers, B = 8, T = 999, dt = 0.01, threshold
10 and 0.1), with W uniform in ±0.1 (the initial weights) and ±1 (a sigmoid network
far from them).  float64 is the reference, from the same float32 numbers cast.

The tolerance: every step rounds each state to float32 (relative error ε = 2^-24 per
operation, a few per step), and the gradients are sums over T steps and B patterns.
At these weights the recursion contracts, so a rounding error dies out over the
following steps instead of piling up; rounding errors of random sign add up like a
random walk, so after T steps (and over the T·B terms of a gradient sum) they stay
below C·√T·ε with a small C.  The bound below takes C = 8, i.e. 1.5e-5 at T = 999
(30 times what these runs show), far below what a float64 constant or a wrong
polynomial in the float32 path would cost.  Sharper: the kernels are no less exact
than torch's own float32 loops (at most twice their error plus 4 ε).
"""

import math

import pytest
import torch

from leakyrnn import kernels, leaky_integrator
from leakyrnn.activations import get_activation

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")

EPS = 2.0 ** -24
NETWORKS = {  # n_input, n_hidden, n_output, B, T, dt, activation, threshold, weight range
    "figure 8": (3, 30, 2, 8, 640, 1.0, "sigmoid", None, 0.1),
    "figure 8, W in ±1": (3, 30, 2, 8, 640, 1.0, "sigmoid", None, 1.0),
    "chapter 4": (2, 10, 4, 8, 999, 0.01, "relu", 10.0, 0.1),
    "chapter 4, threshold 0.1": (2, 10, 4, 8, 999, 0.01, "relu", 0.1, 0.3),
}


def _problem(n_input, n_hidden, n_output, batch, steps, dt, weight_range, seed=0):
    """float32 weights, time constants, sine inputs with noise, targets (T, B, n_output)."""
    generator = torch.Generator().manual_seed(seed)
    n = n_input + n_hidden + n_output
    weight = (torch.rand(n, n, generator=generator) * 2 - 1) * weight_range
    tau = torch.rand(n, generator=generator) * 3 * dt + (0.05 if dt < 1 else 1.0)
    phase = torch.arange(steps).unsqueeze(1) * (4 * math.pi / steps) + torch.arange(n_input)
    inputs = torch.sin(phase).unsqueeze(1) + 0.1 * torch.randn(steps, batch, n_input, generator=generator)
    targets = torch.rand(steps, batch, n_output, generator=generator) * 0.5
    return weight, tau, inputs, torch.zeros(batch, n), targets


def _fwd_bwd(weight, tau, inputs, y0, targets, dt, activation, threshold):
    """(outputs, ∂E/∂W, ∂E/∂τ, ∂E/∂y0) of the error (2.16) on the output neurons."""
    leaves = [t.clone().requires_grad_() for t in (weight, tau, y0)]
    outputs = leaky_integrator(leaves[0], leaves[1], inputs, leaves[2], dt, activation, threshold,
                               output_start=weight.shape[0] - targets.shape[-1])
    ((outputs - targets) ** 2).sum().mul(dt / 2).backward()
    return [outputs.detach()] + [leaf.grad for leaf in leaves]


def _error(actual, expected):
    """max |actual - expected| relative to max |expected|, in float64."""
    return ((actual.double() - expected).abs().max() / expected.abs().max()).item()


@pytest.mark.parametrize("name", list(NETWORKS))
def test_float32_kernels_match_float64_to_float32_precision(name):
    n_input, n_hidden, n_output, batch, steps, dt, activation, threshold, weight_range = NETWORKS[name]
    activation = get_activation(activation)
    problem = _problem(n_input, n_hidden, n_output, batch, steps, dt, weight_range)
    single = _fwd_bwd(*problem, dt, activation, threshold)
    double = _fwd_bwd(*(t.double() for t in problem), dt, activation, threshold)
    with kernels.disabled():
        torch_single = _fwd_bwd(*problem, dt, activation, threshold)
    bound = 8 * math.sqrt(steps) * EPS
    for what, kernel, torch_loop, reference in zip(("outputs", "dW", "dtau", "dy0"), single, torch_single, double):
        assert kernel.dtype == torch.float32
        kernel_error, torch_error = _error(kernel, reference), _error(torch_loop, reference)
        assert kernel_error <= bound, f"{what}: {kernel_error:.1e} > {bound:.1e}"
        assert kernel_error <= 2 * torch_error + 4 * EPS, f"{what}: {kernel_error:.1e} vs torch's {torch_error:.1e}"
        assert _error(kernel, torch_loop.double()) <= bound
