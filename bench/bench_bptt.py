"""Forward + backward time per step of the leaky-integrator network, measured side by side.

Variants (CPU, one call = forward over T steps, an MSE loss on the output neurons,
backward):

- plain autograd through a Python loop  (leakyrnn.reference.leaky_integrator_autograd), float64
- leakyrnn with the torch loops          (LeakyRNN, kernels switched off), float64
- leakyrnn with the compiled kernels     (LeakyRNN), float64 and float32 (the same weights)
- leaky_integrator() with the kernels    (the functional call, without LeakyRNN's bookkeeping), float64
                                         and float32
- the compiled loops alone               (kernels.bptt_forward + kernels.bptt_backward on prepared
                                         tensors: no autograd, no loss), float64 and float32
- the same with the kernels dispatched as the custom operators torch.ops.leakyrnn.* (what
  torch.compile, export and torch.func run; eager calls skip the dispatcher)
- torch.nn.RNN of the same size          (hidden_size = N, input_size = n_input, tanh), float32 and float64

at the figure-8 size (3 in, 30 hidden, 2 out: N = 35, B = 8, T = 640), the biped size
(2 in, 10 hidden, 4 out: N = 16, B = 8, T = 500) and the chapter-4 network (the same
sizes with rectifiers, T = 999 and the error-gradient threshold 10).  The variants take
turns within every repeat (so load from other processes hits them alike); the table shows
the median over the repeats, and every variant's time relative to the kernel.  Below each
table: float32's time over float64's, and the arithmetic limit, the 6 B N² flop of a
step's three (B, N) x (N, N) products over the peak of one core (a 512 x 512 x 512
torch.mm on one thread, the fastest of 10, in each dtype).

A batch section: K (default 24) figure-8 networks (different W and τ, the same patterns) trained
as one batch, i.e. one leaky_integrator() call with weight (K, N, N), against K sequential
calls (of leaky_integrator() and of LeakyRNN); the time per network per step.

With CUDA, a GPU section: N = 512, B = 256, T = 1000, leakyrnn (torch loops on CUDA) vs
cuDNN nn.RNN, float32, and a float64 gradcheck of leaky_integrator on CUDA.

    python bench/bench_bptt.py [--threads 1] [--quick] [--repeats R] [--keep-heap] [--no-gpu]
                               [--networks K]
"""

from __future__ import annotations

import argparse
import copy
import gc
import math
import os
import platform
import random
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from leakyrnn import LeakyRNN, kernels, leaky_integrator  # noqa: E402
from leakyrnn.engine import kernel_loops  # noqa: E402
from leakyrnn.reference import leaky_integrator_autograd  # noqa: E402

SIZES = [  # name, n_input, n_hidden, n_output, batch, steps, dt, activation, grad_threshold
    ("figure 8", 3, 30, 2, 8, 640, 1.0, "sigmoid", None),
    ("biped", 2, 10, 4, 8, 500, 0.01, "sigmoid", None),
    ("chapter 4", 2, 10, 4, 8, 999, 0.01, "relu", 10.0),
]


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _mse(outputs, targets):
    return (outputs - targets).square().mean()


def make_variants(n_input, n_hidden, n_output, batch, steps, dt, activation="sigmoid", grad_threshold=None,
                  device="cpu"):
    """name -> a callable doing one forward + backward (gradients zeroed first, untimed)."""
    generator = torch.Generator().manual_seed(0)
    n = n_input + n_hidden + n_output
    inputs = torch.randn(steps, batch, n_input, generator=generator, dtype=torch.float64)
    targets = torch.rand(steps, batch, n_output, generator=generator, dtype=torch.float64)
    net = LeakyRNN(n_input, n_hidden, n_output, dt=dt, activation=activation, tau_init=2 * dt if dt < 1 else 1.0,
                   tau_min=min(0.05, dt), grad_threshold=grad_threshold,
                   generator=torch.Generator().manual_seed(1), dtype=torch.float64, device=device)
    net32 = copy.deepcopy(net).float()
    inputs, targets = inputs.to(device), targets.to(device)
    inputs32, targets32 = inputs.float(), targets.float()
    outputs = net.output_slice

    def leakyrnn_step(net=net, inputs=inputs, targets=targets):
        net.zero_grad(set_to_none=True)
        prediction, _ = net(inputs)
        _mse(prediction, targets).backward()

    def kernel():
        with_kernels(True, leakyrnn_step)

    def kernel32():
        with_kernels(True, lambda: leakyrnn_step(net32, inputs32, targets32))

    def torch_loop():
        with_kernels(False, leakyrnn_step)

    def functional_kernel(net=net, inputs=inputs, targets=targets):
        net.zero_grad(set_to_none=True)
        y0 = net.initial_state(batch)
        prediction = leaky_integrator(net.effective_weight(), net.effective_tau(), inputs, y0, dt,
                                      net.activation, net.grad_threshold, output_start=outputs.start)
        _mse(prediction, targets).backward()

    def functional_kernel32():
        functional_kernel(net32, inputs32, targets32)

    def loops_alone(net, inputs):  # the compiled forward and backward on tensors made beforehand
        with torch.no_grad():
            weight = net.effective_weight().unsqueeze(0)
            a = (dt / net.effective_tau()).unsqueeze(0)
        inputs_k, y0 = inputs.unsqueeze(1), net.initial_state(batch).detach().unsqueeze(0)
        grad_outputs = torch.ones(steps, 1, batch, n_output, dtype=weight.dtype) / (steps * batch * n_output)

        def run():
            states, pre_activations, saved = kernels.bptt_forward(weight, a, inputs_k, y0, net.activation)
            kernels.bptt_backward(weight, a, inputs_k, states, pre_activations, saved, grad_outputs, None,
                                  outputs.start, net.activation, net.grad_threshold)
        return run

    def through_operators():  # the same call, with the compiled loops dispatched as torch.ops.leakyrnn.*
        direct, kernel_loops.direct = kernel_loops.direct, lambda *tensors: False
        try:
            functional_kernel()
        finally:
            kernel_loops.direct = direct

    def autograd():
        net.zero_grad(set_to_none=True)
        y0 = net.initial_state(batch)
        states = leaky_integrator_autograd(net.effective_weight(), net.effective_tau(), inputs,
                                           y0, dt, net.activation, net.grad_threshold)
        _mse(states[..., outputs], targets).backward()

    def rnn_variant(dtype):
        rnn = torch.nn.RNN(n_input, n, nonlinearity="tanh").to(device=device, dtype=dtype)
        x, target = inputs.to(dtype), targets.to(dtype)

        def run():
            rnn.zero_grad(set_to_none=True)
            out, _ = rnn(x)
            _mse(out[..., -n_output:], target).backward()
        return run

    return {
        "plain autograd (Python loop), f64": autograd,
        "leakyrnn, torch loop, f64": torch_loop,
        "leakyrnn, kernel, f64": kernel,
        "leakyrnn, kernel, f32": kernel32,
        "leaky_integrator(), kernel, f64": functional_kernel,
        "leaky_integrator(), kernel, f32": functional_kernel32,
        "compiled loops alone, f64": loops_alone(net, inputs),
        "compiled loops alone, f32": loops_alone(net32, inputs32),
        "  the same through torch.ops, f64": through_operators,
        "torch.nn.RNN, f32": rnn_variant(torch.float32),
        "torch.nn.RNN, f64": rnn_variant(torch.float64),
    }


def with_kernels(flag, function):
    previous = kernels.set_enabled(flag)
    try:
        function()
    finally:
        kernels.set_enabled(previous)


def measure(variants, repeats, synchronize=None, min_time=0.02):
    """Median seconds per call of every variant; the variants take turns within each repeat,
    in an order shuffled anew for every repeat.

    A fast variant runs several calls per repeat (until ``min_time``) so the timer and
    scheduler noise stay small against it, after one untimed call that warms the caches
    and the heap for it (the previous variant leaves them cold).  The cyclic garbage collector is off while
    the clock runs, as in ``timeit``: a full collection (~0.2 s with torch and numba
    loaded) would otherwise land on whichever variant happens to trigger it.
    """
    calls = {}
    for name, function in variants.items():  # warm-up (compiles the kernels), and sizing
        function()
        start = time.perf_counter()
        function()
        if synchronize:
            synchronize()
        elapsed = time.perf_counter() - start
        calls[name] = max(1, min(20, int(min_time / max(elapsed, 1e-9))))
    samples = {name: [] for name in variants}
    gc.collect()
    gc.disable()
    try:
        _take_turns(variants, calls, repeats, synchronize, samples)
    finally:
        gc.enable()
    return {name: statistics.median(values) for name, values in samples.items()}


def _take_turns(variants, calls, repeats, synchronize, samples):
    order = random.Random(0)
    for _ in range(repeats):
        # A new order every repeat: the variant after the torch loops runs ~6 % slower (its
        # warm-up call does not undo all they leave behind), and that must not always be the same one.
        for name in order.sample(list(variants), len(variants)):
            function = variants[name]
            function()  # untimed: the caches and the heap are this variant's, not the previous one's
            if synchronize:
                synchronize()
            start = time.perf_counter()
            for _ in range(calls[name]):
                function()
            if synchronize:
                synchronize()
            samples[name].append((time.perf_counter() - start) / calls[name])


def peak_flops(dtype, size=512, repeats=10):
    """Flop per second of one core: a (size x size) @ (size x size) torch.mm, the fastest of ``repeats``."""
    generator = torch.Generator().manual_seed(0)
    a = torch.rand(size, size, generator=generator, dtype=dtype)
    b = torch.rand(size, size, generator=generator, dtype=dtype)
    torch.mm(a, b)
    fastest = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        torch.mm(a, b)
        fastest = min(fastest, time.perf_counter() - start)
    return 2 * size ** 3 / fastest


KERNEL_PAIRS = {"compiled loops": ("compiled loops alone, f64", "compiled loops alone, f32"),
                "LeakyRNN": ("leakyrnn, kernel, f64", "leakyrnn, kernel, f32"),
                "leaky_integrator()": ("leaky_integrator(), kernel, f64", "leaky_integrator(), kernel, f32")}


def cpu_section(args):
    reference = "leakyrnn, kernel, f64"
    results = {}
    peaks = {dtype: peak_flops(dtype) for dtype in (torch.float64, torch.float32)}
    for size in SIZES:
        label, n_input, n_hidden, n_output, batch, steps, dt, activation, grad_threshold = size
        n = n_input + n_hidden + n_output
        variants = make_variants(n_input, n_hidden, n_output, batch, steps, dt, activation, grad_threshold)
        if not kernels.supports(torch.zeros(1, 1, dtype=torch.float64), LeakyRNN(1, 1, 1, dt=1).activation):
            for pair in KERNEL_PAIRS.values():
                for name in pair:
                    variants.pop(name)
            variants.pop("  the same through torch.ops, f64")
        start = time.perf_counter()
        times = measure(variants, args.repeats)
        elapsed = time.perf_counter() - start
        results[label] = times
        threshold = "" if grad_threshold is None else f", threshold {grad_threshold:g}"
        print(f"\n{label}: N = {n} ({n_input} in, {n_hidden} hidden, {n_output} out, {activation}{threshold}), "
              f"B = {batch}, T = {steps}, dt = {dt:g}   [{args.repeats} repeats, {elapsed:.0f} s]")
        base = times.get(reference)
        print(f"  {'variant':38s} {'µs/step':>9s} {'x kernel':>9s}")
        for name, seconds in times.items():
            per_step = seconds / steps * 1e6
            ratio = f"{seconds / base:9.1f}" if base else f"{'-':>9s}"
            print(f"  {name:38s} {per_step:9.2f} {ratio}")
        labels = {reference: "the LeakyRNN module", "leaky_integrator(), kernel, f64": "the Function alone"}
        for name, label in labels.items() if base else ():
            seconds = times[name]
            print(f"  speed-up of {label}: "
                  f"{times['plain autograd (Python loop), f64'] / seconds:.1f}x over plain autograd "
                  f"(target >= 20), {times['torch.nn.RNN, f32'] / seconds:.1f}x over nn.RNN f32 and "
                  f"{times['torch.nn.RNN, f64'] / seconds:.1f}x over nn.RNN f64 (target >= 5)")
        if base:
            ratios = ", ".join(f"{face} {times[f32] / times[f64]:.2f}" for face, (f64, f32) in KERNEL_PAIRS.items())
            print(f"  float32 / float64 time, kernels: {ratios} (target <= 0.65)")
        flop = 6 * batch * n * n
        limits = ", ".join(f"{str(dtype)[6:]} {flop / peak * 1e6:.3f} µs ({peak / 1e9:.0f} Gflop/s)"
                           for dtype, peak in peaks.items())
        print(f"  arithmetic limit, 6 B N² = {flop} flop per step at one core's peak: {limits}")
    return results


def batch_section(args):
    """K networks in one call against K sequential calls, fwd+bwd, per network per step."""
    label, n_input, n_hidden, n_output, batch, steps, dt = SIZES[0]
    count = args.networks
    n = n_input + n_hidden + n_output
    output_start = n_input + n_hidden
    generator = torch.Generator().manual_seed(0)
    inputs = torch.randn(steps, batch, n_input, generator=generator, dtype=torch.float64)
    targets = torch.rand(steps, batch, n_output, generator=generator, dtype=torch.float64)
    nets = [LeakyRNN(n_input, n_hidden, n_output, dt=dt, dtype=torch.float64,
                     generator=torch.Generator().manual_seed(1 + j)) for j in range(count)]
    weight = torch.stack([net.effective_weight().detach() for net in nets]).requires_grad_()
    tau = torch.stack([net.effective_tau().detach() for net in nets]).requires_grad_()
    inputs_k = inputs.unsqueeze(1).expand(steps, count, batch, n_input)
    targets_k = targets.unsqueeze(1).expand(steps, count, batch, n_output)
    y0_k = torch.zeros(count, batch, n, dtype=torch.float64)
    activation = nets[0].activation

    def one_call():
        weight.grad = tau.grad = None
        outputs = leaky_integrator(weight, tau, inputs_k, y0_k, dt, activation,
                                   output_start=output_start)
        _mse(outputs, targets_k).mul(count).backward()  # the sum of the K networks' losses

    def functional_calls():
        for j in range(count):
            w, t = weight[j].detach().requires_grad_(), tau[j].detach().requires_grad_()
            outputs = leaky_integrator(w, t, inputs, y0_k[j], dt, activation, output_start=output_start)
            _mse(outputs, targets).backward()

    def module_calls():
        for net in nets:
            net.zero_grad(set_to_none=True)
            prediction, _ = net(inputs)
            _mse(prediction, targets).backward()

    variants = {f"1 call, K = {count} (weight (K, N, N))": one_call,
                f"{count} x leaky_integrator()": functional_calls,
                f"{count} x LeakyRNN": module_calls}
    start = time.perf_counter()
    times = measure(variants, max(3, args.repeats // 2))
    elapsed = time.perf_counter() - start
    print(f"\n{count} {label} networks (N = {n}, B = {batch}, T = {steps}), kernel, f64, fwd+bwd  "
          f"[{elapsed:.0f} s]")
    print(f"  {'variant':38s} {'µs/net/step':>12s} {'x 1 call':>9s}")
    base = times[f"1 call, K = {count} (weight (K, N, N))"]
    for name, seconds in times.items():
        print(f"  {name:38s} {seconds / count / steps * 1e6:12.2f} {seconds / base:9.2f}")
    return times


def gpu_section(args, device=None, steps=None):
    device = torch.device("cuda") if device is None else torch.device(device)
    cuda = device.type == "cuda"
    if cuda:
        print(f"\nGPU: {torch.cuda.get_device_name(device)}, cuDNN {torch.backends.cudnn.version()}")
    n_input, n_hidden, n_output, batch = 16, 480, 16, 256
    steps = steps or (200 if args.quick else 1000)
    n = n_input + n_hidden + n_output
    generator = torch.Generator().manual_seed(0)
    inputs = torch.randn(steps, batch, n_input, generator=generator).to(device)
    targets = torch.rand(steps, batch, n_output, generator=generator).to(device)
    net = LeakyRNN(n_input, n_hidden, n_output, dt=1.0, device=device, dtype=torch.float32,
                   generator=torch.Generator().manual_seed(1))
    rnn = torch.nn.RNN(n_input, n, nonlinearity="tanh").to(device)
    assert not cuda or not kernels.supports(net.W, net.activation)

    def leaky():
        net.zero_grad(set_to_none=True)
        prediction, _ = net(inputs)
        _mse(prediction, targets).backward()

    def cudnn():
        rnn.zero_grad(set_to_none=True)
        out, _ = rnn(inputs)
        _mse(out[..., -n_output:], targets).backward()

    times = measure({"leakyrnn, torch loop on CUDA, f32": leaky, "cuDNN nn.RNN, f32": cudnn},
                    max(3, args.repeats // 4), synchronize=torch.cuda.synchronize if cuda else None,
                    min_time=0)
    print(f"  N = {n}, B = {batch}, T = {steps}, fwd+bwd")
    print(f"  {'variant':38s} {'ms/call':>9s} {'µs/step':>9s}")
    for name, seconds in times.items():
        print(f"  {name:38s} {seconds * 1e3:9.2f} {seconds / steps * 1e6:9.2f}")
    ratio = times["leakyrnn, torch loop on CUDA, f32"] / times["cuDNN nn.RNN, f32"]
    print(f"  leakyrnn / cuDNN = {ratio:.2f}")

    generator = torch.Generator().manual_seed(2)
    weight = (torch.randn(5, 5, generator=generator, dtype=torch.float64) * 0.5).to(device)
    tau = (torch.rand(5, generator=generator, dtype=torch.float64) + 0.5).to(device)
    x = torch.randn(6, 2, 2, generator=generator, dtype=torch.float64).to(device)
    y0 = torch.randn(2, 5, generator=generator, dtype=torch.float64).to(device)
    leaves = tuple(t.requires_grad_() for t in (weight, tau, x, y0))
    ok = torch.autograd.gradcheck(
        lambda w, t, i, y: leaky_integrator(w, t, i, y, 0.5, net.activation), leaves)
    print(f"  float64 gradcheck of leaky_integrator on {device.type} (N = 5, B = 2, T = 6): "
          f"{'passed' if ok else 'FAILED'}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats")
    parser.add_argument("--repeats", type=int, default=None,
                        help="repeats per variant (default 31, 5 with --quick)")
    parser.add_argument("--no-gpu", action="store_true", help="skip the CUDA section")
    parser.add_argument("--networks", type=int, default=24,
                        help="K of the batch section (default 24; 0 skips it)")
    parser.add_argument("--keep-heap", action="store_true",
                        help="glibc only: keep freed memory in the heap (mallopt M_TRIM_THRESHOLD, "
                             "M_MMAP_THRESHOLD), so fresh (T, B, N) tensors do not page-fault")
    args = parser.parse_args(argv)
    if args.keep_heap:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        ok = libc.mallopt(-1, 1 << 30) and libc.mallopt(-3, 32 << 20)  # M_TRIM_, M_MMAP_THRESHOLD
        print(f"mallopt: freed memory stays in the heap ({'ok' if ok else 'FAILED'})")
    if args.repeats is None:
        args.repeats = 5 if args.quick else 31
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    print(f"torch {torch.__version__}, {_cpu_name()}, {os.cpu_count()} CPUs, "
          f"torch threads = {torch.get_num_threads()}")
    try:
        import numba
        print(f"numba {numba.__version__} (kernels on one thread, kernels.get_num_threads() = "
              f"{kernels.get_num_threads()}; each BLAS call of theirs stays "
              f"below OpenBLAS's threading threshold)")
    except ImportError:
        print("numba not installed: no kernel rows")
    if kernels.available():  # compile (or load from cache) outside the timings
        t0 = time.perf_counter()
        warm_up = LeakyRNN(1, 1, 1, dt=1, dtype=torch.float64)
        warm_up(torch.zeros(2, 1, 1, dtype=torch.float64))[0].sum().backward()
        print(f"kernels ready in {time.perf_counter() - t0:.1f} s (compiled or loaded from cache)")
    cpu_section(args)
    if args.networks > 0 and kernels.available():
        batch_section(args)
    if torch.cuda.is_available() and not args.no_gpu:
        gpu_section(args)
    print(f"\ntotal {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
