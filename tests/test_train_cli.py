"""train.py end to end on a short run: curves, summary.json, checkpoint.pt, clear flag errors."""

import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import PIL.Image
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from thesis.commands import train  # noqa: E402


def test_short_figure8_run_writes_its_results(tmp_path):
    logdir = tmp_path / "run"
    assert train.main(["--epochs", "60", "--lr", "0.3", "--eval-every", "20", "--plot-every", "60",
                       "--logdir", str(logdir), "--no-progress"]) == 0
    summary = json.loads((logdir / "summary.json").read_text())
    assert summary["epochs_run"] == 60 and summary["diverged"] is False
    assert summary["best_train_error"] < 5.3  # the untrained network scores 5.33 at seed 0
    assert summary["config"]["lr"] == 0.3
    checkpoint = torch.load(logdir / "checkpoint.pt", weights_only=True)
    assert checkpoint["epoch"] == 60 and "W" in checkpoint["model"]
    assert any(p.name.startswith("events.out.tfevents") for p in logdir.iterdir())


def test_an_existing_run_is_never_overwritten(tmp_path):
    logdir = tmp_path / "run"
    for _ in range(2):
        train.main(["--epochs", "2", "--plot-every", "0", "--logdir", str(logdir), "--no-progress"])
    assert (tmp_path / "run" / "summary.json").exists() and (tmp_path / "run-2" / "summary.json").exists()


def test_a_grid_writes_one_run_per_value_a_picture_and_a_table(tmp_path):
    assert train.main(["--epochs", "20", "--lr", "0.1,0.3", "--optimizer", "momentum", "--momentum",
                       "0,0.5", "--eval-every", "10", "--logdir", str(tmp_path / "grid"),
                       "--no-progress"]) == 0
    runs = sorted(p.name for p in (tmp_path / "grid").iterdir() if p.is_dir())
    assert len(runs) == 4
    table = (tmp_path / "grid" / "table.md").read_text()
    assert "lr=0.1, momentum=0.5" in table and table.count("\n| lr=") == 4
    assert (tmp_path / "grid" / "comparison.png").stat().st_size > 10_000


def test_default_logdir_is_named_from_the_flags():
    config = train.TrainConfig(lr=0.3, grad_threshold=10.0, tau_min=1.0)  # the figure 8's floor
    assert train.run_name(config) == "gd_lr0.3_sigmoid_h30_grad-threshold10_seed0"


BAD_FLAGS = [
    (["--epochs", "0"], "--epochs: must be a finite number in (0, 2^63)"),
    (["--lr", "-1"], "--lr: must be a finite number in (0, inf)"),
    (["--dt", "abc"], "--dt: expected a float"),
    (["--activation", "tanh"], "--activation: invalid choice 'tanh'"),
    (["--lr", "1,,2"], "malformed list '1,,2'"),
    (["--momentum", "1.5"], "--momentum: must be a finite number in [0, 1)"),
    (["--dropout", "random:2"], "dropout must be 'none', 'groups' or 'random:P'"),
    (["--loss", "xent", "--activation", "relu"], "cross-entropy cost (3.13) needs output activations"),
]


def refused_in_one_line(status, stderr, message, folder):
    assert status == 2 and not (folder / "runs").exists()  # no folder for a refused run
    assert message in stderr and "Traceback" not in stderr
    assert len(stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("flags, message", BAD_FLAGS)
def test_bad_flags_get_one_line_and_exit_status_2(flags, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    try:
        status = train.main(flags)
    except SystemExit as exit_:  # argparse's own refusals
        status = exit_.code
    refused_in_one_line(status, capsys.readouterr().err, message, tmp_path)


def test_the_script_refuses_a_bad_flag_in_one_line(tmp_path):
    """The front door: ``python train.py`` itself, in a process of its own (its start-up prints nothing)."""
    flags, message = BAD_FLAGS[-1]
    result = subprocess.run([sys.executable, str(ROOT / "train.py"), *flags],
                            capture_output=True, text=True, cwd=tmp_path)
    refused_in_one_line(result.returncode, result.stderr, message, tmp_path)


@pytest.mark.parametrize("flags", [
    ["--optimizer", "momentum", "--momentum", "0.5"],
    ["--optimizer", "dbd", "--dbd-lambda", "0.001", "--error-cap", "none"],
    ["--optimizer", "adam"],
    ["--loss", "xent"],
    ["--l1", "0.005"], ["--l2", "0.005"],
    ["--dropout", "random:0.1"], ["--dropout", "groups"],
    ["--grad-threshold", "10"], ["--clip-norm", "1"],
])
def test_every_technique_runs_from_the_command_line(tmp_path, flags):
    assert train.main(["--epochs", "6", "--eval-every", "3", "--lr", "0.3", "--logdir", str(tmp_path / "run"),
                       "--no-progress", *flags]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["epochs_run"] == 6 and math.isfinite(summary["best_train_error"])
    assert summary["config"]["epochs"] == 6


def test_group_dropout_reports_each_half_and_both(tmp_path):
    assert train.main(["--epochs", "4", "--eval-every", "2", "--lr", "0.3", "--dropout", "groups",
                       "--logdir", str(tmp_path / "run"), "--no-progress"]) == 0
    errors = json.loads((tmp_path / "run" / "summary.json").read_text())["final_errors"]
    assert set(errors) == {"train", "test", "train_upper_half", "test_upper_half",
                           "train_lower_half", "test_lower_half", "train_averaged", "test_averaged"}
    assert errors["test_upper_half"] != errors["test_lower_half"]


def test_segment_length_trains_the_same_run(tmp_path):
    """--segment-length changes the memory, not the run: the same errors after a few epochs."""
    summaries = []
    for name, flags in (("whole", []), ("segmented", ["--segment-length", "10"])):
        assert train.main(["--epochs", "5", "--eval-every", "5", "--grad-threshold", "1", "--plot-every", "0",
                           "--no-progress", "--logdir", str(tmp_path / name), *flags]) == 0
        summaries.append(json.loads((tmp_path / name / "summary.json").read_text()))
    whole, segmented = summaries
    assert segmented["config"]["segment_length"] == 10 and whole["config"]["segment_length"] is None
    for key in ("final_train_error", "final_test_error"):
        assert segmented[key] == pytest.approx(whole[key], rel=1e-12)


def test_tensorboard_holds_the_curves_and_each_patterns_error(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logdir = tmp_path / "run"
    assert train.main(["--epochs", "20", "--eval-every", "10", "--lr", "0.3", "--plot-every", "1000",
                       "--logdir", str(logdir), "--no-progress"]) == 0
    summary = json.loads((logdir / "summary.json").read_text())
    events = EventAccumulator(str(logdir))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"loss/train_step", "error/train", "error/test", "tau/min"} <= tags
    assert sum(tag.startswith("pattern_error/train/") for tag in tags) == 8
    assert sum(tag.startswith("pattern_error/test/") for tag in tags) == 8
    last = events.Scalars("error/train")[-1]
    assert last.step == 20 and last.value == pytest.approx(summary["final_train_error"], rel=1e-6)
    pattern = min(tag for tag in tags if tag.startswith("pattern_error/test/"))
    assert [event.step for event in events.Scalars(pattern)] == [0, 10, 20]  # 0: the untrained network
    untrained = events.Scalars("error/train")[0]
    first_row = (logdir / "curves.csv").read_text().splitlines()[1].split(",")
    assert untrained.step == 0 and first_row[0] == "0" and untrained.value == pytest.approx(float(first_row[1]))
    assert [event.step for event in events.Scalars("loss/train_step")] == [10, 20]  # no step at epoch 0
    images = events.Images("outputs/test")  # plotted at the last epoch (plot_every > epochs)
    assert [image.step for image in images] == [20] and (images[0].width, images[0].height) == (1280, 560)
    picture = PIL.Image.open(io.BytesIO(images[0].encoded_image_string))
    assert picture.size == (1280, 560) and picture.convert("L").getextrema() == (0, 255)  # a drawing


def test_default_threads_are_the_cores_shared_among_local_ranks(monkeypatch):
    monkeypatch.delenv("LEAKYRNN_THREADS", raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    cores = train.default_threads()
    assert cores == len(os.sched_getaffinity(0))
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert train.default_threads() == max(1, cores // 2)
    monkeypatch.setenv("LOCAL_WORLD_SIZE", str(4 * cores))
    assert train.default_threads() == 1
