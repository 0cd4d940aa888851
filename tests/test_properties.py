"""Property tests (hypothesis): random sizes, activations, thresholds and masks."""

import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from leakyrnn import LeakyRNN, get_activation, leaky_integrator
from leakyrnn.dropout import RandomIsolation, keep_frozen
from leakyrnn.reference import leaky_integrator_autograd
from problems import DOUBLE

problems = st.fixed_dictionaries({
    "n_input": st.integers(0, 3), "n": st.integers(1, 7), "batch": st.integers(1, 4),
    "steps": st.integers(1, 9), "dt": st.floats(0.05, 1.0),
    "activation": st.sampled_from(["sigmoid", "scaled_sigmoid", "linear", "relu"]),
    "threshold": st.one_of(st.none(), st.floats(1e-3, 10.0)), "seed": st.integers(0, 2**31),
})


@settings(max_examples=60, deadline=None)
@given(problems)
def test_adjoint_equals_autograd(problem):
    generator = torch.Generator().manual_seed(problem["seed"])
    n, n_input = problem["n"] + problem["n_input"], problem["n_input"]
    weight = torch.randn(n, n, generator=generator, dtype=DOUBLE).requires_grad_()
    tau = (0.3 + torch.rand(n, generator=generator, dtype=DOUBLE)).requires_grad_()
    inputs = torch.randn(problem["steps"], problem["batch"], n_input, generator=generator,
                         dtype=DOUBLE).requires_grad_()
    y0 = torch.randn(problem["batch"], n, generator=generator, dtype=DOUBLE).requires_grad_()
    activation = get_activation(problem["activation"])
    grad_output = torch.randn(problem["steps"], problem["batch"], n, generator=generator, dtype=DOUBLE)
    leaves = (weight, tau, inputs, y0)
    args = (problem["dt"], activation, problem["threshold"])
    ours = torch.autograd.grad(leaky_integrator(*leaves, *args), leaves, grad_output, allow_unused=True)
    theirs = torch.autograd.grad(leaky_integrator_autograd(*leaves, *args), leaves, grad_output,
                                 allow_unused=True)
    for mine, reference in zip(ours, theirs):
        if reference is None:  # no input neurons: autograd never touched ``inputs``
            assert mine is None or torch.count_nonzero(mine) == 0
        else:
            torch.testing.assert_close(mine, reference, rtol=1e-10, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.floats(1e-3, 0.5), st.floats(-1e3, 1e3), st.sampled_from(["sgd", "adam"]))
def test_tau_never_falls_below_its_floor(tau_min, push, kind):
    network = LeakyRNN(1, 3, 1, dt=0.01, tau_min=tau_min, tau_init=max(1.0, tau_min), dtype=DOUBLE)
    optimizer = (torch.optim.SGD(network.parameters(), lr=1.0) if kind == "sgd"
                 else torch.optim.Adam(network.parameters(), lr=abs(push) + 1e-3))
    for _ in range(3):
        network.tau.grad = torch.full_like(network.tau, push)
        network.W.grad = torch.zeros_like(network.W)
        optimizer.step()
        assert network.tau.min().item() >= tau_min


@settings(max_examples=25, deadline=None)
@given(st.integers(2, 8), st.floats(0.05, 0.95), st.integers(0, 1000), st.integers(0, 50))
def test_isolated_neurons_stay_isolated(n_hidden, p, seed, epoch):
    network = LeakyRNN(2, n_hidden, 2, dt=0.5, dtype=DOUBLE, init_range=0.5,
                       generator=torch.Generator().manual_seed(seed))
    dropout = RandomIsolation(2, n_hidden, 2, p=p, seed=seed)
    mask = dropout.training_mask(epoch)
    isolated = dropout.isolated_neurons(epoch)
    inputs = torch.randn(6, 3, 2, dtype=DOUBLE)
    trajectory = network.states(inputs, connectivity=mask)
    y_rest = torch.sigmoid(torch.zeros(()))  # no input: x = 0, so y relaxes towards σ(0)
    a = network.dt / network.effective_tau().detach()
    expected = y_rest * (1 - (1 - a) ** torch.arange(7, dtype=DOUBLE).unsqueeze(1))
    torch.testing.assert_close(trajectory[:, 0, isolated], expected[:, isolated])
    optimizer = torch.optim.Adam(network.parameters(), lr=0.1)
    before = network.effective_weight().detach()
    outputs, _ = network(inputs, connectivity=mask)
    outputs.square().sum().backward()
    with keep_frozen(mask, network.W, network.tau):
        optimizer.step()
    assert torch.equal(network.effective_weight().detach()[isolated], before[isolated])
    assert torch.equal(network.effective_weight().detach()[:, isolated], before[:, isolated])
