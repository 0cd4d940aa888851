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
from thesis.commands import train  # noqa: E402
from thesis.commands import walk  # noqa: E402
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


def test_two_checkpoints_walk_side_by_side_as_each_walks_alone(tmp_path, biped_checkpoint, capsys):
    other = tmp_path / "other" / biped_checkpoint.name  # the same file name: labelled by its folder
    other.parent.mkdir()
    payload = torch.load(biped_checkpoint, weights_only=True)
    network = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64,
                       generator=torch.Generator().manual_seed(1))
    torch.save({**payload, "model": network.state_dict(), "best_model": network.state_dict()}, other)
    common = ["--u0", "4,5.5,5", "--seconds", "0.3", "--no-progress"]
    assert walk.main(["--checkpoint", str(biped_checkpoint), str(other), "--out", str(tmp_path / "both")] + common) == 0
    printed = capsys.readouterr().out
    summary = json.loads((tmp_path / "both" / "summary.json").read_text())
    labels = [f"{biped_checkpoint.parent.name}/checkpoint", "other/checkpoint"]
    assert [entry["label"] for entry in summary["networks"]] == labels
    assert summary["checkpoints"] == [str(biped_checkpoint), str(other)] and "checkpoint" not in summary
    for k, (path, entry) in enumerate(zip((biped_checkpoint, other), summary["networks"])):
        assert entry["checkpoint"] == str(path)
        assert walk.main(["--checkpoint", str(path), "--out", str(tmp_path / f"alone{k}")] + common) == 0
        alone = json.loads((tmp_path / f"alone{k}" / "summary.json").read_text())
        assert entry["walkers"] == alone["walkers"]
    speeds = [[walker["speed"] for walker in entry["walkers"]] for entry in summary["networks"]]
    assert speeds[0] != speeds[1]
    table = (tmp_path / "both" / "speeds.md").read_text()
    assert table.strip() in printed and len(table.strip().splitlines()) == 2 + 3 + 1
    assert table.splitlines()[3].startswith(f"| 5.5 | {summary['networks'][0]['walkers'][1]['cpg']['speed']:.3f} | "
                                            f"{speeds[0][1]:.3f}")
    for picture in ("postures.png", "angles.png", "speeds.png"):
        assert (tmp_path / "both" / picture).stat().st_size > 0
    assert not (tmp_path / "alone0" / "speeds.png").exists()


def test_a_checkpoint_given_twice_is_refused(tmp_path, biped_checkpoint, capsys):
    with pytest.raises(SystemExit) as exit:
        walk.main(["--checkpoint", str(biped_checkpoint), str(biped_checkpoint), "--out", str(tmp_path / "out")])
    error = capsys.readouterr().err
    assert exit.value.code == 2 and error.count("\n") == 1 and "is given twice" in error, error
    assert not (tmp_path / "out").exists()


def test_speed_table_and_labels():
    from biped import speed_table
    from thesis.cli import path_labels
    table = speed_table.markdown([5.0, 4.0], [1.2, 1.0], {"a": ([1.26, 0.9], [False, True])}).splitlines()
    assert table[2] == "| 5 | 1.200 | 1.260 | +5.0 % |" and table[3] == "| 4 | 1.000 | 0.900 fell | -10.0 % |"
    assert table[4] == "| all | | monotone, 1 fell | worst 10.0 % |"
    assert speed_table.is_monotone([5, 4, 6], [1.1, 1.0, 1.2]) and not speed_table.is_monotone([4, 5], [1.0, 1.0])
    assert path_labels([Path("a/w.pt"), Path("b/v.pt")]) == ["w", "v"]
    assert path_labels([Path("a/w.pt"), Path("b/w.pt")]) == ["a/w", "b/w"]
    assert path_labels([Path("x/a/w.pt"), Path("y/a/w.pt")]) == ["x/a/w.pt", "y/a/w.pt"]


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
