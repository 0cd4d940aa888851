"""Train leaky-integrator networks by exact BPTT, one run or a comparison grid.

    python train.py                                   # the thesis's figure-8 baseline: gradient descent, c = 1
    python train.py --epochs 20000 --optimizer momentum --momentum 0,0.1,0.4,0.5,0.9
    python train.py --lr 0.1,0.3,1,3,10               # a grid: one run each, one folder, one report
    python train.py --study list                      # the thesis's figures and tables as presets (--study NAME)
    tensorboard --logdir runs                         # overlay every run's curves

Each run writes TensorBoard curves, curves.csv, summary.json, checkpoint.pt and
outputs.png into its directory (by default a name under runs/ built from the flags).  A
grid also writes comparison.png (the runs' curves overlaid) and table.md.
Flags marked LIST take comma-separated values; a LIST flag with several values
makes a grid.  --resume continues the run (or grid) in --logdir, from wherever it
was stopped, every setting read from the folder (a flag that contradicts it is
refused; --epochs may extend the run); it never overwrites files it cannot
continue from (a folder with results but no checkpoint.pt is refused).  One process at a time writes a run's
folder.  Bad input gets one line on stderr and exit status 2; Ctrl-C (or SIGTERM)
one line with the command that resumes, and exit status 130 (143).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import sys
import threading
from dataclasses import fields
from pathlib import Path

import torch

from leakyrnn import kernels
from leakyrnn.activations import ACTIVATION_NAMES
from leakyrnn.checkpoint import FolderInUse, FolderLock, is_temporary
from leakyrnn.interrupts import run_tool
from leakyrnn.outputs_picture import write_outputs_picture
from leakyrnn.paths import read_text
from thesis.cli import (OneLineParser, add_version, choice, error_exit, format_value, fresh_directory, invocation,
                        listing, number, program_name, shortened)
from thesis.commands.saved import adopt, existing_names, saved_settings, write_grid_file
from thesis.distributed import Sweep, environment_int
from thesis.grid import expand_grid, label_of, run_result, write_report
from thesis.studies import run_study, split_study
from leakyrnn.tasks import TaskShape, figure8_shape, figure8_task
from leakyrnn.tasks.figure8 import PERIOD, PERIODS
from leakyrnn.tensorboard import write_grid_experiment, write_grid_session
from leakyrnn.training import (BIPED_DT, COST_PATTERNS, COST_TIMES, DEFAULT_READING, DROPOUT_EVALUATIONS,
                               FIGURE8_READINGS, LOSSES, OPTIMIZERS, RUN_FILES, TASK_DEFAULTS, UPDATES, TrainConfig,
                               TrainingInterrupted, fit, fit_population, parse_dropout)
from biped.data import TARGETS
from biped.task import biped_shape, biped_task

TASKS = tuple(TASK_DEFAULTS)
PROGRAM = program_name("train.py", "leakyrnn-train")
BYTES = 8  # a float64
MAX_POPULATION = 1024  # runs trained as one batch, and threads they are split over


def check_size(config: TrainConfig, runs: int) -> None:
    """Refuse a run that leaves no time step or cannot fit in this machine's memory (estimated:
    K weight matrices with their gradients and optimizer state, the trajectories of the task's patterns)."""
    if config.task.startswith("figure8") and not PERIODS * PERIOD / config.dt >= 0.5:
        raise ValueError(f"--dt {config.dt:g} leaves no time step in a figure-8 pattern "
                         f"({PERIODS * PERIOD:g} time units): dt must be at most {2 * PERIODS * PERIOD:g}")
    shape = task_shape(config)
    neurons, steps = shape.neurons(config.hidden), shape.steps
    needed = BYTES * (4 * runs * neurons ** 2 + 3 * shape.patterns * runs * neurons * steps)
    if config.task == "biped":  # the CPG's walk is recorded at 10 kHz: 16 walkers' state
        needed += BYTES * 16 * 32 * config.seconds * 1e4
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if needed > memory:
        raise ValueError(f"--hidden {config.hidden} with {steps:.3g} time steps a pattern "
                         f"(--dt {config.dt:g}{f', --seconds {config.seconds:g}' if config.task == 'biped' else ''}) "
                         f"needs about {needed / 2 ** 30:.3g} GiB, more than this machine's "
                         f"{memory / 2 ** 30:.3g} GiB")


def task_shape(config: TrainConfig) -> TaskShape:
    """The sizes of ``build_task(config)``, known before its data is made."""
    if config.task.startswith("figure8"):
        return figure8_shape(config.dt, count=1 if config.task == "figure8_single" else 8)
    return biped_shape(config.seconds, sample_hz=1 / BIPED_DT)


def build_task(config: TrainConfig):
    """The task's training and test sets; the biped's data is recorded once, then cached."""
    if config.task != "biped" and config.targets != "angles":
        raise ValueError(f"--targets {config.targets} is for --task biped only")
    if config.task == "figure8":
        return figure8_task(config.dt)
    if config.task == "figure8_single":  # Figure 3.6: train on θ = 0 alone, test on θ = π/8
        return figure8_task(config.dt, count=1)
    if abs(BIPED_DT - config.dt) > 1e-12:
        raise ValueError(f"the biped's data is sampled at dt = {BIPED_DT:g} s; --dt {config.dt:g} does not match")
    return biped_task(config.seconds, sample_hz=1 / BIPED_DT, targets=config.targets)


def dropout(text: str):
    try:
        parse_dropout(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def switch(text: str) -> bool:
    """``on`` or ``off`` → True or False."""
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got {text!r}")
    return text == "on"


positive_float = number(float)
positive_int = number(int)
off = ("none", "inf", "off")

# Settings a grid may vary: flag → parser of one value.
GRID_FLAGS = {
    "lr": positive_float, "optimizer": choice(OPTIMIZERS), "momentum": number(float, 0, True, 1),
    "dbd_lambda": number(float, 0, True), "dbd_phi": number(float, 0, True, 1.0000001),
    "dbd_theta": number(float, 0, True, 1), "error_cap": number(float, none_words=off),
    "loss": choice(LOSSES), "l1": number(float, 0, True), "l2": number(float, 0, True),
    "dropout": dropout, "clip_norm": number(float, none_words=off),
    "activation": choice(ACTIVATION_NAMES), "hidden": positive_int,
    "tau_min": positive_float, "grad_threshold": number(float, none_words=off), "grad_scale": positive_float,
    "seed": number(int, 0, True), "cost_patterns": choice(COST_PATTERNS), "cost_time": choice(COST_TIMES),
}
HELP = {
    "lr": "the learning constant c", "optimizer": "gd (2.22)-(2.23), momentum (3.11), dbd (3.4)-(3.10), adam",
    "momentum": "momentum constant a (3.11)", "dbd_lambda": "Λ of delta-bar-delta (3.10)",
    "dbd_phi": "φ, delta-bar-delta's multiplicative decrease", "dbd_theta": "Jacobs' bar-average θ (0 = thesis)",
    "error_cap": "delta-bar-delta's cap on E in K = Λ min(E, cap); 'none' = no cap",
    "loss": "mse (2.16) or xent (3.13)", "l1": "Λ of L1 (3.16)", "l2": "Λ of L2 (3.18)",
    "dropout": "none, random:P (isolate round(P·hidden) neurons each epoch) or groups (3.8)",
    "clip_norm": "Pascanu's parameter-gradient norm clipping; 'none' = off",
    "activation": f"the hidden and output neurons' σ: {', '.join(ACTIVATION_NAMES)} (3.3), (4.5)-(4.7)",
    "hidden": "hidden neurons (the network has inputs + hidden + outputs neurons)",
    "seed": "the seed of the initial W (and of random dropout); several seeds repeat a configuration",
    "tau_min": "floor of the time constants (3.9)",
    "grad_threshold": "error-gradient normalisation (4.9) inside the backward; 'none' = off",
    "cost_patterns": "the cost a step trains on over its patterns: the mean or the sum of (2.16) "
                     "(docs/figure8.md#readings)",
    "cost_time": "each pattern's cost over its time steps: dt Σ_k as (2.16), Σ_k without dt (steps), or "
                 "the mean over the steps (docs/figure8.md#readings)",
    "grad_scale": "each step takes this times ∂E/∂W and ∂E/∂τ (chapter 4's candidate reading: dt, "
                  "the thesis's Δt entering (2.19) and e = ∂E/∂y both)",
}


def default_text(name: str) -> str:
    """The default of setting ``name`` for each task, for --help (TrainConfig.for_task holds them)."""
    values = {task: getattr(TrainConfig.for_task(task), name) for task in TASKS}
    figure8, biped = values["figure8"], values["biped"]
    return f"default {figure8}" + ("" if biped == figure8 else f"; biped {biped}")


def parse_args(argv=None) -> argparse.Namespace:
    parser = OneLineParser(prog=PROGRAM, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_version(parser)
    parser.add_argument("--task", choices=TASKS, default=None,
                        help="figure8: the chapter-3 figure 8s, 8 training and 8 test patterns (docs/figure8.md); "
                             "figure8_single: trained on θ = 0 alone, tested on θ = π/8 (Figure 3.6); biped: the "
                             "chapter-4 walking angles (docs/biped.md#training-data) (default figure8)")

    def setting(name: str, parse, help_text: str = "", **options):
        """A flag for TrainConfig's ``name``; unset (None) means the task's default."""
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=parse, default=None,
                            help=f"{help_text} ({default_text(name)})".lstrip(), **options)

    setting("epochs", positive_int, "epochs to train; with --resume, more than the run's own carries it on")
    for name, parse in GRID_FLAGS.items():
        setting(name, listing(parse), HELP.get(name, ""), metavar="LIST")
    setting("dt", positive_float, "Euler step; the thesis's learning constants assume dt = 1 for the figure 8")
    setting("seconds", positive_float, "biped: seconds of walking in each training pattern (100 samples a second; "
            "Tables 4.1-4.5 trained on 5)")
    setting("targets", choice(TARGETS), "biped: what the network learns, the CPG's angles (§4.2) or the "
            "compensated reference whose segment-law PD torques are the CPG's (docs/pd_laws.md#compensated-targets)")
    setting("update", choice(UPDATES), "epoch: one step per epoch on all training patterns as one batch "
            "(docs/figure8.md#epoch); pattern: one step per training pattern, in their fixed order (8 a "
            "epoch; docs/model.md#per-pattern-updates)")
    setting("threshold_scale", positive_float, "(4.9) acts on ‖z(k)‖ / this: the threshold applied to z(k) is "
            "--grad-threshold times this (chapter 4's candidate reading: dt, the adjoint without e's dt)")
    setting("tau_init", positive_float, "every neuron's initial time constant τ")
    setting("init_range", positive_float, "initial W uniform in ±this")
    setting("segment_length", positive_int, "keep the trajectory only every this many steps and recompute it "
            "in the backward: the same gradients in less memory (None: keep every step)")
    setting("divergence_factor", number(float, 1), "a run whose error exceeds this times its first error has "
            "diverged")
    setting("divergence_window", number(int, 0, True), "a run whose training error stays above the untrained "
            "network's for this many epochs has diverged (half of it at the run's end); 0: never")
    parser.add_argument("--reading", choices=tuple(FIGURE8_READINGS), default=None,
                        help="the figure 8's time step, τ floor and cost scale as one named reading of what the "
                             "thesis leaves open (docs/figure8.md#readings); flags given beside it override it "
                             f"(default {DEFAULT_READING}: " + ", ".join(
                                 f"--{k.replace('_', '-')} {v}" for k, v in FIGURE8_READINGS[DEFAULT_READING].items())
                             + ")")
    setting("early_stop", switch, "on: stop a run by the divergence rules (docs/runs.md#divergence); off: every "
            "run goes its whole length (a non-finite value still ends it) and is judged from its whole curve")
    setting("dropout_eval", choice(DROPOUT_EVALUATIONS), "how a dropout run is scored: scaled (random "
            "isolation with its hidden neurons' outgoing weights times 1 - p; groups with the hidden → output "
            "weights halved) or full (the whole W as trained; docs/model.md#dropout)")
    setting("dtype", choice(("float64", "float32")), "the parameters' and the task's type: float64 or float32 "
            "(docs/performance.md)")
    setting("device", str, "where the run trains: cpu, or a CUDA device such as cuda:0")
    setting("eval_every", positive_int, "score both sets (the curves, the best errors, divergence) every "
            "this many epochs")
    setting("plot_every", number(int, 0, True), "figures of outputs against targets every this many epochs; 0: none")
    setting("checkpoint_every", positive_int, "write checkpoint.pt every this many epochs (and at the end), "
            "where --resume continues from")
    parser.add_argument("--logdir", type=Path, default=None,
                        help="the run's or grid's folder (default: runs/<task>/<a name built from the flags "
                             "that act on the run>; never overwritten)")
    parser.add_argument("--resume", action="store_true", help="continue the run or grid in --logdir, every setting "
                        "taken from it (its checkpoint.pt or grid.json); a flag given beside it must agree, --epochs "
                        "may extend it")
    parser.add_argument("--population", type=number(int, high=MAX_POPULATION + 1), default=32,
                        help="a grid trains up to this many runs of the same shape as one batch (1: one by one; "
                             f"at most {MAX_POPULATION}; default 32); the results do not depend on it")
    parser.add_argument("--threads", type=number(int, high=MAX_POPULATION + 1), default=None,
                        help="threads a population's kernels split its networks over; the results do not "
                             "depend on it (default LEAKYRNN_THREADS, else the cores this process may use, "
                             "shared among torchrun's ranks on the machine)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--study", metavar="NAME",
                        help="run the thesis's grid for a figure or table (thesis/studies.py) into "
                             "--logdir (default runs/studies/NAME); other flags override it; 'list' lists them")
    args = parser.parse_args(argv)
    if args.resume and args.logdir is None:
        parser.error("--resume needs --logdir, the directory of the run to continue")
    if args.device is not None and args.device != "cpu" and not args.device.startswith("cuda"):
        parser.error(f"--device must be 'cpu' or a CUDA device such as 'cuda:0', got {args.device!r}")
    if args.device is not None and args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: this machine has no CUDA device")
    if args.logdir is not None:
        try:
            check_folder(args.logdir)
        except ValueError as error:
            parser.error(str(error))
    if args.threads is None:
        try:
            args.threads = default_threads()
        except ValueError as error:
            parser.error(str(error))
    return args


def check_folder(path: Path) -> None:
    """Refuse a --logdir that cannot be a folder: a file, or a name too long for the file system."""
    existing = path.absolute()
    while existing != existing.parent and not os.path.lexists(existing):  # lexists: False for a long name
        existing = existing.parent
    if not existing.is_dir():
        raise ValueError(f"--logdir {path}: {os.path.relpath(existing) if not path.is_absolute() else existing} "
                         f"is a file, not a folder")
    limit = os.pathconf(existing, "PC_NAME_MAX")
    for part in path.parts:
        if len(os.fsencode(part)) > limit - 3:  # room for fresh_directory's "-2"
            raise ValueError(f"--logdir: the name {part[:16]}… is {len(os.fsencode(part))} bytes long; "
                             f"this file system allows {limit} per name")


def base_config(args: argparse.Namespace) -> tuple[TrainConfig, dict[str, list]]:
    """The configuration shared by every run, and the settings the grid varies."""
    given = {name: getattr(args, name) for name in GRID_FLAGS if getattr(args, name) is not None}
    for name, values in given.items():
        same = parse_dropout if name == "dropout" else format_value  # random:0.5 and random:.5 are one value
        keys = [same(value) for value in values]
        repeated = sorted({format_value(value) for value, key in zip(values, keys) if keys.count(key) > 1})
        if repeated:
            raise ValueError(f"--{name.replace('_', '-')} lists {', '.join(repeated)} more than once; "
                             f"each value makes one run, give each once")
    single = {name: values[0] for name, values in given.items() if len(values) == 1}
    varied = {name: values for name, values in given.items() if len(values) > 1}
    shared = {f.name: getattr(args, f.name) for f in fields(TrainConfig)
              if getattr(args, f.name, None) is not None and f.name not in GRID_FLAGS and f.name != "task"}
    return TrainConfig.for_task(args.task or TASKS[0], **reading(args), **shared, **single), varied


def reading(args: argparse.Namespace) -> dict:
    """The settings of ``--reading NAME`` (the figure 8's, docs/figure8.md#readings), which flags given
    beside it override."""
    if args.reading is None:
        return {}
    task = args.task or TASKS[0]
    if not task.startswith("figure8"):
        raise ValueError(f"--reading {args.reading} is a reading of the figure 8; --task {task} has none")
    return FIGURE8_READINGS[args.reading]


def resolved_config(args: argparse.Namespace) -> tuple[TrainConfig, dict[str, list]]:
    """:func:`base_config`, or with --resume what the folder holds (its checkpoint.pt or grid.json), the
    flags given beside it checked against it."""
    saved = saved_settings(args.logdir) if args.resume else None
    if saved is None:
        return base_config(args)
    given = {name: getattr(args, name) for name in ("task", *(f.name for f in fields(TrainConfig)))
             if getattr(args, name, None) is not None}
    return adopt(args.logdir, given, *saved), saved[1]


# The settings only one optimizer uses: another's run is not named by them.
OPTIMIZER_SETTINGS = {"momentum": ("momentum",), "dbd": ("dbd_lambda", "dbd_phi", "dbd_theta", "error_cap")}


def run_name(config: TrainConfig) -> str:
    """A directory name from the settings that differ from the defaults and act on the run (its
    optimizer's own settings only; hashed past 120 bytes)."""
    defaults = TrainConfig.for_task(config.task)
    parts = [f"{config.optimizer}_lr{format_value(config.lr)}", config.activation, f"h{config.hidden}"]
    unused = {name for optimizer, names in OPTIMIZER_SETTINGS.items() if optimizer != config.optimizer
              for name in names}
    for field in fields(TrainConfig):
        if field.name in ("task", "epochs", "lr", "optimizer", "activation", "hidden", "seed", "device",
                          "eval_every", "plot_every", "checkpoint_every") or field.name in unused:
            continue
        value = getattr(config, field.name)
        if value != getattr(defaults, field.name):
            parts.append(field.name.replace("_", "-") + format_value(value).replace(":", ""))
    return shortened("_".join(parts + [f"seed{config.seed}"]))


def grid_name(varied: dict[str, list]) -> str:
    return shortened("grid_" + "_".join(f"{name.replace('_', '-')}{','.join(map(format_value, values))}"
                                        for name, values in varied.items()))


def populations(runs: list, size: int) -> list[list]:
    """Group a grid's runs that can train as one population (:meth:`TrainConfig.population_key`), at most
    ``size`` to a group."""
    groups: dict[tuple, list] = {}
    for settings, config in runs:
        groups.setdefault(config.population_key(), []).append((settings, config))
    return [group[i:i + size] for group in groups.values() for i in range(0, len(group), size)]


def continues(logdir: Path, in_grid: bool) -> bool:
    """For --resume: whether the run in ``logdir`` continues from its checkpoint (True), or begins
    (False) in a folder that holds nothing of it yet (a run stopped before it wrote anything, a
    grid's run not begun).  A folder holding files but no checkpoint.pt is refused: a new run
    would overwrite what it cannot continue from."""
    if os.path.lexists(logdir / "checkpoint.pt"):
        return True
    held = sorted(path.name for path in logdir.iterdir()
                  if path.name != FolderLock.name and not is_temporary(path.name, RUN_FILES)) if logdir.is_dir() else []
    runs = [path.parent.name for path in sorted(logdir.glob("*/checkpoint.pt"))] if held and not in_grid else []
    if runs:
        raise ValueError(f"--resume: {logdir} is a grid's folder (its runs: {', '.join(runs[:2])}"
                         f"{', …' if len(runs) > 2 else ''}); resume it with the LIST flags that made it")
    if held:
        raise ValueError(f"--resume: {logdir} holds no run to continue (no checkpoint.pt) but holds "
                         f"{', '.join(held[:3])}{', …' if len(held) > 3 else ''}, which a new run would "
                         f"overwrite; move them away or choose another --logdir")
    if in_grid or logdir.is_dir():
        return False
    raise ValueError(f"--resume: {logdir} holds no run to continue (no checkpoint.pt)")


def check_grid_folder(folder: Path, names: list[str]) -> None:
    """For --resume of a grid: ``folder`` must be this grid's (a single run's folder, or runs of
    other settings, mean other flags than those that made it)."""
    if not folder.is_dir():
        raise ValueError(f"--resume: {folder} holds no grid to continue")
    if os.path.lexists(folder / "checkpoint.pt"):
        raise ValueError(f"--resume: {folder} holds a single run (checkpoint.pt), not a grid; resume it "
                         f"without LIST flags of several values")
    others = sorted(path.parent.name for path in folder.glob("*/checkpoint.pt") if path.parent.name not in names)
    if others:
        raise ValueError(f"--resume: {folder} holds runs this grid does not ({', '.join(others[:2])}"
                         f"{', …' if len(others) > 2 else ''}); resume it with the LIST flags that made it")


def finished_at(folder: Path, epochs: int) -> bool:
    """Whether the run in ``folder`` finished (its summary.json) at ``epochs``: resumed, it is left as it is."""
    try:
        summary = json.loads(read_text(folder / "summary.json"))
    except (OSError, ValueError):
        return False
    return isinstance(summary, dict) and (summary.get("config") or {}).get("epochs") == epochs


def kernel_compilations() -> int:
    """How many numba kernels this process has compiled so far, rather than loaded from numba's disk cache."""
    from leakyrnn.kernels import compiler

    loops = [*(compiler.state["compiled"] or {}).values(), *(compiler._parallel.get("loops") or {}).values()]
    return sum(sum(loop.stats.cache_misses.values()) for loop in loops)


def report(summary: dict, logdir: Path, compiled: bool = False) -> None:
    """The run's line; ``compiled``: its wall time includes compiling the numba kernels, which says so."""
    def shown(value):
        return "—" if value is None else f"{value:.4f}"

    state = {"diverged": "diverged (*)", "too short to judge": "done, too short to judge (?)"}.get(
        summary.get("verdict"), "done")
    if summary.get("verdict") == "too short to judge":
        window = summary["config"]["divergence_window"]
        print(f"{PROGRAM}: {logdir.name} ends above its untrained error after {summary['epochs_run']} epochs; "
              f"the divergence rule needs {window // 2} (half of --divergence-window {window}) to judge it",
              file=sys.stderr)
    print(f"{logdir.name}: {state} after {summary['epochs_run']} epochs, "
          f"{1e3 * summary['seconds_per_epoch']:.2f} ms/epoch"
          f"{' (a first compile of the numba kernels included)' if compiled else ''}; training error "
          f"{shown(summary['final_train_error'])} (best {shown(summary['best_train_error'])}), test error "
          f"{shown(summary['final_test_error'])} (best {shown(summary['best_test_error'])})")


def default_threads() -> int:
    """LEAKYRNN_THREADS if set, else this process's cores divided among torchrun's local ranks."""
    if os.environ.get("LEAKYRNN_THREADS", "").strip():
        return kernels.get_num_threads()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores // environment_int("LOCAL_WORLD_SIZE", 1, 1))


def resume_command(argv: list[str], folder: Path) -> str:
    """The command line that continues this one's run or grid in ``folder``."""
    kept, skip = [], False
    for token in argv:
        if skip:
            skip = False
        elif token == "--logdir":
            skip = True
        elif token != "--resume" and not token.startswith("--logdir="):
            kept.append(token)
    return shlex.join([*invocation(PROGRAM), *kept, "--logdir", str(folder), "--resume"])


@contextlib.contextmanager
def _quiet_writer_threads():
    """An OSError in a thread (TensorBoard's event writer on a full disk) is not printed there: the
    writer raises it again in the main thread, which says it in one line."""
    previous = threading.excepthook

    def hook(args):
        if not issubclass(args.exc_type, OSError):
            previous(args)
    threading.excepthook = hook
    try:
        yield
    finally:
        threading.excepthook = previous


def main(argv=None) -> int:
    with _quiet_writer_threads():
        return run_tool(PROGRAM, _main, argv)


def _main(argv=None) -> int:
    try:
        study, argv = split_study(sys.argv[1:] if argv is None else list(argv))
        if study is not None:
            return run_study(study, argv, main)
    except ValueError as error:
        print(f"{PROGRAM}: error: {error}", file=sys.stderr)
        return 2
    args = parse_args(argv)
    kernels.set_num_threads(args.threads)
    folder = None  # the run's or grid's directory, once chosen
    try:
        config, varied = resolved_config(args)
        runs = expand_grid(config, varied)
        check_size(config, min(len(runs), args.population))
        task = build_task(config)
        if not varied:
            if environment_int("WORLD_SIZE", 1, 1) > 1:
                raise ValueError("torchrun splits a grid's runs among its ranks; a single run trains in one "
                                 "process: run it without torchrun")
            folder = args.logdir if args.resume else fresh_directory(
                args.logdir or Path("runs") / config.task / run_name(config))
            compilations = kernel_compilations()
            finished = args.resume and finished_at(folder, config.epochs)
            summary = fit(config, task, folder, progress=not args.no_progress,
                          resume=args.resume and continues(folder, in_grid=False))
            report(summary, folder, kernel_compilations() > compilations)
            if not finished:
                write_outputs_picture(config, task, folder)
            print(f"results in {folder}/ (summary.json, checkpoint.pt, outputs.png); "
                  f"curves: tensorboard --logdir {folder}")
            return 0
        names = [run_name(run_config) for _, run_config in runs]
        if args.resume and args.logdir.is_dir():  # its runs keep the folders they began in
            for k, name in existing_names(args.logdir, [run_config for _, run_config in runs]).items():
                names[k] = name
        if len(set(names)) < len(names):
            twice = sorted({name for name in names if names.count(name) > 1})
            raise ValueError(f"two runs of the grid would share the folder {twice[0]}: they differ only in "
                             f"settings their optimizer does not use")
        if args.resume:
            check_grid_folder(args.logdir, names)
        sweep = Sweep(config.device)  # under torchrun, each rank trains its share of the grid
        folder = args.logdir if args.resume else sweep.leaders(fresh_directory(  # rank 0 names it for all
            args.logdir or Path("runs") / config.task / grid_name(varied)))
        if sweep.is_leader and not args.resume:
            write_grid_file(folder, config, varied)
        folders = {id(run_config): folder / name for (_, run_config), name in zip(runs, names)}
        # A finished grid (every run's summary at these epochs, and the table) resumed is left as it is.
        finished = args.resume and (folder / "table.md").is_file() and all(
            finished_at(folders[id(run_config)], config.epochs) for _, run_config in runs)
        mine = []
        for population in populations(sweep.share(runs), args.population):
            configs = [run_config for _, run_config in population]
            logdirs = [folders[id(run_config)] for run_config in configs]
            resume = [args.resume and continues(logdir, in_grid=True) for logdir in logdirs]
            compilations = kernel_compilations()
            summaries = fit_population(configs, task, logdirs, progress=not args.no_progress, resume=resume)
            compiled = kernel_compilations() > compilations
            for (settings, run_config), summary, logdir in zip(population, summaries, logdirs):
                report(summary, logdir, compiled)
                if not finished:
                    write_outputs_picture(run_config, task, logdir)
                    write_grid_session(logdir, varied, settings)
                mine.append(run_result(label_of(settings), logdir))
        results = sweep.gather(mine)
        sweep.close()
        if sweep.is_leader:
            if finished:
                picture, table = folder / "comparison.png", folder / "table.md"
            else:
                write_grid_experiment(folders[id(runs[0][1])], varied)
                picture, table = write_report(results, folder, f"{config.task}: {', '.join(varied)}")
            print(read_text(table))
            print(f"grid in {folder}/: {picture.name}, {table.name}; "
                  f"curves: tensorboard --logdir {folder}")
        return 0
    except TrainingInterrupted as stop:
        print(f"{PROGRAM}: interrupted at epoch {stop.epoch}; resume with: {resume_command(argv, folder)} "
              f"(continues from epoch {stop.checkpoint_epoch})", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        if folder is not None and folder.is_dir() and any(folder.iterdir()):
            print(f"{PROGRAM}: interrupted; resume with: {resume_command(argv, folder)}", file=sys.stderr)
        else:
            print(f"{PROGRAM}: interrupted before training began; nothing to resume", file=sys.stderr)
        return 130
    except (ValueError, TypeError, FolderInUse, OSError) as error:  # CheckpointError is a ValueError
        return error_exit(PROGRAM, error, folder)
    except MemoryError:
        print(f"{PROGRAM}: error: out of memory; use a smaller --hidden, --population or a larger --dt",
              file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
