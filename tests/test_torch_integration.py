"""leaky_integrator and LeakyRNN inside PyTorch's machinery: the custom operators, torch.compile
(fullgraph), torch.export, meta and fake tensors, torch.func (grad, vmap, jacrev), double
backward (gradgradcheck) and torch.jit.trace.  Tiny sizes: compiling is the slow part."""

import contextlib
import warnings

import pytest
import torch
from torch._subclasses.fake_tensor import FakeTensorMode
from torch.utils._python_dispatch import TorchDispatchMode

from leakyrnn import LeakyRNN, get_activation, leaky_integrator
from leakyrnn.loss import pattern_errors
from leakyrnn.engine import kernel_loops
from leakyrnn.reference import leaky_integrator_autograd
from problems import DOUBLE

DT = 0.5



def _network(threshold=None):
    return LeakyRNN(2, 4, 2, dt=DT, dtype=DOUBLE, init_range=0.5, grad_threshold=threshold,
                    generator=torch.Generator().manual_seed(0))


def _inputs(steps=6, batch=3, seed=1):
    return torch.randn(steps, batch, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(seed))


def _problem(count=None, n=5, batch=3, steps=6, seed=2):
    generator = torch.Generator().manual_seed(seed)
    lead = () if count is None else (count,)
    weight = 0.6 * torch.randn(*lead, n, n, generator=generator, dtype=DOUBLE)
    tau = 0.4 + torch.rand(*lead, n, generator=generator, dtype=DOUBLE)
    inputs = torch.randn(steps, *lead, batch, 2, generator=generator, dtype=DOUBLE)
    y0 = torch.randn(*lead, batch, n, generator=generator, dtype=DOUBLE)
    return weight, tau, inputs, y0


def _loss_and_gradients(network, inputs):
    network.zero_grad(set_to_none=True)
    outputs, final = network(inputs)
    (outputs.square().sum() + final.sum()).backward()
    return outputs.detach(), final.detach(), network.W.grad.clone(), network.tau.grad.clone()


class _OperatorLog(TorchDispatchMode):
    """The names of the operators dispatched under it."""

    def __init__(self):
        super().__init__()
        self.names = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.names.append(str(func))
        return func(*args, **(kwargs or {}))


@pytest.mark.parametrize("name,scale,keep_sigmoid", [("sigmoid", None, True), ("scaled_sigmoid", 2.0, False),
                                                     ("relu", None, False)])
def test_operators_pass_opcheck(name, scale, keep_sigmoid):
    """Schemas, fake implementations (shapes and strides) and AOT dispatch of torch.ops.leakyrnn.*."""
    weight, tau, inputs, y0 = _problem(count=2)
    a = DT / tau
    activation = get_activation(name, scale)
    arguments = (weight, a, inputs, y0, activation.name, float(activation.scale))
    torch.library.opcheck(torch.ops.leakyrnn.states, arguments)
    torch.library.opcheck(torch.ops.leakyrnn.forward, (*arguments, keep_sigmoid))
    states, saved = torch.ops.leakyrnn.forward(*arguments, keep_sigmoid)
    grad_outputs, grad_final = torch.randn(6, 2, 3, 2, dtype=DOUBLE), torch.randn(2, 3, 5, dtype=DOUBLE)
    for errors, threshold in (((grad_outputs, grad_final), 0.3), ((None, grad_final), None), ((grad_outputs, None), None)):
        torch.library.opcheck(torch.ops.leakyrnn.backward,
                              (weight, a, inputs, states, saved, keep_sigmoid, *errors, 3, activation.name,
                               float(activation.scale), threshold, True))


def test_operators_give_the_eager_results():
    """The operators compute what the direct eager call computes, bit for bit."""
    weight, tau, inputs, y0 = (t.requires_grad_() for t in _problem(count=2))
    direct = leaky_integrator(weight, tau, inputs, y0, DT, get_activation("sigmoid"), 0.3, output_start=3)
    direct_grads = torch.autograd.grad(direct.square().sum(), (weight, tau, inputs, y0))
    with _OperatorLog() as log:  # a dispatch mode: the call goes through the operators
        routed = leaky_integrator(weight, tau, inputs, y0, DT, get_activation("sigmoid"), 0.3, output_start=3)
        routed_grads = torch.autograd.grad(routed.square().sum(), (weight, tau, inputs, y0))
    assert "leakyrnn.forward.default" in log.names and "leakyrnn.backward.default" in log.names
    assert torch.equal(routed, direct)
    assert all(torch.equal(a, b) for a, b in zip(routed_grads, direct_grads))
    assert kernel_loops.direct(weight, inputs)  # plain eager tensors: straight to the loops


@pytest.mark.parametrize("threshold", [None, 0.5])
def test_compile_fullgraph_gives_the_eager_gradients(kernel, threshold):
    """torch.compile(fullgraph=True) (dynamo + AOTAutograd): no graph break, the same bits."""
    torch._dynamo.reset()
    network = _network(threshold)
    inputs = _inputs()
    eager = _loss_and_gradients(network, inputs)
    compiled = _loss_and_gradients(torch.compile(network, fullgraph=True, backend="aot_eager"), inputs)
    for actual, expected in zip(compiled, eager):
        assert torch.equal(actual, expected)


def test_compile_with_inductor_keeps_the_operators_strides():
    """The default backend checks every operator's output against its fake implementation's strides."""
    torch._dynamo.reset()
    network = _network()
    inputs = _inputs()
    eager = _loss_and_gradients(network, inputs)
    compiled = _loss_and_gradients(torch.compile(network, fullgraph=True), inputs)
    for actual, expected in zip(compiled, eager):
        torch.testing.assert_close(actual, expected, rtol=1e-13, atol=1e-15)


def test_export_records_the_operator_and_runs_on_new_inputs(kernel):
    network = _network()
    program = torch.export.export(network, (_inputs(),))
    operators = {str(node.target) for node in program.graph.nodes}
    assert ("leakyrnn.forward.default" in operators) == kernel
    new_inputs = _inputs(seed=5)
    for actual, expected in zip(program.module()(new_inputs), network(new_inputs)):
        assert torch.equal(actual, expected)


def test_meta_tensors_propagate_shapes():
    network = LeakyRNN(2, 4, 2, dt=DT, dtype=DOUBLE, device="meta")
    outputs, final = network(torch.empty(9, 5, 2, dtype=DOUBLE, device="meta"))
    assert outputs.shape == (9, 5, 2) and final.shape == (5, 8) and outputs.device.type == "meta"
    (outputs.sum() + final.sum()).backward()
    assert network.W.grad.shape == (6, 8) and network.tau.grad.device.type == "meta"


@pytest.mark.parametrize("count", [None, 3], ids=["one network", "K=3"])
def test_fake_tensors_propagate_shapes_through_forward_and_backward(kernel, count):
    with FakeTensorMode():
        weight, tau, inputs, y0 = (torch.empty(t.shape, dtype=DOUBLE).requires_grad_() for t in _problem(count))
        outputs, final = leaky_integrator(weight, tau, inputs, y0, DT, get_activation("sigmoid"), 0.3,
                                          output_start=3, return_final=True)
        grads = torch.autograd.grad(outputs.sum() + final.sum(), (weight, tau, inputs, y0))
    lead = () if count is None else (count,)
    assert outputs.shape == (6, *lead, 3, 2) and final.shape == (*lead, 3, 5)
    assert [g.shape for g in grads] == [t.shape for t in (weight, tau, inputs, y0)]


def _reference_loss(weight, tau, inputs, y0, activation, threshold=None):
    return leaky_integrator_autograd(weight, tau, inputs, y0, DT, activation, threshold).square().sum()


@pytest.mark.parametrize("segment_length", [None, 4], ids=["whole", "segments"])
def test_func_grad_matches_plain_autograd(kernel, segment_length):
    weight, tau, inputs, y0 = _problem()
    activation = get_activation("sigmoid")

    def loss(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, DT, activation,
                                segment_length=segment_length).square().sum()

    ours = torch.func.grad(loss, argnums=(0, 1, 2, 3))(weight, tau, inputs, y0)
    theirs = torch.func.grad(_reference_loss, argnums=(0, 1, 2, 3))(weight, tau, inputs, y0, activation)
    for actual, expected in zip(ours, theirs):
        torch.testing.assert_close(actual, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("segment_length", [None, 4], ids=["whole", "segments"])
def test_vmap_over_input_sequences_equals_one_call_each(kernel, segment_length):
    weight, tau, _, y0 = _problem()
    sequences = torch.randn(4, 6, 3, 2, dtype=DOUBLE, generator=torch.Generator().manual_seed(7))
    activation = get_activation("relu")

    def run(inputs):
        return leaky_integrator(weight, tau, inputs, y0, DT, activation, output_start=2,
                                segment_length=segment_length)

    def loss(weight, inputs):
        return run(inputs).square().sum()

    batched = torch.func.vmap(run)(sequences)
    one_by_one = torch.stack([run(inputs) for inputs in sequences])
    torch.testing.assert_close(batched, one_by_one, rtol=1e-14, atol=0)
    per_sequence = torch.func.vmap(torch.func.grad(loss), in_dims=(None, 0))(weight, sequences)
    expected = torch.stack([torch.func.grad(loss)(weight, inputs) for inputs in sequences])
    torch.testing.assert_close(per_sequence, expected, rtol=1e-13, atol=1e-15)


def test_jacrev_matches_plain_autograd(kernel):
    weight, tau, inputs, y0 = _problem(steps=4)
    activation = get_activation("scaled_sigmoid", 2.0)
    ours = torch.func.jacrev(lambda w, t: leaky_integrator(w, t, inputs, y0, DT, activation), argnums=(0, 1))(
        weight, tau)
    theirs = torch.func.jacrev(
        lambda w, t: leaky_integrator_autograd(w, t, inputs, y0, DT, activation), argnums=(0, 1))(weight, tau)
    for actual, expected in zip(ours, theirs):
        torch.testing.assert_close(actual, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("threshold", [None, 0.05], ids=["no threshold", "threshold active"])
@pytest.mark.parametrize("count,segment_length", [(None, None), (2, None), (None, 3)],
                         ids=["one network", "K=2", "segments"])
def test_gradgradcheck(kernel, threshold, count, segment_length):
    """The backward is differentiable (create_graph=True): gradients of gradients by finite differences.

    With the threshold active the first derivative is the normalised one (4.9), and that is
    the function whose derivative is checked."""
    leaves = [t.requires_grad_() for t in _problem(count, n=4, batch=2, steps=4)]
    activation = get_activation("sigmoid")

    def run(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, DT, activation, threshold, output_start=2,
                                return_final=True, segment_length=segment_length)

    assert torch.autograd.gradgradcheck(run, leaves)


def test_hessian_vector_product_matches_plain_autograd(kernel):
    weight, tau, inputs, y0 = (t.requires_grad_() for t in _problem())
    activation = get_activation("sigmoid")
    products = []
    for function in (leaky_integrator, leaky_integrator_autograd):
        loss = function(weight, tau, inputs, y0, DT, activation).square().sum()
        grad_weight, = torch.autograd.grad(loss, weight, create_graph=True)
        products.append(torch.autograd.grad(grad_weight.sin().sum(), (weight, tau, inputs, y0)))
    for actual, expected in zip(*products):
        torch.testing.assert_close(actual, expected, rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("mode", ["no_grad", "grad"])
def test_jit_trace_computes_new_inputs(kernel, mode):
    """A traced module follows new inputs (other batch size and length), gradients included;
    the default trace check passes."""
    network = _network(threshold=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", torch.jit.TracerWarning)  # the shape checks run at trace time
        with torch.no_grad() if mode == "no_grad" else contextlib.nullcontext():
            traced = torch.jit.trace(network, (_inputs(),))
    for inputs in (_inputs(batch=5, seed=8), _inputs(steps=11, seed=9)):
        expected = _loss_and_gradients(network, inputs)
        network.zero_grad(set_to_none=True)
        outputs, final = traced(inputs)
        (outputs.square().sum() + final.sum()).backward()
        for actual, wanted in zip((outputs.detach(), final.detach(), network.W.grad, network.tau.grad), expected):
            assert torch.equal(actual, wanted)


def test_pattern_errors_under_func_compile_and_double_backward(kernel):
    """The error (2.16) inside torch.func.grad/vmap, torch.compile(fullgraph) and a second derivative:
    the same values as its formula written out in torch ops."""
    generator = torch.Generator().manual_seed(3)
    outputs = torch.randn(5, 3, 2, dtype=DOUBLE, generator=generator)
    targets = torch.randn(5, 3, 2, dtype=DOUBLE, generator=generator)

    def ours(y):
        return pattern_errors(y, targets, DT).sin().sum()

    def formula(y):
        return (0.5 * DT * (y - targets).square().sum(-1).sum(0)).sin().sum()

    torch.testing.assert_close(torch.func.grad(ours)(outputs), torch.func.grad(formula)(outputs),
                               rtol=1e-13, atol=1e-15)
    batch = torch.stack([outputs, 2 * outputs])
    torch.testing.assert_close(torch.func.vmap(torch.func.grad(ours))(batch),
                               torch.func.vmap(torch.func.grad(formula))(batch), rtol=1e-13, atol=1e-15)
    torch.testing.assert_close(torch.compile(ours, fullgraph=True, backend="eager")(outputs), formula(outputs),
                               rtol=1e-13, atol=0)
    assert torch.autograd.gradgradcheck(lambda y: pattern_errors(y, targets, DT), outputs.clone().requires_grad_())
