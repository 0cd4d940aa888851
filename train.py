"""Train leaky-integrator networks by exact BPTT, one run or a comparison grid.

    python train.py                                   # the thesis's figure-8 baseline: gradient descent, c = 1
    python train.py --epochs 20000 --optimizer momentum --momentum 0,0.1,0.4,0.5,0.9
    python train.py --lr 0.1,0.3,1,3,10               # a grid: one run each, one folder, one report
    python train.py --study list                      # the thesis's figures and tables as presets (--study NAME)
    tensorboard --logdir runs                         # overlay every run's curves

Each run writes TensorBoard curves, curves.csv, summary.json and checkpoint.pt
into its directory (by default a name under runs/ built from the flags).  A
grid also writes comparison.png (the runs' curves overlaid) and table.md.
Flags marked LIST take comma-separated values; a LIST flag with several values
makes a grid.  --resume continues the run (or grid) in --logdir.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import fields, replace
from pathlib import Path

import torch

from leakyrnn import kernels
from leakyrnn.activations import ACTIVATION_NAMES
from leakyrnn.checkpoint import CheckpointError
from leakyrnn.cli import OneLineParser, choice, fresh_directory, listing, number
from leakyrnn.distributed import Sweep
from leakyrnn.grid import expand_grid, label_of, run_result, write_report
from leakyrnn.studies import run_study, split_study
from biped.task import biped_task
from leakyrnn.tasks import figure8_task
from leakyrnn.training import LOSSES, OPTIMIZERS, TrainConfig, fit, fit_population, parse_dropout


BIPED_DT = 0.01  # the chapter-4 network runs at the 100 Hz of its data


def build_task(config: TrainConfig):
    """The task's training and test sets; the biped's data is recorded once, then cached."""
    if config.task == "figure8":
        return figure8_task(config.dt)
    if config.task == "figure8_single":  # Figure 3.6: train on θ = 0 alone, test on θ = π/8
        return figure8_task(config.dt, count=1)
    if abs(BIPED_DT - config.dt) > 1e-12:
        raise ValueError(f"the biped's data is sampled at dt = {BIPED_DT:g} s; --dt {config.dt:g} does not match")
    return biped_task(config.seconds, sample_hz=1 / BIPED_DT)


TASKS = ("figure8", "figure8_single", "biped")
# Tables 4.1-4.5 were trained on 5 s of walking: their c = 0.001 runs, which stay at the error of the best
# constant posture, score 1.22 / 1.28 (training / test); that constant scores 1.18 / 1.24 on 5 s of our data
# and 2.28 / 2.39 on 10 s (docs/reproduction.md, "The chapter-4 mismatch").
CHAPTER4_SECONDS = 5.0
# The thesis's settings for each task: the figure 8 of chapter 3, the biped of chapter 4.
# The figure 8's τ floor is dt (= 1): with the library's 0.05 (the biped's floor, where
# dt/τ_min = 0.2) a neuron can reach dt/τ = 20 and the Euler step (2.14) blows up; at
# c = 1 that stalled 3 of 4 seeds at E ≈ 5.7, while with τ_min = dt all 4 learn.
TASK_DEFAULTS = {"figure8": {"tau_min": 1.0}, "figure8_single": {"tau_min": 1.0},
                 "biped": {"dt": BIPED_DT, "hidden": 10, "activation": "relu", "lr": 0.01,
                           "grad_threshold": 10.0, "plot_every": 5000, "seconds": CHAPTER4_SECONDS}}


def dropout(text: str):
    try:
        parse_dropout(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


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
    "tau_min": positive_float, "grad_threshold": number(float, none_words=off),
    "seed": number(int, 0, True),
}
HELP = {
    "lr": "the learning constant c", "optimizer": "gd (2.22)-(2.23), momentum (3.11), dbd (3.4)-(3.10), adam",
    "momentum": "momentum constant a (3.11)", "dbd_lambda": "Λ of delta-bar-delta (3.10)",
    "dbd_phi": "φ, delta-bar-delta's multiplicative decrease", "dbd_theta": "Jacobs' bar-average θ (0 = thesis)",
    "error_cap": "delta-bar-delta's cap on E in K = Λ min(E, cap); 'none' = no cap",
    "loss": "mse (2.16) or xent (3.13)", "l1": "Λ of L1 (3.16)", "l2": "Λ of L2 (3.18)",
    "dropout": "none, random:P (isolate round(P·hidden) neurons each epoch) or groups (3.8)",
    "clip_norm": "Pascanu's parameter-gradient norm clipping; 'none' = off",
    "tau_min": "floor of the time constants (3.9)",
    "grad_threshold": "error-gradient normalisation (4.9) inside the backward; 'none' = off",
}


def parse_args(argv=None) -> argparse.Namespace:
    defaults = TrainConfig()
    parser = OneLineParser(prog="train.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=TASKS, default=defaults.task)
    parser.add_argument("--epochs", type=positive_int, default=defaults.epochs)
    for name, parse in GRID_FLAGS.items():
        default = TASK_DEFAULTS[defaults.task].get(name, getattr(defaults, name))
        parser.add_argument("--" + name.replace("_", "-"), dest=name, type=listing(parse), default=None,
                            metavar="LIST", help=f"{HELP.get(name, '')} (default {default})")
    parser.add_argument("--dt", type=positive_float, default=None,
                        help="Euler step; the thesis's learning constants assume dt = 1 for the figure 8")
    parser.add_argument("--seconds", type=positive_float, default=None,
                        help="biped: seconds of walking in each training pattern (100 samples a second; "
                             f"default {TASK_DEFAULTS['biped']['seconds']:g}, Tables 4.1-4.5)")
    parser.add_argument("--tau-init", type=positive_float, default=defaults.tau_init)
    parser.add_argument("--init-range", type=positive_float, default=defaults.init_range,
                        help="initial W uniform in ±this")
    parser.add_argument("--segment-length", type=positive_int, default=None,
                        help="keep the trajectory only every this many steps and recompute it in the "
                             "backward: the same gradients in less memory (default: keep every step)")
    parser.add_argument("--divergence-factor", type=number(float, 1), default=defaults.divergence_factor,
                        help="a run whose error exceeds this times its first error has diverged")
    parser.add_argument("--dtype", choices=["float64", "float32"], default=defaults.dtype)
    parser.add_argument("--device", default=defaults.device)
    parser.add_argument("--eval-every", type=positive_int, default=defaults.eval_every)
    parser.add_argument("--plot-every", type=positive_int, default=None,
                        help=f"default {defaults.plot_every} (biped: 5000)")
    parser.add_argument("--checkpoint-every", type=positive_int, default=defaults.checkpoint_every)
    parser.add_argument("--logdir", type=Path, default=None,
                        help="default: runs/<task>/<name built from the flags>")
    parser.add_argument("--resume", action="store_true", help="continue the run or grid in --logdir")
    parser.add_argument("--population", type=positive_int, default=32,
                        help="a grid trains up to this many runs of the same shape as one batch (1: one by one)")
    parser.add_argument("--threads", type=positive_int, default=default_threads(),
                        help="threads a population's kernels split its networks over; the results do not "
                             "depend on it (default LEAKYRNN_THREADS, else the cores this process may use, "
                             "shared among torchrun's ranks on the machine)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--study", metavar="NAME",
                        help="run the thesis's grid for a figure or table (leakyrnn/studies.py) into "
                             "--logdir (default runs/studies/NAME); other flags override it; 'list' lists them")
    args = parser.parse_args(argv)
    if args.resume and args.logdir is None:
        parser.error("--resume needs --logdir, the directory of the run to continue")
    if args.device != "cpu" and not args.device.startswith("cuda"):
        parser.error(f"--device must be 'cpu' or a CUDA device such as 'cuda:0', got {args.device!r}")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: this machine has no CUDA device")
    return args


def base_config(args: argparse.Namespace) -> tuple[TrainConfig, dict[str, list]]:
    """The configuration shared by every run, and the settings the grid varies."""
    task_defaults = TASK_DEFAULTS[args.task]
    given = {name: getattr(args, name) for name in GRID_FLAGS if getattr(args, name) is not None}
    single = {name: values[0] for name, values in given.items() if len(values) == 1}
    varied = {name: values for name, values in given.items() if len(values) > 1}
    shared = {f.name: getattr(args, f.name) for f in fields(TrainConfig)
              if hasattr(args, f.name) and f.name not in GRID_FLAGS}
    for name in ("dt", "plot_every", "seconds"):
        if shared[name] is None:
            shared[name] = task_defaults.get(name, getattr(TrainConfig, name))
    config = TrainConfig(**{**task_defaults, **shared, **single})
    return config, varied


def run_name(config: TrainConfig) -> str:
    """A directory name from the settings that differ from the defaults."""
    defaults = replace(TrainConfig(), **TASK_DEFAULTS[config.task])
    parts = [f"{config.optimizer}_lr{config.lr:g}", config.activation, f"h{config.hidden}"]
    for field in fields(TrainConfig):
        if field.name in ("task", "epochs", "lr", "optimizer", "activation", "hidden", "seed", "device",
                          "eval_every", "plot_every", "checkpoint_every"):
            continue
        value = getattr(config, field.name)
        if value != getattr(defaults, field.name):
            shown = f"{value:g}" if isinstance(value, float) else str(value).replace(":", "")
            parts.append(field.name.replace("_", "-") + shown)
    return "_".join(parts + [f"seed{config.seed}"])


def populations(runs: list, size: int) -> list[list]:
    """Group a grid's runs that can train as one batch (same shape), at most ``size`` to a group."""
    groups: dict[tuple, list] = {}
    for settings, config in runs:
        groups.setdefault(config.shape_key(), []).append((settings, config))
    return [group[i:i + size] for group in groups.values() for i in range(0, len(group), size)]


def report(summary: dict, logdir: Path) -> None:
    state = "diverged (*)" if summary["diverged"] else "done"
    print(f"{logdir.name}: {state} after {summary['epochs_run']} epochs, "
          f"{1e3 * summary['seconds_per_epoch']:.2f} ms/epoch; training error "
          f"{summary['final_train_error']:.4f} (best {summary['best_train_error']:.4f}), test error "
          f"{summary['final_test_error']:.4f} (best {summary['best_test_error']:.4f})")


def default_threads() -> int:
    """LEAKYRNN_THREADS if set, else this process's cores divided among torchrun's local ranks."""
    if os.environ.get("LEAKYRNN_THREADS", "").strip():
        return kernels.get_num_threads()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return max(1, cores // int(os.environ.get("LOCAL_WORLD_SIZE", "1")))


def main(argv=None) -> int:
    study, argv = split_study(sys.argv[1:] if argv is None else list(argv))
    if study is not None:
        try:
            return run_study(study, argv, main)
        except ValueError as error:
            print(f"train.py: error: {error}", file=sys.stderr)
            return 2
    args = parse_args(argv)
    kernels.set_num_threads(args.threads)
    try:
        config, varied = base_config(args)
        runs = expand_grid(config, varied)
        task = build_task(config)
        if not varied:
            logdir = args.logdir if args.resume else fresh_directory(
                args.logdir or Path("runs") / config.task / run_name(config))
            summary = fit(config, task, logdir, progress=not args.no_progress, resume=args.resume)
            report(summary, logdir)
            print(f"results in {logdir}/ (summary.json, checkpoint.pt); "
                  f"curves: tensorboard --logdir {logdir.parent}")
            return 0
        grid_name = "grid_" + "_".join(f"{name.replace('_', '-')}{','.join(map(str, values))}"
                                       for name, values in varied.items())
        sweep = Sweep(config.device)  # under torchrun, each rank trains its share of the grid
        grid_dir = args.logdir if args.resume or sweep.world_size > 1 else fresh_directory(
            args.logdir or Path("runs") / config.task / grid_name)
        if sweep.world_size > 1 and args.logdir is None:
            raise ValueError("a grid under torchrun needs --logdir, the same directory on every rank")
        mine = []
        for population in populations(sweep.share(runs), args.population):
            configs = [run_config for _, run_config in population]
            logdirs = [grid_dir / run_name(run_config) for run_config in configs]
            resume = args.resume and all((logdir / "checkpoint.pt").exists() for logdir in logdirs)
            summaries = fit_population(configs, task, logdirs, progress=not args.no_progress, resume=resume)
            for (settings, _), summary, logdir in zip(population, summaries, logdirs):
                report(summary, logdir)
                mine.append(run_result(label_of(settings), logdir))
        results = sweep.gather(mine)
        sweep.close()
        if sweep.is_leader:
            picture, table = write_report(results, grid_dir, f"{config.task}: {', '.join(varied)}")
            print(table.read_text())
            print(f"grid in {grid_dir}/: {picture.name}, {table.name}; "
                  f"curves: tensorboard --logdir {grid_dir}")
        return 0
    except (ValueError, TypeError) as error:  # CheckpointError is a ValueError
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
