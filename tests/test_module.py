"""LeakyRNN as a PyTorch module: copies keep the τ floor, meta init, pickling, clear errors."""

import copy
import io
import pickle
import subprocess
import sys

import pytest
import torch

from leakyrnn import SAFE_GLOBALS, LeakyRNN
from leakyrnn.activations import ACTIVATION_NAMES, get_activation
from leakyrnn.tau_floor import TimeConstants
from problems import DOUBLE



def make(**kwargs):
    options = dict(dt=0.5, tau_min=0.8, dtype=DOUBLE, generator=torch.Generator().manual_seed(0))
    options.update(kwargs)
    return LeakyRNN(2, 4, 1, **options)


def user_sigma(x):  # a user's own (σ, σ') pair, as module-level functions: picklable, and allowed by name
    return torch.tanh(x)


def user_sigma_derivative(x):  # (any pair works: σ' need not be σ's derivative here)
    return torch.cosh(x)


def torch_save_load(network):
    buffer = io.BytesIO()
    torch.save(network, buffer)
    buffer.seek(0)
    with torch.serialization.safe_globals([*SAFE_GLOBALS, user_sigma, user_sigma_derivative]):
        return torch.load(buffer, weights_only=True)


def assign_loaded(network):
    fresh = make(generator=torch.Generator().manual_seed(1))
    fresh.load_state_dict(network.state_dict(), assign=True)
    return fresh


def emptied_and_loaded(network):
    empty = make(device="meta").to_empty(device="cpu")
    empty.load_state_dict(network.state_dict())
    return empty


COPIES = {
    "deepcopy": copy.deepcopy,
    "pickle": lambda network: pickle.loads(pickle.dumps(network)),
    "torch.save": torch_save_load,
    "load_state_dict(assign=True)": assign_loaded,
    "meta, to_empty, load_state_dict": emptied_and_loaded,
}


def push_tau_down(network, optimizer):
    """The step of the deepcopy example: a gradient of 5 on every τ at lr 1 would leave τ at -4."""
    network.tau.grad = torch.full_like(network.tau, 5.0)
    network.W.grad = torch.zeros_like(network.W)
    optimizer.step()


@pytest.mark.parametrize("copy_of", COPIES.values(), ids=COPIES.keys())
@pytest.mark.parametrize("optimizer_class", [torch.optim.SGD, torch.optim.Adam, torch.optim.Rprop])
def test_a_copy_keeps_the_tau_floor_under_any_optimizer(copy_of, optimizer_class):
    network = copy_of(make())
    assert isinstance(network.tau, TimeConstants) and network.tau_min == 0.8
    optimizer = optimizer_class(network.parameters(), lr=1.0)
    push_tau_down(network, optimizer)
    assert torch.equal(network.tau.detach(), torch.full((5,), 0.8, dtype=DOUBLE))


def test_the_issue_example_leaves_tau_at_its_floor():
    network = copy.deepcopy(LeakyRNN(2, 4, 1, dt=0.5, tau_min=0.8))
    optimizer = torch.optim.SGD(network.parameters(), lr=1.0)
    push_tau_down(network, optimizer)
    assert torch.equal(network.tau.detach(), torch.full((5,), 0.8))


def test_an_optimizer_made_before_a_copy_keeps_projecting_both():
    network = make()
    optimizer = torch.optim.SGD(network.parameters(), lr=1.0)
    twin, twin_optimizer = copy.deepcopy((network, optimizer))
    assert twin_optimizer.param_groups[0]["params"][1] is twin.tau
    for net, opt in ((network, optimizer), (twin, twin_optimizer)):
        push_tau_down(net, opt)
        assert net.tau.min().item() == 0.8


def test_an_optimizer_keeps_projecting_through_to_and_swapped_conversions():
    network = make(dtype=torch.float32)
    optimizer = torch.optim.SGD(network.parameters(), lr=1.0)
    network.double()  # the parameter objects stay; the optimizer still holds them
    push_tau_down(network, optimizer)
    assert network.tau.min().item() == 0.8
    torch.__future__.set_swap_module_params_on_conversion(True)
    try:
        network.float()
    finally:
        torch.__future__.set_swap_module_params_on_conversion(False)
    assert optimizer.param_groups[0]["params"][1] is network.tau and network.tau.dtype == torch.float32
    push_tau_down(network, optimizer)
    assert network.tau.min().item() == pytest.approx(0.8)


def test_a_copy_has_its_own_floor():
    network = make()
    twin = copy.deepcopy(network)
    twin.tau_min = 1.5  # projects the twin at once, and only the twin
    assert twin.tau.min().item() == 1.5 and network.tau_min == 0.8
    assert network.tau.min().item() == 1.0  # tau_init


def test_load_state_dict_projects_tau_to_the_floor():
    low = make(tau_min=0.1, tau_init=0.2)
    network = make()
    network.load_state_dict(low.state_dict())
    assert torch.equal(network.tau.detach(), torch.full((5,), 0.8, dtype=DOUBLE))
    assert torch.equal(network.input_tau, torch.full((2,), 0.8, dtype=DOUBLE))


def test_state_dict_keys_and_weights_only_load():
    network = make()
    assert list(network.state_dict()) == ["W", "tau", "input_tau"]
    buffer = io.BytesIO()
    torch.save(network.state_dict(), buffer)
    buffer.seek(0)
    loaded = torch.load(buffer, weights_only=True)
    assert type(loaded["tau"]) is torch.Tensor and torch.equal(loaded["tau"], network.tau.detach())


def test_meta_to_empty_reset_parameters_equals_an_eager_build():
    eager = LeakyRNN(3, 8, 2, dt=0.5, generator=torch.Generator().manual_seed(3))
    lazy = LeakyRNN(3, 8, 2, dt=0.5, device="meta").to_empty(device="cpu")
    lazy.reset_parameters(torch.Generator().manual_seed(3))
    assert torch.equal(lazy.input_tau, eager.input_tau)
    assert torch.equal(lazy.W, eager.W) and torch.equal(lazy.tau, eager.tau)
    inputs = torch.randn(6, 2, 3)
    assert torch.equal(lazy(inputs)[0], eager(inputs)[0])


def test_meta_then_load_state_dict_with_assign_equals_the_saved_network():
    saved = make()
    lazy = make(device="meta")
    lazy.load_state_dict(saved.state_dict(), assign=True)
    assert lazy.input_tau.device.type == "cpu"
    inputs = torch.randn(5, 3, 2, dtype=DOUBLE)
    assert torch.equal(lazy(inputs)[0], saved(inputs)[0])


ACTIVATIONS = {
    "sigmoid": "sigmoid",
    "scaled_sigmoid gain 2.5": get_activation("scaled_sigmoid", 2.5),
    "linear slope 0.5": get_activation("linear", 0.5),
    "relu": "relu",
    "a user pair": (user_sigma, user_sigma_derivative),
}


def test_every_built_in_activation_has_a_case():
    named = {get_activation(spec).name for spec in ACTIVATIONS.values()}
    assert set(ACTIVATION_NAMES) <= named


@pytest.mark.parametrize("activation", ACTIVATIONS.values(), ids=ACTIVATIONS.keys())
@pytest.mark.parametrize("copy_of", [COPIES["pickle"], COPIES["torch.save"]], ids=["pickle", "torch.save"])
def test_every_activation_pickles_and_computes_the_same(activation, copy_of):
    network = make(activation=activation)
    twin = copy_of(network)
    assert repr(twin) == repr(network)
    inputs = torch.randn(5, 3, 2, dtype=DOUBLE, requires_grad=True)
    outputs, twin_outputs = network(inputs)[0], twin(inputs)[0]
    assert torch.equal(outputs, twin_outputs)
    grads = torch.autograd.grad(outputs.sum(), [network.W, network.tau])
    twin_grads = torch.autograd.grad(twin_outputs.sum(), [twin.W, twin.tau])
    assert all(torch.equal(a, b) for a, b in zip(grads, twin_grads))


def test_a_network_pickled_into_another_process_keeps_its_floor_and_outputs():
    """What a DataLoader worker or a spawned process receives: the pickled module, in a fresh interpreter."""
    network = make(activation=get_activation("scaled_sigmoid", 2.0))
    inputs = torch.randn(4, 3, 2, dtype=DOUBLE)
    script = (
        "import pickle, sys, torch\n"
        "network, inputs = pickle.load(sys.stdin.buffer)\n"
        "optimizer = torch.optim.SGD(network.parameters(), lr=1.0)\n"
        "outputs = network(inputs)[0]\n"
        "network.tau.grad = torch.full_like(network.tau, 5.0); network.W.grad = torch.zeros_like(network.W)\n"
        "optimizer.step()\n"
        "pickle.dump((outputs, network.tau.detach()), sys.stdout.buffer)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], input=pickle.dumps((network, inputs)),
                          capture_output=True, check=True)
    outputs, tau = pickle.loads(done.stdout)
    assert torch.equal(outputs, network(inputs)[0])
    assert torch.equal(tau, torch.full((5,), 0.8, dtype=DOUBLE))


@pytest.mark.parametrize("dtype", [torch.complex64, torch.complex128, torch.int64])
def test_a_complex_or_integer_dtype_is_refused_at_construction(dtype):
    with pytest.raises(TypeError, match=rf"dtype must be a real floating-point torch.dtype.*got {dtype}"):
        LeakyRNN(2, 4, 1, dt=0.5, dtype=dtype)


@pytest.mark.filterwarnings("ignore:Complex modules")
def test_conversion_to_complex_is_refused():
    with pytest.raises(TypeError, match="real floating-point dtype, but its parameters are now torch.complex64"):
        make().to(torch.complex64)


def test_y0_on_another_device_or_dtype_says_what_was_given_and_expected():
    network = make()
    inputs = torch.randn(5, 3, 2, dtype=DOUBLE)
    with pytest.raises(ValueError, match=r"y0 is on meta but the network is on cpu"):
        network(inputs, torch.zeros(3, 7, dtype=DOUBLE, device="meta"))
    with pytest.raises(ValueError, match=r"y0 must be a torch.float64 tensor of shape \(3, 7\), "
                                         r"got torch.float32 \(3, 7\)"):
        network(inputs, torch.zeros(3, 7))
    with pytest.raises(TypeError, match="y0 must be a torch.Tensor, got list"):
        network(inputs, [0.0] * 7)


def test_under_autocast_the_network_runs_in_its_own_dtype_and_gradients_reach_a_bfloat16_layer():
    torch.manual_seed(0)
    linear, network = torch.nn.Linear(3, 2), make(dtype=torch.float32)
    inputs = torch.randn(6, 4, 3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        hidden = linear(inputs)
        outputs, final = network(hidden, torch.zeros(4, 7, dtype=torch.bfloat16))
    assert hidden.dtype == torch.bfloat16 and outputs.dtype == final.dtype == torch.float32
    assert torch.equal(outputs, network(hidden.float())[0])
    outputs.sum().backward()
    assert linear.weight.grad is not None and torch.count_nonzero(linear.weight.grad) > 0
    with pytest.raises(TypeError, match="dtype torch.bfloat16 but the network is torch.float32"):
        network(hidden)  # outside autocast: the clear error
