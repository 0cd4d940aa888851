"""Bad input, everywhere: one line on stderr and exit status 2 from the tools, a ValueError or
TypeError naming the argument from the library.  ``python tests/test_bad_inputs.py`` prints the
table of every case and the message it gets."""

import contextlib
import io
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
import keep_results  # noqa: E402
from thesis.commands import train  # noqa: E402
from thesis.commands import walk  # noqa: E402
from thesis import report  # noqa: E402
from biped import simulate_walkers  # noqa: E402
from thesis import finetune, robustness  # noqa: E402
from leakyrnn import LeakyRNN  # noqa: E402
from leakyrnn.checkpoint import FolderLock  # noqa: E402
from leakyrnn.optim import DeltaBarDelta, Momentum  # noqa: E402
from leakyrnn.clipping import clip_parameter_grad_norm_  # noqa: E402
from leakyrnn.loss import pattern_cross_entropies, pattern_errors  # noqa: E402

TRAIN_CASES = [
    (["--epochs", "0"], "--epochs: must be a finite number in (0, 2^63)"),
    (["--epochs", "-5"], "--epochs: must be"),
    (["--epochs", "ten"], "--epochs: expected an int"),
    (["--lr", "0"], "--lr: must be a finite number in (0, inf)"),
    (["--lr", "nan"], "--lr: must be"),
    (["--lr", "1,,3"], "malformed list '1,,3'"),
    (["--lr", "0.1,abc"], "--lr: expected a float, got 'abc'"),
    (["--dt", "0"], "--dt: must be"),
    (["--dt", "-1"], "--dt: must be"),
    (["--tau-min", "0"], "--tau-min: must be"),
    (["--tau-min", "-0.05"], "--tau-min: must be"),
    (["--tau-init", "inf"], "--tau-init: must be"),
    (["--hidden", "0"], "--hidden: must be"),
    (["--activation", "tanh"], "invalid choice 'tanh'"),
    (["--optimizer", "rmsprop"], "invalid choice 'rmsprop'"),
    (["--loss", "hinge"], "invalid choice 'hinge'"),
    (["--task", "cartpole"], "invalid choice: 'cartpole'"),
    (["--momentum", "1"], "--momentum: must be a finite number in [0, 1)"),
    (["--momentum", "-0.1"], "--momentum: must be"),
    (["--dropout", "random:1.5"], "dropout must be 'none', 'groups' or 'random:P' with 0 < P < 1"),
    (["--dropout", "sometimes"], "dropout must be"),
    (["--l1", "-1"], "--l1: must be a finite number in [0, inf)"),
    (["--grad-threshold", "-10"], "--grad-threshold: must be a finite number in (0, inf) or none/inf/off"),
    (["--clip-norm", "0"], "--clip-norm: must be"),
    (["--seed", "-1"], "--seed: must be"),
    (["--device", "tpu"], "--device must be 'cpu' or a CUDA device"),
    (["--resume"], "--resume needs --logdir"),
    (["--loss", "xent", "--activation", "linear"], "the cross-entropy cost (3.13) needs output activations"),
    (["--dropout", "groups", "--hidden", "5"], "n_hidden"),
    (["--tau-init", "0.5"], "tau_init (0.5) must be >= tau_min (1.0)"),
    (["--targets", "joints"], "invalid choice 'joints'"),
    (["--targets", "compensated"], "--targets compensated is for --task biped only"),
    (["--task", "biped", "--dt", "0.02"], "the biped's data is sampled at dt = 0.01 s; --dt 0.02 does not match"),
    (["--dt", "200"], "--dt 200 leaves no time step in a figure-8 pattern (64 time units): dt must be at most 128"),
    (["--dt", "1e-300"], "more than this machine's"),
    (["--hidden", "10000000"], "--hidden 10000000 with 64 time steps a pattern (--dt 1) needs about"),
    (["--task", "biped", "--seconds", "1e9"], "more than this machine's"),
    (["--lr", "0.1,0.3,0.1"], "--lr lists 0.1 more than once; each value makes one run, give each once"),
    (["--lr", "1,1.0"], "--lr lists 1 more than once"),
    (["--dropout", "random:0.5,random:.5,random:5e-1"],
     "--dropout lists random:.5, random:0.5, random:5e-1 more than once"),
    (["--logdir", "x" * 300], "--logdir: the name xxxxxxxxxxxxxxxx… is 300 bytes long"),
    (["--logdir", "/proc/leakyrnn-run"], "cannot write /proc/leakyrnn-run"),
    (["--logdir", "/sys/leakyrnn-run"], "cannot write /sys/leakyrnn-run"),
    (["--logdir", "/proc/leakyrnn-grid", "--lr", "0.1,0.3"], "cannot write /proc/leakyrnn-grid"),
    (["--resume", "--logdir", "nothing-here"], "--resume: nothing-here holds no run to continue (no checkpoint.pt)"),
    (["--resume", "--logdir", "nothing-here", "--lr", "0.1,0.3"], "--resume: nothing-here holds no grid to continue"),
    (["--divergence-window", "1" + "0" * 400], "--divergence-window: must be a finite number in [0, 2^63), got "
                                               "'1000000000000000000000000000000000000000…'"),
    (["--seed", str(2 ** 64)], "--seed: must be a finite number in [0, 2^63), got '18446744073709551616'"),
    (["--epochs", "1" * 5000], "--epochs: expected an int, got '1111111111111111111111111111111111111111'…"),
    (["--population", "100000000"], "--population: must be a finite number in (0, 1025)"),
    (["--study", "fig3.3", "--study", "fig3.6"], "--study is given twice; run one study at a time"),
    (["--study", "fig3.3", "--resume"], "--resume: runs/studies/fig3.3 holds no study to continue"),
]
WALK_CASES = [
    (["--u0", "nan"], "--u0: must be a finite number"),
    (["--u0", "5,,6"], "malformed list '5,,6'"),
    (["--u0", "five"], "--u0: expected a float, got 'five'"),
    (["--seconds", "0"], "--seconds: must be"),
    (["--seconds", "-3"], "--seconds: must be"),
    (["--controller", "pid"], "invalid choice 'pid'"),
    (["--pd-law", "joint"], "invalid choice 'joint'"),
    (["--integrator", "rk45"], "invalid choice 'rk45'"),
    (["--checkpoint", "/nonexistent/walker.pt"], "does not exist"),
    (["--checkpoint", "/dev/null"], "checkpoint /dev/null is a device, FIFO or socket, not a regular file"),
    (["--checkpoint", "/tmp"], "checkpoint /tmp is a folder, not a regular file"),
    (["--seconds", "1e9"], "--seconds: must be a finite number in [0.01, 3600)"),
    (["--seconds", "1e-9"], "--seconds: must be a finite number in [0.01, 3600)"),
    (["--out", "/proc/leakyrnn-walk"], "cannot write /proc/leakyrnn-walk"),
]


def run_tool(tool, argv, capsys):
    try:
        status = tool.main(argv)
    except SystemExit as exit_:
        status = exit_.code
    err = capsys.readouterr().err
    assert "Traceback" not in err and "PosixPath" not in err and "invalid literal" not in err, err
    return status, err


def one_line(status, err, message):
    return status == 2 and message in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv, message", TRAIN_CASES)
def test_train_py(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, err = run_tool(train, ["--epochs", "1", "--no-progress", *argv], capsys)  # argv's flags win
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv, message", WALK_CASES)
def test_walk_py(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    status, err = run_tool(walk, ["--seconds", "0.01", "--no-progress", *argv], capsys)
    assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("name, value", [("LOCAL_WORLD_SIZE", "0"), ("LOCAL_WORLD_SIZE", "abc"),
                                         ("WORLD_SIZE", "0"), ("WORLD_SIZE", "two"), ("RANK", "-1")])
def test_torchrun_variables_are_checked(name, value, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LEAKYRNN_THREADS", raising=False)
    monkeypatch.setenv(name, value)
    status, err = run_tool(train, ["--epochs", "1", "--lr", "0.1,0.3", "--no-progress"], capsys)
    assert one_line(status, err, f"environment variable {name}={value!r}: expected an integer >="), err


def test_torchrun_variables_without_a_peer_time_out(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name, value in (("WORLD_SIZE", "2"), ("RANK", "1"), ("MASTER_ADDR", "127.0.0.1"), ("MASTER_PORT", "29731"),
                        ("LEAKYRNN_JOIN_TIMEOUT", "1")):
        monkeypatch.setenv(name, value)
    status, err = run_tool(train, ["--epochs", "1", "--lr", "0.1,0.3", "--logdir", "grid", "--no-progress"], capsys)
    assert one_line(status, err, "rank 1 of WORLD_SIZE=2 met no peers at 127.0.0.1:29731 within 1 s"), err


def test_a_logdir_that_is_a_file_is_refused(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("taken").write_text("a file")
    for extra in ([], ["--resume"], ["--lr", "0.1,0.3"], ["--lr", "0.1,0.3", "--resume"]):
        status, err = run_tool(train, ["--epochs", "1", "--logdir", "taken", "--no-progress", *extra], capsys)
        assert one_line(status, err, "--logdir taken: taken is a file, not a folder"), (extra, err)
    status, err = run_tool(train, ["--epochs", "1", "--logdir", "taken/run", "--no-progress"], capsys)
    assert one_line(status, err, "--logdir taken/run: taken is a file, not a folder"), err


def test_a_cache_that_is_a_file_is_refused_before_simulating(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("cache").write_text("a file")
    monkeypatch.setenv("LEAKYRNN_CACHE", str(tmp_path / "cache"))
    import biped.data

    def simulate(*args, **kwargs):
        raise AssertionError("the walks were simulated before the cache was checked")

    monkeypatch.setattr(biped.data, "simulate_walkers", simulate)
    status, err = run_tool(train, ["--task", "biped", "--epochs", "1", "--no-progress"], capsys)
    assert one_line(status, err, "the data cache"), err
    assert "is not a folder" in err


def test_plot_every_0_means_no_figures(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    assert train.main(["--epochs", "2", "--eval-every", "1", "--plot-every", "0", "--logdir", str(tmp_path / "run"),
                       "--no-progress"]) == 0
    events = EventAccumulator(str(tmp_path / "run"))
    events.Reload()
    assert events.Tags()["images"] == [] and [event.step for event in events.Scalars("error/train")] == [0, 1, 2]


def test_summary_json_is_standard_json(tmp_path):
    """A run that diverges before its first evaluation has no final error: null, not NaN."""
    assert train.main(["--epochs", "20", "--eval-every", "20", "--lr", "1e308", "--divergence-factor", "2",
                       "--logdir", str(tmp_path / "run"), "--no-progress"]) == 0

    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    summary = json.loads((tmp_path / "run" / "summary.json").read_text(), parse_constant=refuse)
    assert summary["diverged"] is True and summary["final_train_error"] is None


def test_walk_py_draws_at_most_8_walkers(tmp_path, capsys):
    assert walk.drawn_walkers(1000) == [0, 143, 285, 428, 571, 714, 856, 999]
    assert walk.drawn_walkers(3) == [0, 1, 2]
    u0 = ",".join(f"{4 + 0.1 * k:g}" for k in range(9))
    assert walk.main(["--controller", "cpg", "--u0", u0, "--seconds", "0.05", "--out", str(tmp_path / "walk"),
                      "--no-progress"]) == 0
    assert "the pictures show 8 of the 9 walkers: u0 = 4, 4.1, 4.2, 4.3, 4.5, 4.6, 4.7, 4.8" in capsys.readouterr().out
    assert len(json.loads((tmp_path / "walk" / "summary.json").read_text())["walkers"]) == 9


def test_walk_py_refuses_a_doctored_checkpoint_and_an_out_that_is_a_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    original = torch.load(walk.BUNDLED_NETWORK, weights_only=True)
    del original["digest"]  # the changes below are made by hand
    for change, message in (
            (lambda c: c.pop("model"), "is not a leakyrnn training checkpoint (no 'model')"),
            (lambda c: c.update(config=list(c["config"])), "its config is a list, not a dict"),
            (lambda c: c["best_model"].update(W=torch.zeros(3, 3, dtype=torch.float64)),
             "does not hold a 2-10-4 walking network (ValueError: its W does not fit its config's hidden size)"),
            (lambda c: c["best_model"].pop("tau"), "does not hold a 2-10-4 walking network (RuntimeError"),
            (lambda c: c["config"].pop("dt"), "does not hold a 2-10-4 walking network (KeyError"),
    ):
        doctored = {**original, "config": dict(original["config"]), "best_model": dict(original["best_model"])}
        change(doctored)
        torch.save(doctored, "doctored.pt")
        status, err = run_tool(walk, ["--checkpoint", "doctored.pt", "--no-progress"], capsys)
        assert one_line(status, err, message), err
    Path("taken").write_text("a file")
    status, err = run_tool(walk, ["--controller", "cpg", "--out", "taken", "--no-progress"], capsys)
    assert one_line(status, err, "walk.py: error: cannot write taken: Not a directory"), err
    assert not Path("runs").exists()


def test_walk_py_refuses_a_figure8_network_and_a_corrupt_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert train.main(["--epochs", "2", "--plot-every", "0", "--logdir", "f8", "--no-progress"]) == 0
    capsys.readouterr()
    status, err = run_tool(walk, ["--checkpoint", "f8/checkpoint.pt", "--no-progress"], capsys)
    assert status == 2 and "holds a 'figure8' network, but a 'biped' network is needed" in err
    (tmp_path / "junk.pt").write_bytes(b"\x00garbage")
    status, err = run_tool(walk, ["--checkpoint", "junk.pt", "--no-progress"], capsys)
    assert status == 2 and "is corrupt or not a leakyrnn checkpoint" in err


LIBRARY_CASES = [
    (lambda: LeakyRNN(3, 5, 2, dt=0.0), ValueError, "dt must be a finite positive number"),
    (lambda: LeakyRNN(3, 5, 2, dt=1.0, tau_min=-1.0), ValueError, "tau_min must be"),
    (lambda: LeakyRNN(3, 5, 2, dt=1.0, activation="softsign"), ValueError, "unknown activation 'softsign'"),
    (lambda: LeakyRNN(3, 5, 2, dt=1.0)(torch.zeros(4, 2, 3, dtype=torch.float64)), TypeError,
     "inputs have dtype torch.float64 but the network is torch.float32"),
    (lambda: LeakyRNN(3, 5, 2, dt=1.0)(torch.zeros(4, 2, 7)), ValueError, "n_input = 3"),
    (lambda: Momentum([torch.zeros(2, requires_grad=True)], lr=0.1, momentum=1.0), ValueError, "momentum"),
    (lambda: DeltaBarDelta([torch.zeros(2, requires_grad=True)], lr=-1.0, lam=0.1), ValueError, "lr"),
    (lambda: LeakyRNN(3, 5, 2, dt=1e308), ValueError, "dt (1e+308) must be at most 10000 times tau_min (0.05)"),
    (lambda: Momentum([torch.zeros(2, requires_grad=True)], lr=math.inf, momentum=0.5), ValueError,
     "lr (the learning constant c) must be a finite number >= 0, got inf"),
    (lambda: DeltaBarDelta([torch.zeros(2, requires_grad=True)], lr=0.1, lam=math.inf), ValueError,
     "lam (Λ, the error-to-increase factor) must be a finite number >= 0, got inf"),
    (lambda: pattern_errors(torch.zeros(4, 2, 2), torch.zeros(4, 2, 1), 1.0), ValueError,
     "outputs (4, 2, 2) and targets (4, 2, 1) must have the same shape"),
    (lambda: pattern_cross_entropies(torch.full((4, 2, 2), 0.5), torch.full((4, 2, 2), 2.0), 1.0), ValueError,
     "the cross-entropy cost (3.13) needs targets in [0, 1]"),
    *[(lambda max_norm=max_norm: clip_parameter_grad_norm_([torch.zeros(2, requires_grad=True)], max_norm),
       ValueError, "max_norm must be a finite positive number") for max_norm in (-1.0, math.nan, 0.0)],
    (lambda: simulate_walkers([math.nan], 0.01), ValueError, "u0 must be finite"),
    (lambda: simulate_walkers([5.0], -1.0), ValueError, "seconds must be positive"),
]


@pytest.mark.parametrize("call, error, message", LIBRARY_CASES)
def test_library(call, error, message):
    with pytest.raises(error, match=re.escape(message)):
        call()


def test_a_walker_that_cannot_walk_reports_a_fall_without_nan():
    result = simulate_walkers([1.0, 9.0], 4.0)
    assert result.fell.all()
    assert torch.isfinite(result.angles).all() and torch.isfinite(result.speed).all()


def test_curves_csv_that_is_a_folder_gives_one_line(tmp_path, capsys):
    """A folder (without a checkpoint) whose curves.csv is a directory: --resume refuses it in one line."""
    (tmp_path / "run" / "curves.csv").mkdir(parents=True)
    status, err = run_tool(train, ["--epochs", "2", "--logdir", str(tmp_path / "run"), "--resume", "--no-progress"],
                           capsys)
    assert one_line(status, err, f"--resume: {tmp_path / 'run'} holds no run to continue (no checkpoint.pt) but "
                                 f"holds curves.csv, which a new run would overwrite"), err


# Cases on folders and files: (what, setup run in an empty folder, train.py flags, exit status, the line
# train.py ends with, environment).  A refusal (status 2) leaves every file as it was.
TINY = ["--epochs", "4", "--eval-every", "2", "--checkpoint-every", "2", "--hidden", "6", "--plot-every", "0",
        "--no-progress"]
GRID = ["--lr", "0.1,0.3"]


def quietly(argv):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return train.main(argv)


def made(*flags, logdir="d"):
    def setup():
        assert quietly([*TINY, *flags, "--logdir", logdir]) == 0
    return setup


def then(first, second):
    def setup():
        first()
        second()
    return setup


def foreign_files():
    Path("d").mkdir()
    Path("d/summary.json").write_text('{"my": 1}\n')
    Path("d/curves.csv").write_text("data\n")


def without_checkpoints():
    for path in Path("G").glob("*/checkpoint.pt"):
        path.unlink()


def cut_curves():
    text = Path("d/curves.csv").read_text()
    Path("d/curves.csv").write_text(text[:len(text) // 2])


def edited_curves():
    lines = Path("d/curves.csv").read_text().splitlines(keepends=True)
    Path("d/curves.csv").write_text("".join([*lines[:2], "1x,2,3\r\n", *lines[2:]]))


def linked(name):
    def setup():
        Path("victim.txt").write_text("not the run's\n")
        target = Path("d") / name
        if target.exists():
            target.unlink()
        target.symlink_to(Path("victim.txt").absolute())
    return setup


def linked_run_folder():
    shutil.move("G/gd_lr0.3_sigmoid_h6_seed0", "elsewhere")
    Path("G/gd_lr0.3_sigmoid_h6_seed0").symlink_to(Path("elsewhere").absolute())


def wrong_best_model():
    checkpoint = torch.load("d/checkpoint.pt", weights_only=True)
    checkpoint["best_model"]["W"] = torch.zeros(3, 3, dtype=torch.float64)
    del checkpoint["digest"]  # made by hand, not by train.py
    torch.save(checkpoint, "d/checkpoint.pt")


def changed_byte_in_w():
    W = torch.load("d/checkpoint.pt", weights_only=True)["model"]["W"]
    data = Path("d/checkpoint.pt").read_bytes()
    at = data.index(W.numpy().tobytes()) + 3
    Path("d/checkpoint.pt").write_bytes(data[:at] + bytes([data[at] ^ 0x10]) + data[at + 1:])


def spoilt_cache():
    from biped.data import walking_data

    walking_data(seconds=0.3, cache_dir="cache")
    (path,) = Path("cache").glob("*.npz")
    path.write_bytes(path.read_bytes()[:200])


def fifo(name):
    def setup():
        Path(name).unlink(missing_ok=True)
        os.mkfifo(name)
    return setup


def folder_in_place_of(name):
    def setup():
        Path(name).unlink()
        Path(name).mkdir()
    return setup


def copied_row():
    """The last row's errors replaced by the row before's: as many rows, in order, but not the curve."""
    lines = Path("d/curves.csv").read_text().splitlines(keepends=True)
    epoch = lines[-1].split(",")[0]
    lines[-1] = epoch + "," + lines[-2].split(",", 1)[1]
    Path("d/curves.csv").write_text("".join(lines))


def text_as_best_error():
    checkpoint = torch.load("d/checkpoint.pt", weights_only=True)
    checkpoint["best"]["train_error"] = "low"
    del checkpoint["digest"]  # made by hand, not by train.py
    torch.save(checkpoint, "d/checkpoint.pt")


def stale_lock(folder):
    def setup():
        Path(folder).mkdir()
        (Path(folder) / "train.lock").write_text("")
    return setup


BIPED = ["--task", "biped", "--seconds", "0.3", "--epochs", "2", "--plot-every", "0", "--no-progress"]
FOLDER_CASES = [
    ("--resume on a folder of results without checkpoint.pt", foreign_files,
     [*TINY, "--epochs", "10", "--logdir", "d", "--resume"], 2,
     "--resume: d holds no run to continue (no checkpoint.pt) but holds curves.csv, summary.json, which a new "
     "run would overwrite; move them away or choose another --logdir", {}),
    ("--resume of a finished grid whose checkpoints were deleted", then(made(*GRID, logdir="G"), without_checkpoints),
     [*TINY, "--epochs", "20", *GRID, "--logdir", "G", "--resume"], 2,
     "--resume: G/gd_lr0.1_sigmoid_h6_seed0 holds no run to continue (no checkpoint.pt) but holds curves.csv", {}),
    ("--resume with curves.csv cut mid-row", then(made(), cut_curves), [*TINY, "--logdir", "d", "--resume"], 2,
     "d/curves.csv holds 1 of the 3 rows its checkpoint (epoch 4) was written after: the file was cut short or "
     "edited; restore it, or train the run again in a new folder", {}),
    ("--resume with a torn row inside curves.csv", then(made(), edited_curves), [*TINY, "--logdir", "d", "--resume"],
     2, "d/curves.csv line 3 is not a row of epoch, training and test error ('1x,2,3'): the file is torn or edited",
     {}),
    ("--resume with curves.csv a symbolic link", then(made(), linked("curves.csv")),
     [*TINY, "--logdir", "d", "--resume"], 2,
     "d/curves.csv is a symbolic link, not a regular file (remove the link, or choose another path)", {}),
    ("--resume with summary.json a symbolic link", then(made(), linked("summary.json")),
     [*TINY, "--logdir", "d", "--resume"], 2, "d/summary.json is a symbolic link", {}),
    ("--resume with train.lock a symbolic link", then(made(), linked("train.lock")),
     [*TINY, "--logdir", "d", "--resume"], 2, "d/train.lock is a symbolic link", {}),
    ("--resume of a grid with a run folder a symbolic link", then(made(*GRID, logdir="G"), linked_run_folder),
     [*TINY, *GRID, "--logdir", "G", "--resume"], 2, "G/gd_lr0.3_sigmoid_h6_seed0 is a symbolic link", {}),
    ("--resume of a grid without its LIST flags nor grid.json", then(made(*GRID, logdir="G"), lambda: os.remove("G/grid.json")),
     [*TINY, "--logdir", "G", "--resume"], 2,
     "--resume: G is a grid's folder (its runs: gd_lr0.1_sigmoid_h6_seed0, gd_lr0.3_sigmoid_h6_seed0); resume it "
     "with the LIST flags that made it", {}),
    ("--resume of a grid with other LIST values", made(*GRID, logdir="G"),
     [*TINY, "--lr", "0.1,1", "--logdir", "G", "--resume"], 2,
     "--resume: --lr 0.1,1 (it was made with 0.1,0.3) contradicts G; leave it out: --resume --logdir G alone takes "
     "every setting from the folder (--epochs may extend it)", {}),
    ("--resume of a single run with LIST flags", made(), [*TINY, *GRID, "--logdir", "d", "--resume"], 2,
     "--resume: --lr 0.1,0.3 (it was made with 1) contradicts d", {}),
    ("--resume with a wrong-shaped best_model", then(made(), wrong_best_model), [*TINY, "--logdir", "d", "--resume"],
     2, "does not fit this run (ValueError: its best_model's W is (3, 3) torch.float64, the network's (8, 11) "
        "torch.float64)", {}),
    ("--resume with a changed byte inside W's data in checkpoint.pt", then(made(), changed_byte_in_w),
     [*TINY, "--logdir", "d", "--resume"], 2,
     "checkpoint d/checkpoint.pt is corrupt: its tensors do not match the digest they were saved with", {}),
    ("a single run under torchrun", lambda: None, [*TINY, "--logdir", "d"], 2,
     "torchrun splits a grid's runs among its ranks; a single run trains in one process: run it without torchrun",
     {"WORLD_SIZE": "2", "RANK": "0"}),
    ("a run too short for the divergence rule", lambda: None,
     [*TINY, "--epochs", "60", "--lr", "10", "--divergence-window", "200", "--logdir", "d"], 0,
     "train.py: d ends above its untrained error after 60 epochs; the divergence rule needs 100 (half of "
     "--divergence-window 200) to judge it", {}),
    ("a cut biped data cache", spoilt_cache, [*BIPED, "--logdir", "d"], 0,
     "is unreadable (BadZipFile); recording the data again", {"LEAKYRNN_CACHE": "cache"}),
    ("--resume with curves.csv a FIFO", then(made(), fifo("d/curves.csv")), [*TINY, "--logdir", "d", "--resume"], 2,
     "d/curves.csv is a device, FIFO or socket, not a regular file (choose another path)", {}),
    ("--resume with a row of curves.csv replaced by the row before's",
     then(made("--epochs", "6", "--checkpoint-every", "6"), copied_row),
     [*TINY, "--epochs", "6", "--checkpoint-every", "6", "--logdir", "d", "--resume"], 2,
     "d/curves.csv holds 4 rows up to epoch 6, but not those its checkpoint was written after (their digest "
     "differs): the file was cut short or edited", {}),
    ("--resume with summary.json a folder", then(made(), folder_in_place_of("d/summary.json")),
     [*TINY, "--logdir", "d", "--resume"], 2, "d/summary.json is a folder, not a regular file (choose another path)",
     {}),
    ("--resume with text as the checkpoint's best error", then(made(), text_as_best_error),
     [*TINY, "--logdir", "d", "--resume"], 2,
     "checkpoint d/checkpoint.pt does not fit this run (TypeError: its best train_error is a str, not a number)", {}),
    ("a --logdir holding only a lock no process holds", stale_lock("d"), [*TINY, "--logdir", "d"], 0,
     "results in d/", {}),
]


def doctored(name, change):
    def setup():
        network = torch.load(walk.BUNDLED_NETWORK, weights_only=True)
        network["best_model"] = {key: change(key, value) for key, value in network["best_model"].items()}
        del network["digest"]  # made by hand
        torch.save(network, name)
    return setup


HELD = []  # locks the cases hold, as another process would


def in_progress(folder):
    """A folder another process is writing: its lock held."""
    def setup():
        Path(folder).mkdir()
        HELD.append(FolderLock(folder))
    return setup


WALK = ["--seconds", "0.5", "--no-progress", "--out", "w"]
WALK_FOLDER_CASES = [
    ("a network with NaN in W", doctored("nan.pt", lambda key, value: value * math.nan if key == "W" else value),
     ["--checkpoint", "nan.pt", *WALK], 2,
     "checkpoint nan.pt does not hold a 2-10-4 walking network (ValueError: its W or tau holds NaN or infinite "
     "numbers)", {}),
    ("a network with inf in tau", doctored("inf.pt", lambda key, value: value * math.inf if key == "tau" else value),
     ["--checkpoint", "inf.pt", *WALK], 2, "(ValueError: its W or tau holds NaN or infinite numbers)", {}),
    ("a network with W x 1e6", doctored("big.pt", lambda key, value: value * 1e6 if key == "W" else value),
     ["--checkpoint", "big.pt", *WALK, "--seconds", "1"], 2,
     "the network's angles at u0 = 5 are not finite from t = 0.59 s: its weights are too large to drive a walker",
     {}),
    ("a network with W x 30", doctored("x30.pt", lambda key, value: value * 30 if key == "W" else value),
     ["--checkpoint", "x30.pt", *WALK, "--seconds", "2"], 0,
     "u0 = 5: FAILED, the simulation left physical bounds (constraint drift", {}),
    ("a ground too stiff to simulate", lambda: None, ["--controller", "cpg", "--ground-stiffness", "1e12", *WALK,
                                                     "--seconds", "2"], 0,
     "u0 = 5: FAILED, the simulation left physical bounds (constraint drift", {}),
    ("an --out another walk is writing", in_progress("w"), ["--controller", "cpg", *WALK], 0, "results in w-2/", {}),
    ("an --out holding only a lock no process holds", stale_lock("w"), ["--controller", "cpg", *WALK], 0,
     "results in w/", {}),
    *[(f"a walk with {what}", lambda: None, ["--controller", "cpg", *flags, *WALK], 0,
       f"u0 = {u0}: FAILED, the simulation left physical bounds (a step's state was not finite)", {})
      for what, flags, u0 in (("--u0 1e308", ["--u0", "1e308"], "1e+308"), ("--push 0:1e308", ["--push", "0:1e308"], 5),
                              ("--payload 1e308", ["--payload", "1e308"], 5))],
]


def with_runs(*setups):
    def setup():
        Path("runs").mkdir()
        for step in setups:
            step()
    return setup


def linked_file(name, target="victim.txt"):
    def setup():
        Path(target).write_text("not the run's\n")
        Path(name).symlink_to(Path(target).absolute())
    return setup


def run_folder_with(curves_setup):
    def setup():
        Path("src/run").mkdir(parents=True)
        Path("src/run/summary.json").write_text("{}\n")
        curves_setup()
    return setup


REPORT = ["runs", "--no-pictures"]
TOOL_FOLDER_CASES = [
    (report, "report --out a FIFO", with_runs(fifo("out.md")), [*REPORT, "--out", "out.md"], 2,
     "report: error: cannot write --out: out.md is a device, FIFO or socket, not a regular file", {}),
    (report, "report --out /dev/null", with_runs(), [*REPORT, "--out", "/dev/null"], 2,
     "report: error: cannot write --out: /dev/null is a device, FIFO or socket, not a regular file", {}),
    (report, "report --out a symbolic link", with_runs(linked_file("out.md")), [*REPORT, "--out", "out.md"], 2,
     "report: error: cannot write --out: out.md is a symbolic link, not a regular file", {}),
    (report, "report --include /dev/zero", with_runs(), [*REPORT, "--out", "r.md", "--include", "/dev/zero"], 2,
     "report: error: cannot read --include: /dev/zero is a device, FIFO or socket, not a regular file", {}),
    (report, "report --include a FIFO", with_runs(fifo("evidence.md")),
     [*REPORT, "--out", "r.md", "--include", "evidence.md"], 2,
     "report: error: cannot read --include: evidence.md is a device, FIFO or socket, not a regular file", {}),
    (report, "report --out a folder another report is writing", with_runs(in_progress("out")),
     [*REPORT, "--out", "out/r.md"], 2, "report: error: out is being written by another process", {}),
    (keep_results, "keep_results with a run's curves.csv a symbolic link", run_folder_with(linked_file("src/run/curves.csv")),
     ["src", "kept"], 2, "keep_results.py: error: src/run/curves.csv is a symbolic link, not a regular file", {}),
    (keep_results, "keep_results with a run's curves.csv a FIFO", run_folder_with(fifo("src/run/curves.csv")),
     ["src", "kept"], 2, "keep_results.py: error: src/run/curves.csv is a device, FIFO or socket", {}),
    (keep_results, "keep_results with DEST a file", then(run_folder_with(lambda: Path("src/run/curves.csv").write_text("x")),
                                                         lambda: Path("taken").write_text("a file")),
     ["src", "taken"], 2, "keep_results.py: error: DEST taken is not a folder", {}),
    (keep_results, "keep_results with DEST inside SOURCE", run_folder_with(lambda: Path("src/run/curves.csv").write_text("x")),
     ["src", "src/kept"], 2, "keep_results.py: error: DEST src/kept lies inside SOURCE src; choose a DEST outside it", {}),
    (keep_results, "keep_results with DEST that cannot be made", run_folder_with(lambda: Path("src/run/curves.csv").write_text("x")),
     ["src", "/proc/kept"], 2, "keep_results.py: error: cannot write /proc/kept", {}),
    (finetune, "finetune --population 100000000", lambda: None, ["--population", "100000000"], 2,
     "argument --population: must be a finite number in [2, 1000)", {}),
    (finetune, "finetune --sigma 1e308", lambda: None, ["--sigma", "1e308"], 2,
     "argument --sigma: must be a finite number in (0, 10)", {}),
    (finetune, "finetune --seed 2^40", lambda: None, ["--seed", str(2 ** 40)], 2,
     "argument --seed: must be a finite number in [1, 2^32)", {}),
]


def test_a_full_disk_under_tensorboard_is_one_line(tmp_path, capsys, monkeypatch):
    """TensorBoard's writer thread meets the full disk; train.py says so once, not with its thread's traceback."""
    import errno
    import threading

    from tensorboard.summary.writer import record_writer

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(record_writer.RecordWriter, "write", full)
    printed = []  # what the default hook would print: a thread's traceback
    monkeypatch.setattr(threading, "excepthook", printed.append)
    status, err = run_tool(train, ["--epochs", "4", "--eval-every", "2", "--hidden", "6", "--plot-every", "0",
                                   "--logdir", str(tmp_path / "run"), "--no-progress"], capsys)
    assert one_line(status, err, "train.py: error: cannot write") and "No space left on device" in err, err
    assert printed == [] and threading.excepthook == printed.append


def test_two_walks_that_chose_one_out_at_once(tmp_path):
    """Both saw the folder empty: the second to lock it is refused, and so is one that locks it after
    the first wrote it."""
    from leakyrnn.checkpoint import FolderInUse

    first = walk.claim(tmp_path)
    with pytest.raises(FolderInUse, match=f"{tmp_path} is being written by another process"):
        walk.claim(tmp_path)
    (tmp_path / "summary.json").write_text("{}")
    first.release()
    with pytest.raises(FolderInUse, match=f"{tmp_path} was written by another process meanwhile; choose another --out"):
        walk.claim(tmp_path)


def run_case(setup, argv, env, tool=train):
    """Set the case up in the current folder, run the tool; (status, stderr, stdout, files before, after)."""
    saved = {name: os.environ.get(name) for name in env}
    os.environ.update(env)
    try:
        setup()
        before = {path: path.read_bytes() for path in Path().rglob("*") if path.is_file()}
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = tool.main(argv)
            except SystemExit as exit_:
                status = exit_.code
        after = {path: path.read_bytes() for path in Path().rglob("*") if path.is_file()}
    finally:
        for name, value in saved.items():
            os.environ.pop(name, None) if value is None else os.environ.update({name: value})
    return status, err.getvalue(), out.getvalue(), before, after


CASES = [(train, *case) for case in FOLDER_CASES] + [(walk, *case) for case in WALK_FOLDER_CASES] + TOOL_FOLDER_CASES


@pytest.mark.parametrize("tool, what, setup, argv, status, message, env", CASES, ids=[c[1] for c in CASES])
def test_folder_cases(tool, what, setup, argv, status, message, env, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        got, err, out, before, after = run_case(setup, argv, env, tool)
    finally:
        while HELD:
            HELD.pop().release()
    assert "Traceback" not in err and got == status, err
    if status == 2:
        assert one_line(got, err, message), err
        assert after == before, "a refused command changed a file"
    else:
        assert message in err + out, err + out


def stop_with(signum):
    def stop(*args, **kwargs):
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        os.kill(os.getpid(), signum)
        time.sleep(5)  # the handler interrupts this
        raise AssertionError("SIGTERM did not interrupt the tool")
    return stop


# (tool, its prog, a function it calls early (module, name), its argv): Ctrl-C or SIGTERM there
INTERRUPTED = [
    (report, "python -m thesis.report", (report, "build"), ["runs", "--out", "r.md", "--no-pictures"]),
    (robustness, "python -m thesis.robustness", (robustness, "run_scenarios"), ["--out", "bench"]),
    (walk, "walk.py", (walk.closed_loop, "load_network"), ["--no-progress"]),
    (keep_results, "keep_results.py", (keep_results, "keep"), ["runs", "kept"]),
    (finetune, "python -m thesis.finetune", (finetune.closed_loop, "load_network"), []),
]


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)], ids=["Ctrl-C", "SIGTERM"])
@pytest.mark.parametrize("tool, prog, where, argv", INTERRUPTED, ids=[case[1] for case in INTERRUPTED])
def test_every_tool_stops_in_one_line(tool, prog, where, argv, signum, status, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("runs").mkdir()
    monkeypatch.setattr(*where, stop_with(signum))
    handler = signal.getsignal(signal.SIGTERM)
    got, err = run_tool(tool, argv, capsys)
    assert got == status and err == f"{prog}: interrupted\n", err
    assert signal.getsignal(signal.SIGTERM) is handler


def test_a_closed_pipe_ends_quietly(capsys, monkeypatch):
    from leakyrnn.interrupts import CLOSED_PIPE, run_tool as run

    class ClosedPipe(io.StringIO):
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert run("walk.py", lambda argv: print("u0 = 5: walked") or 0) == CLOSED_PIPE == 141
    assert capsys.readouterr().err == ""


def tool_process(argv, env=None, stdout=subprocess.PIPE):
    return subprocess.Popen([sys.executable, *argv], cwd=ROOT, stdout=stdout, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


@pytest.mark.slow
def test_walk_into_a_closed_pipe_exits_quietly(tmp_path):
    """``walk.py … | head -1``: the pipe closes before walk.py's lines; no traceback, status 141."""
    read, write = os.pipe()
    os.close(read)
    process = tool_process(["walk.py", "--controller", "cpg", "--seconds", "0.05", "--no-progress",
                            "--out", str(tmp_path / "w")], stdout=write)
    os.close(write)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 141 and err == "", err


@pytest.mark.slow
def test_a_name_the_terminal_cannot_encode_does_not_fail_the_closing_line(tmp_path):
    process = tool_process(["train.py", *TINY, "--logdir", str(tmp_path / "rün")],
                           env={"LC_ALL": "C", "PYTHONIOENCODING": "ascii"})
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    assert f"results in {tmp_path}/r\\xfcn/" in out and (tmp_path / "rün" / "summary.json").is_file()


def files_and_times(folder: Path) -> dict:
    return {path: (path.read_bytes(), path.stat().st_mtime_ns) for path in sorted(folder.rglob("*")) if path.is_file()}


@pytest.mark.parametrize("flags", [[], GRID], ids=["run", "grid"])
def test_resuming_a_finished_run_or_grid_touches_nothing(flags, tmp_path):
    logdir = str(tmp_path / "d")
    assert quietly([*TINY, *flags, "--logdir", logdir]) == 0
    before = files_and_times(tmp_path)
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        assert train.main([*TINY, *flags, "--logdir", logdir, "--resume"]) == 0
    assert files_and_times(tmp_path) == before
    assert "done after 4 epochs" in out.getvalue() or "too short to judge" in out.getvalue()


@pytest.mark.slow
def test_resuming_a_finished_study_touches_nothing(tmp_path):
    study = ["--study", "fig3.9", "--epochs", "2", "--seed", "0", "--hidden", "6", "--no-progress",
             "--logdir", str(tmp_path / "S")]
    assert quietly(study) == 0
    before = files_and_times(tmp_path)
    assert quietly([*study, "--resume"]) == 0
    assert files_and_times(tmp_path) == before


def test_an_older_checkpoint_without_a_curves_digest_still_resumes(tmp_path):
    """A checkpoint of an earlier version (no digest of itself or of curves.csv, no row count) resumes."""
    logdir = tmp_path / "d"
    assert quietly([*TINY, "--logdir", str(logdir)]) == 0
    expected = (logdir / "curves.csv").read_bytes()
    state = torch.load(logdir / "checkpoint.pt", weights_only=True)
    assert len(state["curves_digest"]) == 64
    for key in ("digest", "curves_digest", "curve_rows"):
        state.pop(key)
    torch.save(state, logdir / "checkpoint.pt")
    (logdir / "summary.json").unlink()  # finished, but killed before its summary
    assert quietly([*TINY, "--logdir", str(logdir), "--resume"]) == 0
    assert (logdir / "curves.csv").read_bytes() == expected and (logdir / "summary.json").is_file()


def test_finetune_takes_its_folders_lock(tmp_path, monkeypatch):
    from leakyrnn.checkpoint import FolderInUse

    seen = []

    def run(objective, generations, sigma, seed, population, out, settings, payload, **options):
        with pytest.raises(FolderInUse):
            FolderLock(out)
        seen.append(out)
        return {"best": {"objective": 0.0}, "start": {"objective": 0.0}, "evaluations": 0, "wall_s": 0.0}

    monkeypatch.setattr(finetune, "run", run)
    monkeypatch.setenv("LEAKYRNN_CACHE", str(tmp_path / "cache"))
    with contextlib.redirect_stdout(io.StringIO()):
        assert finetune.main(["--seconds", "0.1", "--u0", str(finetune.TRAIN_U0[0]), "--out", str(tmp_path / "o")]) == 0
    assert seen == [tmp_path / "o"]
    FolderLock(tmp_path / "o").release()  # released at the end


def test_shipped_networks_are_in_todays_layout_and_carry_a_digest(tmp_path, capsys, monkeypatch):
    from biped import closed_loop
    from leakyrnn.legacy import is_legacy

    for path in sorted(closed_loop.SHIPPED_NETWORKS.glob("*.pt")):
        payload = torch.load(path, weights_only=True)
        assert "digest" in payload and not is_legacy(payload["model"]) and not is_legacy(payload["best_model"]), path
    W = torch.load(walk.BUNDLED_NETWORK, weights_only=True)["best_model"]["W"]
    data = walk.BUNDLED_NETWORK.read_bytes()
    at = data.index(W.numpy().tobytes()) + 5
    (tmp_path / "flipped.pt").write_bytes(data[:at] + bytes([data[at] ^ 0x01]) + data[at + 1:])
    status, err = run_tool(walk, ["--checkpoint", str(tmp_path / "flipped.pt"), "--no-progress"], capsys)
    assert one_line(status, err, "is corrupt: its tensors do not match the digest they were saved with"), err
    payload = torch.load(walk.BUNDLED_NETWORK, weights_only=True)
    del payload["digest"]
    torch.save(payload, tmp_path / "walker.pt")
    monkeypatch.setattr(closed_loop, "SHIPPED_NETWORKS", tmp_path)
    status, err = run_tool(walk, ["--checkpoint", str(tmp_path / "walker.pt"), "--no-progress"], capsys)
    assert one_line(status, err, "carries no digest; a shipped network must"), err


def test_the_next_writer_of_a_folder_removes_stale_temporaries(tmp_path):
    from leakyrnn.checkpoint import atomic_writer

    dead = tmp_path / "postures.png.k2j4h5g6.999999999.tmp.png"  # no process has that id
    mine = tmp_path / f"report.md.a1b2c3d4.{os.getpid()}.tmp"  # a writer still at work
    theirs = tmp_path / "notes.draft.tmp"  # no temporary of this package's
    for path in (dead, mine, theirs):
        path.write_text("left")
    with atomic_writer(tmp_path / "summary.json") as file:
        file.write(b"{}")
    assert sorted(path.name for path in tmp_path.iterdir()) == sorted([mine.name, theirs.name, "summary.json"])


def test_a_logdir_of_dot_names_the_folder(tmp_path, monkeypatch, capsys):
    (tmp_path / "work").mkdir()
    (tmp_path / "work" / "notes.txt").write_text("mine")
    monkeypatch.chdir(tmp_path / "work")
    status, err = run_tool(train, [*TINY, "--logdir", "."], capsys)
    assert status == 0 and (tmp_path / "work-2" / "summary.json").is_file(), err


def command(tool, argv) -> str:
    """``tool argv`` as the table shows it: an argument past 40 characters cut."""
    return " ".join([Path(tool.__file__).name, *(item if len(item) <= 40 else item[:40] + "…" for item in argv)])


if __name__ == "__main__":  # the table of the closing note
    print("| input | message |\n|---|---|")
    for tool, cases, extra in ((train, TRAIN_CASES, ["--no-progress"]), (walk, WALK_CASES, ["--no-progress"])):
        for argv, _ in cases:
            stderr = io.StringIO()
            with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
                try:
                    tool.main([*argv, *extra])
                except SystemExit:
                    pass
            print(f"| `{command(tool, argv)}` | {stderr.getvalue().strip()} |")
    for call, error, _ in LIBRARY_CASES:
        try:
            call()
        except (ValueError, TypeError) as raised:
            print(f"| library: {type(raised).__name__} | {raised} |")
    home = os.getcwd()
    for tool, what, setup, argv, status, message, env in CASES:
        with tempfile.TemporaryDirectory() as folder:
            os.chdir(folder)
            _, err, out, _, _ = run_case(setup, argv, env, tool)
            os.chdir(home)
        variables = "".join(f"{name}={value} " for name, value in env.items())
        lines = (err + out).strip().splitlines()
        shown = next((line for line in lines if message in line), lines[-1])
        print(f"| {what}: `{variables}{command(tool, argv)}` | {shown} |")
    for tool, prog, (module, name), argv in INTERRUPTED:
        for signum, label in ((signal.SIGINT, "Ctrl-C"), (signal.SIGTERM, "SIGTERM")):
            with tempfile.TemporaryDirectory() as folder, mock.patch.object(module, name, stop_with(signum)):
                os.chdir(folder)
                Path("runs").mkdir()
                status, err, _, _, _ = run_case(lambda: None, argv, {}, tool)
                os.chdir(home)
            print(f"| {label} in `{command(tool, argv)}` | {err.strip()} (exit status {status}) |")
