"""A run killed with SIGKILL and resumed ends bitwise identical to an uninterrupted one."""

import csv
import os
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


def test_sigkill_then_resume_is_bitwise_identical(tmp_path):
    whole, killed = tmp_path / "whole", tmp_path / "killed"
    uninterrupted = train("--logdir", str(whole))
    victim = train("--logdir", str(killed))
    deadline = time.monotonic() + 120
    while checkpoint_epoch(killed / "checkpoint.pt") < 60 and victim.poll() is None:
        assert time.monotonic() < deadline, "no checkpoint within 2 minutes"
        time.sleep(0.05)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    interrupted_at = checkpoint_epoch(killed / "checkpoint.pt")
    assert 0 < interrupted_at < 240, "the run finished before it could be killed"
    resumed = train("--logdir", str(killed), "--resume")
    assert resumed.wait() == 0, resumed.stderr.read()
    assert uninterrupted.wait() == 0, uninterrupted.stderr.read()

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


def test_corrupt_checkpoint_gets_a_clear_error(tmp_path):
    logdir = tmp_path / "run"
    assert train("--logdir", str(logdir), "--epochs", "20").wait() == 0
    (logdir / "checkpoint.pt").write_bytes(b"not a checkpoint")
    result = train("--logdir", str(logdir), "--resume")
    assert result.wait() == 2
    message = result.stderr.read()
    assert "is corrupt or not a leakyrnn checkpoint" in message and "Traceback" not in message


@pytest.mark.parametrize("change, message", [
    (["--lr", "0.1"], "written with another configuration"),
])
def test_resume_with_other_flags_is_refused(tmp_path, change, message):
    logdir = tmp_path / "run"
    assert train("--logdir", str(logdir), "--epochs", "20").wait() == 0
    result = train("--logdir", str(logdir), "--epochs", "20", "--resume", *change)
    assert result.wait() == 2 and message in result.stderr.read()
