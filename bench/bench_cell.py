"""Per-step time of LeakyRNNCell against nn.RNNCell, stepped by hand in a Python loop.

A loop of T steps, each ``y = cell(input[k], y)``, timed forward alone (under no_grad) and
forward plus backward (autograd through the loop), in microseconds per step; the median of
``--repeats`` runs after a warm-up.  nn.RNNCell gets hidden size N (the cell's neuron count)
and the same input width, so both multiply an (N, N) recurrent matrix each step.

    python bench/bench_cell.py                       # N = 35 and 100, B = 8 and 64, T = 200, float32/64
    python bench/bench_cell.py --device cuda --repeats 9
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from torch import nn

from leakyrnn import LeakyRNNCell


def _loop(cell, inputs, y):
    for step_input in inputs:
        y = cell(step_input, y)
    return y


def _time(run, device: torch.device, repeats: int) -> float:
    run()  # warm-up
    times = []
    for _ in range(repeats):
        if device.type == "cuda":
            torch.cuda.synchronize()
        started = time.perf_counter()
        run()
        if device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def row(n_neurons: int, batch: int, steps: int, dtype: torch.dtype, device: torch.device, repeats: int) -> dict:
    """Microseconds per step of both cells, forward and forward+backward, at one size."""
    n_input, n_output = 3, 2
    factory = dict(dtype=dtype, device=device)
    generator = torch.Generator().manual_seed(0)
    ours = LeakyRNNCell(n_input, n_neurons - n_input - n_output, n_output, dt=0.1, generator=generator, **factory)
    theirs = nn.RNNCell(n_input, n_neurons, **factory)
    inputs = torch.rand(steps, batch, n_input, **factory)
    y0 = torch.zeros(batch, n_neurons, **factory)
    result = {}
    for name, cell in (("LeakyRNNCell", ours), ("nn.RNNCell", theirs)):
        def forward(cell=cell):
            with torch.no_grad():
                _loop(cell, inputs, y0)

        def forward_backward(cell=cell):
            cell.zero_grad(set_to_none=True)
            _loop(cell, inputs, y0).sum().backward()

        result[name] = tuple(1e6 * _time(run, device, repeats) / steps for run in (forward, forward_backward))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    print(f"µs per step, median of {args.repeats}, T = {args.steps}, {device}, {torch.get_num_threads()} thread(s)")
    print(f"{'dtype':8} {'N':>4} {'B':>4} | {'LeakyRNNCell fwd':>16} {'nn.RNNCell fwd':>14} {'ratio':>5} | "
          f"{'LeakyRNNCell f+b':>16} {'nn.RNNCell f+b':>14} {'ratio':>5}")
    for dtype in (torch.float32, torch.float64):
        for n_neurons in (35, 100):
            for batch in (8, 64):
                result = row(n_neurons, batch, args.steps, dtype, device, args.repeats)
                (ours_f, ours_fb), (theirs_f, theirs_fb) = result["LeakyRNNCell"], result["nn.RNNCell"]
                print(f"{str(dtype).removeprefix('torch.'):8} {n_neurons:4} {batch:4} | {ours_f:16.1f} "
                      f"{theirs_f:14.1f} {ours_f / theirs_f:5.2f} | {ours_fb:16.1f} {theirs_fb:14.1f} "
                      f"{ours_fb / theirs_fb:5.2f}")


if __name__ == "__main__":
    main()
