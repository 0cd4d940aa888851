"""Training throughput: a grid run one after another vs trained as one population.

    python bench/bench_grid.py                  # 24 figure-8 runs (6 learning constants x 4 seeds)
    python bench/bench_grid.py --biped          # also: the chapter-4 epoch and what 10^6 epochs cost

Both ways train the same runs with the same loop (train.py's); the population
does one batched forward and backward per epoch for all of them, on one thread and
then with its kernels splitting the networks over every core
(kernels.set_num_threads).  Times are medians of --repeats; the ratios are
per-network epochs per second against one by one.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from leakyrnn import kernels  # noqa: E402
from leakyrnn.tasks import figure8_task  # noqa: E402
from leakyrnn.training import TrainConfig, fit, fit_population  # noqa: E402


def timed(function) -> float:
    with tempfile.TemporaryDirectory() as scratch:
        started = time.perf_counter()
        function(Path(scratch))
        return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--epochs", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--biped", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    task = figure8_task()
    base = TrainConfig(epochs=args.epochs, tau_min=1.0, eval_every=50, plot_every=0,
                       checkpoint_every=10**9)
    configs = [replace(base, lr=lr, seed=seed) for lr in (0.1, 0.2, 0.3, 0.5, 0.7, 1.0) for seed in range(4)]
    fit(replace(base, epochs=2), task, tempfile.mkdtemp(), progress=False)  # compile, warm up

    def one_by_one(scratch):
        for k, config in enumerate(configs):
            fit(config, task, scratch / str(k), progress=False)

    def together(scratch):
        fit_population(configs, task, [scratch / str(k) for k in range(len(configs))], progress=False)

    sequential = statistics.median(timed(one_by_one) for _ in range(args.repeats))
    batched = statistics.median(timed(together) for _ in range(args.repeats))
    cores = os.cpu_count() or 1
    kernels.set_num_threads(cores)  # the population's kernels split its networks over the cores
    threaded = statistics.median(timed(together) for _ in range(args.repeats))
    kernels.set_num_threads(1)
    network_epochs = len(configs) * args.epochs
    print(f"figure 8 grid: {len(configs)} runs x {args.epochs} epochs (N = 35, B = 8, T = 64)")
    print(f"{'mode':<34} {'wall s':>8} {'net-epochs/s':>13} {'ms/net-epoch':>13} {'x one by one':>13}")
    for name, seconds in (("one after another, 1 thread", sequential), ("one population, 1 thread", batched),
                          (f"one population, {cores} threads", threaded)):
        print(f"{name:<34} {seconds:8.2f} {network_epochs / seconds:13.0f} {1e3 * seconds / network_epochs:13.3f}"
              f" {sequential / seconds:13.1f}")

    if args.biped:
        from biped.task import biped_task

        biped = biped_task(10.0)
        config = TrainConfig(task="biped", epochs=500, dt=0.01, hidden=10, activation="relu", lr=0.01,
                             grad_threshold=10.0, eval_every=100, plot_every=0, checkpoint_every=10**9)
        seconds = statistics.median(timed(lambda s: fit(config, biped, s, progress=False))
                                    for _ in range(args.repeats))
        per_epoch = seconds / config.epochs
        print(f"\nchapter-4 network (2-10-4 rectifier, T = 999, B = 8): {1e3 * per_epoch:.2f} ms/epoch; "
              f"10^6 epochs: {per_epoch * 1e6 / 60:.0f} min on one core")


if __name__ == "__main__":
    main()
