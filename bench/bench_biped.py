"""Speed of the CPG-driven biped simulation (docs/biped.md#integrators: RK4 at dt = 1e-4 s), on one thread.

Prints, for B = 1, 16, 256 walkers and each backend, the simulated seconds per wall second of the
batch (and of all walkers together), then the wall time of 16 walkers × 10 s, the target workload
(under 60 s; "real time" is under 10 s). Medians over --repeats runs. Run: python bench/bench_biped.py
"""
import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from biped.simulate import simulate_walkers  # noqa: E402


def median_wall(u0, seconds, backend, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        simulate_walkers(u0, seconds, backend=backend)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--fast-seconds", type=float, default=1.0, help="simulated seconds per numba run")
    parser.add_argument("--torch-seconds", type=float, default=0.02, help="simulated seconds per torch run")
    args = parser.parse_args()
    torch.set_num_threads(1)
    simulate_walkers([5.0], 0.01, backend="numba")   # load or compile the numba kernels
    print(f"{'backend':8} {'B':>4} {'sim s':>6} {'wall s':>8} {'batch s/s':>10} {'walker s/s':>11}")
    for backend, seconds in (("numba", args.fast_seconds), ("torch", args.torch_seconds)):
        for batch in (1, 16, 256):
            u0 = torch.linspace(4.0, 6.45, batch, dtype=torch.float64)
            run_seconds = seconds / 4 if batch == 256 and backend == "numba" else seconds
            wall = median_wall(u0, run_seconds, backend, args.repeats)
            print(f"{backend:8} {batch:4d} {run_seconds:6.3g} {wall:8.3f} {run_seconds / wall:10.3f} "
                  f"{batch * run_seconds / wall:11.2f}")
    u0 = torch.linspace(4.0, 6.45, 16, dtype=torch.float64)
    wall = median_wall(u0, 10.0, "numba", args.repeats)
    print(f"16 walkers x 10 s (numba, RK4, 10 kHz): {wall:.2f} s wall, median of {args.repeats}")


if __name__ == "__main__":
    main()
