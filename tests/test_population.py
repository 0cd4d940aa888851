"""A grid trained as one population ends where its runs end one by one."""

import dataclasses

import pytest
import torch

from leakyrnn import LeakyRNN
from leakyrnn.population import Population
from leakyrnn.tasks import figure8_task
from leakyrnn.training import Run, TrainConfig, fit, fit_population

# No figures (plot_every = 0; it must be the same for a whole population): at the default 500 every run
# draws two fresh ones at its last epoch, a second a run, from copies of outputs already scored.
CONFIGS = [dataclasses.replace(config, plot_every=0) for config in (
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=0),
    TrainConfig(epochs=40, lr=0.1, tau_min=1.0, eval_every=10, seed=1, optimizer="momentum", momentum=0.5),
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=2, optimizer="dbd", dbd_lambda=0.001,
                l2=0.005),
    TrainConfig(epochs=40, lr=0.3, tau_min=0.5, eval_every=10, seed=3, dropout="random:0.2"),
    TrainConfig(epochs=40, lr=0.01, tau_min=1.0, eval_every=10, seed=5, optimizer="adam"),  # steps alone
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=6, clip_norm=0.05, l1=0.01),
    TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, seed=7, dropout="groups"),
    TrainConfig(epochs=40, lr=50.0, tau_min=1.0, eval_every=10, seed=4, divergence_factor=2.0),  # diverges
)]


def assert_population_equals_one_by_one(configs, tmp_path):
    """fit_population's runs end where fit (a population of one) ends each of them, bitwise."""
    task = figure8_task()
    together = fit_population(configs, task, [tmp_path / f"pop{k}" for k in range(len(configs))],
                              progress=False)
    for k, (config, summary) in enumerate(zip(configs, together)):
        alone = fit(config, task, tmp_path / f"alone{k}", progress=False)
        for key in ("final_train_error", "best_test_error", "epochs_run", "diverged", "final_errors"):
            assert repr(summary[key]) == repr(alone[key]), (k, key)  # repr: nan equals nan
        mine = torch.load(tmp_path / f"pop{k}" / "checkpoint.pt", weights_only=True)
        theirs = torch.load(tmp_path / f"alone{k}" / "checkpoint.pt", weights_only=True)
        for part in ("model", "best_model"):
            for name in theirs[part]:
                torch.testing.assert_close(mine[part][name], theirs[part][name], rtol=0, atol=0)
    return together


def test_population_equals_one_by_one(tmp_path):
    together = assert_population_equals_one_by_one(CONFIGS, tmp_path)
    assert together[-1]["diverged"] and not any(s["diverged"] for s in together[:-1])
    assert together[-1]["epochs_run"] < 40


def test_a_cross_entropy_population_equals_one_by_one(tmp_path):
    assert_population_equals_one_by_one([TrainConfig(epochs=20, lr=0.3, tau_min=1.0, seed=seed, loss="xent",
                                                     plot_every=0) for seed in (0, 1)], tmp_path)


def test_population_outputs_equal_each_networks_own():
    task = figure8_task()
    networks = [LeakyRNN(3, 30, 2, dt=1.0, tau_min=0.4 * (k + 1), tau_init=2.0, dtype=torch.float64,
                         generator=torch.Generator().manual_seed(k)) for k in range(3)]
    with torch.no_grad():
        for k, network in enumerate(networks):
            network.tau[:] = torch.linspace(0.2, 3.0, 32, dtype=torch.float64)  # some below the floors
    alone = [network(task.train_inputs)[0] for network in networks]
    population = Population(networks, [torch.optim.SGD(n.parameters(), lr=0.1) for n in networks])
    together = population.outputs([0, 1, 2], task.train_inputs, None, [None] * 3)
    for k, outputs in enumerate(alone):
        assert torch.equal(together[:, k], outputs), k
    with torch.no_grad():
        networks[1].W.add_(1.0)  # a network's parameters are views of the population's rows
    assert torch.equal(population.weight[1], networks[1].W)
    assert torch.equal(population.outputs([1], task.train_inputs, None, [None])[:, 0],
                       networks[1](task.train_inputs)[0])


class _Interrupted(Exception):
    pass


def test_a_resumed_population_ends_bitwise_where_an_uninterrupted_one_ends(tmp_path, monkeypatch):
    configs = [TrainConfig(epochs=40, lr=0.3, tau_min=1.0, eval_every=10, checkpoint_every=10, seed=0,
                           plot_every=0, **extra)
               for extra in ({}, {"optimizer": "momentum", "momentum": 0.5},
                             {"optimizer": "dbd", "dbd_lambda": 0.001, "dropout": "random:0.2"})]
    task = figure8_task()
    whole = fit_population(configs, task, [tmp_path / f"whole{k}" for k in range(3)], progress=False)
    interrupted = [tmp_path / f"cut{k}" for k in range(3)]
    save_checkpoint = Run.save_checkpoint

    def save_then_stop_at_20(run, epoch, seconds):
        save_checkpoint(run, epoch, seconds)
        if epoch == 20 and run.logdir == interrupted[-1]:
            raise _Interrupted

    monkeypatch.setattr(Run, "save_checkpoint", save_then_stop_at_20)
    with pytest.raises(_Interrupted):
        fit_population(configs, task, interrupted, progress=False)
    monkeypatch.undo()
    resumed = fit_population(configs, task, interrupted, progress=False, resume=True)
    for k in range(3):
        assert resumed[k]["final_train_error"] == whole[k]["final_train_error"], k
        expected = torch.load(tmp_path / f"whole{k}" / "checkpoint.pt", weights_only=True)
        got = torch.load(interrupted[k] / "checkpoint.pt", weights_only=True)
        for key, value in expected["model"].items():
            assert torch.equal(got["model"][key], value), (k, key)
        for index, state in expected["optimizer"]["state"].items():
            for key, value in state.items():
                assert torch.equal(got["optimizer"]["state"][index][key], value), (k, key)


def test_a_population_checkpoint_holds_its_own_network_only(tmp_path):
    configs = [TrainConfig(epochs=2, seed=k, optimizer="momentum", momentum=0.5, plot_every=0) for k in range(8)]
    fit_population(configs, figure8_task(), [tmp_path / f"pop{k}" for k in range(8)], progress=False)
    fit(configs[0], figure8_task(), tmp_path / "alone", progress=False)
    size_alone = (tmp_path / "alone" / "checkpoint.pt").stat().st_size
    assert (tmp_path / "pop0" / "checkpoint.pt").stat().st_size < 1.1 * size_alone


def test_runs_of_another_shape_are_refused(tmp_path):
    configs = [TrainConfig(epochs=2), TrainConfig(epochs=2, hidden=10)]
    try:
        fit_population(configs, figure8_task(), [tmp_path / "a", tmp_path / "b"], progress=False)
    except ValueError as error:
        assert "must share" in str(error)
    else:
        raise AssertionError("a population of two shapes was accepted")
