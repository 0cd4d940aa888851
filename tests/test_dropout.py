"""Hidden-neuron dropout (§3.8): random isolation and group alternation."""

import pytest
import torch

from leakyrnn import LeakyRNN
from leakyrnn.dropout import GroupAlternation, RandomIsolation, frozen_entries, isolation_mask, keep_frozen
from leakyrnn.optim import Momentum
from leakyrnn.regularization import add_weight_penalty_grad_


def _mask(*rows):
    return torch.tensor([[c == "1" for c in row] for row in rows])


# ----------------------------------------------------------------------------- the masks


def test_isolation_mask_cuts_row_and_column():
    expected = _mask("1011", "0000", "1011", "1011")
    assert torch.equal(isolation_mask(4, torch.tensor([1])), expected)


@pytest.mark.parametrize("p, n_isolated", [(0.033, 1), (0.066, 2), (0.1, 3), (0.5, 15), (0.0, 0), (1.0, 30)])
def test_random_isolation_isolates_round_p_n_hidden_hidden_neurons(p, n_isolated):
    dropout = RandomIsolation(3, 30, 2, p, seed=0)
    for epoch in range(5):
        isolated = dropout.isolated_neurons(epoch)
        assert len(isolated) == n_isolated and len(set(isolated.tolist())) == n_isolated
        assert all(3 <= i < 33 for i in isolated.tolist())  # hidden neurons only
        mask = dropout.training_mask(epoch)
        cut = torch.zeros(35, dtype=torch.bool)
        cut[isolated] = True
        assert torch.equal(mask.any(dim=1), ~cut) and torch.equal(mask.any(dim=0), ~cut)
        assert mask.sum().item() == (35 - n_isolated) ** 2


def test_random_isolation_is_reproducible_from_the_seed():
    forwards = [RandomIsolation(3, 30, 2, 0.1, seed=7).training_mask(e) for e in range(10)]
    backwards = [RandomIsolation(3, 30, 2, 0.1, seed=7).training_mask(e) for e in reversed(range(10))][::-1]
    assert all(torch.equal(f, b) for f, b in zip(forwards, backwards))
    assert len({tuple(RandomIsolation(3, 30, 2, 0.1, seed=7).isolated_neurons(e).tolist()) for e in range(10)}) > 1
    other_seed = [RandomIsolation(3, 30, 2, 0.1, seed=8).training_mask(e) for e in range(10)]
    assert not all(torch.equal(f, o) for f, o in zip(forwards, other_seed))


def test_random_isolation_evaluates_the_whole_network():
    assert torch.equal(RandomIsolation(3, 30, 2, 0.5, seed=0).evaluation_mask(), torch.ones(35, 35, dtype=torch.bool))


@pytest.mark.parametrize(
    "kwargs, argument", [({"p": 1.5}, "p"), ({"seed": -1}, "seed"), ({"n_hidden": 2.5}, "n_hidden")]
)
def test_random_isolation_rejects_bad_arguments(kwargs, argument):
    with pytest.raises(ValueError, match=argument):
        RandomIsolation(**{"n_input": 3, "n_hidden": 30, "n_output": 2, "p": 0.1, "seed": 0, **kwargs})


def test_group_alternation_masks():
    # 1 input (0), hidden upper half {1, 2}, lower half {3, 4}, 1 output (5)
    dropout = GroupAlternation(1, 4, 1)
    combined = _mask("111111", "111001", "111001", "100111", "100111", "111111")
    upper = _mask("111001", "111001", "111001", "000000", "000000", "111001")
    lower = _mask("100111", "000000", "000000", "100111", "100111", "100111")
    assert torch.equal(dropout.evaluation_mask("combined"), combined)
    assert torch.equal(dropout.evaluation_mask("upper half"), upper)
    assert torch.equal(dropout.evaluation_mask("lower half"), lower)
    assert [torch.equal(dropout.training_mask(e), upper) for e in range(4)] == [True, False, True, False]
    assert [torch.equal(dropout.training_mask(e), lower) for e in range(4)] == [False, True, False, True]


def test_group_alternation_rejects_bad_arguments():
    with pytest.raises(ValueError, match="n_hidden must be even"):
        GroupAlternation(3, 29, 2)
    with pytest.raises(ValueError, match="which"):
        GroupAlternation(3, 30, 2).evaluation_mask("both")


def test_remove_cross_group_weights():
    weight = torch.ones(6, 6)
    GroupAlternation(1, 4, 1).remove_cross_group_weights_(weight)
    assert torch.equal(weight, _mask("111111", "111001", "111001", "100111", "100111", "111111").float())


def test_frozen_entries():
    upper = GroupAlternation(1, 4, 1).evaluation_mask("upper half")
    frozen_weight, frozen_neurons = frozen_entries(upper)
    assert torch.equal(frozen_weight, ~upper)
    assert frozen_neurons.tolist() == [False, False, False, True, True, False]
    _, none_isolated = frozen_entries(GroupAlternation(1, 4, 1).combined_mask())
    assert not none_isolated.any()


# ----------------------------------------------------------------------------- with the network

ISOLATED = 3  # hidden neuron of a 2-4-2 network (neurons 2..5 are hidden)


def _network():
    generator = torch.Generator().manual_seed(0)
    return LeakyRNN(2, 4, 2, dt=0.5, init_range=1.0, generator=generator, dtype=torch.float64)


def _batch():
    generator = torch.Generator().manual_seed(1)
    inputs = torch.rand(12, 3, 2, generator=generator, dtype=torch.float64)
    targets = torch.rand(12, 3, 2, generator=generator, dtype=torch.float64)
    return inputs, targets


def test_isolated_neuron_neither_receives_nor_sends():
    model = _network()
    inputs, _ = _batch()
    y0 = torch.rand(3, 8, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    mask = isolation_mask(8, torch.tensor([ISOLATED]))
    trajectory = model.states(inputs, y0, connectivity=mask)
    # Receives nothing: x = 0, so y(k) = σ(0) + (y(0) - σ(0)) (1 - a)^k with a = dt/τ = 0.5.
    k = torch.arange(13, dtype=torch.float64)
    expected = 0.5 + (y0[:, ISOLATED, None] - 0.5) * 0.5**k
    torch.testing.assert_close(trajectory[:, :, ISOLATED], expected.T, rtol=0, atol=1e-15)
    # Sends nothing: changing its state and its weights leaves every other neuron as it was.
    with torch.no_grad():
        model.W[:, ISOLATED] += 1.0
        model.W[ISOLATED - model.n_input, :] -= 1.0
    y0[:, ISOLATED] += 1.0
    changed = model.states(inputs, y0, connectivity=mask)
    others = [i for i in range(8) if i != ISOLATED]
    assert torch.equal(changed[:, :, others], trajectory[:, :, others])


def _train_epoch(model, optimizer, mask, freeze):
    inputs, targets = _batch()
    optimizer.zero_grad()
    outputs, _ = model(inputs, connectivity=mask)
    ((outputs - targets) ** 2).sum().backward()
    add_weight_penalty_grad_(model.W, 0.0, 0.01 if freeze else 0.0, 12)
    if freeze:
        with keep_frozen(mask, model.W, model.tau):
            optimizer.step()
    else:
        optimizer.step()


@pytest.mark.parametrize(
    "make_optimizer, freeze, moves",
    [
        (lambda ps: torch.optim.SGD(ps, lr=0.1), False, False),  # zero gradients: plain GD leaves them
        (lambda ps: Momentum(ps, lr=0.1, momentum=0.5), False, True),  # the velocity still moves them
        (lambda ps: Momentum(ps, lr=0.1, momentum=0.5), True, False),
        (lambda ps: torch.optim.Adam(ps, lr=0.01), True, False),
    ],
    ids=["SGD", "Momentum-unmasked", "Momentum-keep_frozen", "Adam+L2-keep_frozen"],
)
def test_isolated_neuron_gets_no_update(make_optimizer, freeze, moves):
    model = _network()
    optimizer = make_optimizer(model.parameters())
    everything = torch.ones(8, 8, dtype=torch.bool)
    _train_epoch(model, optimizer, everything, freeze)  # builds up a velocity / moments
    mask = isolation_mask(8, torch.tensor([ISOLATED]))
    weight_before, tau_before = model.effective_weight().detach(), model.effective_tau().detach()
    _train_epoch(model, optimizer, mask, freeze)
    weight, tau = model.effective_weight().detach(), model.effective_tau().detach()
    frozen_weight, frozen_neurons = frozen_entries(mask)
    weight_kept = torch.equal(weight[frozen_weight], weight_before[frozen_weight])
    tau_kept = torch.equal(tau[frozen_neurons], tau_before[frozen_neurons])
    assert (weight_kept and tau_kept) is not moves
    assert not torch.equal(weight[~frozen_weight], weight_before[~frozen_weight])  # the rest did train


def test_group_alternation_never_connects_the_groups():
    model = _network()
    dropout = GroupAlternation(2, 4, 2)
    dropout.remove_cross_group_weights_(model.W)
    cross = ~dropout.combined_mask()
    assert cross.sum().item() == 8 and torch.all(model.effective_weight()[cross] == 0)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.01)
    for epoch in range(4):
        mask = dropout.training_mask(epoch)
        resting = dropout.groups[1 - epoch % 2]
        weight_before, tau_before = model.effective_weight().detach(), model.effective_tau().detach()
        _train_epoch(model, optimizer, mask, freeze=True)
        weight, tau = model.effective_weight().detach(), model.effective_tau().detach()
        assert torch.all(weight[cross] == 0)
        assert torch.equal(weight[resting], weight_before[resting])  # rows of the resting group
        assert torch.equal(weight[:, resting], weight_before[:, resting])  # and its columns
        assert torch.equal(tau[resting], tau_before[resting])


def test_keep_frozen_checks_shapes():
    with pytest.raises(ValueError, match="tau"):
        with keep_frozen(torch.ones(3, 3, dtype=torch.bool), torch.zeros(3, 3), torch.zeros(2)):
            pass
    with pytest.raises(ValueError, match=r"weight must have shape \(M, 3\) with M <= 3"):
        with keep_frozen(torch.ones(3, 3, dtype=torch.bool), torch.zeros(4, 3)):
            pass
