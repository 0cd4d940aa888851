"""Train a leaky-integrator network by exact BPTT.

    python train.py                                  # the thesis's figure-8 baseline, c = 1
    python train.py --task figure8 --epochs 20000 --lr 1
    tensorboard --logdir runs                        # overlay every run's curves

Each run writes TensorBoard curves, summary.json and checkpoint.pt into its log
directory (by default a name under runs/ built from the flags).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import fields
from pathlib import Path

import torch

from leakyrnn.activations import ACTIVATION_NAMES
from leakyrnn.tasks import figure8_task
from leakyrnn.training import TrainConfig, fit

TASKS = {"figure8": figure8_task}


def positive(kind):
    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a {kind.__name__}, got {text!r}") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"must be a finite positive number, got {text!r}")
        return value
    parse.__name__ = f"positive {kind.__name__}"
    return parse


def threshold(text: str):
    if text.lower() in ("none", "inf", "off"):
        return None
    return positive(float)(text)


def parse_args(argv=None) -> argparse.Namespace:
    defaults = TrainConfig()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), default=defaults.task)
    parser.add_argument("--epochs", type=positive(int), default=defaults.epochs)
    parser.add_argument("--lr", type=positive(float), default=defaults.lr, help="the learning constant c")
    parser.add_argument("--activation", choices=ACTIVATION_NAMES, default=defaults.activation)
    parser.add_argument("--hidden", type=positive(int), default=defaults.hidden)
    parser.add_argument("--dt", type=positive(float), default=defaults.dt,
                        help="Euler step; the thesis's learning constants assume dt = 1 for the figure 8")
    parser.add_argument("--tau-init", type=positive(float), default=defaults.tau_init)
    parser.add_argument("--tau-min", type=positive(float), default=defaults.tau_min,
                        help="floor of the time constants (3.9)")
    parser.add_argument("--grad-threshold", type=threshold, default=defaults.grad_threshold,
                        help="error-gradient normalisation (4.9) threshold; 'none' = off")
    parser.add_argument("--init-range", type=positive(float), default=defaults.init_range)
    parser.add_argument("--seed", type=int, default=defaults.seed)
    parser.add_argument("--dtype", choices=["float64", "float32"], default=defaults.dtype)
    parser.add_argument("--device", default=defaults.device)
    parser.add_argument("--eval-every", type=positive(int), default=defaults.eval_every)
    parser.add_argument("--plot-every", type=positive(int), default=defaults.plot_every)
    parser.add_argument("--logdir", type=Path, default=None,
                        help="default: runs/<task>/<name built from the flags>")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def run_name(config: TrainConfig) -> str:
    """A directory name from the flags that differ between comparable runs."""
    defaults = TrainConfig()
    parts = [f"lr{config.lr:g}", config.activation, f"h{config.hidden}"]
    for field in fields(TrainConfig):
        if field.name in ("task", "epochs", "lr", "activation", "hidden", "seed", "device",
                          "eval_every", "plot_every"):
            continue
        value = getattr(config, field.name)
        if value != getattr(defaults, field.name):
            parts.append(f"{field.name.replace('_', '-')}{value:g}" if isinstance(value, float)
                         else f"{field.name.replace('_', '-')}{value}")
    return "_".join(parts + [f"seed{config.seed}"])


def fresh_directory(path: Path) -> Path:
    """``path``, or ``path-2``, ``path-3`` … if it already holds a run (never overwrite one)."""
    candidate, n = path, 1
    while (candidate / "summary.json").exists() or (candidate / "checkpoint.pt").exists():
        n += 1
        candidate = path.with_name(f"{path.name}-{n}")
    return candidate


def main(argv=None) -> int:
    args = parse_args(argv)
    config = TrainConfig(**{f.name: getattr(args, f.name) for f in fields(TrainConfig)})
    if config.device != "cpu" and not torch.device(config.device).type == "cuda":
        print(f"train.py: error: --device must be 'cpu' or a CUDA device, got {config.device!r}",
              file=sys.stderr)
        return 2
    task = TASKS[config.task](config.dt)
    logdir = fresh_directory(args.logdir or Path("runs") / config.task / run_name(config))
    summary = fit(config, task, logdir, progress=not args.no_progress)
    state = "diverged" if summary["diverged"] else "done"
    print(f"{state}: {summary['epochs_run']} epochs in {summary['wall_time_s']:.1f} s "
          f"({1e3 * summary['seconds_per_epoch']:.2f} ms/epoch); training error "
          f"{summary['final_train_error']:.4f} (best {summary['best_train_error']:.4f}), test error "
          f"{summary['final_test_error']:.4f} (best {summary['best_test_error']:.4f})")
    print(f"results in {logdir}/ (summary.json, checkpoint.pt); curves: tensorboard --logdir {logdir.parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
