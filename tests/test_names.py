"""Names that explain themselves: run folders named by the flags that act on the run, walk folders by
controller, u0 and every condition not at its default, and the console scripts by their own names."""

import sys

import pytest

from thesis.cli import program_name
from thesis.commands import train, walk
from leakyrnn.training import TrainConfig


def test_a_run_is_named_by_its_own_optimizers_settings():
    assert train.run_name(TrainConfig.for_task(optimizer="gd", momentum=0.5)) == "gd_lr1_sigmoid_h30_seed0"
    assert (train.run_name(TrainConfig.for_task(optimizer="momentum", momentum=0.5))
            == "momentum_lr1_sigmoid_h30_momentum0.5_seed0")
    assert "dbd-lambda" not in train.run_name(TrainConfig.for_task(optimizer="adam", dbd_lambda=0.01))


@pytest.mark.parametrize("argv, name", [
    ([], "rnn_u0-5"),
    (["--u0", "4.5"], "rnn_u0-4.5"),
    (["--u0", "4,5,6.45", "--seconds", "20"], "rnn_u0-4,5,6.45_seconds20"),
    (["--controller", "cpg", "--pd-law", "contact", "--slope", "2"], "cpg_u0-5_slope2"),
    (["--pd-law", "contact", "--payload", "10", "--ground-stiffness", "20000", "--integrator", "euler"],
     "rnn_u0-5_pd-law-contact_integrator-euler_payload10_ground-stiffness20000"),
    (["--u0", "4.5,5.5", "--push", "3:-1.5"], "rnn_u0-4.5,5.5_push3s-1.5"),
    (["--checkpoint", "runs/biped/RUN/checkpoint.pt", "biped/networks/walker_imitation.pt"],
     "rnn-RUN,walker_imitation_u0-5"),
])
def test_a_walk_is_named_by_controller_u0_and_every_condition_not_at_its_default(argv, name):
    assert walk.walk_name(walk.parse_args(argv)) == name


def test_a_console_script_goes_by_its_own_name(monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/venv/bin/leakyrnn-train"])
    assert program_name("train.py", "leakyrnn-train") == "leakyrnn-train"
    monkeypatch.setattr(sys, "argv", ["train.py"])
    assert program_name("train.py", "leakyrnn-train") == "train.py"
