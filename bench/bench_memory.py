"""Peak memory of one fwd+bwd over long sequences (issue: long sequences).

Each configuration runs in a fresh subprocess, which reports the growth of its
peak resident set (VmHWM) over the fwd+bwd, next to what the stored trajectory
alone needs (states and pre-activations: 2 (T+1) B N numbers).

    python bench/bench_memory.py            # T = 10 000 at the thesis's two sizes
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = r"""
import json, sys, torch
sys.path.insert(0, {root!r})
from leakyrnn import LeakyRNN

def peak_kib():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            return int(line.split()[1])

torch.set_num_threads(1)
n_in, n_hidden, n_out, batch, steps = {sizes}
net = LeakyRNN(n_in, n_hidden, n_out, dt=0.1, dtype=torch.float64)
inputs = torch.rand(steps, batch, n_in, dtype=torch.float64)
net(inputs[:10])[0].sum().backward()  # warm up (kernel compile, allocator)
before = peak_kib()
outputs, _ = net(inputs)
outputs.sum().backward()
print(json.dumps({{"peak_growth_mib": (peak_kib() - before) / 1024}}))
"""


def measure(root: str, sizes: tuple[int, ...]) -> float:
    result = subprocess.run([sys.executable, "-c", CHILD.format(root=root, sizes=sizes)],
                            capture_output=True, text=True, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])["peak_growth_mib"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=10_000)
    args = parser.parse_args()
    root = str(__import__("pathlib").Path(__file__).resolve().parents[1])
    print(f"{'size':<22} {'T':>7} {'stored MiB':>11} {'peak growth MiB':>16}")
    for name, sizes in (("figure-8 N=35, B=8", (3, 30, 2, 8)), ("biped N=16, B=8", (2, 10, 4, 8)),
                        ("wide N=256, B=64", (2, 250, 4, 64))):
        n = sizes[0] + sizes[1] + sizes[2]
        stored = 2 * (args.steps + 1) * sizes[3] * n * 8 / 2**20
        peak = measure(root, (*sizes, args.steps))
        print(f"{name:<22} {args.steps:>7} {stored:>11.1f} {peak:>16.1f}")


if __name__ == "__main__":
    main()
