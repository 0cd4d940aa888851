"""Momentum (3.11)-(3.12), modified delta-bar-delta (3.4)-(3.10) and parameter-gradient clipping."""

import io

import pytest
import torch

from leakyrnn.clipping import clip_parameter_grad_norm_
from leakyrnn.optim import DeltaBarDelta, Momentum


def _fixed_gradient_steps(optimizer, param, gradients, errors=None):
    """Step with the given gradients (and errors, returned by the closure); return p after each step."""
    trajectory = []
    for k, gradient in enumerate(gradients):

        def closure():
            param.grad = torch.tensor(gradient, dtype=param.dtype)
            return None if errors is None else errors[k]

        if errors is None:
            closure()
            optimizer.step()
        else:
            optimizer.step(closure)
        trajectory.append(param.detach().clone())
    return trajectory


def _rosenbrock(p):
    return (1 - p[0]) ** 2 + 10 * (p[1] - p[0] ** 2) ** 2


def _saved_and_loaded(state_dict):
    """The state dict as it comes back from a file (state_dict() itself shares the live state tensors)."""
    buffer = io.BytesIO()
    torch.save(state_dict, buffer)
    buffer.seek(0)
    return torch.load(buffer)


def _train(optimizer, param, steps, closure_returns_loss=False):
    for _ in range(steps):

        def closure():
            optimizer.zero_grad()
            loss = _rosenbrock(param)
            loss.backward()
            return loss

        if closure_returns_loss:
            optimizer.step(closure)
        else:
            closure()
            optimizer.step()


# ----------------------------------------------------------------------------- Momentum


def test_momentum_first_steps_by_hand():
    # c = 0.1, a = 0.5: (1 - a) c = 0.05
    # element 0, g = 2, -1, 4:  Δ = -0.1, 0.05 - 0.05 = 0, -0.2             -> p = -0.1, -0.1, -0.3
    # element 1, g = 1, 1, 1:   Δ = -0.05, -0.05 - 0.025, -0.05 - 0.0375     -> p = -0.05, -0.125, -0.2125
    p = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    trajectory = _fixed_gradient_steps(Momentum([p], lr=0.1, momentum=0.5), p, [[2.0, 1.0], [-1.0, 1.0], [4.0, 1.0]])
    expected = [[-0.1, -0.05], [-0.1, -0.125], [-0.3, -0.2125]]
    for got, want in zip(trajectory, expected):
        torch.testing.assert_close(got, torch.tensor(want, dtype=torch.float64), rtol=0, atol=1e-15)


def test_momentum_zero_is_plain_gradient_descent():
    p = torch.tensor([1.0, -2.0], dtype=torch.float64, requires_grad=True)
    (trajectory,) = _fixed_gradient_steps(Momentum([p], lr=0.5, momentum=0.0), p, [[0.2, -0.4]])
    torch.testing.assert_close(trajectory, torch.tensor([0.9, -1.8], dtype=torch.float64))


def test_momentum_is_sgd_with_lr_scaled_by_one_minus_a():
    # Momentum(lr=c, momentum=a) == SGD(lr=(1 - a) c, momentum=a, dampening=0), from step 1, on a nonlinear loss.
    c, a = 0.01, 0.9
    ours = torch.tensor([-1.0, 1.5], dtype=torch.float64, requires_grad=True)
    theirs = ours.detach().clone().requires_grad_()
    momentum, sgd = Momentum([ours], lr=c, momentum=a), torch.optim.SGD([theirs], lr=(1 - a) * c, momentum=a)
    for _ in range(30):
        _train(momentum, ours, 1)
        _train(sgd, theirs, 1)
        torch.testing.assert_close(ours, theirs, rtol=1e-12, atol=1e-14)


def test_sgd_with_dampening_a_differs_by_a_to_the_t():
    # Constant gradient g: ours Δ(t) = -c g (1 - a^t);
    # SGD(lr=c, momentum=a, dampening=a) has b(1) = g, so Δ(t) = -c g: they differ by a^t c g.
    c, a, g = 0.1, 0.5, 2.0
    ours = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    theirs = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    ours_path = _fixed_gradient_steps(Momentum([ours], lr=c, momentum=a), ours, [[g]] * 3)
    theirs_path = _fixed_gradient_steps(torch.optim.SGD([theirs], lr=c, momentum=a, dampening=a), theirs, [[g]] * 3)
    # ours: Δ = -0.1, -0.15, -0.175 -> p = -0.1, -0.25, -0.425; theirs: Δ = -0.2 each -> p = -0.2, -0.4, -0.6
    torch.testing.assert_close(torch.cat(ours_path), torch.tensor([-0.1, -0.25, -0.425], dtype=torch.float64))
    torch.testing.assert_close(torch.cat(theirs_path), torch.tensor([-0.2, -0.4, -0.6], dtype=torch.float64))


def test_momentum_param_groups_use_their_own_constants():
    p, q = (torch.zeros(1, dtype=torch.float64, requires_grad=True) for _ in range(2))
    optimizer = Momentum([{"params": [p]}, {"params": [q], "lr": 1.0, "momentum": 0.0}], lr=0.1, momentum=0.5)
    p.grad, q.grad = torch.ones(1, dtype=torch.float64), torch.ones(1, dtype=torch.float64)
    optimizer.step()
    assert p.item() == pytest.approx(-0.05) and q.item() == pytest.approx(-1.0)


def test_momentum_state_dict_round_trip_gives_the_identical_next_step():
    p = torch.tensor([-1.0, 1.5], dtype=torch.float64, requires_grad=True)
    optimizer = Momentum([p], lr=0.01, momentum=0.9)
    _train(optimizer, p, 5)
    resumed_p = p.detach().clone().requires_grad_()
    resumed = Momentum([resumed_p], lr=0.5, momentum=0.1)
    resumed.load_state_dict(_saved_and_loaded(optimizer.state_dict()))
    _train(optimizer, p, 1)
    _train(resumed, resumed_p, 1)
    assert torch.equal(p, resumed_p)
    assert torch.equal(optimizer.state[p]["delta"], resumed.state[resumed_p]["delta"])


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"lr": -0.1, "momentum": 0.5}, "lr"),
        ({"lr": 0.1, "momentum": 1.0}, "momentum"),
        ({"lr": 0.1, "momentum": -0.1}, "momentum"),
    ],
)
def test_momentum_rejects_bad_constants(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        Momentum([torch.zeros(1, requires_grad=True)], **kwargs)


# ----------------------------------------------------------------------------- delta-bar-delta


def test_delta_bar_delta_first_steps_by_hand():
    # lr = 0.1, Λ = 0.2, φ = 0.5, E_cap = 5.
    # step 1: E = 10 -> rates unchanged (no g(0)); p = -0.1 g(1) = [-0.1, -0.1, -0.1]
    # step 2: E = 2 -> K = 0.4; g(1) g(2) = [2, -1, 0] -> rates [0.5, 0.05, 0.1]; p = [-1.1, -0.05, -0.1]
    # step 3: E = 1 -> K = 0.2; g(2) g(3) = [2, 1, 0] -> rates [0.7, 0.25, 0.1]; p = [-1.8, 0.2, -0.4]
    p = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.1, lam=0.2)
    gradients = [[1.0, 1.0, 1.0], [2.0, -1.0, 0.0], [1.0, -1.0, 3.0]]
    trajectory = _fixed_gradient_steps(optimizer, p, gradients, errors=[10.0, 2.0, 1.0])
    torch.testing.assert_close(trajectory[0], torch.full((3,), -0.1, dtype=torch.float64))
    torch.testing.assert_close(trajectory[1], torch.tensor([-1.1, -0.05, -0.1], dtype=torch.float64))
    torch.testing.assert_close(trajectory[2], torch.tensor([-1.8, 0.2, -0.4], dtype=torch.float64))
    torch.testing.assert_close(optimizer.state[p]["lr"], torch.tensor([0.7, 0.25, 0.1], dtype=torch.float64))


def test_delta_bar_delta_error_cap():
    # The same gradients twice, E = 10: K = 0.2 * 5 = 1 with the cap, 0.2 * 10 = 2 without.
    for error_cap, rate in [(5.0, 1.1), (None, 2.1)]:
        p = torch.zeros(1, dtype=torch.float64, requires_grad=True)
        optimizer = DeltaBarDelta([p], lr=0.1, lam=0.2, error_cap=error_cap)
        _fixed_gradient_steps(optimizer, p, [[1.0], [1.0]], errors=[10.0, 10.0])
        assert optimizer.state[p]["lr"].item() == pytest.approx(rate)


def test_delta_bar_delta_theta_compares_with_the_bar_average():
    # lr = 0.1, Λ = 0.1, θ = 0.5, no cap, E = 1 (K = 0.1).
    # step 1: rates unchanged; p = [-0.1, -0.1]; ḡ(1) = 0.5 g(1) = [0.5, 0.5]
    # step 2: ḡ(1) g(2) = [-0.1, 1] -> rates [0.05, 0.2]; p = [-0.09, -0.5]; ḡ(2) = [0.15, 1.25]
    # step 3: ḡ(2) g(3) = [-0.015, 1.25] -> rates [0.025, 0.3]; p = [-0.0875, -0.8]
    #         (θ = 0 would compare g(2) g(3) = 0.02 > 0 and raise the first rate instead)
    p = torch.zeros(2, dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.1, lam=0.1, error_cap=None, theta=0.5)
    gradients = [[1.0, 1.0], [-0.2, 2.0], [-0.1, 1.0]]
    trajectory = _fixed_gradient_steps(optimizer, p, gradients, errors=[1.0, 1.0, 1.0])
    torch.testing.assert_close(trajectory[1], torch.tensor([-0.09, -0.5], dtype=torch.float64))
    torch.testing.assert_close(trajectory[2], torch.tensor([-0.0875, -0.8], dtype=torch.float64))
    torch.testing.assert_close(optimizer.state[p]["lr"], torch.tensor([0.025, 0.3], dtype=torch.float64))


def test_delta_bar_delta_accepts_a_tensor_error():
    p = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.1, lam=0.2)
    _fixed_gradient_steps(optimizer, p, [[1.0], [1.0]], errors=[torch.tensor(1.0), torch.tensor([2.0])])
    assert optimizer.state[p]["lr"].item() == pytest.approx(0.1 + 0.2 * 2.0)


def test_delta_bar_delta_needs_the_error():
    p = torch.zeros(1, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.1, lam=0.2)
    p.grad = torch.ones(1)
    with pytest.raises(RuntimeError, match="closure"):
        optimizer.step()
    with pytest.raises(RuntimeError, match="None"):
        optimizer.step(lambda: None)
    with pytest.raises(ValueError, match="error E"):
        optimizer.step(lambda: -1.0)
    assert p.item() == 0.0


def test_delta_bar_delta_state_dict_round_trip_gives_the_identical_next_step():
    p = torch.tensor([-1.0, 1.5], dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=1e-3, lam=1e-4, theta=0.3)
    _train(optimizer, p, 5, closure_returns_loss=True)
    resumed_p = p.detach().clone().requires_grad_()
    resumed = DeltaBarDelta([resumed_p], lr=1.0, lam=1.0)
    resumed.load_state_dict(_saved_and_loaded(optimizer.state_dict()))
    _train(optimizer, p, 1, closure_returns_loss=True)
    _train(resumed, resumed_p, 1, closure_returns_loss=True)
    assert torch.equal(p, resumed_p)
    assert torch.equal(optimizer.state[p]["lr"], resumed.state[resumed_p]["lr"])


def test_delta_bar_delta_rates_scale_with_the_group_lr_under_lambda_lr():
    # lr 0.1 halved after every step by LambdaLR (0.5^epoch); Λ = 0.2, E = 1, so K = 0.2.
    # step 1 (lr 0.1): rates 0.1; g(1) = 1 -> p = -0.1
    # step 2 (lr 0.05): rates scaled to 0.05, then + K (g agree) -> 0.25; p = -0.1 - 0.25 = -0.35
    # step 3 (lr 0.025): rates scaled to 0.125, g(2) g(3) < 0 -> 0.0625; p = -0.35 + 0.0625 = -0.2875
    p = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.1, lam=0.2)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 0.5 ** epoch)
    expected_p, expected_rates = [-0.1, -0.35, -0.2875], [0.1, 0.25, 0.0625]
    for gradient, p_after, rates_after in zip([1.0, 1.0, -1.0], expected_p, expected_rates):
        _fixed_gradient_steps(optimizer, p, [[gradient]], errors=[1.0])
        assert p.item() == pytest.approx(p_after) and optimizer.state[p]["lr"].item() == pytest.approx(rates_after)
        scheduler.step()
    assert optimizer.param_groups[0]["lr_of_rates"] == pytest.approx(0.025)


def test_delta_bar_delta_with_a_constant_lambda_lr_takes_the_steps_it_takes_alone():
    """A scheduler that never changes lr changes nothing, bit for bit; one that does changes the steps."""
    trajectories = []
    for factor in (None, lambda epoch: 1.0, lambda epoch: 0.9 ** epoch):
        p = torch.tensor([-1.0, 1.5], dtype=torch.float64, requires_grad=True)
        optimizer = DeltaBarDelta([p], lr=1e-3, lam=1e-4, theta=0.3)
        scheduler = None if factor is None else torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        for _ in range(8):
            _train(optimizer, p, 1, closure_returns_loss=True)
            if scheduler is not None:
                scheduler.step()
        trajectories.append(p.detach().clone())
    assert torch.equal(trajectories[0], trajectories[1])
    assert not torch.equal(trajectories[0], trajectories[2])


def test_delta_bar_delta_rates_restart_at_the_lr_after_a_zero_lr():
    p = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=0.0, lam=0.0)
    _fixed_gradient_steps(optimizer, p, [[1.0]], errors=[1.0])
    assert p.item() == 0.0
    optimizer.param_groups[0]["lr"] = 0.3  # e.g. the end of a warm-up from 0
    _fixed_gradient_steps(optimizer, p, [[1.0]], errors=[1.0])
    assert optimizer.state[p]["lr"].item() == 0.3 and p.item() == pytest.approx(-0.3)


def test_delta_bar_delta_state_dict_round_trip_under_a_scheduler_gives_the_identical_next_step():
    p = torch.tensor([-1.0, 1.5], dtype=torch.float64, requires_grad=True)
    optimizer = DeltaBarDelta([p], lr=1e-3, lam=1e-4)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0 / (1 + epoch))
    for _ in range(4):
        _train(optimizer, p, 1, closure_returns_loss=True)
        scheduler.step()
    resumed_p = p.detach().clone().requires_grad_()
    resumed = DeltaBarDelta([resumed_p], lr=1.0, lam=1.0)
    resumed_scheduler = torch.optim.lr_scheduler.LambdaLR(resumed, lambda epoch: 1.0 / (1 + epoch))
    resumed.load_state_dict(_saved_and_loaded(optimizer.state_dict()))
    resumed_scheduler.load_state_dict(scheduler.state_dict())
    for opt, param, sched in ((optimizer, p, scheduler), (resumed, resumed_p, resumed_scheduler)):
        sched.step()
        _train(opt, param, 1, closure_returns_loss=True)
    assert torch.equal(p, resumed_p)
    assert torch.equal(optimizer.state[p]["lr"], resumed.state[resumed_p]["lr"])


@pytest.mark.parametrize(
    "kwargs, argument",
    [
        ({"lr": -1.0}, "lr"),
        ({"lam": -1.0}, "lam"),
        ({"phi": 1.5}, "phi"),
        ({"error_cap": 0.0}, "error_cap"),
        ({"theta": 1.0}, "theta"),
    ],
)
def test_delta_bar_delta_rejects_bad_constants(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        DeltaBarDelta([torch.zeros(1, requires_grad=True)], **{"lr": 0.1, "lam": 0.2, **kwargs})


# ----------------------------------------------------------------------------- clipping


def test_clip_parameter_grad_norm_rescales_the_joint_norm():
    p, q = torch.zeros(1, requires_grad=True), torch.zeros(1, requires_grad=True)
    p.grad, q.grad = torch.tensor([3.0]), torch.tensor([4.0])
    norm = clip_parameter_grad_norm_([p, q], max_norm=1.0)
    assert norm.item() == pytest.approx(5.0)
    assert p.grad.item() == pytest.approx(0.6) and q.grad.item() == pytest.approx(0.8)
