"""Soak: a long training run keeps memory flat; the CPG walks 60 s at all 16 u0.

    python bench/soak.py                       # 50 000 figure-8 epochs with delta-bar-delta, 60 s walks
    python bench/soak.py --epochs 5000 --walk-seconds 10   # a quicker look

Memory is the process's resident set (VmRSS), sampled every second while the run
trains; the walk reports each walker's fall flag, NaN check and constraint drift.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from biped import TEST_U0, TRAIN_U0, simulate_walkers  # noqa: E402
from leakyrnn.tasks import figure8_task  # noqa: E402
from leakyrnn.training import TrainConfig, fit  # noqa: E402


def resident_mib() -> float:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def soak_training(epochs: int) -> None:
    samples: list[tuple[float, float]] = []
    done = threading.Event()

    def sample():
        start = time.perf_counter()
        while not done.wait(1.0):
            samples.append((time.perf_counter() - start, resident_mib()))

    config = TrainConfig(epochs=epochs, optimizer="dbd", lr=0.3, dbd_lambda=0.0005, eval_every=100,
                         plot_every=max(epochs // 5, 1), checkpoint_every=max(epochs // 10, 1))
    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    with tempfile.TemporaryDirectory() as logdir:
        summary = fit(config, figure8_task(), logdir, progress=False)
    done.set()
    sampler.join()
    print(f"figure 8, delta-bar-delta, {epochs} epochs: {summary['wall_time_s']:.0f} s, "
          f"final training error {summary['final_train_error']:.4f}, diverged {summary['diverged']}")
    print(f"{'t (s)':>8} {'RSS (MiB)':>10}")
    for t, rss in samples[:: max(len(samples) // 10, 1)]:
        print(f"{t:8.0f} {rss:10.1f}")
    half = len(samples) // 2
    if half:
        growth = max(r for _, r in samples[half:]) - max(r for _, r in samples[:half])
        print(f"RSS growth from the first half's peak to the second half's: {growth:+.1f} MiB")


def soak_walk(seconds: float) -> None:
    u0 = sorted(TRAIN_U0 + TEST_U0)
    started = time.perf_counter()
    walk = simulate_walkers(u0, seconds)
    print(f"\nCPG, {len(u0)} walkers x {seconds:g} s (RK4, 10 kHz): {time.perf_counter() - started:.0f} s wall")
    print(f"{'u0':>6} {'fell':>5} {'finite':>7} {'speed':>7} {'drift (mm)':>11}")
    finite = torch.isfinite(walk.angles).all(dim=(0, 2)) & torch.isfinite(walk.hip).all(dim=(0, 2))
    for i, value in enumerate(u0):
        print(f"{value:6.2f} {str(bool(walk.fell[i])):>5} {str(bool(finite[i])):>7} "
              f"{walk.speed[i].item():7.3f} {1e3 * walk.max_constraint_drift[i].item():11.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--epochs", type=int, default=50_000)
    parser.add_argument("--walk-seconds", type=float, default=60.0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    soak_training(args.epochs)
    soak_walk(args.walk_seconds)


if __name__ == "__main__":
    main()
