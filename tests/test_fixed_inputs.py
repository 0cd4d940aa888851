"""Input neurons are fixed (docs/model.md#fixed-input-neurons): no parameter entries, exact gradients
for every entry that is one, and checkpoints of the earlier layout load to the same outputs."""

import pytest
import torch
from torch.func import functional_call

from biped.closed_loop import load_network
from leakyrnn import LeakyRNN
from leakyrnn.checkpoint import load_checkpoint
from leakyrnn.functional import leaky_integrator
from leakyrnn.legacy import upgrade_optimizer_state_
from leakyrnn.network import effective_tau, effective_weight
from leakyrnn.reference import leaky_integrator_autograd
from problems import DOUBLE

WALKER = "biped/networks/walker.pt"


def make(**kwargs):
    return LeakyRNN(2, 3, 1, dt=0.5, dtype=DOUBLE, generator=torch.Generator().manual_seed(0), **kwargs)


def fixed_part(network):
    """What the input neurons run with: their (zero) incoming weights and their τ."""
    return network.effective_weight()[: network.n_input].detach().clone(), network.effective_tau()[
        : network.n_input].detach().clone()


OPTIMIZERS = {
    "AdamW": lambda params: torch.optim.AdamW(params, lr=0.1, weight_decay=0.5),
    "SGD": lambda params: torch.optim.SGD(params, lr=0.1, momentum=0.9, weight_decay=0.5),
}


@pytest.mark.parametrize("make_optimizer", OPTIMIZERS.values(), ids=OPTIMIZERS.keys())
def test_weight_decay_and_momentum_leave_the_input_neurons_as_they_were(make_optimizer):
    network = make()
    inputs = torch.rand(12, 4, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(1))
    weight, tau = fixed_part(network)
    optimizer = make_optimizer(network.parameters())
    tau_before = network.tau.detach().clone()
    for _ in range(100):
        optimizer.zero_grad()
        outputs, _ = network(inputs)
        (outputs - 0.3).square().sum().backward()
        optimizer.step()
    assert not torch.equal(network.tau.detach(), tau_before)  # the trained neurons did move
    after = fixed_part(network)
    assert torch.equal(after[0], weight) and torch.equal(after[1], tau)
    assert torch.equal(tau, torch.ones(2, dtype=DOUBLE))


def test_a_hand_update_of_every_parameter_leaves_the_input_neurons():
    network = make()
    weight, tau = fixed_part(network)
    with torch.no_grad():
        for parameter in network.parameters():
            parameter.add_(0.25)
    after = fixed_part(network)
    assert torch.equal(after[0], weight) and torch.equal(after[1], tau)
    assert [name for name, _ in network.named_buffers()] == ["input_tau"]


def _parameters_and_outputs(network, inputs):
    names = [name for name, _ in network.named_parameters()]
    params = tuple(p.detach().clone().requires_grad_() for p in network.parameters())
    return params, lambda *values: functional_call(network, dict(zip(names, values)), (inputs,))


@pytest.mark.parametrize("segment_length", [None, 3], ids=["whole", "segments"])
def test_gradcheck_and_gradgradcheck_over_every_parameter_entry(segment_length):
    network = make(init_range=0.8, segment_length=segment_length)
    inputs = torch.rand(7, 2, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(2))
    params, outputs = _parameters_and_outputs(network, inputs)
    assert [tuple(p.shape) for p in params] == [(4, 6), (4,)]
    assert torch.autograd.gradcheck(outputs, params)
    assert torch.autograd.gradgradcheck(outputs, params)


@pytest.mark.parametrize("segment_length", [None, 3], ids=["whole", "segments"])
def test_normalised_gradients_over_every_parameter_entry(segment_length):
    """With (4.9) active the first derivative is the normalised one: it equals plain autograd through
    the Python loop with (4.9) as a hook, and gradgradcheck checks its own derivative."""
    network = make(init_range=0.8, grad_threshold=0.05, segment_length=segment_length)
    inputs = torch.rand(7, 2, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(2))
    params, outputs = _parameters_and_outputs(network, inputs)
    y0 = network.initial_state(2)
    ours = torch.autograd.grad(outputs(*params)[0].sin().sum(), params)
    states = leaky_integrator_autograd(effective_weight(params[0]), effective_tau(params[1], network.input_tau),
                                       inputs, y0, network.dt, network.activation, 0.05)
    theirs = torch.autograd.grad(states[..., network.output_slice].sin().sum(), params)
    for actual, expected in zip(ours, theirs):
        torch.testing.assert_close(actual, expected, rtol=1e-12, atol=1e-14)
    assert torch.autograd.gradgradcheck(outputs, params)


def test_the_issue_case_passes_gradcheck_over_all_of_tau():
    network = make()
    inputs = torch.rand(10, 3, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(3))
    tau = network.tau.detach().clone().requires_grad_()
    assert torch.autograd.gradcheck(lambda t: functional_call(network, {"tau": t}, (inputs,))[0], (tau,))


def test_the_bundled_walker_runs_as_its_stored_matrices_do():
    """biped/networks/walker.pt holds today's layout, W (N - 2, N), τ (N - 2,) and input_tau (2,); loaded,
    the network runs bit for bit as the recursion over the whole (N, N) W, input rows zero, does."""
    network = load_network(WALKER)
    stored = torch.load(WALKER, weights_only=True)["best_model"]
    assert stored["W"].shape == (14, 16) and stored["input_tau"].shape == (2,)
    weight = torch.cat([torch.zeros(2, 16, dtype=stored["W"].dtype), stored["W"]])
    tau = torch.cat([stored["input_tau"], stored["tau"]])
    inputs = torch.rand(300, 3, 2, dtype=weight.dtype, generator=torch.Generator().manual_seed(4))
    y0 = torch.rand(3, 16, dtype=weight.dtype, generator=torch.Generator().manual_seed(5))
    with torch.no_grad():
        expected = leaky_integrator(weight, tau, inputs, y0, network.dt, network.activation,
                                    return_final=True)
        outputs, final = network.states(inputs, y0)[1:, :, network.output_slice], network(inputs, y0)[1]
    assert torch.equal(outputs, expected[0][..., network.output_slice]) and torch.equal(final, expected[1])
    assert torch.equal(network.input_tau, stored["input_tau"])


def test_a_checkpoint_of_the_earlier_layout_loads_to_the_same_network(tmp_path):
    network = make()
    old = {"W": network.effective_weight().detach(), "tau": network.effective_tau().detach()}
    twin = LeakyRNN(2, 3, 1, dt=0.5, dtype=DOUBLE, generator=torch.Generator().manual_seed(9))
    with pytest.raises(RuntimeError):  # the network itself takes today's layout only
        twin.load_state_dict(old)
    torch.save({"config": {}, "model": old}, tmp_path / "old.pt")
    twin.load_state_dict(load_checkpoint(tmp_path / "old.pt", n_input=2)["model"])
    for name, value in network.state_dict().items():
        assert torch.equal(twin.state_dict()[name], value), name
    momentum = {"state": {0: {"momentum_buffer": torch.ones(6, 6)}, 1: {"momentum_buffer": torch.ones(6)}}}
    upgrade_optimizer_state_(momentum, 2, 6)
    assert momentum["state"][0]["momentum_buffer"].shape == (4, 6)
    assert momentum["state"][1]["momentum_buffer"].shape == (4,)
