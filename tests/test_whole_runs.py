"""Runs that go their whole length, the cost readings of docs/figure8.md#readings, and dropout
scored as dropout is (docs/model.md#dropout): each against what it must equal."""

import csv
import dataclasses
import json

import pytest
import torch

from leakyrnn import LeakyRNN, training
from leakyrnn.checkpoint import load_checkpoint
from leakyrnn.dropout import GroupAlternation, RandomIsolation
from leakyrnn.loss import pattern_errors
from thesis.studies import STUDIES
from leakyrnn.tasks import figure8_task
from leakyrnn.training import CHECKPOINT_KEYS, TrainConfig, build_network, cost_scale, fit, read_curves

TASK = figure8_task(count=2)


def config(**settings) -> TrainConfig:
    return TrainConfig.for_task("figure8", **{"epochs": 60, "hidden": 6, "eval_every": 10, "plot_every": 0,
                                              "checkpoint_every": 30, **settings})


def curves_text(folder) -> str:
    return (folder / "curves.csv").read_text()


def test_a_run_without_early_stop_goes_its_whole_length_where_the_rule_would_stop_it(tmp_path):
    blowing = dict(lr=30.0, divergence_window=20, epochs=120)
    stopped = fit(config(**blowing), TASK, tmp_path / "user", progress=False)
    whole = fit(config(**blowing, early_stop=False), TASK, tmp_path / "study", progress=False)
    assert stopped["diverged"] and stopped["epochs_run"] < 120
    assert not whole["diverged"] and whole["epochs_run"] == 120
    assert whole["verdict"] == "blew up"  # read from the whole curve
    # the two runs are one run up to where the rule stopped the first
    assert curves_text(tmp_path / "study").startswith(curves_text(tmp_path / "user"))


def test_every_study_runs_its_runs_their_whole_length(tmp_path):
    for study in STUDIES.values():
        argv = study.argv(study.parts[0][0], [], tmp_path)
        assert argv[argv.index("--early-stop") + 1] == "off"


def test_a_resume_may_turn_early_stop_off(tmp_path, monkeypatch):
    """Whether a run stops early decides when it ends, not how it trains: a resume may change it."""
    first = config(epochs=60)
    check = training.Run.check_divergence

    def interrupted_at_epoch_40(self, loss, epoch):
        if epoch == 40:
            raise KeyboardInterrupt
        return check(self, loss, epoch)
    monkeypatch.setattr(training.Run, "check_divergence", interrupted_at_epoch_40)
    with pytest.raises(training.TrainingInterrupted):
        fit(first, TASK, tmp_path / "a", progress=False)  # its checkpoint is epoch 30's
    monkeypatch.setattr(training.Run, "check_divergence", check)
    summary = fit(dataclasses.replace(first, early_stop=False), TASK, tmp_path / "a", progress=False, resume=True)
    assert summary["config"]["early_stop"] is False and summary["epochs_run"] == 60
    fit(first, TASK, tmp_path / "b", progress=False)
    assert curves_text(tmp_path / "a") == curves_text(tmp_path / "b")


@pytest.mark.parametrize("reading, factor", [({"cost_patterns": "sum"}, 2.0),  # 2 patterns
                                             ({"cost_time": "mean"}, 1 / 64)])  # 64 steps of dt = 1
def test_a_cost_reading_is_the_learning_constant_times_its_scale(tmp_path, reading, factor):
    """gd takes lr · (scale · g): the same bits as (lr · scale) · g where the scale is a power of 2."""
    assert cost_scale(config(**reading), patterns=2, steps=64, dt=1.0) == factor
    scaled = fit(config(**reading), TASK, tmp_path / "scaled", progress=False)
    plain = fit(config(lr=factor), TASK, tmp_path / "plain", progress=False)
    assert curves_text(tmp_path / "scaled") == curves_text(tmp_path / "plain")
    assert scaled["final_train_error"] == plain["final_train_error"]


def test_cost_scales_of_each_reading():
    assert cost_scale(config(), 8, 1280, 0.05) == 1
    assert cost_scale(config(cost_time="steps"), 8, 1280, 0.05) == 1 / 0.05
    assert cost_scale(config(cost_time="mean", cost_patterns="sum"), 8, 1280, 0.05) == 8 / (1280 * 0.05)
    with pytest.raises(ValueError, match="cost_time must be one of dt, steps, mean"):
        config(cost_time="sum")


def _outputs(network, weight=None, connectivity=None):
    inputs = TASK.train_inputs
    if weight is not None:
        with torch.no_grad():
            network.W.copy_(weight)
    outputs, _ = network(inputs, network.initial_state(inputs.shape[1]), connectivity=connectivity)
    return outputs


def test_random_isolation_is_scored_with_its_hidden_neurons_outgoing_weights_times_the_fraction_kept():
    network = LeakyRNN(3, 10, 2, dt=1.0, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    dropout = RandomIsolation(3, 10, 2, p=0.3, seed=0)  # 3 of 10 isolated each epoch: 0.7 kept
    scaled = _outputs(network, connectivity=dropout.scaled_evaluation_mask())
    weight = network.W.detach().clone()
    weight[:, 3:13] *= 0.7
    assert torch.allclose(scaled, _outputs(network, weight), rtol=0, atol=1e-15)


def test_group_dropout_scores_each_half_alone_and_both_halved():
    network = LeakyRNN(3, 10, 2, dt=1.0, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    groups = GroupAlternation(3, 10, 2)
    groups.remove_cross_group_weights_(network.W.data)
    trained = network.W.detach().clone()
    upper = _outputs(network, connectivity=groups.evaluation_mask("upper half"))
    cut = trained.clone()
    cut[5:10, :] = 0  # the lower half's rows (W holds rows 3.. of the network) and its columns
    cut[:, 8:13] = 0
    assert torch.allclose(upper, _outputs(network, cut), rtol=0, atol=1e-15)
    network.W.data.copy_(trained)
    halved = _outputs(network, connectivity=groups.evaluation_mask("halved"))
    weight = trained.clone()
    weight[10:, 3:13] *= 0.5  # the output neurons' rows, the hidden neurons' columns
    assert torch.allclose(halved, _outputs(network, weight), rtol=0, atol=1e-15)


def test_a_group_run_logs_each_half_the_halved_and_the_averaged_network(tmp_path):
    run = config(dropout="groups", epochs=40)
    summary = fit(run, TASK, tmp_path / "g", progress=False)
    curves = read_curves(tmp_path / "g" / "curves.csv")
    assert list(curves) == ["epoch", "train_error", "test_error", "train_upper_half_error", "test_upper_half_error",
                            "train_lower_half_error", "test_lower_half_error", "train_averaged_error",
                            "test_averaged_error"]
    state = load_checkpoint(tmp_path / "g" / "checkpoint.pt", keys=CHECKPOINT_KEYS)
    network = build_network(run, TASK)
    network.load_state_dict(state["model"])
    groups = GroupAlternation(3, 6, 2)
    with torch.no_grad():
        scored = {name: _outputs(network, connectivity=groups.evaluation_mask(name))
                  for name in ("halved", "upper half", "lower half")}
    error = lambda outputs: pattern_errors(outputs, TASK.train_targets, TASK.dt).mean().item()  # noqa: E731
    assert curves["train_error"][-1] == pytest.approx(error(scored["halved"]), rel=1e-12)
    assert curves["train_upper_half_error"][-1] == pytest.approx(error(scored["upper half"]), rel=1e-12)
    averaged = (scored["upper half"] + scored["lower half"]) / 2
    assert curves["train_averaged_error"][-1] == pytest.approx(error(averaged), rel=1e-12)
    assert summary["final_errors"]["train_averaged"] == curves["train_averaged_error"][-1]


def test_runs_written_before_a_setting_existed_keep_how_they_were_trained(tmp_path):
    fit(config(dropout="random:0.5", epochs=20, dropout_eval="full"), TASK, tmp_path / "old", progress=False)
    summary = json.loads((tmp_path / "old" / "summary.json").read_text())
    del summary["config"]["dropout_eval"]  # as a summary written before the field existed
    assert TrainConfig.from_dict(summary["config"]).dropout_eval == "full"
    assert TrainConfig().dropout_eval == "scaled"
    plain = {key: value for key, value in summary["config"].items() if key != "dropout_eval"}
    assert TrainConfig.from_dict({**plain, "dropout": "none"}) == TrainConfig(**{**plain, "dropout": "none"})
    with open(tmp_path / "old" / "curves.csv") as file:
        assert next(csv.reader(file)) == ["epoch", "train_error", "test_error"]
