"""L1 (3.15)-(3.16) and L2 (3.17)-(3.18) weight regularisation."""

import pytest
import torch

from leakyrnn.optim import DeltaBarDelta, Momentum
from leakyrnn.regularization import add_weight_penalty_grad_, weight_penalty

WEIGHT = [[0.5, -0.2], [0.0, 1.0]]
ERROR_GRAD = [[0.1, 0.1], [0.1, -0.2]]  # ∂E/∂w


def _gradient_descent_step(c, l1, l2, n_steps):
    weight = torch.tensor(WEIGHT, dtype=torch.float64, requires_grad=True)
    weight.grad = torch.tensor(ERROR_GRAD, dtype=torch.float64)
    add_weight_penalty_grad_(weight, l1, l2, n_steps)
    torch.optim.SGD([weight], lr=c).step()
    return weight.detach()


def test_l1_gradient_descent_step_is_3_16():
    # c = 0.5, Λ = 0.2, n = 4: new w = w - 0.5 ∂E/∂w - 0.025 sgn(w)
    expected = [[0.5 - 0.05 - 0.025, -0.2 - 0.05 + 0.025], [0.0 - 0.05, 1.0 + 0.1 - 0.025]]
    torch.testing.assert_close(_gradient_descent_step(0.5, 0.2, 0.0, 4), torch.tensor(expected, dtype=torch.float64))


def test_l2_gradient_descent_step_is_3_18():
    # c = 0.5, Λ = 0.4, n = 4: new w = w - 0.5 ∂E/∂w - 0.05 w
    expected = [[0.5 - 0.05 - 0.025, -0.2 - 0.05 + 0.01], [0.0 - 0.05, 1.0 + 0.1 - 0.05]]
    torch.testing.assert_close(_gradient_descent_step(0.5, 0.0, 0.4, 4), torch.tensor(expected, dtype=torch.float64))


def test_penalty_value_is_3_15_plus_3_17():
    # Σ|w| = 1.7, Σw² = 1.29: 0.2/4 · 1.7 + 0.4/8 · 1.29 = 0.085 + 0.0645
    weight = torch.tensor(WEIGHT, dtype=torch.float64)
    assert weight_penalty(weight, 0.2, 0.4, 4).item() == pytest.approx(0.1495)


def test_added_gradient_is_the_gradient_of_the_penalty_value():
    weight = torch.tensor(WEIGHT, dtype=torch.float64, requires_grad=True)
    weight_penalty(weight, 0.2, 0.4, 4).backward()
    autograd = weight.grad.clone()
    weight.grad = None  # also checks that a missing gradient is created
    add_weight_penalty_grad_(weight, 0.2, 0.4, 4)
    torch.testing.assert_close(weight.grad, autograd)


@pytest.mark.parametrize(
    "make_optimizer",
    [
        lambda p: torch.optim.SGD([p], lr=0.5),
        lambda p: Momentum([p], lr=0.5, momentum=0.5),
        lambda p: DeltaBarDelta([p], lr=0.5, lam=0.1),
        lambda p: torch.optim.Adam([p], lr=0.01),
    ],
    ids=["SGD", "Momentum", "DeltaBarDelta", "Adam"],
)
def test_penalty_alone_shrinks_weights_under_every_optimizer(make_optimizer):
    weight = torch.tensor(WEIGHT, dtype=torch.float64, requires_grad=True)
    optimizer = make_optimizer(weight)

    def closure():
        weight.grad = torch.zeros_like(weight)  # a zero error gradient: only the penalty acts
        add_weight_penalty_grad_(weight, 0.1, 0.1, 4)
        return weight_penalty(weight, 0.1, 0.1, 4)

    for _ in range(3):
        optimizer.step(closure)
    before = torch.tensor(WEIGHT, dtype=torch.float64)
    nonzero = before != 0
    assert torch.all(weight.detach()[nonzero].abs() < before[nonzero].abs())
    assert torch.all(weight.detach()[nonzero].sign() == before[nonzero].sign())
    assert torch.all(weight.detach()[~nonzero] == 0)  # sgn(0) = 0: zero weights stay zero


@pytest.mark.parametrize(
    "l1, l2, n_steps, argument",
    [(-0.1, 0.0, 4, "l1"), (0.0, -0.1, 4, "l2"), (0.1, 0.1, 0, "n_steps"), (0.1, 0.1, 2.5, "n_steps")],
)
def test_rejects_bad_arguments(l1, l2, n_steps, argument):
    weight = torch.zeros(2, 2, requires_grad=True)
    with pytest.raises(ValueError, match=argument):
        add_weight_penalty_grad_(weight, l1, l2, n_steps)
    with pytest.raises(ValueError, match=argument):
        weight_penalty(weight, l1, l2, n_steps)
