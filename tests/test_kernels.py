"""The compiled time loops (leakyrnn.kernels) against the torch loops of leakyrnn.functional."""

import os
import subprocess
import sys

import pytest
import torch

from leakyrnn import functional, kernels, leaky_integrator
from leakyrnn.activations import ACTIVATION_NAMES, Activation, get_activation
from leakyrnn.reference import leaky_integrator_autograd

pytestmark = pytest.mark.skipif(not kernels.available(), reason="numba is not installed")

ACTIVATIONS = [("sigmoid", None), ("scaled_sigmoid", 3.0), ("scaled_sigmoid", 0.7),
               ("linear", 1.0), ("linear", 0.4), ("relu", None)]
RTOL = 1e-13


def test_every_built_in_activation_has_a_kernel_case():
    assert {name for name, _ in ACTIVATIONS} == set(ACTIVATION_NAMES)


def _problem(seed, dtype=torch.float64, steps=None, batch=None, n=None, n_input=None,
             dt=None):
    generator = torch.Generator().manual_seed(seed)

    def draw(*high):
        return int(torch.randint(*high, (1,), generator=generator))

    steps = steps or draw(1, 40)
    batch = batch or draw(1, 6)
    n = n or draw(2, 12)
    n_input = draw(0, n) if n_input is None else n_input
    dt = dt or float(torch.empty(1).uniform_(0.05, 1.0, generator=generator))
    weight = torch.randn(n, n, generator=generator, dtype=dtype) * 0.8
    tau = torch.rand(n, generator=generator, dtype=dtype) * 2 + 0.1  # a = dt/τ both sides of 0.5
    inputs = torch.randn(steps, batch, n_input, generator=generator, dtype=dtype)
    y0 = torch.randn(batch, n, generator=generator, dtype=dtype)
    grad_states = torch.randn(steps, batch, n, generator=generator, dtype=dtype)
    return weight, tau, inputs, y0, dt, grad_states


def _assert_close(actual, expected, rtol=RTOL):
    assert actual.shape == expected.shape and actual.dtype == expected.dtype
    scale = expected.abs().max().clamp(min=1e-300)
    error = ((actual - expected).abs().max() / scale).item()
    assert error <= rtol, f"relative error {error:.2e} > {rtol:.0e}"


def _activation(name, scale):
    return get_activation(name, scale) if name != "sigmoid" and name != "relu" else get_activation(name)


def test_supports():
    weight = torch.zeros(3, 3, dtype=torch.float64)
    for name, scale in ACTIVATIONS:
        assert kernels.supports(weight, _activation(name, scale))
        assert kernels.supports(weight.float(), _activation(name, scale))
    assert not kernels.supports(weight, get_activation((torch.tanh, lambda x: 1 - torch.tanh(x) ** 2)))
    assert not kernels.supports(weight.half(), get_activation("sigmoid"))
    assert not kernels.supports(weight.to(torch.int64), get_activation("sigmoid"))
    with kernels.disabled():
        assert not kernels.supports(weight, get_activation("sigmoid"))
    assert kernels.supports(weight, get_activation("sigmoid"))


def test_environment_switch():
    code = ("import torch; from leakyrnn import kernels, get_activation; "
            "print(kernels.enabled(), kernels.supports(torch.zeros(3, 3, dtype=torch.float64), "
            "get_activation('sigmoid')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                            env={**os.environ, "LEAKYRNN_DISABLE_KERNEL": "1"})
    assert result.stdout.split() == ["False", "False"]
    assert kernels.enabled()  # this process was started without it


def _one_of_k(weight, a, inputs, y0):
    """A single network's arguments as the K = 1 case of the loops' batched form."""
    return weight.unsqueeze(0), torch.as_tensor(a).unsqueeze(0), inputs.unsqueeze(1), y0.unsqueeze(0)


@pytest.mark.parametrize("name,scale", ACTIVATIONS)
@pytest.mark.parametrize("count", [1, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_forward_loop_matches_torch(name, scale, count, seed):
    activation = _activation(name, scale)
    problems = [_problem(seed, steps=17, batch=3, n=7, n_input=2, dt=0.4 + 0.1 * j) for j in range(count)]
    weight, a, inputs, y0 = (torch.stack(parts, dim) for parts, dim in zip(
        zip(*[(p[0], p[4] / p[1], p[2], p[3]) for p in problems]), (0, 0, 1, 0)))
    states, pre = kernels.euler_forward(weight, a, inputs, y0, activation)
    states_ref, pre_ref = functional.euler_forward(weight, a, inputs, y0, activation)
    assert states.shape == (18, count, 3, 7) and pre.shape == (17, count, 3, 7)
    _assert_close(states, states_ref)
    _assert_close(pre, pre_ref)


def _gradients(weight, tau, inputs, y0, dt, activation, threshold, grad_states, output_start=0,
               grad_final=None, **grad_kwargs):
    """States and (dW, dτ, dI, dy0) of L = Σ grad_states · outputs (+ grad_final · y(T))."""
    leaves = [t.clone().requires_grad_() for t in (weight, tau, inputs, y0)]
    outputs, final = leaky_integrator(*leaves[:2], leaves[2], leaves[3], dt, activation, threshold,
                                      output_start=output_start, return_final=True)
    loss = (outputs * grad_states[..., output_start:]).sum()
    if grad_final is not None:
        loss = loss + (final * grad_final).sum()
    grads = torch.autograd.grad(loss, leaves, **grad_kwargs)
    return [outputs.detach(), final.detach()] + [g.detach() for g in grads]


@pytest.mark.parametrize("name,scale", ACTIVATIONS)
@pytest.mark.parametrize("threshold", [None, 0.4])
@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("errors", ["all states", "outputs", "outputs and final", "final"])
def test_fused_backward_matches_torch(name, scale, threshold, seed, errors):
    """The whole LeakyIntegratorBPTT (compiled forward, one-pass backward) against the torch loops."""
    activation = _activation(name, scale)
    problem = _problem(seed, n_input=1)
    n = problem[0].shape[0]
    output_start = 0 if errors == "all states" else n - 1 - seed % 2
    grad_final = (torch.randn(problem[3].shape, dtype=problem[3].dtype, generator=torch.Generator().manual_seed(seed))
                  if "final" in errors else None)  # its own seed: the same draw in any order of tests
    grad_states = problem[5] * (0 if errors == "final" else 1)
    fused = _gradients(*problem[:5], activation, threshold, grad_states, output_start, grad_final)
    with kernels.disabled():
        plain = _gradients(*problem[:5], activation, threshold, grad_states, output_start, grad_final)
    for actual, wanted in zip(fused, plain):  # outputs, final, dW, dτ, dI, dy0
        _assert_close(actual, wanted)


def test_fused_backward_without_saved_sigmoid():
    activation = get_activation("scaled_sigmoid", 2.0)
    problem = _problem(5)
    previous = kernels._state["save_sigmoid"]
    kernels._state["save_sigmoid"] = False
    try:
        fused = _gradients(*problem[:5], activation, 0.5, problem[5])
    finally:
        kernels._state["save_sigmoid"] = previous
    with kernels.disabled():
        plain = _gradients(*problem[:5], activation, 0.5, problem[5])
    for actual, wanted in zip(fused, plain):
        _assert_close(actual, wanted)


def _assert_matches_plain_autograd(weight, tau, inputs, y0, dt, activation, grad_states):
    """States, final state and gradients of leaky_integrator equal autograd through the loop."""
    fused = _gradients(weight, tau, inputs, y0, dt, activation, None, grad_states)
    leaves = [t.clone().requires_grad_() for t in (weight, tau, inputs, y0)]
    states = leaky_integrator_autograd(*leaves, dt, activation)
    grads = torch.autograd.grad(states, leaves, grad_states)
    for actual, wanted in zip(fused, [states.detach(), states[-1].detach(), *grads]):
        _assert_close(actual, wanted, rtol=1e-12)


@pytest.mark.parametrize("name,scale", ACTIVATIONS)
def test_matches_plain_autograd(name, scale):
    activation = _activation(name, scale)
    weight, tau, inputs, y0, dt, grad_states = _problem(6, steps=25, batch=3, n=6, n_input=2)
    _assert_matches_plain_autograd(weight, tau, inputs, y0, dt, activation, grad_states)


@pytest.mark.parametrize("name,scale", [("sigmoid", None), ("scaled_sigmoid", 3.0),
                                        ("linear", 0.5), ("relu", None)])
def test_gradcheck_with_kernel(name, scale):
    activation = _activation(name, scale)
    weight, tau, inputs, y0, dt, _ = _problem(7, steps=6, batch=2, n=4, n_input=2, dt=0.5)
    weight, tau, inputs, y0 = (t.clone().requires_grad_() for t in (weight, tau, inputs, y0))
    assert kernels.supports(weight, activation)

    def run(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, dt, activation)

    def outputs_and_final(weight, tau, inputs, y0):
        return leaky_integrator(weight, tau, inputs, y0, dt, activation, output_start=3,
                                return_final=True)

    assert torch.autograd.gradcheck(run, (weight, tau, inputs, y0))
    assert torch.autograd.gradcheck(outputs_and_final, (weight, tau, inputs, y0))


def test_custom_activation_falls_back():
    """A user (σ, σ') pair is not the kernels' business; the torch loops give the right gradient."""
    activation = get_activation((torch.tanh, lambda x: 1 - torch.tanh(x) ** 2))
    assert isinstance(activation, Activation) and activation.name is None
    weight, tau, inputs, y0, dt, grad_states = _problem(8, steps=20, batch=3, n=5, n_input=2)
    assert not kernels.supports(weight, activation)
    _assert_matches_plain_autograd(weight, tau, inputs, y0, dt, activation, grad_states)

    def run(weight, tau):
        return leaky_integrator(weight, tau, inputs[:5], y0, dt, activation)

    assert torch.autograd.gradcheck(run, (weight.clone().requires_grad_(),
                                          tau.clone().requires_grad_()))


def test_float32_close_to_torch():
    activation = get_activation("scaled_sigmoid", 3.0)
    problem = _problem(9, dtype=torch.float32, steps=30, batch=4, n=9, n_input=3)
    fused = _gradients(*problem[:5], activation, 0.5, problem[5])
    with kernels.disabled():
        plain = _gradients(*problem[:5], activation, 0.5, problem[5])
    for actual, wanted in zip(fused, plain):
        _assert_close(actual, wanted, rtol=1e-5)


def test_odd_layouts_and_sizes():
    activation = get_activation("sigmoid")
    weight, tau, inputs, y0, dt, grad_states = _problem(11, steps=9, batch=3, n=5, n_input=2)
    weight_t = weight.t().contiguous().t()  # a non-contiguous weight
    inputs_nc = inputs.transpose(0, 1).contiguous().transpose(0, 1)
    y0_nc = y0.t().contiguous().t()
    a = dt / tau
    for w, i, y in [(weight_t, inputs_nc, y0_nc), (weight, inputs[:, :, :0], y0)]:
        states, pre = kernels.euler_forward(*_one_of_k(w, a, i, y), activation)
        states_ref, pre_ref = functional.euler_forward(*_one_of_k(w, a, i, y), activation)
        _assert_close(states, states_ref)
        _assert_close(pre, pre_ref)
    # one step, one pattern
    fused = _gradients(weight, tau, inputs[:1, :1], y0[:1], dt, activation, 0.3, grad_states[:1, :1])
    with kernels.disabled():
        plain = _gradients(weight, tau, inputs[:1, :1], y0[:1], dt, activation, 0.3,
                           grad_states[:1, :1])
    for actual, wanted in zip(fused, plain):
        _assert_close(actual, wanted)


def test_extreme_pre_activations():
    """Saturated sigmoids (exp overflow / underflow) and NaN behave as torch.sigmoid does."""
    activation = get_activation("sigmoid")
    x = torch.tensor([[-800.0, -745.5, -709.0, -40.0, -1e-300, 0.0, 3.0, 40.0, 709.0, 800.0]],
                     dtype=torch.float64)
    weight = torch.eye(10, dtype=torch.float64)
    y0 = x.clone()
    inputs = torch.zeros(1, 1, 0, dtype=torch.float64)
    states, pre = kernels.euler_forward(*_one_of_k(weight, torch.ones(10, dtype=torch.float64),
                                                   inputs, y0), activation)
    expected = torch.sigmoid(x)
    assert torch.allclose(states[1], expected, rtol=1e-15, atol=1e-300)
    weight = torch.eye(10, dtype=torch.float64)
    y0 = torch.cat([x, x]).clone()
    y0[0, 3] = float("nan")
    a = torch.full((10,), 0.3, dtype=torch.float64)
    inputs = torch.zeros(1, 2, 0, dtype=torch.float64)
    states, _ = kernels.euler_forward(*_one_of_k(weight, a, inputs, y0), activation)
    states_ref, _ = functional.euler_forward(*_one_of_k(weight, a, inputs, y0), activation)
    assert torch.equal(torch.isnan(states), torch.isnan(states_ref))
    assert torch.isnan(states[1, 0, 0]).any() and not torch.isnan(states[1, 0, 1]).any()


def test_exp_within_one_and_a_half_ulp_of_numpy():
    """The kernels' vectorisable exp (FMA-contracted) over its whole range, subnormals included."""
    import numpy as np

    kernels._kernels()
    generator = np.random.default_rng(0)
    x = np.concatenate([generator.standard_normal(20000) * 5, generator.uniform(-709, 745, 20000),
                        np.linspace(-0.7, 0.7, 2001), [-709.7, 745.0, 744.4, 708.3]])
    out = np.empty_like(x)
    kernels._exp_neg(x, out, np.empty((2, x.size)))
    expected = np.exp(-x)
    assert np.all(np.abs(out - expected) <= 1.5 * np.spacing(expected))


def test_float32_exp_within_one_and_a_half_ulp():
    """The float32 exp (computed in float32) against float64's exp rounded to float32, over the whole
    float32 range: overflow to inf above 88.72, subnormal results down to 2^-149, 0 below -103.97."""
    import numpy as np

    kernels._kernels()
    generator = np.random.default_rng(1)
    x = np.concatenate([generator.standard_normal(20000) * 5, generator.uniform(-88.8, 104.5, 20000),
                        np.linspace(-0.7, 0.7, 2001), [-88.8, -88.72, -88.7, 87.3, 103.2, 103.97, 104.0, 1e30,
                                                       -1e30, np.inf, -np.inf]]).astype(np.float32)
    out = np.empty_like(x)
    kernels._exp_neg(x, out, np.empty((2, x.size), dtype=np.float32))
    with np.errstate(over="ignore"):
        expected = np.exp(-x.astype(np.float64)).astype(np.float32)
    finite = np.isfinite(expected)
    assert np.array_equal(out[~finite], expected[~finite])
    error = np.abs(out[finite].astype(np.float64) - expected[finite])
    assert np.all(error <= 1.5 * np.spacing(expected[finite]).astype(np.float64))
    assert np.any(expected == 0) and np.any((expected > 0) & (expected < np.finfo(np.float32).tiny))
    nan = np.array([np.nan], dtype=np.float32)
    kernels._exp_neg(nan, out[:1], np.empty((2, 1), dtype=np.float32))
    assert np.isnan(out[0])


def test_import_does_not_compile():
    code = "import sys, leakyrnn; print('numba' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_without_numba_falls_back():
    code = """
import sys
sys.modules["numba"] = None  # as if numba were not installed
import torch
from leakyrnn import kernels, leaky_integrator, get_activation
from leakyrnn.reference import leaky_integrator_autograd
act = get_activation("sigmoid")
g = torch.Generator().manual_seed(0)
w = (torch.randn(4, 4, generator=g, dtype=torch.float64) * 0.5).requires_grad_()
tau = (torch.rand(4, generator=g, dtype=torch.float64) + 0.5).requires_grad_()
x = torch.randn(7, 2, 1, generator=g, dtype=torch.float64)
y0 = torch.zeros(2, 4, dtype=torch.float64)
assert not kernels.supports(w, act) and not kernels.available()
got = torch.autograd.grad(leaky_integrator(w, tau, x, y0, 0.5, act).square().sum(), (w, tau))
ref = torch.autograd.grad(leaky_integrator_autograd(w, tau, x, y0, 0.5, act).square().sum(), (w, tau))
assert all(torch.allclose(a, b, rtol=1e-12, atol=0) for a, b in zip(got, ref))
print("ok")
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr


@pytest.mark.parametrize("activation,threshold", [("sigmoid", None), ("scaled_sigmoid", 1.0)])
def test_leakyrnn_same_with_and_without_kernel(activation, threshold):
    from leakyrnn import LeakyRNN

    net = LeakyRNN(2, 5, 3, dt=0.1, activation=activation, tau_init=0.3, grad_threshold=threshold,
                   dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    inputs = torch.randn(30, 4, 2, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    results = []
    for flag in (True, False):
        net.zero_grad(set_to_none=True)
        with kernels.disabled() if not flag else torch.enable_grad():
            outputs, final = net(inputs)
            (outputs.square().mean() + final.sum()).backward()
        results.append([outputs.detach(), final.detach(), net.W.grad.clone(), net.tau.grad.clone()])
    for actual, wanted in zip(*results):
        _assert_close(actual, wanted)


def test_backward_after_switching_kernels_off():
    """A kernel forward (which keeps s(x), not x) and a generic backward still agree."""
    activation = get_activation("scaled_sigmoid", 2.0)
    weight, tau, inputs, y0, dt, grad_states = _problem(12)
    leaves = [t.clone().requires_grad_() for t in (weight, tau, inputs, y0)]
    states = leaky_integrator(*leaves, dt, activation, 0.5)
    with kernels.disabled():
        grads = torch.autograd.grad(states, leaves, grad_states)
    expected = _gradients(weight, tau, inputs, y0, dt, activation, 0.5, grad_states)
    del expected[1]  # the final state
    for actual, wanted in zip([states.detach(), *grads], expected):
        _assert_close(actual, wanted)


def test_pooled_buffers_are_reused_only_when_free():
    """The forward's big buffers come from a pool; one still referred to is never handed out again."""
    activation = get_activation("sigmoid")
    weight, tau, inputs, y0, dt, _ = _problem(13, steps=20, batch=3, n=6, n_input=2)
    first = leaky_integrator(weight, tau, inputs, y0, dt, activation)
    kept = first.clone()
    second = leaky_integrator(2 * weight, tau, inputs, y0, dt, activation)
    assert torch.equal(first, kept) and not torch.equal(second, kept)
    pointer = second.data_ptr()
    del second
    third = leaky_integrator(2 * weight, tau, inputs, y0, dt, activation)
    assert third.data_ptr() == pointer  # the freed buffer, not a fresh one
    assert torch.equal(first, kept)


def test_stale_cache_index_is_dropped(tmp_path):
    """An index written from other kernel sources is removed (numba then compiles afresh); the
    stamp records the sources; with a matching stamp, and for other files, nothing is removed."""
    from leakyrnn.kernels import compiler

    digest = compiler.sources_digest()
    assert len(digest) == 64
    ours, others = tmp_path / "rnn_loops._forward_loop-87.py311.nbi", tmp_path / "mine.f-3.py311.nbi"
    machine_code = tmp_path / "rnn_loops._forward_loop-87.py311.1.nbc"
    for path in (ours, others, machine_code):
        path.write_bytes(b"x")
    (tmp_path / "leakyrnn-kernels.sha256").write_text("0" * 64)  # written from other sources
    compiler.drop_stale_cache(tmp_path, digest)
    assert not ours.exists() and others.exists() and machine_code.exists()
    assert (tmp_path / "leakyrnn-kernels.sha256").read_text() == digest
    ours.write_bytes(b"x")  # written from these sources: kept
    compiler.drop_stale_cache(tmp_path, digest)
    assert ours.exists()
    compiler.drop_stale_cache(tmp_path / "new", digest)  # no cache yet: only the stamp
    assert (tmp_path / "new" / "leakyrnn-kernels.sha256").read_text() == digest
