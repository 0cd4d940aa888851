"""The error (2.16): the compiled SquaredErrors against the torch ops, values and derivatives."""

import pytest
import torch

from leakyrnn import kernels
from leakyrnn.loss import SquaredErrors, pattern_errors
from problems import DOUBLE



def _torch_errors(outputs, targets, dt):
    return 0.5 * dt * (outputs - targets).square().sum(dim=-1).sum(dim=0)


def _strided_outputs(shape, generator):
    """Outputs as the network hands them over: a strided slice of a larger state tensor."""
    steps, *lead, width = shape
    states = torch.randn(steps + 1, *lead, width + 5, generator=generator, dtype=DOUBLE)
    return states[1:, ..., 5:].detach().requires_grad_()


@pytest.mark.parametrize("shape,target_shape", [((40, 8, 4), (40, 8, 4)), ((40, 3, 8, 2), (40, 1, 8, 2)),
                                                ((40, 3, 8, 2), (40, 3, 8, 2))])
@pytest.mark.parametrize("kernel", [True, False], ids=["kernel", "torch ops"])
def test_pattern_errors_and_derivative_equal_the_torch_ops(shape, target_shape, kernel):
    generator = torch.Generator().manual_seed(0)
    outputs = _strided_outputs(shape, generator)
    targets = torch.randn(target_shape, generator=generator, dtype=DOUBLE)
    weights = torch.randn(shape[1:-1], generator=generator, dtype=DOUBLE)
    previous = kernels.set_enabled(kernel)
    try:
        errors = pattern_errors(outputs, targets, 0.01)
        (grad,) = torch.autograd.grad((errors * weights).sum(), outputs)
    finally:
        kernels.set_enabled(previous)
    expected = _torch_errors(outputs, targets, 0.01)
    (expected_grad,) = torch.autograd.grad((expected * weights).sum(), outputs)
    assert errors.shape == expected.shape
    torch.testing.assert_close(errors, expected, rtol=1e-14, atol=0)
    torch.testing.assert_close(grad, expected_grad, rtol=1e-14, atol=1e-300)


def test_gradcheck_squared_errors():
    generator = torch.Generator().manual_seed(1)
    outputs = torch.randn(6, 2, 3, 2, generator=generator, dtype=DOUBLE, requires_grad=True)
    targets = torch.randn(6, 1, 3, 2, generator=generator, dtype=DOUBLE)
    assert torch.autograd.gradcheck(lambda y: SquaredErrors.apply(y, targets, 0.3), (outputs,))


def test_targets_that_need_a_gradient_get_it():
    generator = torch.Generator().manual_seed(2)
    outputs = torch.randn(5, 4, 2, generator=generator, dtype=DOUBLE, requires_grad=True)
    targets = torch.randn(5, 4, 2, generator=generator, dtype=DOUBLE, requires_grad=True)
    pattern_errors(outputs, targets, 1.0).sum().backward()
    torch.testing.assert_close(targets.grad, -(outputs - targets).detach())


def test_mismatched_targets_are_refused():
    with pytest.raises(ValueError, match="must have the same shape"):
        pattern_errors(torch.zeros(5, 4, 2), torch.zeros(5, 3, 2), 1.0)
