"""Stacked optimizer rules take K optimizers' steps at once, bitwise as the optimizers take them."""

import pytest
import torch

from leakyrnn.optim import DeltaBarDelta, Momentum
from leakyrnn.optim.stacked import PlainSGD, stacked_rule

K, N = 5, 7  # N odd: the elementwise kernels' vector tails are exercised too

OPTIMIZERS = {
    "sgd": lambda params, k: torch.optim.SGD(params, lr=0.1 + 0.3 * k),
    "momentum": lambda params, k: Momentum(params, lr=0.2 + 0.1 * k, momentum=0.15 * k),
    "dbd": lambda params, k: DeltaBarDelta(params, lr=0.05 * (k + 1), lam=0.01 * k, phi=0.1 + 0.2 * k,
                                           error_cap=None if k == 3 else 2.0, theta=0.2 * (k % 2)),
}


def _networks(seed):
    generator = torch.Generator().manual_seed(seed)
    return [[torch.randn(N, N, generator=generator, dtype=torch.float64).requires_grad_(),
             torch.rand(N, generator=generator, dtype=torch.float64).add_(1).requires_grad_()]
            for _ in range(K)]


def _gradients(step, like):
    """Gradients with sign changes and exact zeros between steps (delta-bar-delta's three cases)."""
    generator = torch.Generator().manual_seed(100 + step)
    grads = [torch.randn(p.shape, generator=generator, dtype=torch.float64) for p in like]
    for grad in grads:
        grad[torch.rand(grad.shape, generator=generator) < 0.2] = 0.0
    return grads


@pytest.mark.parametrize("kind", sorted(OPTIMIZERS))
def test_stacked_steps_equal_each_optimizers_own(kind):
    alone = _networks(0)
    optimizers = [OPTIMIZERS[kind](params, k) for k, params in enumerate(alone)]
    rule = stacked_rule(optimizers[0], alone[0])
    stacked = [torch.stack([params[i].detach() for params in alone]) for i in range(2)]
    states = [{name: torch.stack([rule.initial_state(params[i], optimizer.param_groups[0])[name]
                                  for params, optimizer in zip(alone, optimizers)])
               for name in rule.initial_state(alone[0][i], optimizers[0].param_groups[0])} for i in range(2)]
    for step in range(6):
        errors = [0.5 + step + k for k in range(K)]  # some above the cap
        for k, (params, optimizer) in enumerate(zip(alone, optimizers)):
            for p, grad in zip(params, _gradients(step * K + k, params)):
                p.grad = grad
            optimizer.step(lambda: errors[k])
        grads = [torch.stack([_gradients(step * K + k, alone[k])[i] for k in range(K)]) for i in range(2)]
        rule.stacked_update_(stacked, grads, states, [o.param_groups[0] for o in optimizers], errors)
        for i in range(2):
            for k, (params, optimizer) in enumerate(zip(alone, optimizers)):
                assert torch.equal(stacked[i][k], params[i].detach()), (step, i, k)
                for name, value in optimizer.state[params[i]].items():
                    assert torch.equal(states[i][name][k], value), (step, i, k, name)


@pytest.mark.filterwarnings("ignore:Detected call of `lr_scheduler")  # stacked_groups step stacked
def test_stacked_delta_bar_delta_follows_each_group_lr_as_the_optimizers_do():
    """Under LambdaLR (each network its own factor) the stacked rates scale as each optimizer's own."""
    alone, twins = _networks(0), _networks(0)
    optimizers = [OPTIMIZERS["dbd"](params, k) for k, params in enumerate(alone)]
    stacked_groups = [OPTIMIZERS["dbd"](params, k) for k, params in enumerate(twins)]  # the same groups, apart
    schedulers = [torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch, k=k: (0.7 + 0.1 * k) ** epoch)
                  for k, optimizer in list(enumerate(optimizers)) + list(enumerate(stacked_groups))]
    groups = [optimizer.param_groups[0] for optimizer in stacked_groups]
    stacked = [torch.stack([params[i].detach() for params in alone]) for i in range(2)]
    states = [{name: torch.stack([DeltaBarDelta.initial_state(params[i], group)[name]
                                  for params, group in zip(alone, groups)]) for name in ("lr", "bar_grad")}
              for i in range(2)]
    for step in range(5):
        errors = [0.5 + step + k for k in range(K)]
        for k, (params, optimizer) in enumerate(zip(alone, optimizers)):
            for p, grad in zip(params, _gradients(step * K + k, params)):
                p.grad = grad
            optimizer.step(lambda: errors[k])
        grads = [torch.stack([_gradients(step * K + k, alone[k])[i] for k in range(K)]) for i in range(2)]
        DeltaBarDelta.stacked_update_(stacked, grads, states, groups, errors)
        for scheduler in schedulers:
            scheduler.step()
        for i in range(2):
            for k, params in enumerate(alone):
                assert torch.equal(stacked[i][k], params[i].detach()), (step, i, k)
                assert torch.equal(states[i]["lr"][k], optimizers[k].state[params[i]]["lr"]), (step, i, k)
    assert groups[1]["lr_of_rates"] == optimizers[1].param_groups[0]["lr_of_rates"] != 0.1


def test_which_optimizers_have_a_stacked_rule():
    params = _networks(0)[0]
    assert stacked_rule(torch.optim.SGD(params, lr=0.1), params) is PlainSGD
    assert stacked_rule(Momentum(params, lr=0.1, momentum=0.5), params) is Momentum
    assert stacked_rule(DeltaBarDelta(params, lr=0.1, lam=0.01), params) is DeltaBarDelta
    for own_steps in (torch.optim.SGD(params, lr=0.1, momentum=0.9), torch.optim.SGD(params, lr=0.1, weight_decay=1e-3),
                      torch.optim.Adam(params, lr=0.1), torch.optim.SGD(params, lr=torch.tensor(0.1)),
                      torch.optim.SGD([{"params": params[:1]}, {"params": params[1:]}], lr=0.1),
                      torch.optim.SGD(params[::-1], lr=0.1)):
        assert stacked_rule(own_steps, params) is None, own_steps


def test_stacked_delta_bar_delta_refuses_a_negative_error():
    params = _networks(0)[0]
    optimizer = DeltaBarDelta(params, lr=0.1, lam=0.01)
    stacked = [p.detach().unsqueeze(0).clone() for p in params]
    states = [{name: value.unsqueeze(0) for name, value in DeltaBarDelta.initial_state(p, optimizer.param_groups[0]).items()}
              for p in params]
    with pytest.raises(ValueError, match="error E"):
        DeltaBarDelta.stacked_update_(stacked, [torch.ones_like(p) for p in stacked], states,
                                      optimizer.param_groups, [-1.0])
