"""The fully recurrent leaky-integrator network of the thesis, as an ``nn.Module``."""

from __future__ import annotations

import math

import torch
from torch import nn

from .activations import Activation, get_activation
from .functional import leaky_integrator
from .tau_floor import TimeConstants, project_

MAX_STEP_RATIO = 1e4  # dt / tau_min: beyond, an Euler step multiplies the leak (1 - dt/τ) by more than this


def _check_positive(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        allowed = "a finite positive number" + (" or None" if allow_none else "")
        raise ValueError(f"{name} must be {allowed}, got {value!r}")


def _check_count(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")


def effective_weight(weight: torch.Tensor, connectivity: torch.Tensor | None = None) -> torch.Tensor:
    """The (N, N) W the recursion (2.12) runs with: zero rows for the input neurons (they have no
    incoming weights), then ``weight``, the other neurons' incoming weights, times ``connectivity``
    (a dropout mask (3.8)) if given.

    ``weight`` is one network's (N - n_input, N) or K networks' (K, N - n_input, N) stacked,
    ``connectivity`` broadcasting against the (N, N) result.
    """
    n = weight.shape[-1]
    zero_rows = weight.new_zeros(*weight.shape[:-2], n - weight.shape[-2], n)
    weight = torch.cat([zero_rows, weight], dim=-2)
    return weight if connectivity is None else weight * connectivity


def effective_tau(tau: torch.Tensor, input_tau: torch.Tensor) -> torch.Tensor:
    """The (N,) τ the recursion (2.14) runs with: the input neurons' fixed ``input_tau`` (n_input,),
    then ``tau``, the trained neurons' (N - n_input,); K networks' ``tau`` (K, N - n_input) stacked
    with ``input_tau`` (n_input,) or (K, n_input) give (K, N)."""
    return torch.cat([input_tau.expand(*tau.shape[:-1], -1), tau], dim=-1)


class LeakyRNN(nn.Module):
    r"""A fully recurrent network of leaky-integrator neurons, (2.11)-(2.14).

    The N = n_input + n_hidden + n_output neurons form one vector ordered
    ``[inputs | hidden | outputs]``.  Every step of length ``dt``

    .. math::
        x(k) = W y(k), \qquad
        y(k+1) = (1 - dt/\tau)\, y(k) + (dt/\tau)\,(\sigma(x(k)) + I(k)),

    where only input neurons receive the external input I.  Input neurons have
    no incoming weights and a fixed τ, so neither is a parameter: ``W`` holds the
    incoming weights of the other neurons only and ``tau`` their time constants; the
    input neurons' τ is the buffer ``input_tau`` (docs/model.md#fixed-input-neurons).
    No optimizer, weight decay or hand update of the parameters can reach them, and
    every parameter entry has its exact gradient, from the discrete adjoint
    (:class:`leakyrnn.functional.LeakyIntegratorBPTT`).  :attr:`cell` is the same
    network as a one-step :class:`~leakyrnn.LeakyRNNCell`.

    Args:
        n_input, n_hidden, n_output: neuron counts.
        dt: the Euler step (the thesis uses 1 for the figure 8, 0.01 s for the biped).
        activation: ``"sigmoid"``, ``"scaled_sigmoid"``, ``"linear"``, ``"relu"``, an
            :class:`~leakyrnn.Activation`, or a pair ``(σ, σ')`` of callables.
        tau_init: the initial time constant of every neuron.
        tau_min: the floor τ is projected to after every optimizer step and every
            ``load_state_dict`` (3.9); τ carries it (:class:`~leakyrnn.tau_floor.TimeConstants`),
            so every copy of the network keeps it.
        grad_threshold: error-gradient normalisation (4.9) in the backward; None = off.
        segment_length: keep the trajectory only every this many steps and recompute it
            in the backward (:mod:`leakyrnn.segments`): the same gradients in memory
            O(T/S + S) instead of O(T), for one more forward pass.  None = keep every step.
        batch_first: inputs and outputs are (B, T, F) instead of (T, B, F).
        init_range: W starts uniform in ±init_range (input rows zero).
        generator: the ``torch.Generator`` that draws the initial W (reproducible runs).
        device, dtype: where the parameters live; dtype a real floating-point type.
            ``device="meta"``, then ``to_empty(device=...)`` and ``reset_parameters(generator)``
            (or ``load_state_dict``), builds the same network as an eager build.

    Attributes:
        W: the (N - n_input, N) incoming weights of the hidden and output neurons,
            ``W[i, j]`` the weight from neuron j to neuron n_input + i; the recursion runs with
            :meth:`effective_weight`, the (N, N) matrix whose input rows are zero.
        tau: the (N - n_input,) time constants of the hidden and output neurons, a
            :class:`~leakyrnn.tau_floor.TimeConstants` whose ``floor`` is ``tau_min``.
        input_tau: the (n_input,) fixed time constants of the input neurons (a buffer, tau_init).
    """

    def __init__(self, n_input: int, n_hidden: int, n_output: int, *, dt: float,
                 activation: str | Activation | tuple = "sigmoid", tau_init: float = 1.0,
                 tau_min: float = 0.05, grad_threshold: float | None = None,
                 segment_length: int | None = None, batch_first: bool = False, init_range: float = 0.1,
                 generator: torch.Generator | None = None, device=None, dtype=None):
        super().__init__()
        _check_count("n_input", n_input, 0)
        _check_count("n_hidden", n_hidden, 0)
        _check_count("n_output", n_output, 1)
        _check_positive("dt", dt)
        _check_positive("tau_min", tau_min)
        _check_positive("tau_init", tau_init)
        if grad_threshold == math.inf:
            grad_threshold = None  # "off", as in the thesis's tables
        _check_positive("grad_threshold", grad_threshold, allow_none=True)
        if segment_length is not None:
            _check_count("segment_length", segment_length, 1)
        _check_positive("init_range", init_range)
        if not dt <= MAX_STEP_RATIO * tau_min:
            raise ValueError(f"dt ({dt}) must be at most {MAX_STEP_RATIO:g} times tau_min ({tau_min}): an Euler step "
                             f"that long multiplies a neuron's leak by more than {MAX_STEP_RATIO:g}")
        if tau_init < tau_min:
            raise ValueError(f"tau_init ({tau_init}) must be >= tau_min ({tau_min})")
        if dtype is not None and not (isinstance(dtype, torch.dtype) and dtype.is_floating_point):
            raise TypeError(f"dtype must be a real floating-point torch.dtype (e.g. torch.float32, "
                            f"torch.float64), got {dtype!r}")
        self.n_input, self.n_hidden, self.n_output = n_input, n_hidden, n_output
        self.dt = float(dt)
        self.activation = get_activation(activation)
        self.tau_init = float(tau_init)
        self.grad_threshold = grad_threshold
        self.segment_length = segment_length
        self.batch_first = batch_first
        self.init_range = float(init_range)
        n = self.n_neurons
        factory = {"device": device, "dtype": dtype}
        self.W = nn.Parameter(torch.empty(n - n_input, n, **factory))
        self.tau = TimeConstants(torch.empty(n - n_input, **factory), float(tau_min))
        self.register_buffer("input_tau", torch.empty(n_input, **factory))
        self._restore_derived_state(float(tau_min))
        self.reset_parameters(generator)

    @property
    def n_neurons(self) -> int:
        return self.n_input + self.n_hidden + self.n_output

    @property
    def output_slice(self) -> slice:
        return slice(self.n_input + self.n_hidden, self.n_neurons)

    @property
    def tau_min(self) -> float:
        """The floor of τ (3.9), held by τ itself; setting it projects τ at once."""
        return self.tau.floor

    @tau_min.setter
    def tau_min(self, floor: float) -> None:
        _check_positive("tau_min", floor)
        self.tau.floor = float(floor)
        self.project_tau_()

    def _restore_derived_state(self, floor: float) -> None:
        """What the parameters imply and copies may lose: τ a :class:`TimeConstants` with ``floor``
        (``to_empty`` and ``load_state_dict(assign=True)`` put a plain ``nn.Parameter`` in its place;
        it is made one in place, so an optimizer holding it keeps projecting it)."""
        if not self.W.dtype.is_floating_point:
            raise TypeError(f"LeakyRNN needs a real floating-point dtype, but its parameters are now "
                            f"{self.W.dtype}; use e.g. torch.float32 or torch.float64")
        if type(self.tau) is not TimeConstants:
            self.tau.__class__ = TimeConstants
        self.tau.floor = floor

    def _apply(self, fn, recurse=True):
        floor = self.tau_min
        super()._apply(fn, recurse)
        self._restore_derived_state(floor)
        return self

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        floor = self.tau_min
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._restore_derived_state(floor)
        self.project_tau_()

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """W uniform in ±init_range; every τ (``input_tau`` too) = tau_init.

        W is drawn as the rows n_input.. of an (N, N) matrix (the input rows, drawn and dropped,
        keep one seed's W what it was when they were stored as zeros), on the CPU in float64,
        so one generator seed gives one W on every device
        and in every dtype (rounded to it: a float32 network starts where the float64 one
        does); on the meta device nothing is drawn.
        """
        if self.W.is_meta:
            return
        with torch.no_grad():
            n = self.n_neurons
            weights = torch.rand(n, n, generator=generator, dtype=torch.float64)[self.n_input:]
            self.W.copy_((2 * weights - 1) * self.init_range)
            self.tau.fill_(self.tau_init)
            self.input_tau.fill_(self.tau_init)

    @torch.no_grad()
    def project_tau_(self) -> None:
        """(3.9): τ ← max(τ, τ_min).  Runs by itself after every optimizer step and load; call it
        after writing into τ by hand.  A new floor (``tau_min = ...``) projects ``input_tau`` too."""
        self.tau.project_()
        project_(self.input_tau, self.tau.floor)

    def initial_state(self, batch_size: int, output: torch.Tensor | None = None) -> torch.Tensor:
        """y(0): zeros, with the output neurons at ``output`` ((B, n_output) or (n_output,)) if given.

        The biped network starts its outputs at the first target sample (docs/model.md#initial-state).
        """
        y0 = self.W.new_zeros(batch_size, self.n_neurons)
        if output is not None:
            y0[:, self.output_slice] = output
        return y0

    def effective_weight(self, connectivity: torch.Tensor | None = None) -> torch.Tensor:
        """The (N, N) W, zero input rows then ``W`` (times ``connectivity``, for dropout): :func:`effective_weight`."""
        return effective_weight(self.W, self._checked_connectivity(connectivity))

    def _checked_connectivity(self, connectivity: torch.Tensor | None) -> torch.Tensor | None:
        """A dropout mask (N, N) in W's dtype (None stays None); any other shape is refused."""
        if connectivity is None:
            return None
        if connectivity.shape != (self.n_neurons, self.n_neurons):
            raise ValueError(f"connectivity must have shape {(self.n_neurons, self.n_neurons)}, "
                             f"got {tuple(connectivity.shape)}")
        return connectivity.to(self.W.dtype)

    def effective_tau(self) -> torch.Tensor:
        """The (N,) τ of every neuron, ``input_tau`` then ``tau``: :func:`effective_tau`."""
        return effective_tau(self.tau, self.input_tau)

    def _time_major_inputs(self, inputs: torch.Tensor) -> tuple[torch.Tensor, bool]:
        if not isinstance(inputs, torch.Tensor):
            raise TypeError(f"inputs must be a torch.Tensor, got {type(inputs).__name__}")
        inputs = self._autocast(inputs)
        if inputs.dtype != self.W.dtype:
            raise TypeError(f"inputs have dtype {inputs.dtype} but the network is {self.W.dtype}; "
                            f"convert one of them (e.g. inputs.to({self.W.dtype}))")
        if inputs.device != self.W.device:
            raise ValueError(f"inputs are on {inputs.device} but the network is on {self.W.device}")
        if inputs.dim() not in (2, 3) or inputs.shape[-1] != self.n_input:
            layout = "(B, T, n_input)" if self.batch_first else "(T, B, n_input)"
            raise ValueError(f"inputs must be {layout} or unbatched (T, n_input) with "
                             f"n_input = {self.n_input}, got shape {tuple(inputs.shape)}")
        if inputs.shape[-2 if inputs.dim() == 2 else (1 if self.batch_first else 0)] == 0:
            raise ValueError("inputs must have at least one time step")
        unbatched = inputs.dim() == 2
        if unbatched:
            inputs = inputs.unsqueeze(1)
        elif self.batch_first:
            inputs = inputs.transpose(0, 1)
        return inputs.contiguous(), unbatched

    def _autocast(self, tensor: torch.Tensor) -> torch.Tensor:
        """Under ``torch.autocast`` a floating-point tensor is cast to the network's dtype: the network
        runs in its own precision, as autocast runs its float32 ops (errors would grow over T steps)."""
        if (tensor.dtype != self.W.dtype and tensor.is_floating_point()
                and torch.is_autocast_enabled(tensor.device.type)):
            return tensor.to(self.W.dtype)
        return tensor

    def _check_y0(self, y0: torch.Tensor | None, batch_size: int, unbatched: bool) -> torch.Tensor:
        if y0 is None:
            return self.initial_state(batch_size)
        if not isinstance(y0, torch.Tensor):
            raise TypeError(f"y0 must be a torch.Tensor, got {type(y0).__name__}")
        if y0.device != self.W.device:
            raise ValueError(f"y0 is on {y0.device} but the network is on {self.W.device}; "
                             f"move it there (y0.to({str(self.W.device)!r}))")
        y0 = self._autocast(y0)
        if unbatched and y0.dim() == 1:
            y0 = y0.unsqueeze(0)
        if y0.shape != (batch_size, self.n_neurons) or y0.dtype != self.W.dtype:
            raise ValueError(f"y0 must be a {self.W.dtype} tensor of shape ({batch_size}, "
                             f"{self.n_neurons}), got {y0.dtype} {tuple(y0.shape)}")
        return y0

    def _run(self, inputs, y0, connectivity, output_start):
        """y(1..T) of the neurons ``output_start:`` (time-major, (T, B, ·)), y(T), y(0), unbatched."""
        time_major, unbatched = self._time_major_inputs(inputs)
        y0 = self._check_y0(y0, time_major.shape[1], unbatched)
        after_steps, final = self._integrate(self.W, self.tau, self.input_tau, time_major, y0,
                                             self._checked_connectivity(connectivity), output_start=output_start,
                                             return_final=True)
        return after_steps, final, y0, unbatched

    def _integrate(self, weight: torch.Tensor, tau: torch.Tensor, input_tau: torch.Tensor, inputs: torch.Tensor,
                   y0: torch.Tensor, connectivity: torch.Tensor | None = None, *, output_start: int = 0,
                   return_final: bool = False):
        """(2.11)-(2.14) with this network's dt, activation, threshold (4.9) and segments, and the parameters
        ``weight``, ``tau`` and fixed ``input_tau``: its own, or those of K networks of its shape stacked
        (a population); ``inputs``, ``y0`` as :func:`~leakyrnn.functional.leaky_integrator` takes them
        (time-major, unchecked: see :meth:`forward`).

        The recursion runs with :func:`effective_weight` (``connectivity`` a dropout mask that broadcasts
        against ``weight``, in its dtype) and :func:`effective_tau`.
        """
        return leaky_integrator(effective_weight(weight, connectivity), effective_tau(tau, input_tau),
                                inputs, y0, self.dt, self.activation, self.grad_threshold, output_start=output_start,
                                return_final=return_final, segment_length=self.segment_length)

    def _caller_layout(self, time_major: torch.Tensor, unbatched: bool) -> torch.Tensor:
        if unbatched:
            return time_major.squeeze(1)
        return time_major.transpose(0, 1) if self.batch_first else time_major

    def states(self, inputs: torch.Tensor, y0: torch.Tensor | None = None, *,
               connectivity: torch.Tensor | None = None) -> torch.Tensor:
        """Every neuron's trajectory y(0..T): (T+1, B, N), or (B, T+1, N) with batch_first."""
        after_steps, _, y0, unbatched = self._run(inputs, y0, connectivity, 0)
        return self._caller_layout(torch.cat([y0.unsqueeze(0), after_steps]), unbatched)

    def forward(self, inputs: torch.Tensor, y0: torch.Tensor | None = None, *,
                connectivity: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Run the network over ``inputs``; ``inputs[k]`` is the external input during step k.

        Returns ``(outputs, final_state)``: ``outputs[k]`` is the output neurons'
        activation after step k, (T, B, n_output) (batch_first: (B, T, n_output));
        ``final_state`` is y(T) of every neuron, (B, N).
        """
        outputs, final, _, unbatched = self._run(inputs, y0, connectivity, self.output_slice.start)
        return self._caller_layout(outputs, unbatched), final.squeeze(0) if unbatched else final

    def extra_repr(self) -> str:
        text = (f"{self.n_input}, {self.n_hidden}, {self.n_output}, dt={self.dt:g}, "
                f"activation={self.activation!r}, tau_init={self.tau_init:g}, tau_min={self.tau_min:g}")
        if self.grad_threshold is not None:
            text += f", grad_threshold={self.grad_threshold:g}"
        if self.segment_length is not None:
            text += f", segment_length={self.segment_length}"
        if self.batch_first:
            text += ", batch_first=True"
        return text
