"""The hand-written adjoint against autograd, in float64 (torchdiffeq's gradient_tests style)."""

import math

import pytest
import torch

from leakyrnn import LeakyRNN, get_activation, leaky_integrator
from leakyrnn.activations import ACTIVATION_NAMES as ACTIVATIONS
from leakyrnn.functional import adjoint_recursion, euler_forward
from leakyrnn.reference import leaky_integrator_autograd
from problems import DOUBLE



def random_problem(activation, n_input=2, n=6, batch=3, steps=5, seed=0):
    generator = torch.Generator().manual_seed(seed)
    weight = (0.8 * torch.randn(n, n, generator=generator, dtype=DOUBLE)).requires_grad_()
    tau = (0.5 + torch.rand(n, generator=generator, dtype=DOUBLE)).requires_grad_()
    inputs = torch.randn(steps, batch, n_input, generator=generator, dtype=DOUBLE).requires_grad_()
    y0 = torch.randn(batch, n, generator=generator, dtype=DOUBLE).requires_grad_()
    return weight, tau, inputs, y0, 0.3, get_activation(activation)


@pytest.mark.parametrize("activation", ACTIVATIONS)
@pytest.mark.parametrize("threshold", [None, 1e3])  # 1e3: the normalising code runs, inactive
def test_gradcheck(activation, threshold):
    weight, tau, inputs, y0, dt, act = random_problem(activation)
    if activation == "relu":  # keep pre-activations away from the kink at 0
        with torch.no_grad():
            weight.copy_(weight.abs())
            inputs.copy_(inputs.abs())
            y0.copy_(y0.abs() + 0.1)

    def run(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, dt, act, threshold)

    assert torch.autograd.gradcheck(run, (weight, tau, inputs, y0), eps=1e-6, atol=1e-7)


@pytest.mark.parametrize("activation", ACTIVATIONS)
@pytest.mark.parametrize("threshold", [None, 0.05])
@pytest.mark.parametrize("output_start", [0, 6])
def test_adjoint_equals_autograd_through_the_loop(activation, threshold, output_start):
    """Loss on the neurons output_start: after every step and on the final state y(T)."""
    weight, tau, inputs, y0, dt, act = random_problem(activation, n=9, batch=4, steps=12, seed=1)
    generator = torch.Generator().manual_seed(2)
    grad_output = torch.randn(12, 4, 9 - output_start, dtype=DOUBLE, generator=generator)
    grad_final = torch.randn(4, 9, dtype=DOUBLE, generator=generator)
    leaves = (weight, tau, inputs, y0)
    ours, final = leaky_integrator(weight, tau, inputs, y0, dt, act, threshold,
                                   output_start=output_start, return_final=True)
    theirs = leaky_integrator_autograd(weight, tau, inputs, y0, dt, act, threshold)
    torch.testing.assert_close(ours, theirs[..., output_start:], rtol=1e-13, atol=1e-14)
    torch.testing.assert_close(final, theirs[-1], rtol=1e-13, atol=1e-14)
    our_grads = torch.autograd.grad((ours * grad_output).sum() + (final * grad_final).sum(), leaves)
    their_loss = (theirs[..., output_start:] * grad_output).sum() + (theirs[-1] * grad_final).sum()
    their_grads = torch.autograd.grad(their_loss, leaves)
    for name, mine, reference in zip(("W", "tau", "inputs", "y0"), our_grads, their_grads):
        torch.testing.assert_close(mine, reference, rtol=1e-12, atol=1e-14, msg=f"d/d{name}")


def _adjoint_problem(seed):
    """One network's forward as the K = 1 case of the loops, and a ⊙ σ'(x)."""
    weight, tau, inputs, y0, dt, act = random_problem("sigmoid", n=9, batch=4, steps=12, seed=seed)
    weight, a = weight.detach().unsqueeze(0), (dt / tau.detach()).unsqueeze(0)
    states, pre_activations = euler_forward(weight, a, inputs.detach().unsqueeze(1),
                                            y0.detach().unsqueeze(0), act)
    return weight, a, a.unsqueeze(1) * act.derivative(pre_activations)


def test_threshold_bounds_every_error_gradient_and_changes_the_result():
    """(4.9): every z(k) = dE/dy(k) is rescaled to norm <= threshold, per pattern."""
    weight, a, a_sigma_prime = _adjoint_problem(3)
    grad_states = 10 * torch.ones(12, 1, 4, 9, dtype=DOUBLE)
    _, _, free = adjoint_recursion(weight, a, a_sigma_prime, grad_states, None, 0, None)
    z0, _, capped = adjoint_recursion(weight, a, a_sigma_prime, grad_states, None, 0, 0.1)
    assert torch.linalg.vector_norm(free, dim=-1).min() > 1.0
    torch.testing.assert_close(torch.linalg.vector_norm(capped, dim=-1),
                               torch.full((12, 1, 4), 0.1, dtype=DOUBLE))
    assert torch.linalg.vector_norm(z0, dim=-1).max() <= 0.1 + 1e-15


@pytest.mark.parametrize("threshold", [None, 0.5])
def test_errors_of_some_neurons_equal_zero_padded_errors(threshold):
    """e(k) injected into the neurons output_start: (and y(T)'s own) = the dense zero-padded e(k)."""
    weight, a, a_sigma_prime = _adjoint_problem(5)
    generator = torch.Generator().manual_seed(6)
    grad_outputs = torch.randn(12, 1, 4, 3, generator=generator, dtype=DOUBLE)
    grad_final = torch.randn(1, 4, 9, generator=generator, dtype=DOUBLE)
    dense = torch.zeros(12, 1, 4, 9, dtype=DOUBLE)
    dense[..., 6:] = grad_outputs
    dense[-1] += grad_final
    sparse = adjoint_recursion(weight, a, a_sigma_prime, grad_outputs, grad_final, 6, threshold)
    padded = adjoint_recursion(weight, a, a_sigma_prime, dense, None, 0, threshold)
    for mine, reference in zip(sparse, padded):
        torch.testing.assert_close(mine, reference, rtol=1e-14, atol=1e-15)
    no_error = adjoint_recursion(weight, a, a_sigma_prime, None, None, 6, threshold)
    assert all(torch.count_nonzero(t) == 0 for t in no_error)


def test_infinite_threshold_means_off():
    weight, tau, inputs, y0, dt, act = random_problem("sigmoid")
    off = leaky_integrator(weight, tau, inputs, y0, dt, act, None).sum()
    infinite = leaky_integrator(weight, tau, inputs, y0, dt, act, math.inf).sum()
    assert torch.equal(torch.autograd.grad(off, weight)[0], torch.autograd.grad(infinite, weight)[0])


def test_user_activation_pair_matches_the_built_in_one():
    pair = (torch.tanh, lambda x: 1 - torch.tanh(x) ** 2)
    weight, tau, inputs, y0, dt, _ = random_problem("sigmoid")
    act = get_activation(pair)
    ours = leaky_integrator(weight, tau, inputs, y0, dt, act)
    theirs = leaky_integrator_autograd(weight, tau, inputs, y0, dt, act)
    torch.testing.assert_close(torch.autograd.grad(ours.sum(), weight)[0],
                               torch.autograd.grad(theirs.sum(), weight)[0], rtol=1e-12, atol=1e-14)


def test_module_gradient_matches_finite_differences_of_the_error():
    """The thesis's error (2.16) through the module: gradient equals central differences."""
    network = LeakyRNN(2, 3, 2, dt=0.5, dtype=DOUBLE, init_range=0.5,
                       generator=torch.Generator().manual_seed(4))
    inputs = torch.rand(8, 2, 2, dtype=DOUBLE)
    targets = torch.rand(8, 2, 2, dtype=DOUBLE)

    def error():
        outputs, _ = network(inputs)
        return 0.5 * network.dt * (outputs - targets).square().sum()

    error().backward()
    index = (3, 3)  # from neuron 3 to neuron 5 (W leaves out the two input rows)
    with torch.no_grad():
        network.W[index] += 1e-6
        up = error()
        network.W[index] -= 2e-6
        down = error()
    assert network.W.grad[index].item() == pytest.approx(((up - down) / 2e-6).item(), rel=1e-7)
