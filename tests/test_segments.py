"""Segment checkpointing (leakyrnn.segments): the unsegmented gradients, in less stored memory."""

import pytest
import torch

from leakyrnn import LeakyRNN, get_activation, kernels, leaky_integrator
from problems import DOUBLE

N, N_INPUT, BATCH, STEPS, OUTPUT_START, DT = 9, 2, 4, 23, 6, 0.3


def _problem(seed, count=None, weight_scale=0.5):
    generator = torch.Generator().manual_seed(seed)
    lead = () if count is None else (count,)
    weight = weight_scale * torch.randn(*lead, N, N, generator=generator, dtype=DOUBLE)
    tau = 0.3 + 0.5 * torch.rand(*lead, N, generator=generator, dtype=DOUBLE)
    inputs = torch.randn(STEPS, *lead, BATCH, N_INPUT, generator=generator, dtype=DOUBLE)
    y0 = torch.randn(*lead, BATCH, N, generator=generator, dtype=DOUBLE)
    grad_outputs = torch.randn(STEPS, *lead, BATCH, N - OUTPUT_START, generator=generator, dtype=DOUBLE)
    grad_final = torch.randn(*lead, BATCH, N, generator=generator, dtype=DOUBLE)
    return (weight, tau, inputs, y0), grad_outputs, grad_final


def _run(arguments, activation, threshold, segment_length, grad_outputs, grad_final):
    """(outputs, final, dW, dτ, dI, dy0) of L = Σ grad_outputs · outputs + Σ grad_final · y(T)."""
    leaves = [t.clone().requires_grad_() for t in arguments]
    outputs, final = leaky_integrator(*leaves, DT, activation, threshold, output_start=OUTPUT_START,
                                      return_final=True, segment_length=segment_length)
    loss = (outputs * grad_outputs).sum() + (final * grad_final).sum()
    return [outputs.detach(), final.detach(), *torch.autograd.grad(loss, leaves)]


def _assert_close(actual, expected, rtol=1e-13):
    assert actual.shape == expected.shape
    error = ((actual - expected).abs().max() / expected.abs().max().clamp(min=1e-300)).item()
    assert error <= rtol, f"relative error {error:.2e} > {rtol:.0e}"


@pytest.mark.parametrize("name", ["sigmoid", "linear", "relu"])
@pytest.mark.parametrize("threshold", [None, 0.05])
@pytest.mark.parametrize("count", [None, 3], ids=["one network", "K=3"])
@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "torch loop"])
def test_segments_give_the_unsegmented_gradients(name, threshold, count, kernel):
    arguments, grad_outputs, grad_final = _problem(0, count, weight_scale=2.0 / N**0.5 * 3)
    activation = get_activation(name)
    previous = kernels.set_enabled(kernel)
    try:
        whole = _run(arguments, activation, threshold, None, grad_outputs, grad_final)
        for segment_length in (1, 5, 7, 22):
            segmented = _run(arguments, activation, threshold, segment_length, grad_outputs, grad_final)
            for actual, expected in zip(segmented, whole):
                _assert_close(actual, expected)
    finally:
        kernels.set_enabled(previous)


def test_boundary_is_handed_over_before_normalisation():
    """Expanding linear dynamics: normalising z at a segment's start, as the unbroken
    recursion never does, would change the gradient by percents (so the test above can fail)."""
    arguments, grad_outputs, _ = _problem(0, weight_scale=2.0 / N**0.5)
    activation = get_activation("linear")
    grad_outputs = 0.01 * grad_outputs
    none = torch.zeros(BATCH, N, dtype=DOUBLE)
    whole = _run(arguments, activation, 0.05, None, grad_outputs, none)
    segmented = _run(arguments, activation, 0.05, 5, grad_outputs, none)
    _assert_close(segmented[2], whole[2])
    without = _run(arguments, activation, None, None, grad_outputs, none)
    assert ((without[2] - whole[2]).abs().max() / whole[2].abs().max()) > 1e-2  # (4.9) is active


@pytest.mark.parametrize("threshold", [None, 1e3])  # (4.9) is not a derivative: only inactive here
def test_gradcheck_segmented(threshold):
    arguments, _, _ = _problem(3)
    weight, tau, inputs, y0 = (t[:5].clone() if i == 2 else t.clone() for i, t in enumerate(arguments))
    activation = get_activation("sigmoid")

    def function(weight, tau, inputs, y0):
        outputs, final = leaky_integrator(weight, tau, inputs, y0, DT, activation, threshold,
                                          output_start=OUTPUT_START, return_final=True, segment_length=2)
        return outputs, final

    leaves = [t.requires_grad_() for t in (weight, tau, inputs, y0)]
    assert torch.autograd.gradcheck(function, leaves)


def _saved_bytes(function) -> int:
    """Bytes of every tensor autograd keeps for the backward of ``function()``."""
    total = 0

    def pack(tensor):
        nonlocal total
        total += tensor.numel() * tensor.element_size()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        function()
    return total


@pytest.mark.parametrize("name", ["sigmoid", "relu"])
def test_segments_store_a_fraction_of_the_trajectory(name):
    steps, batch, segment = 2000, 4, 50
    net = LeakyRNN(2, 30, 2, dt=0.1, activation=name, dtype=DOUBLE)
    segmented = LeakyRNN(2, 30, 2, dt=0.1, activation=name, dtype=DOUBLE, segment_length=segment)
    segmented.load_state_dict(net.state_dict())
    inputs = torch.rand(steps, batch, 2, dtype=DOUBLE)
    whole = _saved_bytes(lambda: net(inputs))
    part = _saved_bytes(lambda: segmented(inputs))
    trajectory = (steps + 1) * batch * net.n_neurons * 8
    own_inputs = inputs.numel() * 8  # the caller's tensor, saved by reference in both
    assert whole >= trajectory  # y of every step (and x, or s(x) of a sigmoid kept aside)
    # y at every segment's start and the parameters: ~1/50 of one trajectory
    assert part - own_inputs < trajectory / 40
    outputs, final = net(inputs)
    outputs_segmented, final_segmented = segmented(inputs)
    _assert_close(outputs_segmented.detach(), outputs.detach())


def test_network_segment_length_trains_the_same():
    torch.manual_seed(0)
    inputs, targets = torch.rand(40, 3, 2, dtype=DOUBLE), torch.rand(40, 3, 2, dtype=DOUBLE)
    grads = []
    for segment_length in (None, 8):
        net = LeakyRNN(2, 5, 2, dt=0.2, dtype=DOUBLE, segment_length=segment_length, grad_threshold=0.1,
                       generator=torch.Generator().manual_seed(4))
        outputs, _ = net(inputs)
        (outputs - targets).square().sum().backward()
        grads.append([net.W.grad, net.tau.grad])
    for actual, expected in zip(*grads):
        _assert_close(actual, expected)
    assert "segment_length=8" in repr(LeakyRNN(2, 5, 2, dt=0.2, segment_length=8))


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10"])
def test_bad_segment_length(bad):
    arguments, _, _ = _problem(0)
    with pytest.raises(ValueError, match="segment_length must be a positive integer"):
        leaky_integrator(*arguments, DT, get_activation("sigmoid"), segment_length=bad)
    with pytest.raises(ValueError, match="segment_length must be an integer >= 1"):
        LeakyRNN(2, 5, 2, dt=0.2, segment_length=bad)
