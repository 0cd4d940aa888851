"""K networks in one leaky_integrator call: each exactly as if it ran alone."""

import contextlib

import pytest
import torch

from leakyrnn import get_activation, kernels, leaky_integrator
from problems import ACTIVATIONS, DOUBLE

K, N, N_INPUT, BATCH, STEPS, OUTPUT_START = 3, 7, 2, 4, 15, 5


def _networks(seed, count=K, n=N, n_input=N_INPUT, batch=BATCH, steps=STEPS):
    generator = torch.Generator().manual_seed(seed)
    weight = 0.8 * torch.randn(count, n, n, generator=generator, dtype=DOUBLE)
    tau = 0.2 + torch.rand(count, n, generator=generator, dtype=DOUBLE)  # dt/τ both sides of 0.5
    inputs = torch.randn(steps, count, batch, n_input, generator=generator, dtype=DOUBLE)
    y0 = torch.randn(count, batch, n, generator=generator, dtype=DOUBLE)
    return weight, tau, inputs, y0


def _run(weight, tau, inputs, y0, activation, threshold, grad_outputs, grad_final):
    """(outputs, final, dW, dτ, dI, dy0) of L = Σ grad_outputs · outputs + Σ grad_final · y(T)."""
    leaves = [t.clone().requires_grad_() for t in (weight, tau, inputs, y0)]
    outputs, final = leaky_integrator(*leaves, 0.3, activation, threshold,
                                      output_start=OUTPUT_START, return_final=True)
    loss = (outputs * grad_outputs).sum() + (final * grad_final).sum()
    return [outputs.detach(), final.detach(), *torch.autograd.grad(loss, leaves)]


def _assert_close(actual, expected, rtol=1e-13):
    assert actual.shape == expected.shape
    scale = expected.abs().max().clamp(min=1e-300)
    error = ((actual - expected).abs().max() / scale).item()
    assert error <= rtol, f"relative error {error:.2e} > {rtol:.0e}"


@pytest.mark.parametrize("name,scale", ACTIVATIONS)
@pytest.mark.parametrize("threshold", [None, 0.3])
@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "torch loop"])
def test_batch_equals_separate_networks(name, scale, threshold, kernel):
    activation = get_activation(name, scale)
    weight, tau, inputs, y0 = _networks(0)
    generator = torch.Generator().manual_seed(1)
    grad_outputs = torch.randn(STEPS, K, BATCH, N - OUTPUT_START, generator=generator, dtype=DOUBLE)
    grad_final = torch.randn(K, BATCH, N, generator=generator, dtype=DOUBLE)
    previous = kernels.set_enabled(kernel)
    try:
        batched = _run(weight, tau, inputs, y0, activation, threshold, grad_outputs, grad_final)
        alone = [_run(weight[j], tau[j], inputs[:, j], y0[j], activation, threshold,
                      grad_outputs[:, j], grad_final[j]) for j in range(K)]
    finally:
        kernels.set_enabled(previous)
    # outputs, final, dW, dτ, dI, dy0: the network axis is 1 for the time-major ones
    for index, axis in enumerate((1, 0, 0, 0, 1, 0)):
        expected = torch.stack([results[index] for results in alone], dim=axis)
        _assert_close(batched[index], expected)


def test_kernel_batch_equals_torch_loop_batch():
    activation = get_activation("scaled_sigmoid", 2.0)
    weight, tau, inputs, y0 = _networks(2)
    grad_outputs = torch.randn(STEPS, K, BATCH, N - OUTPUT_START, dtype=DOUBLE)
    grad_final = torch.zeros(K, BATCH, N, dtype=DOUBLE)
    fused = _run(weight, tau, inputs, y0, activation, 0.5, grad_outputs, grad_final)
    with kernels.disabled():
        plain = _run(weight, tau, inputs, y0, activation, 0.5, grad_outputs, grad_final)
    for actual, wanted in zip(fused, plain):
        _assert_close(actual, wanted)


@pytest.mark.parametrize("name,scale", [("sigmoid", None), ("relu", None)])
@pytest.mark.parametrize("threshold", [None, 1e3])  # 1e3: the normalising code runs, inactive
def test_gradcheck_two_networks(name, scale, threshold):
    activation = get_activation(name, scale)
    leaves = [t.requires_grad_() for t in _networks(3, count=2, n=4, batch=2, steps=5)]
    if name == "relu":  # keep pre-activations away from the kink at 0
        with torch.no_grad():
            for t in (leaves[0], leaves[2], leaves[3]):
                t.abs_()

    def run(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, 0.3, activation, threshold, output_start=2,
                                return_final=True)

    assert torch.autograd.gradcheck(run, leaves, eps=1e-6, atol=1e-7)


def test_shapes_are_checked():
    activation = get_activation("sigmoid")
    weight, tau, inputs, y0 = _networks(4)
    with pytest.raises(ValueError, match="shapes"):
        leaky_integrator(weight, tau[0], inputs, y0, 0.3, activation)
    with pytest.raises(ValueError, match="shapes"):
        leaky_integrator(weight, tau, inputs[:, 0], y0, 0.3, activation)
    with pytest.raises(ValueError, match="output_start"):
        leaky_integrator(weight, tau, inputs, y0, 0.3, activation, output_start=N)


@pytest.mark.parametrize("numba_threads", [True, False], ids=["numba-threads", "worker-pool"])
@pytest.mark.parametrize("threads", [2, 3])
def test_networks_split_over_threads_give_the_same_bits(threads, numba_threads):
    """A batched call's K networks run on several threads exactly as on one."""
    weight, tau, inputs, y0 = _networks(3, count=5)
    activation = get_activation("sigmoid")
    generator = torch.Generator().manual_seed(4)
    grad_outputs = torch.randn(STEPS, 5, BATCH, N - OUTPUT_START, generator=generator, dtype=DOUBLE)
    grad_final = torch.randn(5, BATCH, N, generator=generator, dtype=DOUBLE)
    previous, kernels._state["numba_threads"] = kernels.set_num_threads(1), numba_threads
    try:
        alone = _run(weight, tau, inputs, y0, activation, 0.3, grad_outputs, grad_final)
        kernels.set_num_threads(threads)
        split = _run(weight, tau, inputs, y0, activation, 0.3, grad_outputs, grad_final)
        if kernels.available():  # it did split, the way asked for
            if numba_threads and kernels._parallel_loops() is None:
                pytest.skip("numba has no thread-safe threading layer here (OpenMP or TBB)")
            assert numba_threads or threads in kernels._workers
    finally:
        kernels.set_num_threads(previous)
        kernels._state["numba_threads"] = True
    for actual, expected in zip(split, alone):
        assert torch.equal(actual, expected)


@pytest.mark.parametrize("numba_threads", [True, False], ids=["numba-threads", "worker-pool"])
def test_split_calls_from_several_python_threads_at_once(numba_threads):
    """Two Python threads, each running batched calls split over threads, get their own right bits."""
    import concurrent.futures

    activation = get_activation("sigmoid")
    problems = [_networks(seed, count=4) for seed in (5, 6)]
    generator = torch.Generator().manual_seed(7)
    grad_outputs = torch.randn(STEPS, 4, BATCH, N - OUTPUT_START, generator=generator, dtype=DOUBLE)
    grad_final = torch.randn(4, BATCH, N, generator=generator, dtype=DOUBLE)
    previous, kernels._state["numba_threads"] = kernels.set_num_threads(1), numba_threads
    try:
        expected = [_run(*problem, activation, None, grad_outputs, grad_final) for problem in problems]
        kernels.set_num_threads(2)
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            results = [pool.submit(lambda p: [_run(*p, activation, None, grad_outputs, grad_final)
                                              for _ in range(20)], problem) for problem in problems]
            got = [result.result() for result in results]
    finally:
        kernels.set_num_threads(previous)
        kernels._state["numba_threads"] = True
    for runs, alone in zip(got, expected):
        for run in runs:
            for actual, wanted in zip(run, alone):
                assert torch.equal(actual, wanted)


def test_an_error_on_a_worker_thread_reaches_the_caller():
    def fail_on(flag):
        if flag:
            raise RuntimeError("share 1 failed")

    with pytest.raises(RuntimeError, match="share 1 failed"):
        kernels._workers_for(2).run(fail_on, [(False,), (True,)])


@pytest.mark.parametrize("name,scale", ACTIVATIONS)
@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "torch loop"])
@pytest.mark.parametrize("count", [None, K], ids=["one network", "K networks"])
def test_a_forward_without_gradients_gives_the_same_bits(name, scale, kernel, count):
    """Under no_grad only the Euler loop runs; its outputs are those of the differentiable call."""
    weight, tau, inputs, y0 = _networks(8)
    if count is None:
        weight, tau, inputs, y0 = weight[0], tau[0], inputs[:, 0], y0[0]
    activation = get_activation(name) if scale is None else get_activation(name, scale)
    leaves = [t.clone().requires_grad_() for t in (weight, tau, inputs, y0)]
    with kernels.disabled() if not kernel else contextlib.nullcontext():
        differentiable = leaky_integrator(*leaves, 0.3, activation, output_start=OUTPUT_START, return_final=True)
        with torch.no_grad():
            plain = leaky_integrator(*leaves, 0.3, activation, output_start=OUTPUT_START, return_final=True)
    for actual, expected in zip(plain, differentiable):
        assert actual.grad_fn is None and torch.equal(actual, expected)


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_thread_counts_are_refused(bad):
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        kernels.set_num_threads(bad)
