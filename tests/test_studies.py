"""Each study preset builds the grid the thesis's figure or table varies: values, epochs, seeds."""

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from thesis.commands import train  # noqa: E402
from thesis.grid import expand_grid  # noqa: E402
from thesis.studies import STUDIES, split_study  # noqa: E402


def grid(name, part, overrides=()):
    args = train.parse_args(STUDIES[name].argv(part, list(overrides), Path("/nonexistent")))
    config, varied = train.base_config(args)
    return config, varied, expand_grid(config, varied)


def values(runs, field):
    return sorted({getattr(config, field) for _, config in runs}, key=lambda v: (v is None, v))


# study, part, {field: the thesis's values}, epochs, {field: value every run shares}
EXPECTED = [
    ("fig3.3", "lr", {"lr": [0.1, 0.3, 1.0, 3.0, 10.0]}, 20000, {"optimizer": "gd", "task": "figure8"}),
    ("fig3.6", "dbd", {"dbd_lambda": [0.01, 0.2], "error_cap": [5.0, None]}, 20000,
     {"optimizer": "dbd", "dbd_phi": 0.5, "task": "figure8_single"}),
    ("fig3.6", "baseline", {"lr": [1.0]}, 20000, {"optimizer": "gd", "task": "figure8_single"}),
    ("fig3.9", "dbd", {"dbd_lambda": [0.01, 0.2], "error_cap": [5.0]}, 20000, {"optimizer": "dbd", "dbd_phi": 0.5}),
    ("fig3.10", "momentum", {"momentum": [0.0, 0.1, 0.4, 0.5, 0.9]}, 20000, {"optimizer": "momentum", "lr": 1.0}),
    ("fig3.13", "xent", {"lr": [0.01, 0.02, 0.06, 0.1, 0.2, 0.4]}, 20000, {"loss": "xent"}),
    ("fig3.13", "baseline", {"lr": [1.0]}, 20000, {"loss": "mse"}),
    ("fig3.16", "l1", {"l1": [0.0, 0.0005, 0.005, 0.05]}, 20000, {"lr": 1.0, "l2": 0.0}),
    ("fig3.19", "l2", {"l2": [0.0, 0.0005, 0.005, 0.05]}, 20000, {"lr": 1.0, "l1": 0.0}),
    ("fig3.22", "dropout", {"dropout": sorted(["none", "random:0.033", "random:0.066", "random:0.1",
                                               "random:0.5", "groups"])}, 20000, {"lr": 1.0}),
    ("table4.1-4.3", "tables", {"activation": ["linear", "relu", "scaled_sigmoid"],
                                "lr": [0.001, 0.01, 0.1, 1.0], "grad_threshold": [10.0, None]}, 1_000_000,
     {"task": "biped", "optimizer": "gd", "hidden": 10, "dt": 0.01, "tau_min": 0.05}),
    ("table4.4-4.5", "tables", {"activation": ["linear", "relu"], "lr": [0.001, 0.01, 0.1, 1.0],
                                "grad_threshold": [10.0, None]}, 2_000_000, {"task": "biped", "optimizer": "gd"}),
]


@pytest.mark.parametrize("name, part, varied, epochs, shared", EXPECTED, ids=[f"{e[0]}-{e[1]}" for e in EXPECTED])
def test_each_preset_builds_the_grid_it_claims(name, part, varied, epochs, shared):
    config, _, runs = grid(name, part)
    seeds = STUDIES[name].seeds
    assert values(runs, "seed") == list(seeds)
    for field, wanted in varied.items():
        assert values(runs, field) == sorted(wanted, key=lambda v: (v is None, v))
    size = len(seeds)
    for wanted in varied.values():
        size *= len(wanted)
    assert len(runs) == size
    assert {config.epochs for _, config in runs} == {epochs}
    for field, value in shared.items():
        assert {getattr(config, field) for _, config in runs} == {value}


def test_every_study_is_tested_and_counts_its_runs():
    assert {name for name, *_ in EXPECTED} == set(STUDIES)
    for name, study in STUDIES.items():
        assert study.runs() == sum(len(grid(name, part)[2]) for part, _ in study.parts)


def test_flags_given_on_the_command_line_override_the_preset():
    _, varied, runs = grid("fig3.3", "lr", ["--epochs", "300", "--seed", "7", "--lr", "1,3"])
    assert values(runs, "lr") == [1.0, 3.0] and values(runs, "seed") == [7]
    assert {config.epochs for _, config in runs} == {300}


def test_the_chapter_3_presets_use_the_figure_8_floor_and_the_tables_the_chapter_4_network():
    config, _, _ = grid("fig3.10", "momentum")
    assert config.tau_min == 1.0 and config.hidden == 30 and config.activation == "sigmoid"
    config, _, _ = grid("table4.1-4.3", "tables")
    assert config.seconds == train.TASK_DEFAULTS["biped"]["seconds"]


def test_split_study_and_the_listing(capsys):
    assert split_study(["--epochs", "3", "--study", "fig3.3"]) == ("fig3.3", ["--epochs", "3"])
    assert split_study(["--study=list"]) == ("list", [])
    assert split_study(["--epochs", "3"]) == (None, ["--epochs", "3"])
    assert train.main(["--study", "list"]) == 0
    out = capsys.readouterr().out
    for study in STUDIES.values():
        assert study.name in out and study.source in out


def test_an_unknown_study_is_one_line_and_status_2(capsys):
    assert train.main(["--study", "fig9.9"]) == 2
    assert "unknown study 'fig9.9'" in capsys.readouterr().err


def test_a_study_runs_every_part_into_its_folder(tmp_path):
    logdir = tmp_path / "fig3.6"
    assert train.main(["--study", "fig3.6", "--epochs", "4", "--seed", "0", "--eval-every", "2",
                       "--plot-every", "0", "--no-progress", "--logdir", str(logdir)]) == 0
    assert len(list((logdir / "dbd").glob("*/summary.json"))) == 4
    assert (logdir / "baseline" / "summary.json").exists()  # one run, not a grid: the part folder is the run


def test_the_chapter_4_default_is_five_seconds_of_walking_and_ten_stays_a_flag():
    config, _ = train.base_config(train.parse_args(["--task", "biped"]))
    assert (config.seconds, config.dt, config.hidden, config.tau_min) == (5.0, 0.01, 10, 0.05)
    assert "seconds" not in train.run_name(config)
    config, _ = train.base_config(train.parse_args(["--task", "biped", "--seconds", "10"]))
    assert config.seconds == 10.0 and "seconds10" in train.run_name(config)


def test_an_interrupted_study_resumes_with_the_line_it_prints(tmp_path, monkeypatch, capsys):
    """Ctrl-C in the second part (baseline): the study's own resume line; it continues baseline and
    keeps the finished part, ending as an uninterrupted study."""
    from leakyrnn import training

    flags = ["--study", "fig3.6", "--epochs", "4", "--seed", "0", "--eval-every", "2", "--plot-every", "0",
             "--no-progress"]
    logdir = tmp_path / "fig3.6"
    check = training.Run.check_divergence

    def checking(self, loss, epoch):
        if self.config.optimizer == "gd" and epoch == 2:
            raise KeyboardInterrupt
        return check(self, loss, epoch)

    monkeypatch.setattr(training.Run, "check_divergence", checking)
    assert train.main([*flags, "--logdir", str(logdir)]) == 130
    resume = capsys.readouterr().err.strip().splitlines()[-1]
    assert resume == (f"train.py: the whole study resumes with: python train.py --study fig3.6 {' '.join(flags[2:])} "
                      f"--logdir {logdir} --resume")
    monkeypatch.undo()
    assert train.main(resume.partition("python train.py ")[2].split()) == 0
    whole = tmp_path / "whole"
    assert train.main([*flags, "--logdir", str(whole)]) == 0
    for part in ("baseline", "dbd"):
        for got in sorted((logdir / part).glob("**/curves.csv")):
            assert got.read_bytes() == (whole / got.relative_to(logdir)).read_bytes(), got
    assert len(list((logdir / "dbd").glob("*/summary.json"))) == 4 and (logdir / "baseline" / "summary.json").exists()
