"""A population's training epoch in one compiled call (:mod:`leakyrnn.kernels.epoch_loops`).

:func:`leakyrnn.training.fit_population` trains an epoch of its K networks either by the
general path — per step a batched forward, a loss, autograd's backward and the
optimizers' stacked steps, each a run of torch ops — or, where the runs allow it, by
:class:`FusedEpoch`: every step of every network (the forward, the error (2.16), rule 1
of the divergence check, the adjoint with (4.9), ``grad_scale``, L1/L2 (3.16)/(3.18),
the update, the τ floor (3.9), dropout's frozen entries (3.8)) in one call of the
compiled loop.  In float64 both paths give the same curves, summaries and checkpoints,
bitwise.  :func:`fast_path_reason` says which path a population takes and why.

The fused path covers the MSE (2.16), gradient descent (``torch.optim.SGD`` without
momentum), :class:`~leakyrnn.optim.Momentum` and :class:`~leakyrnn.optim.DeltaBarDelta`
(with or without its error cap), the built-in activations, no or random or group dropout,
batch and per-pattern updates, float64 on the CPU.  The rest (Adam, a user's own
activation, the cross-entropy, ``clip_norm``, ``segment_length``, float32, CUDA, the
kernels switched off) keeps the general path.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch

from . import kernels
from .kernels import epoch_loops
from .kernels.elementwise import CODES
from .kernels.rnn import _BLOCK_MNK
from .kernels.switches import state as kernel_state
from .kernels.workers import run as run_loop
from .optim import DeltaBarDelta, Momentum

_RULES = {torch.optim.SGD: epoch_loops.GD, Momentum: epoch_loops.MOMENTUM, DeltaBarDelta: epoch_loops.DELTA_BAR_DELTA}
_STATE_NAMES = {epoch_loops.GD: (), epoch_loops.MOMENTUM: ("delta",), epoch_loops.DELTA_BAR_DELTA: ("lr", "bar_grad")}
_LANES = (4, 8, 2, 16, 1)  # SIMD lengths torch's sum may run with (float64: AVX2 4, AVX-512 8)
_lanes_of: dict[int, int | None] = {}
counts = {"fused": 0, "general": 0}  # epochs trained by each path in this process (tests read it)


def set_enabled(flag: bool) -> bool:
    """Let populations take the fused path (the default) or not; returns the previous setting."""
    previous = kernel_state["fused_epoch"]
    kernel_state["fused_epoch"] = bool(flag)
    return previous


@contextlib.contextmanager
def disabled():
    """``with fused_epoch.disabled(): fit(...)`` trains by the general path."""
    previous = set_enabled(False)
    try:
        yield
    finally:
        set_enabled(previous)


def torch_sum_lanes(count: int) -> int | None:
    """The lane count with which :func:`~leakyrnn.kernels.epoch_loops._torch_mean` sums ``count``
    float64 values as torch's ``mean(dim=1)`` does here (checked on random rows), or None."""
    if count not in _lanes_of:
        generator = torch.Generator().manual_seed(count)
        rows = torch.rand(16, count, generator=generator, dtype=torch.float64)
        rows *= torch.logspace(-6, 6, count, dtype=torch.float64)[torch.randperm(count, generator=generator)]
        means = rows.mean(dim=1).tolist()
        arrays = rows.numpy()
        _lanes_of[count] = next((lanes for lanes in _LANES
                                 if all(epoch_loops._torch_mean(arrays[i], lanes) == means[i] for i in range(16))),
                                None)
    return _lanes_of[count]


def _rule_of(optimizer: torch.optim.Optimizer, network) -> int | None:
    """The loop's code for ``optimizer``'s rule, or None where the loop has no copy of it."""
    rule = _RULES.get(type(optimizer))
    if rule is None or len(optimizer.param_groups) != 1:
        return None
    group = optimizer.param_groups[0]
    if len(group["params"]) != 2 or group["params"][0] is not network.W or group["params"][1] is not network.tau:
        return None
    if any(isinstance(value, torch.Tensor) for key, value in group.items() if key != "params"):
        return None
    if rule == epoch_loops.GD and (group["momentum"] or group["weight_decay"] or group["nesterov"]
                                   or group["maximize"] or group["dampening"]):
        return None
    if rule == epoch_loops.DELTA_BAR_DELTA and group.get("lr_of_rates", group["lr"]) != group["lr"]:
        return None
    return rule


def fast_path_reason(runs, task) -> str | None:
    """None where :class:`FusedEpoch` can train ``runs`` (a population's :class:`~leakyrnn.training.Run`
    list) on ``task``, else why the general path trains them."""
    if not kernel_state["fused_epoch"]:
        return "the fused epoch is switched off"
    if not (kernels.enabled() and kernels.available()):
        return "the compiled kernels are off or unavailable"
    for run in runs:
        config, network = run.config, run.network
        if config.dtype != "float64" or config.device != "cpu":
            return "only float64 on the CPU"
        if config.loss != "mse":
            return f"loss {config.loss!r}: only the MSE (2.16)"
        if config.clip_norm is not None:
            return "clip_norm"
        if (config.cost_patterns, config.cost_time) != ("mean", "dt"):
            return "a cost reading other than the mean of (2.16) (docs/figure8.md#readings)"
        if network.segment_length is not None:
            return "segment_length"
        if network.activation.name not in CODES:
            return "a user's own activation"
        if _rule_of(run.optimizer, network) is None:
            return f"optimizer {type(run.optimizer).__name__} has no compiled copy"
    batch = 1 if runs[0].config.update == "pattern" else task.train_inputs.shape[1]
    if torch_sum_lanes(batch) is None:
        return f"torch's mean over {batch} patterns is summed in an order the loop does not know"
    return None


def _settings(run, n_steps: int) -> tuple[list[float], list[int]]:
    """The loop's ``settings`` and ``switches`` rows (:data:`epoch_loops.SETTINGS`, ``SWITCHES``) of ``run``."""
    config, network = run.config, run.network
    group = run.optimizer.param_groups[0]
    rule = _rule_of(run.optimizer, network)
    momentum = group.get("momentum", 0.0) if rule == epoch_loops.MOMENTUM else 0.0
    values = {"scale": float(network.activation.scale),
              "threshold": 0.0 if network.grad_threshold is None else float(network.grad_threshold),
              "grad_scale": float(config.grad_scale), "l1": config.l1 / n_steps, "l2": config.l2 / n_steps,
              "lr": group["lr"], "momentum": momentum, "step_factor": -(1.0 - momentum) * group["lr"],
              "lam": group.get("lam", 0.0), "phi": group.get("phi", 0.0), "grad_weight": 1.0 - group.get("theta", 0.0),
              "error_cap": group.get("error_cap") or 0.0, "tau_floor": float(network.tau_min),
              "divergence_factor": float(config.divergence_factor) if config.early_stop else math.inf}
    switches = {"activation": CODES[network.activation.name], "use_threshold": network.grad_threshold is not None,
                "scales": config.grad_scale != 1, "regularises": bool(config.l1 or config.l2), "rule": rule,
                "has_cap": group.get("error_cap") is not None, "masked": run.dropout is not None}
    return ([values[name] for name in epoch_loops.SETTINGS],
            [int(switches[name]) for name in epoch_loops.SWITCHES])


class FusedEpoch:
    """The epochs of a population's ``runs`` on ``task`` (``population`` holds their stacked W and τ),
    one compiled call each (:meth:`train`).

    The optimizers' state moves into stacks of the loop's own (each optimizer's ``state`` holding
    views of its row, so ``state_dict`` and the checkpoints read it as ever): from here on the
    population's stacked steps must not run (``fit_population`` takes one path for a whole call).
    """

    def __init__(self, runs, population, task):
        self.runs = runs
        count = len(runs)
        self.weight = population.weight.data.numpy()
        self.tau = population.tau.data.numpy()
        self.input_tau = population.input_tau.contiguous().numpy()
        inputs, targets, initial = task.train_inputs, task.train_targets, task.train_initial_outputs
        self.inputs, self.targets = inputs.contiguous().numpy(), targets.contiguous().numpy()
        self.has_initial = initial is not None
        self.initial = (initial if self.has_initial else targets.new_zeros(1, 1)).contiguous().numpy()
        patterns = inputs.shape[1]
        self.batch = 1 if runs[0].config.update == "pattern" else patterns
        steps, n = inputs.shape[0], population.weight.shape[-1]
        self.chunk = max(1, min(steps, _BLOCK_MNK // (self.batch * n * n)))
        first = runs[0].network
        self.dt, self.output_start = float(first.dt), first.output_slice.start
        self.lanes = torch_sum_lanes(self.batch)
        rows = [_settings(run, steps) for run in runs]
        self.settings = np.array([row[0] for row in rows], dtype=np.float64)
        self.switches = np.array([row[1] for row in rows], dtype=np.int64)
        self.connectivity = np.ones((count, n, n), dtype=np.float64)
        self.states = [self._stack_states(population, i) for i in range(2)]  # W's, τ's: (first, second)
        self.costs = np.zeros((count, patterns // self.batch), dtype=np.float64)
        self.taken = np.zeros(count, dtype=np.int64)
        self.buffers = (np.empty((count, steps + 1, self.batch, n)), np.empty((count, steps, self.batch, n)))

    def _stack_states(self, population, i: int) -> tuple[np.ndarray, np.ndarray]:
        """The optimizers' state of parameter ``i`` (W, τ) as two (K, …) stacks; each ``state`` a view of its row."""
        like = (population.weight if i == 0 else population.tau).data
        stacks = [torch.zeros_like(like), torch.zeros_like(like)]
        for k, run in enumerate(self.runs):
            parameter = (run.network.W, run.network.tau)[i]
            state = run.optimizer.state.get(parameter)
            names = _STATE_NAMES[_rule_of(run.optimizer, run.network)]
            if names and not state:
                state = run.optimizer.state[parameter] = type(run.optimizer).initial_state(
                    parameter, run.optimizer.param_groups[0])
            for stack, name in zip(stacks, names):
                stack[k] = state[name]
                state[name] = stack[k]
        return stacks[0].numpy(), stacks[1].numpy()

    def train(self, active: list[int], connectivity_of: dict) -> dict[int, list[float]]:
        """One epoch of the runs at ``active`` (their dropout masks in ``connectivity_of``): each run's
        step costs, through the last step it took or the one rule 1 stopped it at, checked by the runs'
        own :meth:`~leakyrnn.training.Run.check_divergence` as the general path checks them."""
        flags = np.zeros(len(self.runs), dtype=np.int64)
        flags[active] = 1
        first_cost = np.array([math.nan if run.best["initial_error"] is None else run.best["initial_error"]
                               for run in self.runs], dtype=np.float64)
        for k in active:
            mask = connectivity_of[k]
            if mask is not None:
                self.connectivity[k] = mask.numpy()
        if not run_loop("_epoch_loop", self.weight, self.tau, self.input_tau, self.connectivity,
                        *self.states[0], *self.states[1], self.inputs, self.targets, self.initial,
                        self.has_initial, self.batch, self.dt, self.output_start, self.chunk, self.lanes,
                        self.switches, self.settings, flags, first_cost, self.costs, self.taken,
                        *self.buffers):
            raise RuntimeError("the compiled epoch failed to build; train with fused_epoch.disabled()")
        counts["fused"] += 1
        return {k: self.costs[k, :min(self.taken[k] + 1, self.costs.shape[1])].tolist() for k in active}
