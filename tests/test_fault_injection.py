"""Interrupts at random points of a small population run: the printed line resumes it, and it ends
bitwise where an uninterrupted run ends (weights, optimizer state, best weights, curves, summaries
without their wall times, the grid's table).

In this process, Ctrl-C (KeyboardInterrupt) is raised at the k-th of the moments that matter, k drawn at
random: building a run (setup), an epoch's divergence check (mid-epoch), the fsync of any file written
atomically (mid-checkpoint, mid-summary), an append to curves.csv, the report.  In a real train.py process,
SIGINT and SIGKILL at a random time.  Each seed is one trial; the trials stop after about a minute.
"""

import contextlib
import io
import json
import random
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from leakyrnn import checkpoint, training  # noqa: E402
from thesis import grid  # noqa: E402
from thesis.commands import train  # noqa: E402

# lr = 10 diverges at epoch 45 (rule 3), after its checkpoint at 40; lr = 0.3 learns to the end.
FLAGS = ["--epochs", "80", "--lr", "0.3,10", "--divergence-window", "40", "--eval-every", "5",
         "--checkpoint-every", "10", "--hidden", "8", "--plot-every", "0", "--no-progress"]
BUDGET_S = 60


def quietly(argv) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        status = train.main(argv)
    return status, err.getvalue()


def results(folder: Path) -> dict:
    """Everything a finished grid's result is, wall times aside."""
    found = {"table.md": (folder / "table.md").read_text()}
    for run in sorted(path for path in folder.iterdir() if path.is_dir()):
        state = torch.load(run / "checkpoint.pt", weights_only=True)
        summary = json.loads((run / "summary.json").read_text())
        found[run.name] = {
            "curves": (run / "curves.csv").read_bytes(),
            "summary": {k: v for k, v in summary.items() if k not in ("wall_time_s", "seconds_per_epoch")},
            "epoch": state["epoch"], "best": state["best"], "diverged": state["diverged"],
            "tensors": [(name, key, value.tolist()) for name in ("model", "best_model")
                        for key, value in state[name].items()],
            "optimizer": [(index, key, value.tolist()) for index, values in state["optimizer"]["state"].items()
                          for key, value in values.items()],
        }
    return found


def resume(folder: Path, status: int, err: str) -> None:
    """Continue as the interrupted command said (or, with nothing on disk, run the command again)."""
    line = err.strip().splitlines()[-1] if err.strip() else ""
    if "resume with: " in line:
        argv = shlex.split(line.partition("resume with: ")[2].partition(" (continues from")[0])[2:]
    elif status == 130 and "nothing to resume" in line:
        argv = [*FLAGS, "--logdir", str(folder)]
    else:  # SIGKILL: no line; the command it would have printed
        argv = shlex.split(train.resume_command([*FLAGS], folder))[2:]
        if not folder.is_dir():
            argv = [*FLAGS, "--logdir", str(folder)]
    got, message = quietly(argv)
    assert got == 0, (status, err, message)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    folder = tmp_path_factory.mktemp("whole") / "grid"
    moments = Moments(None)
    with moments:
        assert quietly([*FLAGS, "--logdir", str(folder)])[0] == 0
    return results(folder), moments.count


class Moments:
    """Counts the moments that matter, raising KeyboardInterrupt at the ``stop``-th (None: never)."""

    def __init__(self, stop):
        self.stop, self.count, self.patches = stop, 0, contextlib.ExitStack()

    def tick(self):
        self.count += 1
        if self.count == self.stop:
            raise KeyboardInterrupt

    def wrap(self, owner, name):
        original = getattr(owner, name)

        def wrapped(*args, **kwargs):
            self.tick()
            return original(*args, **kwargs)
        self.patches.callback(setattr, owner, name, original)
        setattr(owner, name, wrapped)

    def __enter__(self):
        for owner, name in ((training.Run, "__init__"), (training.Run, "check_divergence"),
                            (training.CurveFile, "append"), (checkpoint.os, "fsync"), (grid, "atomic_writer"),
                            (train, "write_report"), (training.Run, "finish")):
            self.wrap(owner, name)
        return self

    def __exit__(self, *exc):
        self.patches.close()


def test_ctrl_c_at_random_moments_then_resume_is_bitwise_identical(tmp_path, uninterrupted):
    expected, moments = uninterrupted
    deadline = time.monotonic() + BUDGET_S * 0.4
    trials = 0
    for seed in range(10_000):
        if time.monotonic() > deadline and trials >= 8:
            break
        stop = random.Random(seed).randint(1, moments)
        folder = tmp_path / f"seed{seed}"
        with Moments(stop):
            status, err = quietly([*FLAGS, "--logdir", str(folder)])
        assert status == 130, (stop, err)
        resume(folder, status, err)
        assert results(folder) == expected, f"seed {seed}: interrupted at moment {stop} of {moments}"
        trials += 1


def test_sigint_and_sigkill_at_random_times_then_resume_is_bitwise_identical(tmp_path, uninterrupted):
    expected, _ = uninterrupted
    started = time.monotonic()  # the whole run in a process of its own: how long the signals may wait
    whole = subprocess.run([sys.executable, str(ROOT / "train.py"), *FLAGS, "--logdir", str(tmp_path / "whole")],
                           cwd=ROOT, capture_output=True)
    duration = time.monotonic() - started
    assert whole.returncode == 0 and results(tmp_path / "whole") == expected
    deadline = time.monotonic() + BUDGET_S / 4
    for seed in range(100):
        if seed >= 2 and time.monotonic() > deadline:
            break
        signum = (signal.SIGINT, signal.SIGKILL)[seed % 2]
        folder = tmp_path / f"seed{seed}"
        victim = subprocess.Popen([sys.executable, str(ROOT / "train.py"), *FLAGS, "--logdir", str(folder)],
                                  cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        time.sleep(random.Random(seed).uniform(0.2, 1.0) * duration)
        victim.send_signal(signum)
        status = victim.wait(timeout=60)
        err = victim.stderr.read()
        if status == 0:  # it had finished
            continue
        if status == -signal.SIGINT:  # before Python ran train.py (nothing written) or after it ended
            assert not folder.exists() or results(folder) == expected, err
            continue
        assert status == (130 if signum == signal.SIGINT else -signal.SIGKILL) and "Traceback" not in err, err
        resume(folder, status, err)
        assert results(folder) == expected, f"seed {seed}: {signal.Signals(signum).name} after {duration:.1f} s"
