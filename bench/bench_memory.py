"""Peak memory of one fwd+bwd over long sequences, storing every step or segments.

Each configuration runs in a fresh subprocess, which reports the growth of its
peak resident set (VmHWM) over the fwd+bwd and its time, next to what the stored
trajectory alone needs (states and pre-activations: 2 (T+1) B N numbers).  The
segmented runs keep y only every S steps (LeakyRNN(segment_length=S),
leakyrnn.segments) and recompute each segment in the backward.

    python bench/bench_memory.py            # T = 10 000, S = 100
    python bench/bench_memory.py --steps 100000 --segment 300
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = r"""
import json, sys, time, torch
sys.path.insert(0, {root!r})
from leakyrnn import LeakyRNN

def peak_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])

torch.set_num_threads(1)
n_in, n_hidden, n_out, batch, steps, segment = {sizes}
net = LeakyRNN(n_in, n_hidden, n_out, dt=0.1, dtype=torch.float64, segment_length=segment)
inputs = torch.rand(steps, batch, n_in, dtype=torch.float64)
net(inputs[:2 * (segment or 5)])[0].sum().backward()  # warm up (kernel compile, allocator)
before = peak_kib()
started = time.perf_counter()
outputs, _ = net(inputs)
outputs.sum().backward()
seconds = time.perf_counter() - started
print(json.dumps({{"peak_growth_mib": (peak_kib() - before) / 1024, "seconds": seconds}}))
"""


def measure(root: str, sizes: tuple) -> dict:
    result = subprocess.run([sys.executable, "-c", CHILD.format(root=root, sizes=sizes)],
                            capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--segment", type=int, default=100, help="S of the segmented runs")
    args = parser.parse_args()
    root = str(__import__("pathlib").Path(__file__).resolve().parents[1])
    print(f"T = {args.steps}; peak growth of the resident set over one fwd+bwd, and its time")
    print(f"{'size':<22} {'stored MiB':>11} {'every step MiB':>15} {'S=' + str(args.segment) + ' MiB':>11} "
          f"{'memory /':>9} {'time x':>7}")
    for name, sizes in (("figure-8 N=35, B=8", (3, 30, 2, 8)), ("biped N=16, B=8", (2, 10, 4, 8)),
                        ("wide N=256, B=64", (2, 250, 4, 64))):
        n = sizes[0] + sizes[1] + sizes[2]
        stored = 2 * (args.steps + 1) * sizes[3] * n * 8 / 2**20
        whole = measure(root, (*sizes, args.steps, None))
        segmented = measure(root, (*sizes, args.steps, args.segment))
        print(f"{name:<22} {stored:>11.1f} {whole['peak_growth_mib']:>15.1f} "
              f"{segmented['peak_growth_mib']:>11.1f} "
              f"{whole['peak_growth_mib'] / max(segmented['peak_growth_mib'], 0.1):>9.1f} "
              f"{segmented['seconds'] / whole['seconds']:>7.2f}")


if __name__ == "__main__":
    main()
