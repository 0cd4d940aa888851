"""The GPU section of bench/bench_bptt.py runs (here on the CPU, a few steps), so it works the day a GPU is lent."""

import argparse
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_section_runs_on_the_cpu(capsys):
    spec = importlib.util.spec_from_file_location("bench_bptt", ROOT / "bench" / "bench_bptt.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.gpu_section(argparse.Namespace(quick=True, repeats=3), device="cpu", steps=2)
    printed = capsys.readouterr().out
    assert "leakyrnn / cuDNN = " in printed
    assert "gradcheck of leaky_integrator on cpu" in printed and "passed" in printed
