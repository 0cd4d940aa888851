"""``train.py --resume --logdir DIR`` needs nothing but the folder: a run's checkpoint.pt or a grid's grid.json
holds every setting, a flag that contradicts them is refused, and --epochs carries a run on to where a
longer run of the same settings ends, bitwise."""

import contextlib
import io
import json
import os
import shutil

import torch

from thesis.commands import train

FLAGS = ["--hidden", "6", "--eval-every", "5", "--checkpoint-every", "5", "--plot-every", "0", "--lr", "0.3",
         "--optimizer", "momentum", "--momentum", "0.5", "--no-progress"]


def quietly(argv) -> int:
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return train.main(argv)


def test_a_run_resumes_from_its_folder_alone_and_extends_to_the_longer_run(tmp_path):
    assert quietly([*FLAGS, "--epochs", "10", "--logdir", str(tmp_path / "short")]) == 0
    assert quietly([*FLAGS, "--epochs", "20", "--logdir", str(tmp_path / "long")]) == 0
    assert quietly(["--resume", "--logdir", str(tmp_path / "short"), "--epochs", "20", "--no-progress"]) == 0
    extended, whole = (json.loads((tmp_path / name / "summary.json").read_text()) for name in ("short", "long"))
    assert extended["epochs_run"] == 20 and extended["config"] == whole["config"]
    assert extended["final_train_error"] == whole["final_train_error"]
    assert (tmp_path / "short" / "curves.csv").read_text() == (tmp_path / "long" / "curves.csv").read_text()
    a, b = (torch.load(tmp_path / name / "checkpoint.pt", weights_only=True)["model"] for name in ("short", "long"))
    assert all(torch.equal(a[key], b[key]) for key in b)


def test_a_grid_resumes_from_its_folder_alone(tmp_path):
    grid = [*FLAGS, "--lr", "0.1,0.3", "--seed", "0,1"]
    assert quietly([*grid, "--epochs", "10", "--logdir", str(tmp_path / "short")]) == 0
    assert quietly([*grid, "--epochs", "20", "--logdir", str(tmp_path / "long")]) == 0
    assert quietly(["--resume", "--logdir", str(tmp_path / "short"), "--epochs", "20", "--no-progress"]) == 0
    assert (tmp_path / "short" / "table.md").read_text() == (tmp_path / "long" / "table.md").read_text()
    table = (tmp_path / "short" / "table.md").read_text()  # extended once, it resumes as the longer grid
    assert quietly(["--resume", "--logdir", str(tmp_path / "short"), "--no-progress"]) == 0
    assert (tmp_path / "short" / "table.md").read_text() == table


def test_a_contradicting_flag_is_refused_and_named(tmp_path, capsys):
    assert quietly([*FLAGS, "--epochs", "10", "--logdir", str(tmp_path / "run")]) == 0
    assert train.main(["--resume", "--logdir", str(tmp_path / "run"), "--momentum", "0.9", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--momentum 0.9 (it was made with 0.5) contradicts" in err and len(err.splitlines()) == 1


def test_a_grids_runs_resume_in_the_folders_they_began_in(tmp_path):
    """A run named before the names changed (a gd run carried momentum0.5) resumes in its own folder."""
    grid = [*FLAGS, "--optimizer", "gd", "--lr", "0.1,0.3", "--epochs", "10", "--logdir", str(tmp_path / "G")]
    assert quietly(grid) == 0
    old = tmp_path / "G" / "gd_lr0.3_sigmoid_h6_momentum0.5_seed0"
    os.rename(tmp_path / "G" / "gd_lr0.3_sigmoid_h6_seed0", old)
    os.remove(tmp_path / "G" / "grid.json")  # a grid made before grid.json: resumed with its LIST flags
    shutil.copy(old / "summary.json", tmp_path / "before.json")
    assert quietly([*grid, "--resume"]) == 0
    assert sorted(path.name for path in (tmp_path / "G").iterdir() if path.is_dir()) == [
        "gd_lr0.1_sigmoid_h6_seed0", old.name]
    assert (old / "summary.json").read_text() == (tmp_path / "before.json").read_text()
