"""walk.py end to end on short walks: summary.json, pictures, and one-line errors for bad input."""

import json
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from leakyrnn.commands import train  # noqa: E402
from leakyrnn.commands import walk  # noqa: E402
from leakyrnn.network import LeakyRNN  # noqa: E402
from leakyrnn.training import TrainConfig  # noqa: E402


@pytest.fixture(scope="module")
def biped_checkpoint(tmp_path_factory):
    """An untrained 2-10-4 walking network saved as train.py saves a biped run."""
    config = TrainConfig(task="biped", hidden=10, dt=0.01, activation="relu")
    network = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64)
    path = tmp_path_factory.mktemp("biped") / "checkpoint.pt"
    torch.save({"config": asdict(config), "model": network.state_dict(), "best_model": network.state_dict()}, path)
    return path


@pytest.fixture(scope="module")
def figure8_checkpoint(tmp_path_factory):
    logdir = tmp_path_factory.mktemp("figure8") / "run"
    assert train.main(["--epochs", "2", "--plot-every", "0", "--logdir", str(logdir), "--no-progress"]) == 0
    return logdir / "checkpoint.pt"


def test_cpg_walk_writes_summary_and_pictures(tmp_path, capsys):
    out = tmp_path / "walk"
    assert walk.main(["--controller", "cpg", "--u0", "5", "--seconds", "1", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "cpg" and summary["u0"] == 5.0 and summary["fell"] is False
    assert 0.5 < summary["distance"] < 2 and summary["max_constraint_drift"] < 1e-3
    assert {"speed", "min_hip_height"} <= summary.keys() and "tracking_error" not in summary
    assert (out / "postures.png").stat().st_size > 0 and (out / "angles.png").stat().st_size > 0
    assert "speed" in capsys.readouterr().out


def test_rnn_walk_of_several_u0_with_gif_and_no_overwrite(tmp_path, biped_checkpoint):
    out = tmp_path / "walk"
    arguments = ["--checkpoint", str(biped_checkpoint), "--u0", "4,5.5", "--seconds", "0.3", "--out", str(out),
                 "--no-progress"]
    assert walk.main(arguments + ["--gif"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pd_law"] == "segment" and [w["u0"] for w in summary["walkers"]] == [4.0, 5.5]
    for walker in summary["walkers"]:
        assert walker["tracking_error"] >= 0 and walker["reference_tracking_error"] >= 0
    assert (out / "walk.gif").stat().st_size > 0
    assert walk.main(arguments) == 0
    assert (tmp_path / "walk-2" / "summary.json").exists()


def test_perturbations_reach_the_physics_and_the_summary(tmp_path):
    out = tmp_path / "walk"
    flags = ["--controller", "cpg", "--u0", "5", "--seconds", "0.3", "--no-progress", "--push", "0.1:1.5,0.2:-0.5",
             "--slope", "3", "--payload", "10", "--ground-stiffness", "20000"]
    assert walk.main(flags + ["--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pushes"] == [{"time": 0.1, "dv": 1.5}, {"time": 0.2, "dv": -0.5}]
    assert (summary["slope_deg"], summary["payload_kg"], summary["ground_stiffness"]) == (3.0, 10.0, 20000.0)
    plain = tmp_path / "plain"
    assert walk.main(flags[:7] + ["--out", str(plain)]) == 0
    baseline = json.loads((plain / "summary.json").read_text())
    assert baseline["pushes"] == [] and baseline["slope_deg"] == 0 and baseline["payload_kg"] == 0
    assert abs(summary["distance"] - baseline["distance"]) > 0.05   # the walk itself changed


BAD_FLAGS = [["--u0", "abc"], ["--u0", "nan"], ["--u0", "4,,5"], ["--u0", "inf"], ["--seconds", "0"],
             ["--seconds", "-1"], ["--controller", "pid"], ["--pd-law", "printed"], ["--integrator", "rk45"],
             ["--checkpoint", "no/such/file.pt"], ["--push", "12:1"], ["--push", "-1:1"], ["--push", "3"],
             ["--push", "3:x"], ["--push", "1:1", "--seconds", "1"], ["--slope", "45"], ["--slope", "-60"],
             ["--payload", "-1"], ["--ground-stiffness", "0"], ["--ground-stiffness", "-5"]]


@pytest.mark.parametrize("flags", BAD_FLAGS, ids=lambda flags: " ".join(flags))
def test_bad_input_is_one_line_and_status_2(flags, tmp_path, capsys):
    try:
        status = walk.main(flags + ["--out", str(tmp_path / "out"), "--no-progress"])
    except SystemExit as exit:
        status = exit.code
    error = capsys.readouterr().err
    assert status == 2 and error.count("\n") == 1 and error.startswith("walk.py: error:"), error
    assert not (tmp_path / "out").exists()


def test_corrupt_and_figure8_checkpoints_are_refused(tmp_path, figure8_checkpoint, capsys):
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"not a checkpoint")
    for path, words in ((corrupt, "corrupt"), (figure8_checkpoint, "'figure8' network")):
        assert walk.main(["--checkpoint", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and words in error, error


def test_the_script_answers_a_figure8_checkpoint_without_traceback(figure8_checkpoint, tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "walk.py"), "--checkpoint", str(figure8_checkpoint),
                             "--out", str(tmp_path / "out")], capture_output=True, text=True, cwd=tmp_path)
    assert result.returncode == 2 and result.stderr.count("\n") == 1 and "Traceback" not in result.stderr
