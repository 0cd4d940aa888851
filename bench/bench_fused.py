"""The fused epoch (leakyrnn.fused_epoch) against the general path and torch.nn.RNN float32, side by side.

    python bench/bench_fused.py [--repeats 7] [--epochs 10] [--threads 2]

Every variant takes its turn within each repeat (load from other processes hits them
alike); each time is the minimum (and the median) over the repeats of an epoch's
time, averaged over ``--epochs`` epochs.  An epoch as train.py trains it: its steps,
plus one evaluation of both sets every ``eval_every`` (10) epochs, timed on its own
and added as a tenth.  torch.nn.RNN (float32, one thread, its tanh or ReLU, the same
width N, B = 8, T) takes a forward, an MSE on its last n_output units, a backward and
an SGD step.  The rows:

- the Tables 4.1-4.3 preset (24 chapter-4 configurations as one mixed population, one
  step per pattern, ``--threads`` threads) against one nn.RNN epoch: target ≥ 0.6×;
- one chapter-4 batch epoch (2-10-4 rectifiers, 5 s, threshold 10, gd): target ≥ 27×;
- a figure-8 population of 8 at dt = 0.05 (T = 1280, one thread), per network and step,
  against nn.RNN per step: target ≥ 15×;
- the general path's figure-8 epoch in float32 over float64 (the fused epoch is float64 only).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from leakyrnn import fused_epoch, kernels  # noqa: E402
from leakyrnn.population import Population  # noqa: E402
from leakyrnn.tasks import figure8_task  # noqa: E402
from leakyrnn.training import (OBJECTIVES, Run, TrainConfig, _general_epoch, pattern_steps,  # noqa: E402
                               population_scores)

TABLE_READING = {"update": "pattern", "grad_scale": 0.01, "threshold_scale": 0.01, "optimizer": "gd"}


class Trainer:
    """The epochs of a population of ``configs`` on ``task`` by one path (fused or general), from fresh runs."""

    def __init__(self, configs, task, folder: Path, fused: bool):
        self.task = task.to(dtype=getattr(torch, configs[0].dtype))
        self.runs = [Run(config, self.task, folder / str(k), False) for k, config in enumerate(configs)]
        self.population = Population([run.network for run in self.runs], [run.optimizer for run in self.runs])
        self.fused = fused_epoch.FusedEpoch(self.runs, self.population, self.task) if fused else None
        self.steps = pattern_steps(self.task, configs[0].update)
        self.active = list(range(len(configs)))
        self.epoch = 0

    def train(self) -> None:
        masks = {k: run.training_mask(self.epoch) for k, run in enumerate(self.runs)}
        if self.fused is not None:
            self.fused.train(self.active, masks)
        else:
            _general_epoch(self.runs, self.population, self.task, OBJECTIVES["mse"], self.steps, self.active,
                           masks, self.epoch)
        self.epoch += 1

    def evaluate(self) -> None:
        population_scores(self.population, self.runs, self.active, self.task)

    def close(self) -> None:
        for run in self.runs:
            run.writer.close()
            run.lock.release()


def rnn_epoch(n_input, n, n_output, batch, steps, nonlinearity):
    """One torch.nn.RNN float32 epoch: forward, MSE on the last n_output units, backward, SGD step."""
    generator = torch.Generator().manual_seed(0)
    rnn = torch.nn.RNN(n_input, n, nonlinearity=nonlinearity)
    optimizer = torch.optim.SGD(rnn.parameters(), lr=1e-3)
    inputs = torch.rand(steps, batch, n_input, generator=generator)
    targets = torch.rand(steps, batch, n_output, generator=generator)

    def run():
        optimizer.zero_grad(set_to_none=True)
        outputs, _ = rnn(inputs)
        ((outputs[..., -n_output:] - targets) ** 2).mean().backward()
        optimizer.step()
    return run


def timed(function, epochs: int) -> float:
    started = time.perf_counter()
    for _ in range(epochs):
        function()
    return (time.perf_counter() - started) / epochs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--epochs", type=int, default=10, help="epochs a repeat averages over")
    parser.add_argument("--threads", type=int, default=2, help="the Tables preset's threads")
    parser.add_argument("--no-general", action="store_true",
                        help="skip the general path's chapter-4 variants (the slow ones)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    from biped.task import biped_task

    biped = biped_task(5.0)
    figure8 = figure8_task(dt=0.05)
    base = TrainConfig.for_task("biped", epochs=10**6, plot_every=0, checkpoint_every=10**9)
    tables = [dataclasses.replace(base, activation=activation, lr=lr, grad_threshold=threshold, **TABLE_READING)
              for activation in ("scaled_sigmoid", "linear", "relu") for lr in (0.001, 0.01, 0.1, 1.0)
              for threshold in (None, 10.0)]
    eight = [TrainConfig(epochs=10**6, dt=0.05, tau_min=1.0, lr=0.1, seed=k, plot_every=0, checkpoint_every=10**9)
             for k in range(8)]
    cases = {"tables": (tables, biped, args.threads), "chapter4": ([base], biped, 1), "figure8": (eight, figure8, 1),
             "figure8_f32": ([dataclasses.replace(c, dtype="float32") for c in eight], figure8, 1)}
    scratch = Path(tempfile.mkdtemp())
    variants, trainers = {}, []
    for name, (configs, task, threads) in cases.items():
        paths = {"figure8": [True, False], "figure8_f32": [False]}.get(name, [True] + [False] * (not args.no_general))
        for fused in paths:
            trainer = Trainer(configs, task, scratch / f"{name}{fused}", fused)
            trainers.append(trainer)
            variants[f"{name}, {'fused' if fused else 'general'}"] = (trainer, threads)
    rnns = {"nn.RNN f32, chapter-4 size (N=16, B=8, T=%d)" % biped.train_inputs.shape[0]:
            rnn_epoch(2, 16, 4, 8, biped.train_inputs.shape[0], "relu"),
            "nn.RNN f32, figure-8 size (N=35, B=8, T=%d)" % figure8.train_inputs.shape[0]:
            rnn_epoch(3, 35, 2, 8, figure8.train_inputs.shape[0], "tanh")}
    for trainer, threads in variants.values():  # compile, warm up
        kernels.set_num_threads(threads)
        trainer.train()
        trainer.evaluate()
    for run in rnns.values():
        run()
    times = {name: [] for name in [*variants, *rnns]}
    evaluations = {name: [] for name in variants}
    for _ in range(args.repeats):
        for name, (trainer, threads) in variants.items():
            kernels.set_num_threads(threads)
            times[name].append(timed(trainer.train, args.epochs))
            evaluations[name].append(timed(trainer.evaluate, 1))
        for name, run in rnns.items():
            times[name].append(timed(run, args.epochs))
    kernels.set_num_threads(1)
    for trainer in trainers:
        trainer.close()

    def epoch(name, pick):
        if name in evaluations:
            return pick(times[name]) + pick(evaluations[name]) / 10
        return pick(times[name])

    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()}, "
          f"torch {torch.__version__}, {args.repeats} repeats x {args.epochs} epochs")
    print(f"{'variant':<52} {'min ms':>9} {'median ms':>10}")
    for name in times:
        print(f"{name:<52} {1e3 * epoch(name, min):9.3f} {1e3 * epoch(name, statistics.median):10.3f}")
    rnn4, rnn8 = list(rnns)
    steps8 = figure8.train_inputs.shape[0]
    print("\nratios (min / median), > 1: faster than the yardstick")
    rows = [("Tables 4.1-4.3 preset epoch, fused vs one nn.RNN f32 epoch (target >= 0.6)", rnn4, "tables, fused", 1),
            ("one chapter-4 batch epoch, fused vs nn.RNN f32 (target >= 27)", rnn4, "chapter4, fused", 1),
            ("figure 8 dt=0.05 per network and step, fused vs nn.RNN f32 (target >= 15)", rnn8, "figure8, fused",
             len(eight)),
            ("figure 8 dt=0.05 per network and step, general vs nn.RNN f32", rnn8, "figure8, general", len(eight)),
            ("general path float64 over float32 at the figure-8 size (target >= 1/0.65)", "figure8, general",
             "figure8_f32, general", 1)]
    if not args.no_general:
        rows += [("Tables preset, fused vs general (today's path)", "tables, general", "tables, fused", 1),
                 ("chapter-4 batch epoch, fused vs general", "chapter4, general", "chapter4, fused", 1)]
    for label, yardstick, variant, count in rows:
        ratios = [epoch(yardstick, pick) * count / epoch(variant, pick) for pick in (min, statistics.median)]
        print(f"{label:<84} {ratios[0]:7.2f} {ratios[1]:7.2f}")
    print(f"(figure 8: {steps8} steps; per network and step divides an epoch by 8 networks x {steps8} steps)")


if __name__ == "__main__":
    main()
