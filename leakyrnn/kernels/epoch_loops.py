"""The compiled training epoch: every step of an epoch of K networks, in one call.

Plain Python functions, compiled on first use by :mod:`leakyrnn.kernels.compiler`.  Each
network takes the steps of its epoch one after the other — the whole training set at
once, or one pattern after another (``update="pattern"``) — and each step is

1. the forward pass (2.11)-(2.14) (:func:`~.rnn_loops._forward_network`) with the
   effective weight (input rows zero, times the epoch's dropout mask (3.8));
2. the error (2.16) per pattern and its mean over the step's patterns, summed in
   torch's order (:func:`_torch_mean`);
3. rule 1 of the divergence check (:mod:`leakyrnn.training`): a cost that is not finite or
   above ``divergence_factor`` times the run's first stops the network before its step;
4. the adjoint (2.19)-(2.21) with the normalisation (4.9) (:func:`~.rnn_loops._backward_network`),
   ∂E/∂τ (2.21) and the mask's product;
5. ``grad_scale``, the penalties (3.16), (3.18), the update — gradient descent
   (2.22)-(2.23), momentum (3.11)-(3.12) or delta-bar-delta (3.4)-(3.10) with the error
   cap — the τ floor (3.9), and what the mask cuts off put back as it was.

The arithmetic is the general path's, operation by operation: every product that a
torch op rounds before it adds is rounded in a loop of its own (LLVM contracts a
multiply into an add only within one loop), and every product that torch's kernels
fuse into an add (``add_(alpha=)``, ``addcmul_``, ``lerp_``) is one expression here, which
fastmath's ``contract`` fuses the same way; so in float64 the epoch ends bitwise where
the torch ops end it (tests/test_fused_epoch.py).
"""

from __future__ import annotations

import numpy as np

from .elementwise import SIGMOID
from .rnn_loops import _backward_network, _forward_network

prange = range  # numba.prange once compiled: a plain range but where compiled parallel

# The optimizers' codes (``rules``) and the columns of ``settings`` and ``switches``.
GD, MOMENTUM, DELTA_BAR_DELTA = 0, 1, 2
SETTINGS = ("scale", "threshold", "grad_scale", "l1", "l2", "lr", "momentum", "step_factor", "lam", "phi",
            "grad_weight", "error_cap", "tau_floor", "divergence_factor")
SWITCHES = ("activation", "use_threshold", "scales", "regularises", "rule", "has_cap", "masked")


def _torch_mean(values, lanes):
    """The mean of ``values`` (a contiguous (B,) array) summed as torch sums the last dim of a
    contiguous tensor (ATen's ``vectorized_inner_sum``, ``lanes`` the SIMD vector's length),
    then divided by B: accumulators of ``lanes`` entries in four interleaved chains, the
    scalar tail first, then the lanes in order.  Exact for B < 64 · lanes, where ATen's
    cascade has no second level."""
    count = values.shape[0]
    total = values.dtype.type(0.0)
    if count < lanes:
        for b in range(count):
            total += values[b]
        return total / count
    vectors = count // lanes
    chains = np.zeros((4, lanes), dtype=values.dtype)
    for v in range(vectors // 4 * 4):
        for lane in range(lanes):
            chains[v % 4, lane] += values[v * lanes + lane]
    for v in range(vectors // 4 * 4, vectors):
        for lane in range(lanes):
            chains[0, lane] += values[v * lanes + lane]
    for chain in range(1, 4):
        for lane in range(lanes):
            chains[0, lane] += chains[chain, lane]
    for b in range(vectors * lanes, count):
        total += values[b]
    for lane in range(lanes):
        total += chains[0, lane]
    return total / count


def _update(parameter, grad, first, second, rule, lr, momentum, step_factor, increase, phi, grad_weight, scratch):
    """One optimizer's step on the flat ``parameter`` with gradient ``grad`` and its state ``first``,
    ``second`` (momentum: Δ; delta-bar-delta: the rates c and ḡ), as :mod:`leakyrnn.optim` takes it."""
    size = parameter.shape[0]
    if rule == GD:  # SGD: p.add_(g, alpha=-c), one FMA
        negative = -lr
        for m in range(size):
            parameter[m] = parameter[m] + grad[m] * negative
    elif rule == MOMENTUM:  # Δ.mul_(a) rounded, then Δ.addcmul_(g, f) one FMA, p.add_(Δ) (3.11)-(3.12)
        for m in range(size):
            first[m] = first[m] * momentum
        for m in range(size):
            first[m] = first[m] + grad[m] * step_factor
        for m in range(size):
            parameter[m] = parameter[m] + first[m]
    else:  # (3.4)-(3.9): c += K where ḡ g > 0, c -= φ c (φ c rounded) where ḡ g < 0; p -= c g (FMA)
        for m in range(size):
            scratch[m] = phi * first[m]
        for m in range(size):
            agreement = second[m] * grad[m]
            if agreement > 0:
                first[m] = first[m] + increase
            elif agreement < 0:
                first[m] = first[m] - scratch[m]
        for m in range(size):
            parameter[m] = parameter[m] - first[m] * grad[m]
        small = abs(grad_weight) < 0.5  # ḡ.lerp_(g, 1 - θ): torch's fma(coeff, g - ḡ, base)
        coefficient = grad_weight if small else grad_weight - 1.0
        for m in range(size):
            base = second[m] if small else grad[m]
            second[m] = base + coefficient * (grad[m] - second[m])


def _epoch_network(weight, tau, input_tau, connectivity, weight_first, weight_second, tau_first, tau_second,
                   inputs, targets, initial, has_initial, batch, dt, output_start, chunk, lanes, switches, settings,
                   first_cost, costs, states, trajectory):
    """One network's epoch: steps of ``batch`` patterns of ``inputs`` (T, P, n_input) against
    ``targets`` (T, P, n_output), each starting with the outputs at ``initial`` (P, n_output) if
    ``has_initial``; ``weight`` (N - n_input, N) and ``tau`` (N - n_input,) updated in place,
    with the optimizer's state (``*_first``, ``*_second``).  ``costs[s]`` gets step s's cost;
    ``first_cost[0]`` (NaN: none yet) is rule 1's yardstick.  ``states`` (T + 1, B, N) and
    ``trajectory`` (T, B, N) are the caller's buffers for y(k) and s(x(k)) or x(k) (fresh ones would
    cost a page fault a page, each epoch).  Returns the steps taken (fewer
    than the epoch's when rule 1 stopped the network).  A sigmoid's s(x(k)) is kept for the
    adjoint (as :func:`leakyrnn.kernels.rnn.keeps_sigmoid` keeps it; the adjoint computes the same
    numbers from x(k))."""
    rows, n = weight.shape
    n_input = n - rows
    steps, patterns = inputs.shape[0], inputs.shape[1]
    n_output = targets.shape[2]
    real = weight.dtype.type
    code, use_threshold, scales, regularises, rule, has_cap, masked = (
        switches[0], switches[1] != 0, switches[2] != 0, switches[3] != 0, switches[4], switches[5] != 0,
        switches[6] != 0)
    keep_sigmoid = code == SIGMOID
    (scale, threshold, grad_scale, l1, l2, lr, momentum, step_factor, lam, phi, grad_weight, error_cap,
     tau_floor, divergence_factor) = (settings[0], settings[1], settings[2], settings[3], settings[4],
                                      settings[5], settings[6], settings[7], settings[8], settings[9],
                                      settings[10], settings[11], settings[12], settings[13])
    effective = np.zeros((n, n), dtype=weight.dtype)
    effective_t = np.empty((n, n), dtype=weight.dtype)
    a = np.empty(n, dtype=weight.dtype)
    step_scratch = np.empty((1, batch, n), dtype=weight.dtype)
    grad_outputs = np.empty((steps, batch, n_output), dtype=weight.dtype)
    z = np.empty((batch, n), dtype=weight.dtype)
    grad_effective = np.empty((n, n), dtype=weight.dtype)
    grad_a = np.empty(n, dtype=weight.dtype)
    grad_inputs = np.empty((steps, batch, n_input), dtype=weight.dtype)
    errors = np.empty(batch, dtype=weight.dtype)
    grad_weight_flat = np.empty(rows * n, dtype=weight.dtype)
    grad_tau = np.empty(rows, dtype=weight.dtype)
    scratch = np.empty(rows * n, dtype=weight.dtype)
    saved_weight = np.empty((rows, n), dtype=weight.dtype)
    saved_tau = np.empty(rows, dtype=weight.dtype)
    frozen_tau = np.zeros(rows, dtype=np.bool_)  # the isolated neurons: row and column of the mask zero
    if masked:
        for r in range(rows):
            isolated = True
            for c in range(n):
                if connectivity[n_input + r, c] != 0 or connectivity[c, n_input + r] != 0:
                    isolated = False
            frozen_tau[r] = isolated
    weight_flat = weight.reshape(rows * n)
    weight_first_flat = weight_first.reshape(rows * n)
    weight_second_flat = weight_second.reshape(rows * n)
    weight_grad_rows = grad_weight_flat.reshape((rows, n))
    one_over_batch = real(1.0) / batch  # ∂(mean)/∂E_p
    for s in range(patterns // batch):
        first = s * batch
        for r in range(rows):
            for c in range(n):
                effective[n_input + r, c] = weight[r, c] * connectivity[n_input + r, c]
        for r in range(n):
            for c in range(n):
                effective_t[c, r] = effective[r, c]
        for i in range(n_input):  # a = dt / τ as torch's scalar / tensor computes it: (1 / τ) · dt
            a[i] = (real(1.0) / input_tau[i]) * dt
        for r in range(rows):
            a[n_input + r] = (real(1.0) / tau[r]) * dt
        states[0] = 0.0
        if has_initial:
            for b in range(batch):
                for i in range(n_output):
                    states[0, b, output_start + i] = initial[first + b, i]
        step_inputs = inputs[:, first:first + batch]
        pre = step_scratch if keep_sigmoid else trajectory
        _forward_network(effective_t, a, step_inputs, states, pre, not keep_sigmoid, trajectory, keep_sigmoid,
                         code, scale)
        for b in range(batch):  # (2.16), as leakyrnn.kernels.loss_loops sums it
            total = 0.0
            for k in range(steps):
                row = 0.0
                for i in range(n_output):
                    difference = states[k + 1, b, output_start + i] - targets[k, first + b, i]
                    row += difference * difference
                total += row
            errors[b] = (0.5 * dt) * total
        cost = _torch_mean(errors, lanes)
        costs[s] = cost
        if first_cost[0] != first_cost[0]:
            first_cost[0] = cost
        if not (np.isfinite(cost) and cost <= divergence_factor * first_cost[0]):
            return s
        factor = dt * one_over_batch
        for k in range(steps):
            for b in range(batch):
                for i in range(n_output):
                    grad_outputs[k, b, i] = factor * (states[k + 1, b, output_start + i] - targets[k, first + b, i])
        z[:] = 0.0
        _backward_network(effective, a, step_inputs, states, trajectory, trajectory, keep_sigmoid, grad_outputs,
                          True, output_start, code, scale, threshold, use_threshold, True, chunk, z,
                          grad_effective, grad_a, grad_inputs)
        for r in range(rows):
            for c in range(n):
                weight_grad_rows[r, c] = grad_effective[n_input + r, c] * connectivity[n_input + r, c]
            grad_tau[r] = -grad_a[n_input + r] * dt / (tau[r] * tau[r])  # (2.21)
        if scales:
            for m in range(rows * n):
                grad_weight_flat[m] = grad_weight_flat[m] * grad_scale
            for r in range(rows):
                grad_tau[r] = grad_tau[r] * grad_scale
        if regularises:  # (3.16), (3.18): g.add_(sgn w, alpha=Λ1/n), then g.add_(w, alpha=Λ2/n), FMAs
            for m in range(rows * n):
                w = weight_flat[m]
                sign = real(1.0) if w > 0 else (real(-1.0) if w < 0 else real(0.0))
                grad_weight_flat[m] = grad_weight_flat[m] + sign * l1
            for m in range(rows * n):
                grad_weight_flat[m] = grad_weight_flat[m] + weight_flat[m] * l2
        if masked:
            saved_weight[:] = weight
            saved_tau[:] = tau
        increase = lam * (cost if not has_cap or not error_cap < cost else error_cap)  # K = Λ min(E, cap) (3.10)
        _update(weight_flat, grad_weight_flat, weight_first_flat, weight_second_flat, rule, lr, momentum,
                step_factor, increase, phi, grad_weight, scratch)
        _update(tau, grad_tau, tau_first, tau_second, rule, lr, momentum, step_factor, increase, phi,
                grad_weight, scratch)
        for r in range(rows):  # (3.9)
            if tau[r] < tau_floor:
                tau[r] = tau_floor
        if masked:
            for r in range(rows):
                for c in range(n):
                    if connectivity[n_input + r, c] == 0:
                        weight[r, c] = saved_weight[r, c]
                if frozen_tau[r]:
                    tau[r] = saved_tau[r]
    return patterns // batch


def _epoch_loop(weight, tau, input_tau, connectivity, weight_first, weight_second, tau_first, tau_second,
                inputs, targets, initial, has_initial, batch, dt, output_start, chunk, lanes, switches, settings,
                active, first_cost, costs, taken, states, trajectory):
    """K networks' epochs, one after the other (each exactly as it would run alone); a network whose
    ``active`` is 0 takes no step."""
    for j in prange(weight.shape[0]):
        if active[j]:
            taken[j] = _epoch_network(weight[j], tau[j], input_tau[j], connectivity[j], weight_first[j],
                                      weight_second[j], tau_first[j], tau_second[j], inputs, targets, initial,
                                      has_initial, batch, dt, output_start, chunk, lanes, switches[j],
                                      settings[j], first_cost[j:j + 1], costs[j], states[j], trajectory[j])


# The network axis of every argument of the loop (None: shared by all networks), as in rnn_loops.
NETWORK_AXES = {"_epoch_loop": (0, 0, 0, 0, 0, 0, 0, 0, None, None, None, None, None, None, None, None, None,
                                0, 0, 0, 0, 0, 0, 0, 0)}
HELPERS = ("_torch_mean", "_update", "_epoch_network")
LOOPS = ("_epoch_loop",)
