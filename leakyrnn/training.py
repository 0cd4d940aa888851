"""The training loop: BPTT epochs over a :class:`SequenceTask`, logged to TensorBoard.

One epoch is a forward and backward pass over every training pattern as one
batch and one optimizer step (SPEC §2).  Every ``eval_every`` epochs the whole
network is scored on the training and the test set with the error (2.16) — the
curves stay in that error whatever the training cost — and each pattern's error
is logged; every ``plot_every`` epochs a figure of outputs against targets.

A run's directory holds TensorBoard events, ``curves.csv`` (epoch, training and
test error), ``checkpoint.pt`` (everything the run depends on, written every
``checkpoint_every`` epochs through a temporary file and a rename) and, at the
end, ``summary.json``.  ``fit(..., resume=True)`` continues from the checkpoint
and ends bitwise identical to an uninterrupted run on the CPU.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from .checkpoint import CheckpointError, load_checkpoint, save_atomically
from .clipping import clip_parameter_grad_norm_
from .dropout import GroupAlternation, RandomIsolation, keep_frozen
from .loss import check_cross_entropy_activation, pattern_cross_entropies, pattern_errors
from .network import LeakyRNN
from .optim import DeltaBarDelta, Momentum
from .plots import plot_outputs
from .regularization import add_weight_penalty_grad_
from .tasks import SequenceTask

OPTIMIZERS = ("gd", "momentum", "dbd", "adam")
LOSSES = ("mse", "xent")


@dataclass
class TrainConfig:
    """Everything that shapes a run; stored whole in ``summary.json`` and the checkpoint."""

    task: str = "figure8"
    epochs: int = 2000
    lr: float = 1.0
    optimizer: str = "gd"
    momentum: float = 0.0
    dbd_lambda: float = 0.001
    dbd_phi: float = 0.5
    dbd_theta: float = 0.0
    error_cap: float | None = 5.0
    loss: str = "mse"
    l1: float = 0.0
    l2: float = 0.0
    dropout: str = "none"
    clip_norm: float | None = None
    activation: str = "sigmoid"
    hidden: int = 30
    dt: float = 1.0
    tau_init: float = 1.0
    tau_min: float = 0.05
    grad_threshold: float | None = None
    init_range: float = 0.1
    divergence_factor: float = 10.0
    seed: int = 0
    dtype: str = "float64"
    device: str = "cpu"
    eval_every: int = 10
    plot_every: int = 500
    checkpoint_every: int = 1000
    seconds: float = 10.0  # the biped task's pattern length

    def __post_init__(self):
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        parse_dropout(self.dropout)

    @classmethod
    def from_dict(cls, values: dict) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in values.items() if k in known})


def parse_dropout(text: str) -> tuple[str, float]:
    """``"none"``, ``"groups"`` or ``"random:P"`` with 0 < P < 1 → (mode, P)."""
    if text in ("none", "groups"):
        return text, 0.0
    mode, _, rate = text.partition(":")
    try:
        p = float(rate)
    except ValueError:
        p = math.nan
    if mode != "random" or not 0 < p < 1:
        raise ValueError(f"dropout must be 'none', 'groups' or 'random:P' with 0 < P < 1, got {text!r}")
    return mode, p


def build_network(config: TrainConfig, task: SequenceTask) -> LeakyRNN:
    """The network of ``config`` for ``task``, its initial W drawn from ``config.seed``."""
    generator = torch.Generator().manual_seed(config.seed)
    network = LeakyRNN(task.n_input, config.hidden, task.n_output, dt=config.dt,
                       activation=config.activation, tau_init=config.tau_init,
                       tau_min=config.tau_min, grad_threshold=config.grad_threshold,
                       init_range=config.init_range, generator=generator,
                       dtype=getattr(torch, config.dtype))
    if config.loss == "xent":
        check_cross_entropy_activation(network.activation)
    return network.to(config.device)


def build_optimizer(config: TrainConfig, network: LeakyRNN) -> torch.optim.Optimizer:
    """Plain gradient descent (2.22)-(2.23), momentum (3.11)-(3.12), delta-bar-delta (3.4)-(3.10) or Adam."""
    parameters = list(network.parameters())
    if config.optimizer == "gd":
        return torch.optim.SGD(parameters, lr=config.lr)
    if config.optimizer == "momentum":
        return Momentum(parameters, lr=config.lr, momentum=config.momentum)
    if config.optimizer == "dbd":
        return DeltaBarDelta(parameters, lr=config.lr, lam=config.dbd_lambda, phi=config.dbd_phi,
                             error_cap=config.error_cap, theta=config.dbd_theta)
    return torch.optim.Adam(parameters, lr=config.lr)


def build_dropout(config: TrainConfig, network: LeakyRNN):
    """Hidden-neuron dropout (3.8): None, :class:`RandomIsolation` or :class:`GroupAlternation`."""
    mode, p = parse_dropout(config.dropout)
    sizes = (network.n_input, network.n_hidden, network.n_output)
    if mode == "random":
        return RandomIsolation(*sizes, p=p, seed=config.seed)
    if mode == "groups":
        groups = GroupAlternation(*sizes)
        groups.remove_cross_group_weights_(network.W.data)
        return groups
    return None


def evaluation_masks(dropout) -> dict[str, torch.Tensor | None]:
    """The networks a run is scored as: the whole one, or for groups each half and both."""
    if isinstance(dropout, GroupAlternation):
        return {"": dropout.evaluation_mask("combined"),
                "_upper_half": dropout.evaluation_mask("upper half"),
                "_lower_half": dropout.evaluation_mask("lower half")}
    return {"": None}


@torch.no_grad()
def evaluate(network: LeakyRNN, inputs, targets, initial_outputs, dt: float, connectivity=None):
    """Outputs (T, B, n_output) and the per-pattern errors (2.16) of the network."""
    y0 = network.initial_state(inputs.shape[1], initial_outputs)
    outputs, _ = network(inputs, y0, connectivity=connectivity)
    return outputs, pattern_errors(outputs, targets, dt)


class CurveFile:
    """``curves.csv``: one row per evaluation; on resume, rows past the checkpoint are dropped."""

    header = ["epoch", "train_error", "test_error"]

    def __init__(self, path: Path, resume_epoch: int | None):
        self.path = path
        rows = []
        if resume_epoch is not None and path.exists():
            with path.open() as file:
                rows = [row for row in csv.reader(file)][1:]
            rows = [row for row in rows if len(row) == 3 and int(row[0]) <= resume_epoch]
        with path.open("w", newline="") as file:
            csv.writer(file).writerows([self.header, *rows])

    def append(self, epoch: int, train_error: float, test_error: float) -> None:
        with self.path.open("a", newline="") as file:
            csv.writer(file).writerow([epoch, repr(train_error), repr(test_error)])


def read_curves(path: Path) -> dict[str, list[float]]:
    with Path(path).open() as file:
        rows = list(csv.DictReader(file))
    return {key: [float(row[key]) for row in rows] for key in CurveFile.header}


def fit(config: TrainConfig, task: SequenceTask, logdir: str | Path, progress: bool = True,
        resume: bool = False) -> dict:
    """Train a network on ``task`` as ``config`` says; return the summary written to ``logdir``."""
    logdir = Path(logdir)
    logdir.mkdir(parents=True, exist_ok=True)
    task = task.to(config.device, getattr(torch, config.dtype))
    network = build_network(config, task)
    optimizer = build_optimizer(config, network)
    dropout = build_dropout(config, network)
    objective = pattern_cross_entropies if config.loss == "xent" else pattern_errors
    n_steps = task.train_inputs.shape[0]
    train_y0 = network.initial_state(task.train_inputs.shape[1], task.train_initial_outputs)
    masks = evaluation_masks(dropout)

    start_epoch, elapsed = 0, 0.0
    best = {"train_error": math.inf, "train_epoch": None, "test_error": math.inf, "test_epoch": None,
            "initial_error": None}
    best_weights = {k: v.clone() for k, v in network.state_dict().items()}
    if resume:
        state = load_checkpoint(logdir / "checkpoint.pt", kind=config.task)
        if TrainConfig.from_dict(state["config"]) != config:
            raise CheckpointError(f"checkpoint {logdir / 'checkpoint.pt'} was written with another "
                                  f"configuration; resume with the same flags")
        network.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, elapsed, best, best_weights = (state["epoch"], state["elapsed_s"], state["best"],
                                                    state["best_model"])
    curves = CurveFile(logdir / "curves.csv", start_epoch if resume else None)
    writer = SummaryWriter(str(logdir), purge_step=start_epoch if resume else None)

    def save_checkpoint(epoch: int, seconds: float) -> None:
        save_atomically({"config": asdict(config), "model": network.state_dict(),
                         "optimizer": optimizer.state_dict(), "epoch": epoch, "elapsed_s": seconds,
                         "best": best, "best_model": best_weights}, logdir / "checkpoint.pt")

    train_error = test_error = math.nan
    diverged = False
    epoch = start_epoch
    started = time.perf_counter() - elapsed
    bar = tqdm(range(start_epoch, config.epochs), disable=not progress, desc=task.name,
               unit="epoch", initial=start_epoch, total=config.epochs)
    for epoch in bar:
        connectivity = None if dropout is None else dropout.training_mask(epoch).to(config.device)

        def closure():
            optimizer.zero_grad(set_to_none=True)
            outputs, _ = network(task.train_inputs, train_y0, connectivity=connectivity)
            loss = objective(outputs, task.train_targets, task.dt).mean()
            loss.backward()
            add_weight_penalty_grad_(network.W, config.l1, config.l2, n_steps)  # (3.16), (3.18)
            if config.clip_norm is not None:
                clip_parameter_grad_norm_(network.parameters(), config.clip_norm)
            return loss

        frozen = (contextlib.nullcontext() if connectivity is None
                  else keep_frozen(connectivity, network.W, network.tau))
        with frozen:
            loss = optimizer.step(closure)  # τ is then projected to τ_min (3.9) by leakyrnn.tau_floor
        loss = loss.item()
        if best["initial_error"] is None:
            best["initial_error"] = loss
        if not (math.isfinite(loss) and loss <= config.divergence_factor * best["initial_error"]):
            diverged = True
            break

        done = epoch + 1
        if done % config.eval_every == 0 or done == config.epochs:
            scores = {}
            for suffix, mask in masks.items():
                for split, inputs, targets, y0_outputs in (
                        ("train", task.train_inputs, task.train_targets, task.train_initial_outputs),
                        ("test", task.test_inputs, task.test_targets, task.test_initial_outputs)):
                    scores[split + suffix] = evaluate(network, inputs, targets, y0_outputs, task.dt, mask)
            train_error, test_error = (scores[s][1].mean().item() for s in ("train", "test"))
            if not (math.isfinite(train_error) and math.isfinite(test_error)):
                diverged = True
                break
            curves.append(done, train_error, test_error)
            writer.add_scalar("loss/train_step", loss, done)  # the optimised cost, before the step
            for name, (_, errors) in scores.items():
                writer.add_scalar(f"error/{name}", errors.mean().item(), done)
            writer.add_scalar("tau/min", network.tau[network.n_input:].min().item(), done)
            for split, labels in (("train", task.train_labels), ("test", task.test_labels)):
                for label, error in zip(labels, scores[split][1].tolist()):
                    writer.add_scalar(f"pattern_error/{split}/{label}", error, done)
            if train_error < best["train_error"]:
                best.update(train_error=train_error, train_epoch=done)
                best_weights = {k: v.clone() for k, v in network.state_dict().items()}
            if test_error < best["test_error"]:
                best.update(test_error=test_error, test_epoch=done)
            if done % config.plot_every == 0 or done == config.epochs:
                for split, targets, labels in (("train", task.train_targets, task.train_labels),
                                               ("test", task.test_targets, task.test_labels)):
                    figure = plot_outputs(scores[split][0], targets, labels, task.output_names,
                                          task.dt, f"{task.name} {split}, epoch {done}")
                    writer.add_figure(f"outputs/{split}", figure, done)
            bar.set_postfix(train=f"{train_error:.4f}", test=f"{test_error:.4f}")
        if done % config.checkpoint_every == 0:
            writer.flush()
            save_checkpoint(done, time.perf_counter() - started)
    else:
        epoch = config.epochs
    wall_time = time.perf_counter() - started
    writer.close()

    save_checkpoint(epoch, wall_time)  # its best_model holds the best weights, diverged or not
    epochs_run = epoch
    summary = {
        "final_train_error": train_error, "final_test_error": test_error,
        "best_train_error": best["train_error"], "best_train_epoch": best["train_epoch"],
        "best_test_error": best["test_error"], "best_test_epoch": best["test_epoch"],
        "epochs_run": epochs_run, "diverged": diverged, "wall_time_s": wall_time,
        "seconds_per_epoch": wall_time / max(epochs_run, 1),
        "config": asdict(config),
    }
    (logdir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
