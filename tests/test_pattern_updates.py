"""Chapter 4's candidate reading as flags: one step per training pattern (``update="pattern"``),
the step's gradient scale and the threshold's scale (docs/model.md#per-pattern-updates)."""

import dataclasses

import pytest
import torch

from leakyrnn.loss import pattern_errors
from leakyrnn.tasks import figure8_task
from leakyrnn.training import TrainConfig, build_network, fit, fit_population

BASE = TrainConfig(epochs=3, lr=0.5, hidden=6, tau_min=1.0, eval_every=1, plot_every=0, seed=3)


def final_weights(logdir):
    model = torch.load(logdir / "checkpoint.pt", weights_only=True)["model"]
    return model["W"], model["tau"]


def test_a_pattern_epoch_is_eight_single_pattern_steps_written_out(tmp_path):
    """Each epoch steps once per pattern in their order: forward on pattern p alone, E_p (2.16), its
    gradient times grad_scale, the step (2.22)-(2.23) and the τ floor (3.9)."""
    config = dataclasses.replace(BASE, update="pattern", grad_scale=0.25, grad_threshold=0.3,
                                 threshold_scale=0.5)
    task = figure8_task()
    fit(config, task, tmp_path / "run", progress=False)

    network = build_network(dataclasses.replace(config, grad_threshold=0.3 * 0.5, threshold_scale=1.0), task)
    optimizer = torch.optim.SGD(network.parameters(), lr=config.lr)
    for _ in range(config.epochs):
        for p in range(task.train_inputs.shape[1]):
            inputs, targets = task.train_inputs[:, p:p + 1], task.train_targets[:, p:p + 1]
            outputs, _ = network(inputs, network.initial_state(1))
            loss = pattern_errors(outputs, targets, task.dt).mean()
            optimizer.zero_grad()
            loss.backward()
            for parameter in network.parameters():
                parameter.grad.mul_(config.grad_scale)
            optimizer.step()
    weight, tau = final_weights(tmp_path / "run")
    torch.testing.assert_close(weight, network.W.detach(), rtol=0, atol=0)
    torch.testing.assert_close(tau, network.tau.detach(), rtol=0, atol=0)
    assert not torch.equal(weight, build_network(config, task).W.detach())  # it trained


def test_grad_scale_and_threshold_scale_are_the_scaled_learning_constant_and_threshold(tmp_path):
    """With gradient descent, grad_scale s at c is c·s (a power of 2: both products exact), and
    threshold_scale s at threshold t is threshold t·s; 1 and 1 are the plain run."""
    task = figure8_task()
    runs = {"scaled": dataclasses.replace(BASE, grad_scale=2.0, grad_threshold=0.05, threshold_scale=4.0),
            "folded": dataclasses.replace(BASE, lr=1.0, grad_threshold=0.2),
            "neutral": dataclasses.replace(BASE, grad_scale=1.0, threshold_scale=1.0, grad_threshold=0.2, lr=1.0),
            "unscaled": dataclasses.replace(BASE, grad_threshold=0.05)}
    for name, config in runs.items():
        fit(config, task, tmp_path / name, progress=False)
    scaled, folded = final_weights(tmp_path / "scaled"), final_weights(tmp_path / "folded")
    for mine, theirs in zip(scaled, folded):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=0)
    for mine, theirs in zip(final_weights(tmp_path / "neutral"), folded):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=0)
    assert not torch.equal(final_weights(tmp_path / "unscaled")[0], scaled[0])


def test_a_pattern_population_equals_its_runs_one_by_one(tmp_path):
    task = figure8_task()
    configs = [dataclasses.replace(BASE, update="pattern", seed=seed, lr=lr, optimizer=optimizer, momentum=0.5)
               for seed, lr, optimizer in ((0, 0.5, "gd"), (1, 0.2, "momentum"), (2, 0.5, "dbd"))]
    fit_population(configs, task, [tmp_path / f"pop{k}" for k in range(3)], progress=False)
    for k, config in enumerate(configs):
        fit(config, task, tmp_path / f"alone{k}", progress=False)
        for mine, theirs in zip(final_weights(tmp_path / f"pop{k}"), final_weights(tmp_path / f"alone{k}")):
            torch.testing.assert_close(mine, theirs, rtol=0, atol=0)


@pytest.mark.parametrize("settings, message", [
    ({"update": "batch"}, "update must be one of epoch, pattern, got 'batch'"),
    ({"grad_scale": 0.0}, "grad_scale must be a finite number > 0, got 0.0"),
    ({"threshold_scale": float("nan")}, "threshold_scale must be a finite number > 0, got nan"),
])
def test_bad_update_settings_are_refused(settings, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(BASE, **settings)
