"""LeakyRNNCell: one Euler step (2.14) with nn.RNNCell's face, sharing its parameters with a LeakyRNN."""

import io

import pytest
import torch
from torch.func import functional_call

from leakyrnn import SAFE_GLOBALS, LeakyRNN, LeakyRNNCell
from problems import DOUBLE

TOLERANCE = {torch.float64: dict(rtol=1e-12, atol=1e-13), torch.float32: dict(rtol=2e-5, atol=2e-6)}


def make(dtype=DOUBLE, **options):
    return LeakyRNN(2, 5, 2, dt=0.3, dtype=dtype, init_range=0.8, generator=torch.Generator().manual_seed(0),
                    **options)


def _problem(dtype, batched, steps=9):
    generator = torch.Generator().manual_seed(1)
    shape = (steps, 3, 2) if batched else (steps, 2)
    inputs = torch.randn(*shape, generator=generator, dtype=DOUBLE).to(dtype)
    y0 = torch.randn(*shape[1:-1], 9, generator=generator, dtype=DOUBLE).to(dtype)
    return inputs, y0


def _cell_loop(cell, inputs, y0):
    y, outputs = y0, []
    for step_input in inputs:
        y = cell(step_input, y)
        outputs.append(y[..., cell.network.output_slice])
    return torch.stack(outputs), y



@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("batched", [True, False], ids=["batched", "unbatched"])
def test_a_loop_of_the_cell_is_the_network(kernel, dtype, batched):
    network = make(dtype)
    inputs, y0 = (t.requires_grad_() for t in _problem(dtype, batched))
    results = []
    for run in (lambda: network(inputs, y0), lambda: _cell_loop(LeakyRNNCell.from_network(network), inputs, y0)):
        outputs, final = run()
        loss = outputs.sin().sum() + final.square().sum()
        results.append((outputs, final, *torch.autograd.grad(loss, (network.W, network.tau, inputs, y0))))
    for name, ours, theirs in zip(("outputs", "final", "W", "tau", "inputs", "y0"), *results):
        assert ours.shape == theirs.shape, name
        torch.testing.assert_close(ours, theirs, **TOLERANCE[dtype], msg=name)


def test_the_cell_shares_the_networks_parameters():
    network = make()
    cell = LeakyRNNCell.from_network(network)
    assert cell.network is network and LeakyRNNCell.from_network(network).network is network
    assert [name for name, _ in cell.named_parameters()] == ["network.W", "network.tau"]
    assert all(a is b for a, b in zip(cell.parameters(), network.parameters()))
    optimizer = torch.optim.AdamW(cell.parameters(), lr=0.1, weight_decay=0.5)
    before = network.W.detach().clone()
    cell(torch.ones(2, dtype=DOUBLE), torch.ones(9, dtype=DOUBLE)).sum().backward()
    optimizer.step()
    assert not torch.equal(network.W.detach(), before)
    network.float()
    assert cell(torch.ones(2), None).dtype == torch.float32


def test_a_cell_built_from_arguments_is_the_network_of_those_arguments():
    cell = LeakyRNNCell(2, 5, 2, dt=0.3, dtype=DOUBLE, init_range=0.8, generator=torch.Generator().manual_seed(0))
    network = make()
    assert all(torch.equal(a, b) for a, b in zip(cell.state_dict().values(), network.state_dict().values()))
    y = torch.rand(4, 9, dtype=DOUBLE)
    step_input = torch.rand(4, 2, dtype=DOUBLE)
    assert torch.equal(cell(step_input, y), LeakyRNNCell.from_network(network)(step_input, y))
    assert torch.equal(cell(step_input), cell(step_input, torch.zeros(4, 9, dtype=DOUBLE)))


def test_one_step_by_hand():
    network = make()
    y = torch.rand(3, 9, dtype=DOUBLE)
    step_input = torch.rand(3, 2, dtype=DOUBLE)
    a = network.dt / network.effective_tau().detach()
    drive = torch.sigmoid(y @ network.effective_weight().detach().T)
    drive[:, :2] += step_input
    torch.testing.assert_close(LeakyRNNCell.from_network(network)(step_input, y), (1 - a) * y + a * drive, rtol=1e-15, atol=1e-15)


def test_gradcheck_and_gradgradcheck_over_parameters_input_and_state():
    cell = LeakyRNNCell.from_network(make())
    names = [name for name, _ in cell.named_parameters()]
    step_input, y = torch.rand(3, 2, dtype=DOUBLE), torch.rand(3, 9, dtype=DOUBLE)
    leaves = tuple(t.detach().clone().requires_grad_() for t in (*cell.parameters(), step_input, y))

    def step(weight, tau, step_input, y):
        return functional_call(cell, dict(zip(names, (weight, tau))), (step_input, y))

    assert torch.autograd.gradcheck(step, leaves)
    assert torch.autograd.gradgradcheck(step, leaves)


def test_torch_func_vmap_and_jacrev():
    cell = LeakyRNNCell.from_network(make())
    params = {name: p.detach() for name, p in cell.named_parameters()}
    step_inputs, ys = torch.rand(4, 2, dtype=DOUBLE), torch.rand(4, 9, dtype=DOUBLE)
    vmapped = torch.func.vmap(lambda i, y: functional_call(cell, params, (i, y)))(step_inputs, ys)
    torch.testing.assert_close(vmapped, cell(step_inputs, ys).detach(), rtol=1e-14, atol=1e-15)
    jacobian = torch.func.jacrev(lambda y: functional_call(cell, params, (step_inputs[0], y)))(ys[0])
    expected = torch.autograd.functional.jacobian(lambda y: cell(step_inputs[0], y), ys[0])
    torch.testing.assert_close(jacobian, expected, rtol=1e-13, atol=1e-15)


def test_torch_compile_and_jit_trace_give_the_eager_steps():
    cell = LeakyRNNCell.from_network(make())
    step_input, y = torch.rand(3, 2, dtype=DOUBLE), torch.rand(3, 9, dtype=DOUBLE)
    eager = cell(step_input, y)
    compiled = torch.compile(cell, fullgraph=True)
    torch.testing.assert_close(compiled(step_input, y), eager, rtol=1e-14, atol=1e-15)
    traced = torch.jit.trace(cell, (step_input, y))
    other_input, other_y = torch.rand(5, 2, dtype=DOUBLE), torch.rand(5, 9, dtype=DOUBLE)
    assert torch.equal(traced(other_input, other_y), cell(other_input, other_y))
    weight_grad, = torch.autograd.grad(compiled(step_input, y).sum(), cell.network.W)
    eager_grad, = torch.autograd.grad(eager.sum(), cell.network.W)
    torch.testing.assert_close(weight_grad, eager_grad, rtol=1e-14, atol=1e-15)


def test_a_whole_pickled_cell_loads_with_weights_only():
    cell = LeakyRNNCell.from_network(make())
    buffer = io.BytesIO()
    torch.save(cell, buffer)
    buffer.seek(0)
    with torch.serialization.safe_globals(SAFE_GLOBALS):
        twin = torch.load(buffer, weights_only=True)
    step_input, y = torch.rand(3, 2, dtype=DOUBLE), torch.rand(3, 9, dtype=DOUBLE)
    assert torch.equal(twin(step_input, y), cell(step_input, y))


@pytest.mark.parametrize("call, message", [
    (lambda cell: cell(torch.ones(3, 3, dtype=DOUBLE)), r"input must have shape \(B, 2\) or unbatched \(2,\)"),
    (lambda cell: cell(torch.ones(3, 2, dtype=DOUBLE), torch.ones(3, 8, dtype=DOUBLE)), r"y must have shape \(B, 9\)"),
    (lambda cell: cell(torch.ones(3, 2)), "input must be a torch.float64 tensor"),
    (lambda cell: cell(torch.ones(3, 2, dtype=DOUBLE), torch.ones(2, 9, dtype=DOUBLE)), "one batch size"),
    (lambda cell: cell([1.0, 2.0]), "input must be a torch.Tensor"),
    (lambda cell: LeakyRNNCell.from_network(cell), "from_network needs a LeakyRNN"),
])
def test_bad_calls_are_refused_clearly(call, message):
    with pytest.raises((TypeError, ValueError), match=message):
        call(LeakyRNNCell.from_network(make()))
