"""A run killed with SIGKILL and resumed ends bitwise identical to an uninterrupted one."""

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
FLAGS = ["--epochs", "240", "--lr", "0.3", "--optimizer", "dbd", "--dbd-lambda", "0.0005",
         "--dropout", "random:0.1", "--eval-every", "10", "--checkpoint-every", "20",
         "--plot-every", "1000", "--no-progress"]


def train(*flags):
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *FLAGS, *flags], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def checkpoint_epoch(path: Path) -> int:
    try:
        return torch.load(path, weights_only=True)["epoch"]
    except Exception:  # not written yet
        return 0


# The victim is a real train.py process, killed with SIGKILL; its resumption and the uninterrupted run
# are train.main(argv) in this process, which is what train.py runs.
sys.path.insert(0, str(ROOT))
from thesis.commands import train as train_py  # noqa: E402
from leakyrnn import training  # noqa: E402
from leakyrnn.checkpoint import FolderLock  # noqa: E402


def test_sigkill_then_resume_is_bitwise_identical(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    victim = train("--logdir", str(killed))
    deadline = time.monotonic() + 120
    while checkpoint_epoch(killed / "checkpoint.pt") < 60 and victim.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 2 minutes"
        time.sleep(0.05)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    interrupted_at = checkpoint_epoch(killed / "checkpoint.pt")
    assert 0 < interrupted_at < 240, "the run finished before it could be killed"
    assert train_py.main([*FLAGS, "--logdir", str(killed), "--resume"]) == 0
    assert train_py.main([*FLAGS, "--logdir", str(whole)]) == 0

    expected = torch.load(whole / "checkpoint.pt", weights_only=True)
    got = torch.load(killed / "checkpoint.pt", weights_only=True)
    assert got["epoch"] == expected["epoch"] == 240
    for name in ("model", "best_model"):
        for key in expected[name]:
            assert torch.equal(got[name][key], expected[name][key]), f"{name}.{key} differs"
    for index, state in expected["optimizer"]["state"].items():
        for key, value in state.items():
            assert torch.equal(got["optimizer"]["state"][index][key], value), f"optimizer {key} differs"
    with (whole / "curves.csv").open() as a, (killed / "curves.csv").open() as b:
        assert list(csv.reader(a)) == list(csv.reader(b))  # no duplicated or missing epochs


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A finished 20-epoch run of FLAGS; each test below works on its own copy."""
    logdir = tmp_path_factory.mktemp("finished") / "run"
    assert train_py.main([*FLAGS, "--logdir", str(logdir), "--epochs", "20"]) == 0
    return logdir


def test_corrupt_checkpoint_gets_a_clear_error(tmp_path, finished_run):
    """Through the front door: ``python train.py --resume`` in a process of its own."""
    logdir = tmp_path / "run"
    shutil.copytree(finished_run, logdir)
    (logdir / "checkpoint.pt").write_bytes(b"not a checkpoint")
    result = train("--logdir", str(logdir), "--resume")
    assert result.wait() == 2
    message = result.stderr.read()
    assert "is corrupt or not a leakyrnn checkpoint" in message and "Traceback" not in message


@pytest.mark.parametrize("change, message", [
    (["--lr", "0.1"], "--resume: --lr 0.1 (it was made with 0.3) contradicts"),
    (["--optimizer", "gd", "--hidden", "7"], "--optimizer gd (it was made with dbd); --hidden 7 (it was made with"),
])
def test_resume_with_other_flags_is_refused(tmp_path, finished_run, change, message, capsys):
    logdir = tmp_path / "run"
    shutil.copytree(finished_run, logdir)
    status = train_py.main([*FLAGS, "--logdir", str(logdir), "--epochs", "20", "--resume", *change])
    assert status == 2 and message in capsys.readouterr().err


# In-process cases: train.main(argv) with a Ctrl-C injected at a chosen epoch.
QUICK = ["--epochs", "40", "--eval-every", "10", "--checkpoint-every", "20", "--plot-every", "0", "--lr", "0.3",
         "--no-progress"]


def interrupt_at(monkeypatch, epoch: int):
    """Ctrl-C as the runs are about to take the step of epoch ``epoch`` (1-based), once."""
    check = training.Run.check_divergence  # called by every run each epoch, before its step

    def checking(self, loss, zero_based_epoch):
        if zero_based_epoch + 1 == epoch:
            monkeypatch.setattr(training.Run, "check_divergence", check)
            raise KeyboardInterrupt
        return check(self, loss, zero_based_epoch)
    monkeypatch.setattr(training.Run, "check_divergence", checking)


def main(argv, capsys):
    status = train_py.main(argv)
    return status, capsys.readouterr().err


def steps(logdir: Path, tag="error/train") -> list[int]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(logdir))
    events.Reload()
    return [event.step for event in events.Scalars(tag)]


def curve_epochs(logdir: Path) -> list[int]:
    with (logdir / "curves.csv").open() as file:
        return [int(row[0]) for row in list(csv.reader(file))[1:]]


def test_ctrl_c_gives_one_line_and_resume_keeps_every_tensorboard_point(tmp_path, monkeypatch, capsys):
    logdir = tmp_path / "run"
    interrupt_at(monkeypatch, 31)  # after the checkpoint at 20 and the evaluation at 30
    status, err = main([*QUICK, "--logdir", str(logdir)], capsys)
    assert status == 130 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("train.py: interrupted at epoch 31; resume with: python train.py")
    assert f"--logdir {logdir} --resume (continues from epoch 20)" in err
    (logdir / "checkpoint.pt.x1y2.tmp").write_bytes(b"left by a crash during a checkpoint write")
    assert main([*QUICK, "--logdir", str(logdir), "--resume"], capsys)[0] == 0
    assert not list(logdir.glob("*.tmp"))  # a stale temporary is removed
    assert steps(logdir) == [0, 10, 20, 30, 40]  # 20 kept (the checkpoint's epoch), 30 purged and logged again
    assert curve_epochs(logdir) == [0, 10, 20, 30, 40]


def test_resuming_a_finished_run_or_grid_changes_nothing(tmp_path, capsys):
    run, grid = tmp_path / "run", tmp_path / "grid"
    assert main([*QUICK, "--logdir", str(run)], capsys)[0] == 0
    # --population 1: two populations, the first finished long before the second
    assert main([*QUICK, "--lr", "0.1,0.3", "--population", "1", "--logdir", str(grid)], capsys)[0] == 0
    before = {path: path.read_bytes() for path in [run / "summary.json", *grid.glob("*/summary.json"),
                                                   grid / "table.md"]}
    assert main([*QUICK, "--logdir", str(run), "--resume"], capsys)[0] == 0
    assert main([*QUICK, "--lr", "0.1,0.3", "--population", "1", "--logdir", str(grid), "--resume"], capsys)[0] == 0
    for path, contents in before.items():
        assert path.read_bytes() == contents, path
    for summary in [run / "summary.json", *grid.glob("*/summary.json")]:
        assert isinstance(json.loads(summary.read_text())["final_train_error"], float)
    assert "—" not in (grid / "table.md").read_text()


def test_a_single_run_stopped_before_its_first_checkpoint_continues_from_epoch_0(tmp_path, monkeypatch, capsys):
    """A run's epoch-0 checkpoint is written before any other file: a run stopped before its first
    periodic checkpoint resumes from it, silently, with no duplicated point."""
    logdir = tmp_path / "run"
    interrupt_at(monkeypatch, 15)
    status, err = main([*QUICK, "--logdir", str(logdir)], capsys)
    assert status == 130 and "(continues from epoch 0)" in err
    status, err = main([*QUICK, "--logdir", str(logdir), "--resume"], capsys)
    assert status == 0 and err == ""
    assert steps(logdir) == [0, 10, 20, 30, 40] and curve_epochs(logdir) == [0, 10, 20, 30, 40]
    alone = tmp_path / "alone"
    assert main([*QUICK, "--logdir", str(alone)], capsys)[0] == 0
    assert (alone / "curves.csv").read_bytes() == (logdir / "curves.csv").read_bytes()


def test_a_grid_run_without_its_checkpoint_is_refused_and_kept(tmp_path, monkeypatch, capsys):
    grid = tmp_path / "grid"
    flags = [*QUICK, "--lr", "0.1,0.3", "--logdir", str(grid)]
    interrupt_at(monkeypatch, 31)
    assert main(flags, capsys)[0] == 130
    lost = grid / "gd_lr0.3_sigmoid_h30_seed0"
    (lost / "checkpoint.pt").unlink()
    before = (lost / "curves.csv").read_bytes()
    status, err = main([*flags, "--resume"], capsys)
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"train.py: error: --resume: {lost} holds no run to continue (no checkpoint.pt) "
                          f"but holds curves.csv, events.out.tfevents"), err
    assert err.strip().endswith("which a new run would overwrite; move them away or choose another --logdir")
    assert (lost / "curves.csv").read_bytes() == before


def test_a_second_writer_is_refused(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main([*QUICK, "--epochs", "20", "--logdir", str(logdir)], capsys)[0] == 0
    lock = FolderLock(logdir)  # another train.py writing this run
    try:
        status, err = main([*QUICK, "--epochs", "20", "--logdir", str(logdir), "--resume"], capsys)
        assert status == 2 and len(err.strip().splitlines()) == 1, err
        assert f"train.py: error: {logdir} is being written by another process" in err
    finally:
        lock.release()
    with pytest.raises(training.CheckpointError, match="already holds a run"):  # the library never overwrites
        training.fit(train_py.TrainConfig.for_task(epochs=2), train_py.figure8_task(), logdir, progress=False)


def test_close_values_get_their_own_folders(tmp_path, capsys):
    grid = tmp_path / "grid"
    assert main(["--epochs", "2", "--lr", "0.1,0.1000001", "--plot-every", "0", "--logdir", str(grid), "--no-progress"],
                capsys)[0] == 0
    assert sorted(p.name for p in grid.iterdir() if p.is_dir()) == ["gd_lr0.1000001_sigmoid_h30_seed0",
                                                                     "gd_lr0.1_sigmoid_h30_seed0"]
    table = (grid / "table.md").read_text()
    assert "| lr=0.1 |" in table and "| lr=0.1000001 |" in table


def test_long_lists_get_short_folder_names(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    values = [f"{0.001 * (k + 1):g}" for k in range(1000)]
    name = train_py.grid_name({"lr": [float(v) for v in values]})
    assert len(name.encode()) <= 120 and name.startswith("grid_lr0.001,0.002,")
    assert name != train_py.grid_name({"lr": [float(v) for v in values[:-1]]})
    config = train_py.TrainConfig.for_task(dropout="random:0.123456789", l1=0.123456789, l2=0.987654321,
                                           clip_norm=1.23456789, grad_threshold=9.87654321, tau_init=1.23456789)
    assert len(train_py.run_name(config).encode()) <= 120


@pytest.mark.parametrize("lr, window, epochs, diverged", [
    (10.0, 100, 300, True),     # stalls above its start: rule 3, stops after 100 epochs above
    (0.3, 100, 300, False),     # above its start for at most 50 epochs (seeds 0-11), then learns
    (1e308, 2000, 30, True),    # |W| beyond WEIGHT_LIMIT: rule 2
])
def test_the_divergence_rule(tmp_path, capsys, lr, window, epochs, diverged):
    logdir = tmp_path / "run"
    assert main(["--epochs", str(epochs), "--lr", str(lr), "--divergence-window", str(window), "--plot-every", "0",
                 "--logdir", str(logdir), "--no-progress"], capsys)[0] == 0
    summary = json.loads((logdir / "summary.json").read_text())
    assert summary["diverged"] is diverged
    if diverged and lr == 10.0:
        assert summary["epochs_run"] == 110 and summary["best_train_epoch"] == 0  # the untrained weights are best


def test_the_divergence_rule_at_the_end_of_a_run(tmp_path, capsys):
    """Above its start for half the window when the run ends: diverged, though it ran to the end."""
    logdir = tmp_path / "run"
    assert main(["--epochs", "120", "--lr", "10", "--divergence-window", "200", "--plot-every", "0",
                 "--logdir", str(logdir), "--no-progress"], capsys)[0] == 0
    summary = json.loads((logdir / "summary.json").read_text())
    assert summary["diverged"] is True and summary["epochs_run"] == 120


def test_a_doctored_checkpoint_is_refused_in_one_line(tmp_path, capsys):
    logdir = tmp_path / "run"
    assert main([*QUICK, "--epochs", "20", "--logdir", str(logdir)], capsys)[0] == 0
    original = torch.load(logdir / "checkpoint.pt", weights_only=True)
    for change, message in (
            (lambda c: c.pop("optimizer"), "is not a leakyrnn training checkpoint (no 'optimizer')"),
            (lambda c: c.update(config=list(c["config"])), "its config is a list, not a dict"),
            (lambda c: c["model"].update(W=torch.zeros(3, 3, dtype=torch.float64)), "does not fit this run"),
            (lambda c: c.update(epoch="ten"), "does not fit this run"),
    ):
        doctored = {**original, "config": dict(original["config"]), "model": dict(original["model"])}
        del doctored["digest"]  # made by hand, not by train.py
        change(doctored)
        torch.save(doctored, logdir / "checkpoint.pt")
        status, err = main([*QUICK, "--epochs", "20", "--logdir", str(logdir), "--resume"], capsys)
        assert status == 2 and message in err and len(err.strip().splitlines()) == 1, err


class _Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_malicious_checkpoint_runs_nothing(tmp_path, capsys):
    from thesis.commands import walk

    logdir, marker = tmp_path / "run", tmp_path / "pwned"
    assert main([*QUICK, "--epochs", "20", "--logdir", str(logdir)], capsys)[0] == 0
    payload = torch.load(logdir / "checkpoint.pt", weights_only=True)
    payload["config"] = _Payload(marker)
    torch.save(payload, logdir / "checkpoint.pt")
    status, err = main([*QUICK, "--epochs", "20", "--logdir", str(logdir), "--resume"], capsys)
    assert status == 2 and "is corrupt or not a leakyrnn checkpoint (UnpicklingError)" in err
    assert walk.main(["--checkpoint", str(logdir / "checkpoint.pt"), "--out", str(tmp_path / "walk"),
                      "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "is corrupt or not a leakyrnn checkpoint (UnpicklingError)" in err and len(err.strip().splitlines()) == 1
    assert not marker.exists()


def _in_the_earlier_layout(path: Path) -> None:
    """Rewrite a checkpoint as it was written when W (N, N) and τ (N,) held the input neurons' entries
    (before checkpoints carried a digest)."""
    payload = torch.load(path, weights_only=True)
    del payload["digest"]
    n_input = payload["model"]["input_tau"].numel()
    for name in ("model", "best_model"):
        state = payload[name]
        weight = state["W"]
        state["W"] = torch.cat([weight.new_zeros(n_input, weight.shape[1]), weight])
        state["tau"] = torch.cat([state.pop("input_tau"), state["tau"]])
    for parameter_state in payload["optimizer"]["state"].values():
        for key, value in parameter_state.items():
            if torch.is_tensor(value) and value.dim() >= 1:
                parameter_state[key] = torch.cat([value.new_full((n_input, *value.shape[1:]), 7.0), value])
    torch.save(payload, path)


def test_a_checkpoint_of_the_earlier_layout_resumes_to_the_same_run(tmp_path, monkeypatch, capsys):
    flags = [*QUICK, "--optimizer", "dbd", "--dbd-lambda", "0.0005"]
    today, earlier = tmp_path / "today", tmp_path / "earlier"
    interrupt_at(monkeypatch, 21)
    assert main([*flags, "--logdir", str(today)], capsys)[0] != 0
    assert checkpoint_epoch(today / "checkpoint.pt") == 20
    shutil.copytree(today, earlier)
    _in_the_earlier_layout(earlier / "checkpoint.pt")
    for logdir in (today, earlier):
        assert main([*flags, "--logdir", str(logdir), "--resume"], capsys)[0] == 0
    expected = torch.load(today / "checkpoint.pt", weights_only=True)
    got = torch.load(earlier / "checkpoint.pt", weights_only=True)
    assert got["epoch"] == expected["epoch"] == 40
    for name in ("model", "best_model"):
        assert list(got[name]) == ["W", "tau", "input_tau"]
        for key in expected[name]:
            assert torch.equal(got[name][key], expected[name][key]), (name, key)


def same_results(got: Path, expected: Path) -> None:
    """Two runs' checkpoints (weights, optimizer state, best weights), curves and summaries agree
    bitwise (wall times aside)."""
    a, b = (torch.load(folder / "checkpoint.pt", weights_only=True) for folder in (got, expected))
    assert a["epoch"] == b["epoch"] and a["best"] == b["best"] and a["diverged"] == b["diverged"], got
    for name in ("model", "best_model"):
        for key in b[name]:
            assert torch.equal(a[name][key], b[name][key]), f"{got}: {name}.{key} differs"
    for index, state in b["optimizer"]["state"].items():
        for key, value in state.items():
            assert torch.equal(a["optimizer"]["state"][index][key], value), f"{got}: optimizer {key} differs"
    assert (got / "curves.csv").read_bytes() == (expected / "curves.csv").read_bytes(), got
    timeless = [{k: v for k, v in json.loads((folder / "summary.json").read_text()).items()
                 if k not in ("wall_time_s", "seconds_per_epoch")} for folder in (got, expected)]
    assert timeless[0] == timeless[1], got


POPULATION = ["--epochs", "200", "--lr", "0.3,10", "--divergence-window", "40", "--checkpoint-every", "20",
              "--eval-every", "10", "--hidden", "8", "--plot-every", "0", "--no-progress"]


def test_a_resumed_population_never_ends_a_healthy_run_early(tmp_path, monkeypatch, capsys):
    """lr = 10 diverges at epoch 50 (rule 3), after its checkpoint at 40; the interrupt at 121 leaves lr = 0.3's at
    120.  The resume retrains lr = 10 from 40 alone, and lr = 0.3 goes on from 120 to the end (it ended at 120)."""
    interrupted, whole = tmp_path / "interrupted", tmp_path / "whole"
    interrupt_at(monkeypatch, 121)
    assert main([*POPULATION, "--logdir", str(interrupted)], capsys)[0] == 130
    for _ in range(2):  # a resume of the finished grid changes nothing
        status, _ = main([*POPULATION, "--logdir", str(interrupted), "--resume"], capsys)
        assert status == 0
    assert main([*POPULATION, "--logdir", str(whole)], capsys)[0] == 0
    names = ("gd_lr0.3_sigmoid_h8_divergence-window40_seed0", "gd_lr10_sigmoid_h8_divergence-window40_seed0")
    assert sorted(path.name for path in whole.iterdir() if path.is_dir()) == list(names)
    for name in names:
        same_results(interrupted / name, whole / name)
    healthy, diverged = (json.loads((interrupted / name / "summary.json").read_text()) for name in names)
    assert (healthy["epochs_run"], healthy["diverged"]) == (200, False)
    assert (diverged["epochs_run"], diverged["verdict"]) == (50, "diverged")


def test_ctrl_c_after_the_runs_finish_prints_the_resume_line(tmp_path, monkeypatch, capsys):
    """An interrupt while the grid's report is written: the resume line, then the resume writes the report."""
    grid = tmp_path / "grid"
    flags = [*QUICK, "--lr", "0.1,0.3", "--logdir", str(grid)]

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_py, "write_report", interrupted)
    status, err = main(flags, capsys)
    assert status == 130 and err == f"train.py: interrupted; resume with: {train_py.resume_command(flags, grid)}\n"
    assert not (grid / "table.md").exists()
    monkeypatch.undo()
    assert main([*flags, "--resume"], capsys)[0] == 0
    assert (grid / "table.md").exists() and (grid / "comparison.png").exists()
    whole = tmp_path / "whole"
    assert main([*QUICK, "--lr", "0.1,0.3", "--logdir", str(whole)], capsys)[0] == 0
    assert (grid / "table.md").read_text() == (whole / "table.md").read_text()


def test_ctrl_c_inside_a_runs_final_write_resumes(tmp_path, monkeypatch, capsys):
    logdir = tmp_path / "run"
    write_json = training.write_json

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(training, "write_json", interrupted)
    status, err = main([*QUICK, "--logdir", str(logdir)], capsys)
    assert status == 130 and err.startswith("train.py: interrupted; resume with: python train.py"), err
    monkeypatch.setattr(training, "write_json", write_json)
    assert main([*QUICK, "--logdir", str(logdir), "--resume"], capsys)[0] == 0
    whole = tmp_path / "whole"
    assert main([*QUICK, "--logdir", str(whole)], capsys)[0] == 0
    same_results(logdir, whole)


def test_sigterm_stops_with_the_resume_line_and_143(tmp_path):
    logdir = tmp_path / "run"
    victim = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *QUICK, "--epochs", "100000",
                               "--checkpoint-every", "10", "--logdir", str(logdir)], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while checkpoint_epoch(logdir / "checkpoint.pt") < 10 and victim.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 2 minutes"
        time.sleep(0.05)
    victim.send_signal(signal.SIGTERM)
    assert victim.wait(timeout=300) == 143  # a cold numba cache compiles for minutes on a loaded machine
    err = victim.stderr.read()
    assert err.startswith("train.py: interrupted at epoch") and f"--logdir {logdir} --resume" in err, err


def test_a_finished_run_keeps_its_population_size(tmp_path, capsys):
    grid = tmp_path / "grid"
    flags = [*QUICK, "--epochs", "20", "--lr", "0.1,0.3", "--logdir", str(grid)]
    assert main(flags, capsys)[0] == 0
    assert main([*flags, "--resume", "--population", "1"], capsys)[0] == 0
    for summary in grid.glob("*/summary.json"):
        assert json.loads(summary.read_text())["population_size"] == 2


def test_a_new_run_never_overwrites_results(tmp_path):
    (tmp_path / "summary.json").write_text('{"my": 1}\n')
    with pytest.raises(training.CheckpointError, match="holds summary.json but no checkpoint.pt"):
        training.fit(train_py.TrainConfig.for_task(epochs=2), train_py.figure8_task(), tmp_path, progress=False)
    assert (tmp_path / "summary.json").read_text() == '{"my": 1}\n'
    assert sorted(path.name for path in tmp_path.iterdir()) == ["summary.json", "train.lock"]


def test_a_short_run_is_marked_too_short_to_judge(tmp_path, capsys):
    grid = tmp_path / "grid"
    status, err = main(["--epochs", "60", "--lr", "0.3,10", "--divergence-window", "200", "--hidden", "8",
                        "--plot-every", "0", "--no-progress", "--logdir", str(grid)], capsys)
    assert status == 0
    assert err == ("train.py: gd_lr10_sigmoid_h8_divergence-window200_seed0 ends above its untrained error after 60 epochs; the divergence "
                   "rule needs 100 (half of --divergence-window 200) to judge it\n")
    table = (grid / "table.md").read_text()
    row = next(line for line in table.splitlines() if line.startswith("| lr=10 |"))
    assert row.count("?") == 4 and "`?`: the run ends above its untrained error" in table
    verdicts = {path.parent.name: json.loads(path.read_text())["verdict"] for path in grid.glob("*/summary.json")}
    assert verdicts == {"gd_lr10_sigmoid_h8_divergence-window200_seed0": "too short to judge",
                        "gd_lr0.3_sigmoid_h8_divergence-window200_seed0": "not diverged"}


def test_a_file_size_limit_during_the_curves_rewrite_leaves_them_whole(tmp_path, capsys):
    """ulimit -f: the resume of a run that ended before its summary cannot rewrite curves.csv (exit 2);
    the file stays whole, and a later resume changes nothing in it."""
    import resource

    logdir = tmp_path / "run"
    flags = ["--epochs", "300", "--eval-every", "1", "--checkpoint-every", "300", "--hidden", "6", "--plot-every", "0",
             "--no-progress", "--logdir", str(logdir)]
    assert main(flags, capsys)[0] == 0
    before = (logdir / "curves.csv").read_bytes()
    assert len(before) > 8192
    (logdir / "summary.json").unlink()  # killed after its last checkpoint: the resume rewrites the curves

    def limited():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    resumed = subprocess.run([sys.executable, str(ROOT / "train.py"), *flags, "--resume"], cwd=ROOT,
                             capture_output=True, text=True, preexec_fn=limited)
    assert resumed.returncode == 2 and "File too large" in resumed.stderr, resumed.stderr
    assert len(resumed.stderr.strip().splitlines()) == 1, resumed.stderr
    assert (logdir / "curves.csv").read_bytes() == before
    assert main([*flags, "--resume"], capsys)[0] == 0
    assert (logdir / "curves.csv").read_bytes() == before
