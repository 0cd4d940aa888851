"""The training loop: BPTT epochs over a :class:`SequenceTask`, logged to TensorBoard.

One epoch is a forward and backward pass over every training pattern as one
batch and one optimizer step (SPEC §2).  Every ``eval_every`` epochs the whole
network is scored on the training and the test set with the error (2.16), each
pattern's error is logged, and every ``plot_every`` epochs a figure of outputs
against targets.  The run ends with ``summary.json`` and ``checkpoint.pt`` in its
log directory.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from .checkpoint import save_atomically
from .loss import pattern_errors
from .network import LeakyRNN
from .plots import plot_outputs
from .tasks import SequenceTask


@dataclass
class TrainConfig:
    """Everything that shapes a run; stored whole in ``summary.json`` and the checkpoint."""

    task: str = "figure8"
    epochs: int = 2000
    lr: float = 1.0
    activation: str = "sigmoid"
    hidden: int = 30
    dt: float = 1.0
    tau_init: float = 1.0
    tau_min: float = 0.05
    grad_threshold: float | None = None
    init_range: float = 0.1
    seed: int = 0
    dtype: str = "float64"
    device: str = "cpu"
    eval_every: int = 10
    plot_every: int = 500


def build_network(config: TrainConfig, task: SequenceTask) -> LeakyRNN:
    """The network of ``config`` for ``task``, its initial W drawn from ``config.seed``."""
    generator = torch.Generator().manual_seed(config.seed)
    return LeakyRNN(task.n_input, config.hidden, task.n_output, dt=config.dt,
                    activation=config.activation, tau_init=config.tau_init,
                    tau_min=config.tau_min, grad_threshold=config.grad_threshold,
                    init_range=config.init_range, generator=generator,
                    dtype=getattr(torch, config.dtype)).to(config.device)


@torch.no_grad()
def evaluate(network: LeakyRNN, inputs, targets, initial_outputs, dt: float):
    """Outputs (T, B, n_output) and the per-pattern errors (2.16) of the whole network."""
    y0 = network.initial_state(inputs.shape[1], initial_outputs)
    outputs, _ = network(inputs, y0)
    return outputs, pattern_errors(outputs, targets, dt)


def fit(config: TrainConfig, task: SequenceTask, logdir: str | Path, progress: bool = True) -> dict:
    """Train a network on ``task`` as ``config`` says; return the summary written to ``logdir``."""
    logdir = Path(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    task = task.to(config.device, getattr(torch, config.dtype))
    network = build_network(config, task)
    optimizer = torch.optim.SGD(network.parameters(), lr=config.lr)  # (2.22)-(2.23)
    train_y0 = network.initial_state(task.train_inputs.shape[1], task.train_initial_outputs)
    writer = SummaryWriter(str(logdir))

    best = {"train": math.inf, "test": math.inf, "train_epoch": None, "test_epoch": None}
    best_weights = {k: v.clone() for k, v in network.state_dict().items()}
    train_error = test_error = math.nan
    diverged = False
    started = time.perf_counter()
    bar = tqdm(range(config.epochs), disable=not progress, desc=f"{task.name}", unit="epoch")
    for epoch in bar:
        optimizer.zero_grad(set_to_none=True)
        outputs, _ = network(task.train_inputs, train_y0)
        loss = pattern_errors(outputs, task.train_targets, task.dt).mean()
        loss.backward()
        if not torch.isfinite(loss):
            diverged = True
            break
        optimizer.step()  # τ is projected to τ_min (3.9) right after, by leakyrnn.tau_floor
        writer.add_scalar("loss/train_step", loss.item(), epoch)

        done = epoch + 1
        if done % config.eval_every == 0 or done == config.epochs:
            train_outputs, train_errors = evaluate(network, task.train_inputs, task.train_targets,
                                                   task.train_initial_outputs, task.dt)
            test_outputs, test_errors = evaluate(network, task.test_inputs, task.test_targets,
                                                 task.test_initial_outputs, task.dt)
            train_error, test_error = train_errors.mean().item(), test_errors.mean().item()
            if not (math.isfinite(train_error) and math.isfinite(test_error)):
                diverged = True
                break
            writer.add_scalar("error/train", train_error, done)
            writer.add_scalar("error/test", test_error, done)
            writer.add_scalar("tau/min", network.tau[network.n_input:].min().item(), done)
            for label, error in zip(task.train_labels, train_errors.tolist()):
                writer.add_scalar(f"pattern_error/train/{label}", error, done)
            for label, error in zip(task.test_labels, test_errors.tolist()):
                writer.add_scalar(f"pattern_error/test/{label}", error, done)
            if train_error < best["train"]:
                best.update(train=train_error, train_epoch=done)
                best_weights = {k: v.clone() for k, v in network.state_dict().items()}
            if test_error < best["test"]:
                best.update(test=test_error, test_epoch=done)
            if done % config.plot_every == 0 or done == config.epochs:
                for split, outs, targets, labels in (
                        ("train", train_outputs, task.train_targets, task.train_labels),
                        ("test", test_outputs, task.test_targets, task.test_labels)):
                    figure = plot_outputs(outs, targets, labels, task.output_names, task.dt,
                                          f"{task.name} {split}, epoch {done}")
                    writer.add_figure(f"outputs/{split}", figure, done)
            bar.set_postfix(train=f"{train_error:.4f}", test=f"{test_error:.4f}")
    wall_time = time.perf_counter() - started
    epochs_run = epoch + 1 if not diverged else epoch
    writer.close()

    summary = {
        "final_train_error": train_error, "final_test_error": test_error,
        "best_train_error": best["train"], "best_train_epoch": best["train_epoch"],
        "best_test_error": best["test"], "best_test_epoch": best["test_epoch"],
        "epochs_run": epochs_run, "diverged": diverged, "wall_time_s": wall_time,
        "seconds_per_epoch": wall_time / max(epochs_run, 1), "config": asdict(config),
    }
    save_atomically({"config": asdict(config), "model": network.state_dict(),
                     "best_model": best_weights, "optimizer": optimizer.state_dict(),
                     "epoch": epochs_run, "summary": summary}, logdir / "checkpoint.pt")
    (logdir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    return summary
