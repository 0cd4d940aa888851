"""The fused epoch (leakyrnn.fused_epoch) trains bitwise as the general path's torch ops train, and
the runs it does not cover still train, by the general path."""

import contextlib
import dataclasses
import json

import pytest
import torch

from leakyrnn import fused_epoch, kernels
from leakyrnn.activations import get_activation
from leakyrnn.kernels import epoch_loops
from leakyrnn.optim import DeltaBarDelta, Momentum
from leakyrnn.population import Population
from leakyrnn.tasks import figure8_task
from leakyrnn.training import Run, TrainConfig, build_network, fit, fit_population

BASE = TrainConfig(epochs=8, lr=0.3, hidden=8, tau_min=1.0, eval_every=4, checkpoint_every=4, plot_every=0)
TIMING = ("wall_time_s", "seconds_per_epoch")
# available() compiles the loops and binds the compiled helpers (epoch_loops._update, _torch_mean).
pytestmark = pytest.mark.skipif(not kernels.available(), reason="the compiled kernels (numba) are unavailable")

# One run per optimizer with and without (4.9), L1/L2, grad_scale, both dropouts, a mixed activation
# and one that diverges (rule 1 stops it inside the loop).
COVERED = [dataclasses.replace(BASE, seed=seed, **settings) for seed, settings in enumerate((
    {},
    {"grad_threshold": 0.05},
    {"optimizer": "momentum", "momentum": 0.5, "lr": 0.1},
    {"optimizer": "momentum", "momentum": 0.3, "lr": 0.1, "grad_threshold": 0.05, "l2": 0.01},
    {"optimizer": "dbd", "dbd_lambda": 0.01, "error_cap": 0.3},
    {"optimizer": "dbd", "dbd_lambda": 0.001, "error_cap": None, "dbd_theta": 0.3, "grad_threshold": 0.05},
    {"l1": 0.02, "l2": 0.01, "grad_scale": 0.7},
    {"dropout": "random:0.25", "optimizer": "momentum", "momentum": 0.5},
    {"dropout": "groups", "optimizer": "dbd", "dbd_lambda": 0.01},
    {"activation": "relu", "lr": 0.05, "grad_threshold": 0.1},
    {"activation": "linear", "lr": 0.02, "optimizer": "momentum", "momentum": 0.4},
    {"lr": 60.0, "divergence_factor": 1.5, "early_stop": False},  # goes its whole length
    {"lr": 60.0, "divergence_factor": 1.5},
))]


def _with_initial_outputs(task):
    """The figure 8 with the outputs starting at the first target (as the biped's do)."""
    return dataclasses.replace(task, train_initial_outputs=task.train_targets[0].clone(),
                               test_initial_outputs=task.test_targets[0].clone())


def assert_same_run(mine, theirs, ignored=TIMING):
    """Two run folders hold the same curves, summary (but its ``ignored`` keys) and checkpoint, bitwise."""
    assert (mine / "curves.csv").read_text() == (theirs / "curves.csv").read_text()
    summaries = [json.loads((folder / "summary.json").read_text()) for folder in (mine, theirs)]
    for summary in summaries:
        for key in ignored:
            summary.pop(key)
    assert summaries[0] == summaries[1]
    checkpoints = [torch.load(folder / "checkpoint.pt", weights_only=True) for folder in (mine, theirs)]
    for part in ("model", "best_model"):
        for name, value in checkpoints[1][part].items():
            assert torch.equal(checkpoints[0][part][name], value), (part, name)
    states = [checkpoint["optimizer"]["state"] for checkpoint in checkpoints]
    assert states[0].keys() == states[1].keys()
    for index, state in states[1].items():
        for name, value in state.items():
            assert torch.equal(states[0][index][name], value), (index, name)
    for key in ("epoch", "best", "diverged", "curve_rows"):
        assert repr(checkpoints[0][key]) == repr(checkpoints[1][key]), key


def _train_both_ways(configs, task, tmp_path, threads=1):
    """The runs of ``configs`` as one population by the fused path (its networks split over ``threads``)
    and by the general path: their folders."""
    fused = [tmp_path / f"fused{k}" for k in range(len(configs))]
    general = [tmp_path / f"general{k}" for k in range(len(configs))]
    before = dict(fused_epoch.counts)
    previous = kernels.set_num_threads(threads)
    try:
        fit_population(configs, task, fused, progress=False)
    finally:
        kernels.set_num_threads(previous)
    assert fused_epoch.counts["fused"] > before["fused"] and fused_epoch.counts["general"] == before["general"]
    with fused_epoch.disabled():
        fit_population(configs, task, general, progress=False)
    assert fused_epoch.counts["general"] > before["general"]
    return fused, general


@pytest.mark.parametrize("update", ["epoch", "pattern"])
def test_the_fused_epoch_trains_bitwise_as_the_general_path(update, tmp_path):
    # dt = 0.3 (not a power of 2): a = dt / τ is (1 / τ) · dt, as torch computes a scalar / tensor
    configs = [dataclasses.replace(config, update=update, dt=0.3, tau_min=0.5) for config in COVERED]
    task = figure8_task(dt=0.3)
    task = _with_initial_outputs(task) if update == "pattern" else task
    fused, general = _train_both_ways(configs, task, tmp_path)
    for k in range(len(configs)):
        assert_same_run(fused[k], general[k])
    diverged = json.loads((fused[-1] / "summary.json").read_text())
    assert diverged["diverged"] and diverged["epochs_run"] < BASE.epochs


def test_a_mixed_population_ends_where_its_runs_end_one_by_one(tmp_path):
    """Activations, thresholds, learning constants, penalties and momenta differ inside one population."""
    configs = [dataclasses.replace(BASE, update="pattern", seed=k, **settings) for k, settings in enumerate((
        {"activation": "sigmoid", "lr": 0.3},
        {"activation": "scaled_sigmoid", "lr": 0.1, "grad_threshold": 0.05},
        {"activation": "linear", "lr": 0.02, "l2": 0.01, "optimizer": "momentum", "momentum": 0.3},
        {"activation": "relu", "lr": 0.05, "grad_threshold": 0.1, "l1": 0.01},
    ))]
    task = figure8_task()
    fused, general = _train_both_ways(configs, task, tmp_path, threads=2)  # the general path: a call per kind
    for k, config in enumerate(configs):
        fit(config, task, tmp_path / f"alone{k}", progress=False)
        assert_same_run(fused[k], tmp_path / f"alone{k}", TIMING + ("population_size",))
        assert_same_run(general[k], tmp_path / f"alone{k}", TIMING + ("population_size",))


def _runs(configs, task, tmp_path):
    return [Run(config, task, tmp_path / f"run{k}", False) for k, config in enumerate(configs)]


@pytest.mark.parametrize("settings, reason", [
    ({"optimizer": "adam"}, "Adam"), ({"loss": "xent"}, "MSE"), ({"clip_norm": 0.1}, "clip_norm"),
    ({"segment_length": 4}, "segment_length"), ({"dtype": "float32"}, "float64"),
    ({"cost_time": "mean"}, "cost reading"), ({"cost_patterns": "sum"}, "cost reading"),
])
def test_runs_the_fused_epoch_does_not_cover_train_by_the_general_path(settings, reason, tmp_path):
    config = dataclasses.replace(BASE, **settings)
    task = figure8_task()
    runs = _runs([BASE, config], task, tmp_path)
    assert fused_epoch.fast_path_reason(runs[:1], task) is None
    assert reason in fused_epoch.fast_path_reason(runs, task)
    for run in runs:
        run.lock.release()
    before = dict(fused_epoch.counts)
    summary = fit(config, task, tmp_path / "trained", progress=False)
    assert fused_epoch.counts["fused"] == before["fused"]
    assert fused_epoch.counts["general"] == before["general"] + config.epochs
    trained = torch.load(tmp_path / "trained" / "checkpoint.pt", weights_only=True)["model"]["W"]
    assert summary["epochs_run"] == config.epochs
    assert not torch.equal(trained, build_network(config, task).W.detach())  # it trained


def test_a_users_own_activation_takes_the_general_path(tmp_path):
    task = figure8_task()
    runs = _runs([BASE], task, tmp_path)
    runs[0].network.activation = get_activation((torch.tanh, lambda x: 1 - torch.tanh(x) ** 2))
    assert "own activation" in fused_epoch.fast_path_reason(runs, task)
    runs[0].lock.release()


class _Interrupted(Exception):
    pass


def _path(name):
    return fused_epoch.disabled() if name == "general" else contextlib.nullcontext()


@pytest.mark.parametrize("first_path, second_path", [("fused", "general"), ("general", "fused")])
def test_a_run_resumed_by_the_other_path_ends_bitwise_where_it_ends_uninterrupted(first_path, second_path,
                                                                                   tmp_path, monkeypatch):
    configs = [dataclasses.replace(config, epochs=12, update="pattern") for config in COVERED[2:9:3]]
    task = figure8_task()
    whole = [tmp_path / f"whole{k}" for k in range(len(configs))]
    fit_population(configs, task, whole, progress=False)
    cut = [tmp_path / f"cut{k}" for k in range(len(configs))]
    save_checkpoint = Run.save_checkpoint

    def save_then_stop_at_4(run, epoch, seconds):
        save_checkpoint(run, epoch, seconds)
        if epoch == 4 and run.logdir == cut[-1]:
            raise _Interrupted

    monkeypatch.setattr(Run, "save_checkpoint", save_then_stop_at_4)
    with _path(first_path), pytest.raises(_Interrupted):
        fit_population(configs, task, cut, progress=False)
    monkeypatch.undo()
    with _path(second_path):
        fit_population(configs, task, cut, progress=False, resume=True)
    for k in range(len(configs)):
        assert_same_run(cut[k], whole[k])


def test_the_loops_update_rules_equal_the_optimizers_step_by_step():
    """The loop's copies of SGD, Momentum and DeltaBarDelta (epoch_loops._update) take each step bitwise
    as the torch.optim classes take it."""
    generator = torch.Generator().manual_seed(0)
    size = 37  # odd: the optimizers' vector tails too
    for rule, make in ((epoch_loops.GD, lambda p: torch.optim.SGD([p], lr=0.3)),
                       (epoch_loops.MOMENTUM, lambda p: Momentum([p], lr=0.3, momentum=0.7)),
                       (epoch_loops.DELTA_BAR_DELTA, lambda p: DeltaBarDelta([p], lr=0.3, lam=0.01, phi=0.4,
                                                                              error_cap=1.0, theta=0.3))):
        parameter = torch.randn(size, generator=generator, dtype=torch.float64).requires_grad_()
        mine = parameter.detach().clone().numpy()
        optimizer = make(parameter)
        group = optimizer.param_groups[0]
        first = torch.full((size,), 0.3, dtype=torch.float64).numpy() if rule == epoch_loops.DELTA_BAR_DELTA \
            else torch.zeros(size, dtype=torch.float64).numpy()
        second = torch.zeros(size, dtype=torch.float64).numpy()
        for step in range(6):
            grad = torch.randn(size, generator=generator, dtype=torch.float64)
            grad[torch.rand(size, generator=generator) < 0.2] = 0.0
            error = 0.4 * step
            parameter.grad = grad.clone()
            optimizer.step(lambda: error)
            momentum = group.get("momentum", 0.0) if rule == epoch_loops.MOMENTUM else 0.0
            epoch_loops._update(mine, grad.numpy(), first, second, rule, group["lr"], momentum,
                                -(1.0 - momentum) * group["lr"], group.get("lam", 0.0) * min(error, 1.0),
                                group.get("phi", 0.0), 1.0 - group.get("theta", 0.0), torch.empty(size, dtype=torch.float64).numpy())
            assert torch.equal(torch.from_numpy(mine), parameter.detach()), (rule, step)


def test_the_loop_sums_a_mean_as_torch_does():
    lanes = fused_epoch.torch_sum_lanes(8)
    assert lanes is not None
    generator = torch.Generator().manual_seed(1)
    for count in (1, 3, 8, 13, 40):
        rows = torch.rand(5, count, generator=generator, dtype=torch.float64) * 10.0 ** torch.randint(
            -5, 5, (5, count), generator=generator)
        for row, mean in zip(rows, rows.mean(dim=1).tolist()):
            assert epoch_loops._torch_mean(row.numpy(), fused_epoch.torch_sum_lanes(count)) == mean


def test_the_population_owns_no_stale_state_after_the_loop_took_it(tmp_path):
    """The loop's stacks hold the optimizers' state: each optimizer's state is a view of its row."""
    task = figure8_task()
    runs = _runs([dataclasses.replace(BASE, optimizer="dbd", dbd_lambda=0.01, seed=k) for k in range(2)], task,
                 tmp_path)
    population = Population([run.network for run in runs], [run.optimizer for run in runs])
    epoch = fused_epoch.FusedEpoch(runs, population, task)
    epoch.train([0, 1], {0: None, 1: None})
    rates = runs[1].optimizer.state[runs[1].network.W]["lr"]
    assert rates.data_ptr() == torch.from_numpy(epoch.states[0][0])[1].data_ptr()
    for run in runs:
        run.lock.release()
