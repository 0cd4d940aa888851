"""The module's face: shapes, batch_first, frozen input neurons, τ floor, clear errors."""

import math

import pytest
import torch

from leakyrnn import LeakyRNN
from problems import DOUBLE



def make(**kwargs):
    options = dict(dt=0.1, dtype=DOUBLE, generator=torch.Generator().manual_seed(0))
    options.update(kwargs)
    return LeakyRNN(3, 5, 2, **options)


def test_shapes_time_major_and_batch_first_agree():
    network = make()
    inputs = torch.randn(7, 4, 3, dtype=DOUBLE)
    outputs, final = network(inputs)
    assert outputs.shape == (7, 4, 2) and final.shape == (4, 10)
    network.batch_first = True
    outputs_bf, final_bf = network(inputs.transpose(0, 1))
    assert outputs_bf.shape == (4, 7, 2)
    torch.testing.assert_close(outputs_bf.transpose(0, 1), outputs, rtol=0, atol=0)
    torch.testing.assert_close(final_bf, final, rtol=0, atol=0)


def test_unbatched_input():
    network = make()
    inputs = torch.randn(7, 3, dtype=DOUBLE)
    outputs, final = network(inputs)
    assert outputs.shape == (7, 2) and final.shape == (10,)
    batched, _ = network(inputs.unsqueeze(1))
    torch.testing.assert_close(outputs, batched.squeeze(1), rtol=0, atol=0)


def test_outputs_are_the_output_neurons_after_each_step():
    network = make()
    inputs = torch.randn(6, 2, 3, dtype=DOUBLE)
    trajectory = network.states(inputs)
    outputs, final = network(inputs)
    assert trajectory.shape == (7, 2, 10)
    assert torch.equal(trajectory[0], torch.zeros(2, 10, dtype=DOUBLE))
    assert torch.equal(outputs, trajectory[1:, :, 8:])
    assert torch.equal(final, trajectory[-1])


def test_one_step_by_hand():
    """y(1) = (1 - a) y(0) + a (σ(W y(0)) + I(0)), a = dt/τ — (2.14) written out."""
    network = make()
    y0 = torch.randn(1, 10, dtype=DOUBLE)
    inputs = torch.randn(1, 1, 3, dtype=DOUBLE)
    a = network.dt / network.effective_tau().detach()
    drive = torch.sigmoid(network.effective_weight().detach() @ y0[0])
    drive[:3] += inputs[0, 0]
    expected = (1 - a) * y0[0] + a * drive
    torch.testing.assert_close(network.states(inputs, y0)[1, 0], expected, rtol=1e-15, atol=1e-15)


def test_input_neurons_settle_at_input_plus_half_and_are_no_parameters():
    network = make(dt=0.5)
    inputs = torch.full((200, 2, 3), 0.25, dtype=DOUBLE)
    trajectory = network.states(inputs)
    torch.testing.assert_close(trajectory[-1, :, :3], torch.full((2, 3), 0.75, dtype=DOUBLE))
    assert {name: tuple(p.shape) for name, p in network.named_parameters()} == {"W": (7, 10), "tau": (7,)}
    assert torch.equal(network.input_tau, torch.ones(3, dtype=DOUBLE))
    assert torch.count_nonzero(network.effective_weight()[:3]) == 0
    assert torch.equal(network.effective_tau()[:3], network.input_tau)


def test_initial_weights_are_seeded_uniform_with_zero_input_rows():
    a, b = make(), make()
    assert torch.equal(a.W, b.W)
    assert a.W.abs().max() <= 0.1 and a.W.abs().min() > 0
    c = make(generator=torch.Generator().manual_seed(1))
    assert not torch.equal(a.W, c.W)


def test_tau_is_projected_after_any_optimizer_step():
    network = make(tau_min=0.2)
    for optimizer in (torch.optim.SGD(network.parameters(), lr=1e3),
                      torch.optim.Adam(network.parameters(), lr=10.0)):
        network.tau.grad = torch.ones_like(network.tau)
        network.W.grad = torch.zeros_like(network.W)
        optimizer.step()
        assert network.tau.min().item() == 0.2


def test_initial_state_puts_outputs_where_asked():
    network = make()
    y0 = network.initial_state(2, torch.tensor([0.3, 0.7], dtype=DOUBLE))
    assert torch.equal(y0[:, 8:], torch.tensor([[0.3, 0.7], [0.3, 0.7]], dtype=DOUBLE))
    assert torch.count_nonzero(y0[:, :8]) == 0


def test_connectivity_mask_cuts_connections():
    network = make()
    inputs = torch.randn(5, 2, 3, dtype=DOUBLE)
    mask = torch.ones(10, 10, dtype=DOUBLE)
    mask[:, 4] = 0  # neuron 4 sends nothing
    outputs, _ = network(inputs, connectivity=mask)
    with torch.no_grad():
        network.W[:, 4] = 0
    torch.testing.assert_close(outputs, network(inputs)[0], rtol=0, atol=0)


def test_extra_repr_names_the_configuration():
    text = repr(make(grad_threshold=10.0, activation="relu"))
    assert "3, 5, 2" in text and "relu" in text and "grad_threshold=10" in text


@pytest.mark.parametrize("kwargs, message", [
    (dict(dt=-0.1), "dt must be a finite positive number"),
    (dict(dt=0.0), "dt must be"),
    (dict(dt=math.nan), "dt must be"),
    (dict(tau_min=0.0), "tau_min must be"),
    (dict(tau_min=-1.0), "tau_min must be"),
    (dict(tau_init=0.01, tau_min=0.05), "tau_init"),
    (dict(activation="tanhh"), "unknown activation 'tanhh'"),
    (dict(grad_threshold=-1.0), "grad_threshold must be"),
])
def test_bad_constructor_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make(**kwargs)


def test_bad_counts():
    with pytest.raises(ValueError, match="n_output must be an integer >= 1"):
        LeakyRNN(3, 5, 0, dt=1.0)
    with pytest.raises(ValueError, match="n_hidden"):
        LeakyRNN(3, 2.5, 1, dt=1.0)


def test_activation_of_the_wrong_type():
    with pytest.raises(TypeError, match="activation must be one of"):
        make(activation=3)


def test_wrong_input_shape_dtype_and_state():
    network = make()
    with pytest.raises(ValueError, match=r"inputs must be \(T, B, n_input\).*n_input = 3.*\(7, 4, 2\)"):
        network(torch.randn(7, 4, 2, dtype=DOUBLE))
    with pytest.raises(TypeError, match="dtype torch.float32 but the network is torch.float64"):
        network(torch.randn(7, 4, 3))
    with pytest.raises(TypeError, match="must be a torch.Tensor"):
        network([[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"y0 must be a torch.float64 tensor of shape \(4, 10\)"):
        network(torch.randn(7, 4, 3, dtype=DOUBLE), torch.zeros(4, 9, dtype=DOUBLE))
    with pytest.raises(ValueError, match="at least one time step"):
        network(torch.randn(0, 4, 3, dtype=DOUBLE))


def test_one_seed_one_initial_network_in_every_dtype():
    """W is drawn in float64 whatever the dtype: a float32 network starts at the float64 one, rounded
    (so a float32 run and a float64 run of one seed compare precision, not two draws)."""
    build = {dtype: LeakyRNN(2, 10, 4, dt=0.01, dtype=dtype, generator=torch.Generator().manual_seed(3))
             for dtype in (torch.float64, torch.float32)}
    assert torch.equal(build[torch.float32].W, build[torch.float64].W.float())
    assert torch.equal(build[torch.float32].tau, build[torch.float64].tau.float())
