"""The training loop: BPTT epochs over a :class:`SequenceTask`, logged to TensorBoard.

One epoch is a forward and backward pass over every training pattern as one
batch and one optimizer step (docs/figure8.md#epoch), or with ``update="pattern"``
one step per training pattern (:func:`pattern_steps`).  :func:`fit_population` trains
several networks of the same shape together — a grid's runs, each with its own
settings, optimizer state, curves and files — in one batched forward, backward and
step per epoch (:class:`~leakyrnn.population.Population`); :func:`fit` is a population
of one, so both run the same epochs (:func:`_train`).  Every ``eval_every`` epochs the whole network is scored on the training
and the test set with the error (2.16) — the curves stay in that error whatever
the training cost — and each pattern's error is logged; every ``plot_every``
epochs a figure of outputs against targets.

A run's directory holds TensorBoard events, ``curves.csv`` (epoch, training and
test error), ``checkpoint.pt`` (everything the run depends on, written every
``checkpoint_every`` epochs through a temporary file and a rename) and, at the
end, ``summary.json``.  ``fit(..., resume=True)`` continues from the checkpoint
and ends bitwise identical to an uninterrupted run on the CPU.

With ``early_stop`` (train.py's default, to save time) a run *diverges* (it stops, is
marked ``diverged`` in summary.json and ``*`` in a grid's table, as the thesis marks runs
"terminated because of instability or divergence") when

1. an epoch's cost is NaN/Inf or above ``divergence_factor`` times the first epoch's
   (checked every epoch, before its step);
2. an evaluation's error is NaN/Inf, or a weight or time constant is not finite or
   above ``WEIGHT_LIMIT`` in magnitude (checked every evaluation);
3. its training error (2.16) has been above the untrained network's (epoch 0) at every
   evaluation for ``divergence_window`` epochs (the run stops there), or for half of
   that when the run ends (it ends worse than it began).  With bounded outputs (a
   sigmoid) a run that blew up cannot grow without limit: it stalls worse than it
   began.  Healthy runs rise above their start for a while only: over seeds 0-3 of
   Figure 3.3's grid (3000 epochs) the longest such stretch of c = 0.1, 0.3, 1 is 990
   epochs (c = 1, seed 2, which then learns to 1.72; over seeds 4-11 at c = 1, 1360
   epochs, seed 6, then 2.38), while c = 3 and 10 never get below their start.

A run shorter than half the window that ends above its untrained error cannot be judged by
rule 3: its summary's ``verdict`` says "too short to judge" (else "diverged" or "not
diverged"), and train.py says so (``?`` in a grid's table).

Without ``early_stop`` (``--early-stop off``, as the studies run) a run goes its whole length
and stops early only on a non-finite cost, error, weight or time constant; its summary's
``verdict`` is then read from the whole curve (:mod:`leakyrnn.curve_verdict`: blew up, rose
after learning, oscillates or stable).

The trained cost is the mean over a step's patterns of (2.16) (or (3.13)); ``cost_patterns``
and ``cost_time`` choose other scales of it (:func:`cost_scale`, docs/figure8.md#readings).
The curves stay in the error (2.16) whatever the cost.

The untrained network is evaluated once, at epoch 0, and logged as epoch 0 of the curves
(curves.csv, TensorBoard): it is the first "best", so a run that never improves on it keeps
the untrained weights as its best.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import PIL.Image
import torch
from tensorboard.compat.proto.summary_pb2 import Summary
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from .checkpoint import (CheckpointError, FolderLock, append_to, atomic_writer, load_checkpoint, refuse_links,
                         remove_stale_temporaries, save_atomically, write_json)
from . import curve_verdict
from .clipping import clip_parameter_grad_norm_
from .dropout import GroupAlternation, RandomIsolation, keep_frozen
from .fused_epoch import FusedEpoch, counts, fast_path_reason
from .loss import check_cross_entropy_activation, pattern_cross_entropies, pattern_errors
from .network import LeakyRNN
from .optim import DeltaBarDelta, Momentum
from .paths import check_plain, read_text
from .plots import OutputsFigure
from .population import Population
from .regularization import add_weight_penalty_grad_
from .tasks import SequenceTask
from .tensorboard import write_error_layout

OPTIMIZERS = ("gd", "momentum", "dbd", "adam")
UPDATES = ("epoch", "pattern")  # one step per epoch on the whole set, or one per training pattern
COST_PATTERNS = ("mean", "sum")  # the trained cost over a step's patterns (docs/figure8.md#readings)
COST_TIMES = ("dt", "steps", "mean")  # each pattern's cost over its time steps (docs/figure8.md#readings)
DROPOUT_EVALUATIONS = ("scaled", "full")  # docs/model.md#dropout
RESUMABLE_CHANGES = ("epochs", "early_stop")  # what a resume may change: when a run ends, not how it trains
# How a dropout run whose config lacks a field was trained (scored); a run without dropout is scored alike either way.
EARLIER_DROPOUT_DEFAULTS = {"dropout_eval": "full"}
WEIGHT_LIMIT = 1e12  # |W| or |τ| beyond this is divergence (rule 2): healthy figure-8 runs stay below 100
CHECKPOINT_KEYS = ("config", "model", "optimizer", "epoch", "elapsed_s", "best", "best_model", "diverged")
OBJECTIVES = {"mse": pattern_errors, "xent": pattern_cross_entropies}  # what each loss trains on
LOSSES = tuple(OBJECTIVES)
RUN_FILES = ("checkpoint.pt", "curves.csv", "summary.json", FolderLock.name)  # what a run writes in place


@dataclass
class TrainConfig:
    """Everything that shapes a run; stored whole in ``summary.json`` and the checkpoint.

    The field defaults are the library's; :meth:`for_task` adds each task's own
    (:data:`TASK_DEFAULTS`) and is where train.py takes every default from.
    """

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
    segment_length: int | None = None  # keep the trajectory every this many steps (leakyrnn.segments)
    init_range: float = 0.1
    divergence_factor: float = 10.0
    divergence_window: int = 2000  # epochs above the untrained error that make a run diverged; 0: never
    seed: int = 0
    dtype: str = "float64"
    device: str = "cpu"
    eval_every: int = 10
    plot_every: int = 500  # 0: no figures
    checkpoint_every: int = 1000
    seconds: float = 10.0  # the biped task's pattern length
    targets: str = "angles"  # the biped task's targets: the CPG's angles or "compensated" (biped.data.TARGETS)
    update: str = "epoch"  # one step per epoch on all patterns, or "pattern": one per training pattern in order
    grad_scale: float = 1.0  # the step takes grad_scale times ∂E/∂W, ∂E/∂τ (chapter 4's reading: dt)
    threshold_scale: float = 1.0  # (4.9) compares ‖z(k)‖ / threshold_scale with the threshold (reading: dt)
    early_stop: bool = True  # stop a run by the divergence rules; False: it goes its whole length
    cost_patterns: str = "mean"  # the trained cost E over a step's patterns: their "mean" or "sum"
    cost_time: str = "dt"  # each pattern's E over time: "dt" Σ_k as (2.16), "steps" Σ_k, or "mean" over k
    dropout_eval: str = "scaled"  # dropout runs scored with (1 - p)-scaled weights, or "full" (all of W)

    def __post_init__(self):
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {', '.join(OPTIMIZERS)}, got {self.optimizer!r}")
        if self.loss not in LOSSES:
            raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        parse_dropout(self.dropout)
        for name, allowed in (("update", UPDATES), ("cost_patterns", COST_PATTERNS), ("cost_time", COST_TIMES),
                              ("dropout_eval", DROPOUT_EVALUATIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {', '.join(allowed)}, got {getattr(self, name)!r}")
        if not isinstance(self.early_stop, bool):
            raise ValueError(f"early_stop must be True or False, got {self.early_stop!r}")
        for name in ("grad_scale", "threshold_scale"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")

    def shape_key(self) -> tuple:
        """What runs trained as one population shared before populations could mix activations and
        thresholds (4.9): :meth:`population_key` with those two (how the runs of older results were grouped)."""
        return (*self.population_key(), self.activation, self.grad_threshold)

    def population_key(self) -> tuple:
        """What runs must share to train in one population: activations and thresholds (4.9) may differ
        (one batched forward per kind, :func:`leakyrnn.population.kind_of`; one compiled epoch for all)."""
        return (self.task, self.epochs, self.hidden, self.dt, self.segment_length, self.loss, self.dtype,
                self.device, self.eval_every, self.plot_every, self.checkpoint_every, self.seconds, self.targets,
                self.update, self.threshold_scale)

    @classmethod
    def for_task(cls, task: str = "figure8", **settings) -> "TrainConfig":
        """The thesis's configuration for ``task`` (the field defaults, then :data:`TASK_DEFAULTS`),
        with ``settings`` on top."""
        if task not in TASK_DEFAULTS:
            raise ValueError(f"task must be one of {', '.join(TASK_DEFAULTS)}, got {task!r}")
        return cls(**{"task": task, **TASK_DEFAULTS[task], **settings})

    @classmethod
    def from_dict(cls, values: dict) -> "TrainConfig":
        """The config of a summary or checkpoint; a field it lacks (written before the field existed)
        takes the value that reproduces how that run was trained (:data:`EARLIER_DROPOUT_DEFAULTS` for a
        dropout run; the field's default otherwise)."""
        known = {f.name for f in fields(cls)}
        earlier = EARLIER_DROPOUT_DEFAULTS if values.get("dropout", "none") != "none" else {}
        return cls(**{**earlier, **{k: v for k, v in values.items() if k in known}})


BIPED_DT = 0.01  # the chapter-4 network runs at the 100 Hz of its data
# Each task's settings where they differ from TrainConfig's: the figure 8 of chapter 3, the
# biped of chapter 4.  The figure 8's τ floor is dt (= 1): with the library's 0.05 (the biped's
# floor, where dt/τ_min = 0.2) a neuron can reach dt/τ = 20 and the Euler step (2.14) blows up;
# at c = 1 that stalled 3 of 4 seeds at E ≈ 5.7, while with τ_min = dt all 4 learn.
# Tables 4.1-4.5 were trained on 5 s of walking: their c = 0.001 runs, which stay at the error of the best
# constant posture, score 1.22 / 1.28 (training / test); that constant scores 1.18 / 1.24 on 5 s of our data
# and 2.28 / 2.39 on 10 s (docs/reproduction.md, "The chapter-4 mismatch").
CHAPTER4_SECONDS = 5.0
# The figure 8's readings of what the thesis leaves open (docs/figure8.md#readings): the time step, the τ floor
# and the scale of the trained cost.  DEFAULT_READING is train.py's; the others are named alternatives
# (``train.py --reading NAME``).
FIGURE8_READINGS = {"dt1": {"dt": 1.0, "tau_min": 1.0, "cost_patterns": "mean", "cost_time": "dt"},
                    "dt0.5-sum-mean": {"dt": 0.5, "tau_min": 0.05, "cost_patterns": "sum", "cost_time": "mean"},
                    "dt0.5-mean-dt": {"dt": 0.5, "tau_min": 0.05, "cost_patterns": "mean", "cost_time": "dt"}}
DEFAULT_READING = "dt1"
TASK_DEFAULTS = {"figure8": FIGURE8_READINGS[DEFAULT_READING], "figure8_single": FIGURE8_READINGS[DEFAULT_READING],
                 "biped": {"dt": BIPED_DT, "hidden": 10, "activation": "relu", "lr": 0.01,
                           "grad_threshold": 10.0, "plot_every": 5000, "seconds": CHAPTER4_SECONDS}}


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
                       tau_min=config.tau_min, grad_threshold=scaled_threshold(config),
                       segment_length=config.segment_length,
                       init_range=config.init_range, generator=generator,
                       dtype=getattr(torch, config.dtype))
    if config.loss == "xent":
        check_cross_entropy_activation(network.activation)
    return network.to(config.device)


def scaled_threshold(config: TrainConfig) -> float | None:
    """The threshold (4.9) applies to z(k): ``grad_threshold`` on ‖z(k)‖ / ``threshold_scale``."""
    return None if config.grad_threshold is None else config.grad_threshold * config.threshold_scale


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


def evaluation_masks(dropout, evaluation: str = "scaled") -> dict[str, torch.Tensor | None]:
    """The networks a run is scored as, by score suffix ("" is the one its curves judge): the whole
    one; with random isolation under ``evaluation="scaled"`` its (1 - p)-scaled weights; for groups
    each half, and both with the hidden → output weights halved ("scaled") or as trained ("full")."""
    if isinstance(dropout, GroupAlternation):
        return {"": dropout.evaluation_mask("halved" if evaluation == "scaled" else "combined"),
                "_upper_half": dropout.evaluation_mask("upper half"),
                "_lower_half": dropout.evaluation_mask("lower half")}
    if isinstance(dropout, RandomIsolation) and evaluation == "scaled":
        return {"": dropout.scaled_evaluation_mask()}
    return {"": None}


def averaged_halves(scores: dict, task: SequenceTask) -> dict:
    """The scores of the network whose outputs are the mean of the two halves' (group dropout's other
    combination), by split, from the halves' scores."""
    averaged = {}
    for split, targets in (("train", task.train_targets), ("test", task.test_targets)):
        outputs = (scores[f"{split}_upper_half"][0] + scores[f"{split}_lower_half"][0]) / 2
        averaged[f"{split}_averaged"] = (outputs, pattern_errors(outputs, targets, task.dt))
    return averaged


def log_scalars(writer: SummaryWriter, values: dict[str, float], step: int) -> None:
    """Scalars of one step as one TensorBoard event (``add_scalar`` writes an event each, ~50 µs apiece)."""
    summary = Summary(value=[Summary.Value(tag=tag, simple_value=float(value)) for tag, value in values.items()])
    writer._get_file_writer().add_summary(summary, step)


def log_image(writer: SummaryWriter, tag: str, image, step: int) -> None:
    """An (H, W, 3) uint8 image as a TensorBoard image, PNG at zlib's fastest level (half of
    ``add_image``'s ~30 ms for a figure of eight panels, for files ~1 % larger)."""
    buffer = io.BytesIO()
    PIL.Image.fromarray(image).save(buffer, format="PNG", compress_level=1)
    encoded = Summary.Image(height=image.shape[0], width=image.shape[1], colorspace=3,
                            encoded_image_string=buffer.getvalue())
    writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=encoded)]), step)


class CurveFile:
    """``curves.csv``: one row per evaluation, the untrained network's (epoch 0) first.

    The file is rewritten whole through a temporary file and a rename, and appended to without
    following a symbolic link.  On resume the rows up to the checkpoint's epoch are kept, and
    they must be the rows the checkpoint vouches for: as many as it counted (``expected_rows``)
    and, for a checkpoint that has it, of the sha256 digest it holds (``expected_digest``) of the
    file's text as written; a file cut short or edited is refused, not continued.  A torn last
    row (a crash during an append) is dropped.  Without ``rewrite`` (a finished run) it is only checked.
    """

    header = ["epoch", "train_error", "test_error"]  # and one column per further score (group dropout's halves)

    def __init__(self, path: Path, resume_epoch: int | None = None, expected_rows: int | None = None,
                 expected_digest: str | None = None, rewrite: bool = True,
                 scores: tuple[str, ...] = ("train", "test")):
        self.path, self.scores = path, scores
        header = ["epoch", *(f"{score}_error" for score in scores)]
        rows = []
        if resume_epoch is not None and path.exists():
            rows = [row for row in curve_rows(path) if int(row[0]) <= resume_epoch]
            if rows and len(rows[0]) != len(header):
                raise CheckpointError(f"{path} has {len(rows[0])} columns, its run writes {len(header)} "
                                      f"({','.join(header)}): the file is another run's or edited")
        text = self._text([header, *rows])
        self.hasher = hashlib.sha256(text.encode())
        refusal = None
        if expected_rows is not None and len(rows) != expected_rows:
            refusal = f"holds {len(rows)} of the {expected_rows} rows its checkpoint (epoch {resume_epoch}) was written after"
        elif expected_digest is not None and self.digest() != expected_digest:
            refusal = (f"holds {len(rows)} rows up to epoch {resume_epoch}, but not those its checkpoint was written "
                       f"after (their digest differs)")
        if refusal:
            raise CheckpointError(f"{path} {refusal}: the file was cut short or edited; restore it, or train the "
                                  f"run again in a new folder")
        if rewrite:
            with atomic_writer(path) as file:
                file.write(text.encode())
        self.rows = len(rows)

    @staticmethod
    def _text(rows: list) -> str:
        text = io.StringIO()
        csv.writer(text).writerows(rows)
        return text.getvalue()

    def digest(self) -> str:
        """sha256 of the file's text so far (a checkpoint holds it as ``curves_digest``)."""
        return self.hasher.hexdigest()

    def append(self, epoch: int, errors: dict[str, float]) -> None:
        """The row of ``epoch``: its errors by score name (``"train"``, ``"test"``, …)."""
        text = self._text([[epoch, *(repr(errors[score]) for score in self.scores)]])
        with append_to(self.path) as file:
            file.write(text)
        self.hasher.update(text.encode())
        self.rows += 1


def curve_rows(path: Path) -> list[list[str]]:
    """The rows of ``curves.csv`` (epoch, training error, test error as written), checked: an
    unfinished last line (torn by a crash during an append) is left out, any other line that is
    not a row of non-decreasing epochs and finite errors is a ``ValueError`` naming it."""
    text = read_text(path)
    lines = text.splitlines()
    if not lines or lines[0].split(",")[:3] != CurveFile.header:
        raise ValueError(f"{path} is not a curves file (its first line does not begin with "
                         f"{','.join(CurveFile.header)})")
    width = len(lines[0].split(","))
    if not text.endswith("\n"):
        lines = lines[:-1]
    rows, last = [], -1
    for number, line in enumerate(lines[1:], start=2):
        row = line.split(",")
        try:
            epoch = int(row[0])
            good = len(row) == width and epoch >= last and all(math.isfinite(float(value)) for value in row[1:])
        except ValueError:
            good = False
        if not good:
            raise ValueError(f"{path} line {number} is not a row of epoch, training and test error "
                             f"({line[:60]!r}): the file is torn or edited")
        rows.append(row)
        last = epoch
    return rows


def read_curves(path: Path) -> dict[str, list[float]]:
    """A run's curves.csv as columns by header name (with or without the epoch-0 row that older runs lack)."""
    rows = curve_rows(path)
    header = Path(path).read_text().partition("\n")[0].split(",")
    return {key: [float(row[column]) for row in rows] for column, key in enumerate(header)}


def check_run_folder(logdir: Path) -> None:
    """Refuse a run folder that is a symbolic link, or whose files are not regular files (a link, a
    FIFO, a device: writes would follow them, reads block or never end)."""
    refuse_links(logdir.parent, [logdir.name])
    for name in RUN_FILES:
        check_plain(logdir / name)


class Run:
    """One network of a population: its settings, optimizer, dropout, files and best results."""

    def __init__(self, config: TrainConfig, task: SequenceTask, logdir: Path, resume: bool,
                 figures: dict | None = None):
        self.config, self.logdir = config, Path(logdir)
        self.network = build_network(config, task)
        self.optimizer = build_optimizer(config, self.network)
        self.dropout = build_dropout(config, self.network)
        self.evaluation_masks = evaluation_masks(self.dropout, config.dropout_eval)
        self.averages_halves = isinstance(self.dropout, GroupAlternation) and config.dropout_eval == "scaled"
        self.start_epoch, self.elapsed, self.diverged = 0, 0.0, False
        self.best = {"train_error": math.inf, "train_epoch": None, "test_error": math.inf,
                     "test_epoch": None, "initial_error": None, "untrained_error": None, "worse_since": None}
        self.best_weights = {k: v.clone() for k, v in self.network.state_dict().items()}
        self.train_error = self.test_error = math.nan
        self.final_errors: dict[str, float] = {}  # "train", "test" (and "test_upper_half", … for groups)
        self.curves, self.population_size = None, None  # the latter: as checkpointed
        self.vouched = None, None  # the checkpointed row count and digest of curves.csv
        self.logdir.mkdir(parents=True, exist_ok=True)
        check_run_folder(self.logdir)
        self.lock = FolderLock(self.logdir)  # held until finish (or the process ends)
        try:
            remove_stale_temporaries(self.logdir, RUN_FILES)
            if resume:
                self._load(config)
            else:
                self._refuse_results()
            # Begun: the untrained network was scored and logged.  Until then a run's checkpoint is its
            # epoch-0 one, written before any other file, so a folder with files always has a checkpoint.
            self.begun = resume and self.best["untrained_error"] is not None
            self.was_finished = resume and (self.start_epoch >= config.epochs or self.diverged)
            # A finished run with its summary is left as it is: resuming it writes nothing.
            self.untouched = self.begun and self.was_finished and (self.logdir / "summary.json").is_file()
            if not self.begun:
                self.save_checkpoint(0, 0.0)
            self.curves = CurveFile(self.logdir / "curves.csv", *((self.start_epoch, *self.vouched)
                                                                  if self.begun else ()), rewrite=not self.untouched,
                                    scores=self.curve_scores())
        except BaseException:
            self.lock.release()
            raise
        # TensorBoard hides what earlier event files hold from purge_step on: a resumed run logged
        # its checkpoint's epoch already, one started over logged nothing that stays.
        self.writer = None if self.untouched else SummaryWriter(
            str(self.logdir), purge_step=self.start_epoch + 1 if self.begun else 0)
        if self.writer is not None:
            write_error_layout(self.writer)
        # Per split, laid out at the first plot; a population's runs share them (one task).
        self.figures: dict[str, OutputsFigure] = {} if figures is None else figures
        self.epoch, self.stopped = self.start_epoch, self.diverged
        self.checkpoint_epoch = self.start_epoch if resume else 0  # the epoch a resume would continue from

    def _refuse_results(self) -> None:
        """A new run never overwrites a result: refuse a folder that holds a run's files already."""
        taken = [name for name in RUN_FILES if name != FolderLock.name and os.path.lexists(self.logdir / name)]
        if "checkpoint.pt" in taken:
            raise CheckpointError(f"{self.logdir} already holds a run (checkpoint.pt); continue it "
                                  f"with resume (train.py --resume) or choose another folder")
        if taken:
            raise CheckpointError(f"{self.logdir} holds {', '.join(taken)} but no checkpoint.pt: not a run "
                                  f"that can continue, and a new one would overwrite them; move them away "
                                  f"or choose another folder")

    def _load(self, config: TrainConfig) -> None:
        path = self.logdir / "checkpoint.pt"
        state = load_checkpoint(path, kind=config.task, keys=CHECKPOINT_KEYS, n_input=self.network.n_input)
        try:  # the epochs may differ (a run carried on further), and early stop (it decides when a run ends)
            saved = asdict(TrainConfig.from_dict(state["config"]))
            differ = [name for name, value in asdict(config).items()
                      if name not in RESUMABLE_CHANGES and saved[name] != value]
        except (TypeError, ValueError):
            differ = ["its configuration, which this version does not read"]
        if differ:
            raise CheckpointError(f"checkpoint {path} was written with another configuration "
                                  f"({', '.join(differ)}); resume with the same settings")
        try:
            self.network.load_state_dict(state["model"])
            self.optimizer.load_state_dict(state["optimizer"])
            self.start_epoch, self.elapsed = int(state["epoch"]), float(state["elapsed_s"])
            self.best = {**self.best, **state["best"]}
            for key, value in self.best.items():
                if not (value is None or isinstance(value, (int, float)) and not isinstance(value, bool)):
                    raise TypeError(f"its best {key} is a {type(value).__name__}, not a number")
            self.best_weights = {name: state["best_model"][name].clone() for name in self.best_weights}
            self.diverged = bool(state["diverged"])
            errors = state.get("errors", {})  # the last evaluation's errors, for a finished run's summary
            self.train_error = float(errors.get("train", math.nan))
            self.test_error = float(errors.get("test", math.nan))
            self.final_errors = {name: float(value) for name, value in errors.get("final", {}).items()}
            self.vouched = state.get("curve_rows"), state.get("curves_digest")  # older checkpoints: no digest
            self.population_size = state.get("population_size")
            for name, value in self.network.state_dict().items():
                best = self.best_weights[name]
                if best.shape != value.shape or best.dtype != value.dtype:
                    raise ValueError(f"its best_model's {name} is {tuple(best.shape)} {best.dtype}, "
                                     f"the network's {tuple(value.shape)} {value.dtype}")
        except (KeyError, TypeError, ValueError, AttributeError, RuntimeError) as error:
            detail = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise CheckpointError(f"checkpoint {path} does not fit this run ({type(error).__name__}: "
                                  f"{detail[:200]})") from None
        if not 0 <= self.start_epoch <= config.epochs:
            raise CheckpointError(f"checkpoint {path} is at epoch {self.start_epoch}, outside 0..{config.epochs}")

    def curve_scores(self) -> tuple[str, ...]:
        """The scores curves.csv holds: training and test error, and under a scaled evaluation of
        group dropout each half's and the averaged halves'."""
        if not self.averages_halves:
            return ("train", "test")
        return ("train", "test", *(split + suffix for suffix in ("_upper_half", "_lower_half", "_averaged")
                                   for split in ("train", "test")))

    def training_mask(self, epoch: int) -> torch.Tensor | None:
        return None if self.dropout is None else self.dropout.training_mask(epoch).to(self.config.device)

    def keep_cut_off(self, connectivity: torch.Tensor | None):
        """The step's context: what this epoch's dropout ``connectivity`` cuts off stays as it was."""
        if connectivity is None:
            return contextlib.nullcontext()
        return keep_frozen(connectivity, self.network.W, self.network.tau)

    def adjusts_gradient(self) -> bool:
        config = self.config
        return bool(config.l1 or config.l2 or config.clip_norm is not None or config.grad_scale != 1)

    def adjust_gradient(self, n_steps: int) -> None:
        """Scale the gradient the backward left by ``grad_scale``, regularise (3.16), (3.18) and clip
        it, before the step."""
        config, network = self.config, self.network
        if config.grad_scale != 1:
            for parameter in network.parameters():
                parameter.grad.mul_(config.grad_scale)
        if config.l1 or config.l2:
            add_weight_penalty_grad_(network.W, config.l1, config.l2, n_steps)
        if config.clip_norm is not None:
            clip_parameter_grad_norm_(network.parameters(), config.clip_norm)

    def check_divergence(self, loss: float, epoch: int) -> None:
        """Rule 1 of :data:`DIVERGENCE_RULE` on this epoch's cost: NaN/Inf, or above
        ``divergence_factor`` times the first one: stop this run (before this epoch's step: the
        weights stay those that gave the error)."""
        if self.best["initial_error"] is None:
            self.best["initial_error"] = loss
        limit = self.config.divergence_factor * self.best["initial_error"] if self.config.early_stop else math.inf
        if not (math.isfinite(loss) and loss <= limit):
            self.diverged = self.stopped = True
            self.epoch = epoch  # this epoch's step is not taken

    def save_checkpoint(self, epoch: int, seconds: float) -> None:
        self.checkpoint_epoch = epoch
        errors = {"train": self.train_error, "test": self.test_error, "final": self.final_errors}
        save_atomically({"config": asdict(self.config), "model": self.network.state_dict(),
                         "optimizer": self.optimizer.state_dict(), "epoch": epoch, "elapsed_s": seconds,
                         "best": self.best, "best_model": self.best_weights, "diverged": self.diverged,
                         "errors": errors, "curve_rows": 0 if self.curves is None else self.curves.rows,
                         "curves_digest": None if self.curves is None else self.curves.digest(),
                         "population_size": self.population_size},
                        self.logdir / "checkpoint.pt")

    def record_untrained(self, scores: dict, task: SequenceTask) -> None:
        """The untrained network's errors (epoch 0): the first best, and rule 3's yardstick; logged as
        epoch 0 of the curves (curves.csv, TensorBoard) where finite."""
        train_error, test_error = scores["train"][1].mean().item(), scores["test"][1].mean().item()
        self.best.update(untrained_error=train_error)
        if math.isfinite(train_error) and math.isfinite(test_error):
            self.curves.append(0, {name: errors.mean().item() for name, (_, errors) in scores.items()})
            self.log(0, scores, task, {})
        if math.isfinite(train_error):
            self.best.update(train_error=train_error, train_epoch=0)
        if math.isfinite(test_error):
            self.best.update(test_error=test_error, test_epoch=0)

    def check_bounded_divergence(self, done: int) -> None:
        """Rules 2 and 3 of the module's divergence rule, after an evaluation at epoch ``done``."""
        largest = max(self.network.W.detach().abs().max().item(), self.network.tau.detach().abs().max().item())
        untrained, window = self.best["untrained_error"], self.config.divergence_window
        if untrained is not None and self.train_error > untrained:
            if self.best["worse_since"] is None:
                self.best["worse_since"] = done
        else:
            self.best["worse_since"] = None
        worse_for = math.nan if self.best["worse_since"] is None else done - self.best["worse_since"]
        stalled = bool(window) and (worse_for >= window or (done == self.config.epochs and worse_for >= window / 2))
        if not math.isfinite(largest) or (self.config.early_stop and (largest > WEIGHT_LIMIT or stalled)):
            self.diverged = self.stopped = True

    def log(self, done: int, scores: dict, task: SequenceTask, scalars: dict) -> None:
        """``scalars`` and an evaluation's errors, each pattern's error and the smallest τ, to TensorBoard."""
        scalars = {**scalars, **{f"error/{name}": errors.mean().item() for name, (_, errors) in scores.items()}}
        scalars["tau/min"] = self.network.tau.min().item()  # the trained neurons' τ
        for split, labels in (("train", task.train_labels), ("test", task.test_labels)):
            for label, error in zip(labels, scores[split][1].tolist()):
                scalars[f"pattern_error/{split}/{label}"] = error
        log_scalars(self.writer, scalars, done)

    def record(self, done: int, loss: float, scores: dict, task: SequenceTask) -> None:
        """Log an evaluation: curves, each pattern's error, the smallest τ, figures; track the best;
        check for divergence."""
        mean_errors = {name: errors.mean().item() for name, (_, errors) in scores.items()}
        self.train_error, self.test_error = mean_errors["train"], mean_errors["test"]
        if not (math.isfinite(self.train_error) and math.isfinite(self.test_error)):
            self.diverged = self.stopped = True
            return
        self.curves.append(done, mean_errors)
        self.final_errors = mean_errors
        self.log(done, scores, task, {"loss/train_step": loss})  # the optimised cost, before the step
        if self.train_error < self.best["train_error"]:
            self.best.update(train_error=self.train_error, train_epoch=done)
            self.best_weights = {k: v.clone() for k, v in self.network.state_dict().items()}
        if self.test_error < self.best["test_error"]:
            self.best.update(test_error=self.test_error, test_epoch=done)
        if self.config.plot_every and (done % self.config.plot_every == 0 or done == self.config.epochs):
            for split, targets, labels in (("train", task.train_targets, task.train_labels),
                                           ("test", task.test_targets, task.test_labels)):
                if split not in self.figures:
                    self.figures[split] = OutputsFigure(targets, labels, task.output_names, task.dt)
                image = self.figures[split].image(scores[split][0], f"{task.name} {split}, epoch {done}")
                log_image(self.writer, f"outputs/{split}", image, done)
        self.check_bounded_divergence(done)

    def verdict(self) -> str:
        """The divergence rule's verdict: "diverged", "not diverged", or "too short to judge" for a
        run that ends above its untrained error before rule 3 could have seen half its window; for a
        run without early stop, its whole curve's (:func:`leakyrnn.curve_verdict.verdict`)."""
        window = self.config.divergence_window
        if not self.config.early_stop:  # judged from the whole curve
            curves = read_curves(self.logdir / "curves.csv")
            return curve_verdict.verdict(curve_verdict.Curve(tuple(curves["epoch"]), tuple(curves["train_error"]),
                                                             non_finite=self.diverged))
        if self.diverged:
            return "diverged"
        if window and self.best["worse_since"] is not None and self.epoch < window / 2:
            return "too short to judge"
        return "not diverged"

    def close_writer(self) -> None:
        if self.writer is not None:
            self.writer.close()

    def finish(self, wall_time: float, population_size: int) -> dict:
        """Write the last checkpoint and summary.json (standard JSON: a NaN error is null) and unlock;
        a run that had finished before it was resumed keeps its own wall time and results, and one
        whose summary.json is there is left untouched (that summary is returned)."""
        self.close_writer()
        if self.untouched:
            self.lock.release()
            return json.loads(read_text(self.logdir / "summary.json"))
        if self.was_finished:
            wall_time = self.elapsed
            population_size = self.population_size or population_size
        self.population_size = population_size
        self.save_checkpoint(self.epoch, wall_time)  # its best_model holds the best weights, diverged or not
        summary = {
            "final_train_error": self.train_error, "final_test_error": self.test_error,
            "best_train_error": self.best["train_error"], "best_train_epoch": self.best["train_epoch"],
            "best_test_error": self.best["test_error"], "best_test_epoch": self.best["test_epoch"],
            "epochs_run": self.epoch, "diverged": self.diverged, "verdict": self.verdict(),
            "wall_time_s": wall_time,
            "seconds_per_epoch": wall_time / max(self.epoch, 1), "population_size": population_size,
            "final_errors": self.final_errors,
            "config": asdict(self.config),
        }
        write_json(summary, self.logdir / "summary.json")
        self.lock.release()
        return summary


def _splits(task: SequenceTask) -> tuple:
    """(split, inputs, targets, initial outputs) of the training and the test set."""
    return (("train", task.train_inputs, task.train_targets, task.train_initial_outputs),
            ("test", task.test_inputs, task.test_targets, task.test_initial_outputs))


def _progress_bar(desc: str, start_epoch: int, epochs: int, progress: bool):
    """The epochs start_epoch..epochs - 1, iterated through a tqdm bar (shown if ``progress``)."""
    return tqdm(range(start_epoch, epochs), disable=not progress, unit="epoch", desc=desc,
                initial=start_epoch, total=epochs)


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C during training: ``epoch`` reached, ``checkpoint_epoch`` the newest epoch every run can
    resume from."""

    def __init__(self, epoch: int, checkpoint_epoch: int):
        super().__init__(epoch, checkpoint_epoch)
        self.epoch, self.checkpoint_epoch = epoch, checkpoint_epoch


@contextlib.contextmanager
def _interrupted_as_training_interrupted(runs: list[Run], bar):
    """Ctrl-C in the block closes the bar and the runs' event files and raises :class:`TrainingInterrupted`."""
    try:
        yield
    except KeyboardInterrupt:
        bar.close()
        for run in runs:
            run.close_writer()
        raise TrainingInterrupted(max(run.epoch for run in runs),
                                  min(run.checkpoint_epoch for run in runs)) from None


def fit(config: TrainConfig, task: SequenceTask, logdir: str | Path, progress: bool = True,
        resume: bool = False) -> dict:
    """Train a network on ``task`` as ``config`` says; return the summary written to ``logdir``.

    Every epoch is one forward and backward pass over all training patterns as one batch and
    one optimizer step (docs/figure8.md#epoch), or with ``update="pattern"`` one step per
    training pattern; every ``eval_every`` epochs both sets are scored, every
    ``checkpoint_every`` epochs a checkpoint is written.  ``resume`` continues from the
    checkpoint in ``logdir``; Ctrl-C raises :class:`TrainingInterrupted`.  A run alone is a
    population of one: :func:`fit_population`'s epochs (:func:`_train`) train it, so a run
    ends where the same run in a population ends by construction.
    """
    return fit_population([config], task, [logdir], progress=progress, resume=resume)[0]


@torch.no_grad()
def population_scores(population: Population, runs: list[Run], positions: list[int],
                      task: SequenceTask) -> list[dict]:
    """The outputs and per-pattern errors (2.16) on both sets of the runs at ``positions``, for each
    of their evaluation masks, in one batched call per mask and set (a mask that only some runs
    have, such as group dropout's halves, scores those runs); and the averaged halves' where a run
    has them (:func:`averaged_halves`)."""
    scores = [{} for _ in positions]
    suffixes = dict.fromkeys(suffix for position in positions for suffix in runs[position].evaluation_masks)
    for suffix in suffixes:
        members = [k for k, position in enumerate(positions) if suffix in runs[position].evaluation_masks]
        scored = [positions[k] for k in members]
        masks = [runs[position].evaluation_masks[suffix] for position in scored]
        for split, inputs, targets, initial in _splits(task):
            outputs = population.outputs(scored, inputs, initial, masks)
            errors = pattern_errors(outputs, targets.unsqueeze(1), task.dt)  # (K', B)
            for row, k in enumerate(members):
                scores[k][split + suffix] = (outputs[:, row], errors[row])
    return [{**score, **averaged_halves(score, task)} if runs[position].averages_halves else score
            for position, score in zip(positions, scores)]


def fit_population(configs: list[TrainConfig], task: SequenceTask, logdirs: list[str | Path],
                   progress: bool = True, resume: bool | list[bool] = False) -> list[dict]:
    """Train one network per config on ``task``, together; return the summaries written to ``logdirs``.

    Each run takes :func:`fit`'s steps, and the K runs take each of them in one batched call
    (:class:`~leakyrnn.population.Population`): one forward, one backward, one step per kind
    of optimizer.  ``resume`` (one for all, or one per run) continues a run from its
    ``checkpoint.pt``; a run not resumed starts at epoch 0 in a folder that holds no checkpoint.
    Each folder is locked (:class:`~leakyrnn.checkpoint.FolderLock`) while its run trains.
    Ctrl-C raises :class:`TrainingInterrupted`.

    The configs must agree on :meth:`TrainConfig.population_key` (size, dt, …); learning
    constants, optimizers and their settings, regularisation, dropout, seeds, activations
    and thresholds may differ.  Each run ends bitwise where :func:`fit` ends it.
    """
    if len({config.population_key() for config in configs}) != 1:
        raise ValueError("runs trained as one population must share task, epochs, hidden, dt, segment_length, "
                         "loss, dtype, device and logging intervals")
    config = configs[0]
    task = task.to(config.device, getattr(torch, config.dtype))
    figures = {}  # the runs' outputs figures, drawn one after another
    resumes = resume if isinstance(resume, list) else [resume] * len(configs)
    for logdir in logdirs:  # before any run writes a file
        check_run_folder(Path(logdir))
    runs = []
    try:
        for run_config, logdir, resumed in zip(configs, logdirs, resumes, strict=True):
            runs.append(Run(run_config, task, logdir, resumed, figures))
    except BaseException:
        for run in runs:
            run.close_writer()
            run.lock.release()
        raise
    population = Population([run.network for run in runs], [run.optimizer for run in runs])
    fresh = [position for position, run in enumerate(runs) if not run.begun]
    for position, scores in zip(fresh, population_scores(population, runs, fresh, task) if fresh else []):
        runs[position].record_untrained(scores, task)
    started = time.perf_counter() - max(run.elapsed for run in runs)
    bar = _progress_bar(task.name if len(runs) == 1 else f"{task.name} x{len(runs)}",
                        min(run.start_epoch for run in runs), config.epochs, progress)
    with _interrupted_as_training_interrupted(runs, bar):
        _train(runs, population, task, OBJECTIVES[config.loss], started, bar)
    wall_time = time.perf_counter() - started
    return [run.finish(wall_time, len(runs)) for run in runs]


def cost_scale(config: TrainConfig, patterns: int, steps: int, dt: float) -> float:
    """What the mean over a step's ``patterns`` of (2.16) is multiplied by to give the cost the step
    trains on (docs/figure8.md#readings): ``patterns`` for their sum, and 1 (dt Σ_k, as (2.16)),
    1/dt (Σ_k) or 1/(steps·dt) (the mean over the ``steps`` time steps) over time."""
    over_patterns = patterns if config.cost_patterns == "sum" else 1
    over_time = {"dt": 1.0, "steps": 1 / dt, "mean": 1 / (steps * dt)}[config.cost_time]
    return over_patterns * over_time


def trained_costs(errors: torch.Tensor, configs: list[TrainConfig], steps: int, dt: float) -> torch.Tensor:
    """Each network's cost for this step, (K,), from its patterns' errors (K, B) over ``steps`` time
    steps: the mean over the patterns times :func:`cost_scale` (the mean alone where every scale is 1)."""
    costs = errors.mean(dim=1)
    scales = [cost_scale(config, errors.shape[1], steps, dt) for config in configs]
    if all(scale == 1 for scale in scales):
        return costs
    return costs * costs.new_tensor(scales)


def pattern_steps(task: SequenceTask, update: str) -> list[tuple]:
    """What each step of an epoch trains on, (inputs, targets, initial outputs): the whole training
    set at once, or with ``update="pattern"`` one pattern after another in their fixed order."""
    whole = (task.train_inputs, task.train_targets, task.train_initial_outputs)
    if update == "epoch":
        return [whole]
    return [(inputs[:, p:p + 1], targets[:, p:p + 1], None if initial is None else initial[p:p + 1])
            for inputs, targets, initial in [whole] for p in range(inputs.shape[1])]


def _train(runs: list[Run], population: Population, task: SequenceTask, objective, started: float,
           bar) -> None:
    """The epochs of :func:`fit_population` (``bar`` iterates them): each is one step per entry of
    :func:`pattern_steps` — forward, cost, backward, divergence check, gradient adjustments, step —
    taken by :func:`_general_epoch`'s torch ops or, where :func:`~leakyrnn.fused_epoch.fast_path_reason`
    allows, by one compiled call for the whole population (:class:`~leakyrnn.fused_epoch.FusedEpoch`),
    bitwise the same in float64."""
    config = runs[0].config
    steps = pattern_steps(task, config.update)
    fused = FusedEpoch(runs, population, task) if fast_path_reason(runs, task) is None else None
    for epoch in bar:
        active = [k for k, run in enumerate(runs) if not run.stopped and run.start_epoch <= epoch]
        if not active:
            if all(run.stopped for run in runs):
                break
            continue  # the runs left resume at a later epoch
        connectivity_of = {k: runs[k].training_mask(epoch) for k in active}  # dropout (3.8), or None
        done = epoch + 1
        if fused is None:
            costs = _general_epoch(runs, population, task, objective, steps, active, connectivity_of, epoch)
        else:
            costs = fused.train(active, connectivity_of)
            for position, losses in costs.items():
                for loss in losses:
                    runs[position].epoch = done
                    runs[position].check_divergence(loss, epoch)
        if done % config.eval_every == 0 or done == config.epochs:
            scored = [position for position in active if not runs[position].stopped]
            for position, scores in zip(scored, population_scores(population, runs, scored, task) if scored else []):
                runs[position].record(done, sum(costs[position]) / len(costs[position]), scores, task)
            if len(runs) == 1 and not runs[0].stopped:
                bar.set_postfix(train=f"{runs[0].train_error:.4f}", test=f"{runs[0].test_error:.4f}")
        if done % config.checkpoint_every == 0:
            for run in (runs[position] for position in active):
                if not run.stopped:
                    run.writer.flush()
                    run.save_checkpoint(done, time.perf_counter() - started)


def _general_epoch(runs: list[Run], population: Population, task: SequenceTask, objective, steps: list[tuple],
                   active: list[int], connectivity_of: dict, epoch: int) -> dict[int, list[float]]:
    """One epoch of the runs at ``active`` by torch ops: per entry of ``steps`` one batched forward,
    cost and backward, each run's divergence check and gradient adjustments, the stacked steps;
    returns each run's step costs (before its steps)."""
    done = epoch + 1
    costs = {k: [] for k in active}
    for inputs, targets, initial in steps:
        running = [k for k in active if not runs[k].stopped]
        if not running:
            break
        connectivities = [connectivity_of[k] for k in running]
        outputs = population.outputs(running, inputs, initial, connectivities)
        losses = trained_costs(objective(outputs, targets.unsqueeze(1), task.dt),
                               [runs[k].config for k in running], inputs.shape[0], task.dt)  # (K,)
        population.backward(losses.sum())
        stepping, errors = [], []
        with contextlib.ExitStack() as frozen:
            for position, loss, connectivity in zip(running, losses.tolist(), connectivities):
                run = runs[position]
                run.epoch = done
                costs[position].append(loss)
                run.check_divergence(loss, epoch)
                if run.stopped:  # no step from a diverged error
                    continue
                if run.adjusts_gradient():
                    population.hand_gradient(position)
                    run.adjust_gradient(task.train_inputs.shape[0])  # scale, (3.16), (3.18), clipping
                frozen.enter_context(run.keep_cut_off(connectivity))
                stepping.append(position)
                errors.append(loss)
            population.step(stepping, errors)  # the closure values: delta-bar-delta reads them; τ floor (3.9)
    counts["general"] += 1
    return costs
