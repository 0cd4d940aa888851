"""The closed loop with feedback: a controller that senses the body at every network step (100 Hz).

``closed_loop.drive_with_network`` computes the trained network's whole trajectory before the walk,
which its constant inputs (u0, 0.5) allow. A controller that reacts to the body cannot be run that
way: ``drive_with_controller`` calls it once per reference sample with what it senses,
:class:`Senses` (joint angles θ1..θ4, their rates, foot contact, its own previous output), and the
PD law (docs/pd_laws.md) tracks the samples it returns, as ``track_reference`` tracks a fixed one.

Timing. The walk between samples k and k+1 tracks the line from sample k to k+1, and RK4's last
stage of that interval's last body step already reads the slope towards sample k+2. So sample j is
computed from the body sensed at sample j−2's time (j ≥ 2; samples 1 and 2 both from the start): a
sensor delay of one network step (10 ms). With that delay a controller that ignores its senses
gives the open-loop walk (``drive_with_network``), to round-off.

:class:`NetworkController` steps a ``LeakyRNN`` by its :class:`~leakyrnn.LeakyRNNCell`, one Euler step
(2.14) per sample, with inputs that are any function of the senses (by default the constant (4.3)).
"""
import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import torch

from leakyrnn.cell import LeakyRNNCell

from . import body as bd
from . import simulate as sim
from .closed_loop import ClosedLoopResult, track_reference
from .control import network_inputs


@dataclass
class Senses:
    """What a controller sees at one network step, for B walkers (float64, (B, ·)).

    time: the time sensed at (s); angles, rates: θ1..θ4 and θ̇1..θ̇4 (rad, rad/s); contact: the feet's
    contact h(Fg2), h(Fg4) (1 on the ground, 0 in the air); output: the controller's previous output
    (the last reference sample; at the start the standing posture's angles).
    """

    time: float
    angles: torch.Tensor
    rates: torch.Tensor
    contact: torch.Tensor
    output: torch.Tensor


Controller = Callable[[Senses], torch.Tensor]


class NetworkController:
    """A ``LeakyRNN`` as a controller: each call is one step of its cell, y(k+1) = cell(I(k), y(k)), and
    returns the output neurons of y(k+1) as the next reference sample (B, 4).

    ``inputs(senses)`` gives I(k) (B, n_input); None: the constant (u0, 0.5) of (4.3), the network's
    training inputs, with which the loop walks as ``drive_with_network``. y(0) has the output neurons at
    the first ``senses.output`` (the standing posture), the rest zero, as ``network_reference``.
    """

    def __init__(self, network, u0: Union[Sequence[float], torch.Tensor],
                 inputs: Optional[Callable[[Senses], torch.Tensor]] = None):
        self.network, self.cell = network, LeakyRNNCell.from_network(network)
        self.u0 = sim.check_u0(u0)
        self.inputs = inputs
        self.state = None

    def __call__(self, senses: Senses) -> torch.Tensor:
        network = self.network
        dtype, device = network.W.dtype, network.W.device
        if self.state is None:
            self.state = network.initial_state(self.u0.numel(), senses.output.to(dtype=dtype, device=device))
        external = network_inputs(self.u0, 1)[0] if self.inputs is None else self.inputs(senses)
        with torch.no_grad():
            self.state = self.cell(external.to(dtype=dtype, device=device), self.state)
        return self.state[:, network.output_slice].to(torch.float64).cpu()


def drive_with_controller(controller: Controller, u0: Union[Sequence[float], torch.Tensor], seconds: float = 10.0,
                          *, reference_hz: float = 100.0, dt: float = 1e-4, body: bd.BodyParams = bd.BodyParams(),
                          **options) -> ClosedLoopResult:
    """Walk one biped per u0 (which labels the walkers) for ``seconds``, following the samples that
    ``controller(senses)`` returns (B, 4) at ``reference_hz``, each computed one sample ahead (module
    docstring). ``options`` go to ``track_reference`` (pd_law, kp, kd, integrator, record_hz, backend,
    fall_height, pushes, progress)."""
    u0 = sim.check_u0(u0)
    if not (float(seconds) > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds must be positive and finite, got {seconds}")
    batch, n_samples = u0.numel(), math.ceil(float(seconds) * reference_hz - 1e-9) + 1
    steps_per_sample = round(1.0 / (dt * reference_hz))
    samples = torch.zeros(batch, n_samples, 4, dtype=torch.float64)  # (B, T_ref, 4): the loop reads these
    reference = samples.transpose(0, 1)
    reference[0] = bd.initial_state(body, batch).q[:, list(bd.ANGLES)]

    def sample(j: int, q, qd, contact, time) -> None:
        if j < n_samples:
            senses = Senses(time, q[:, list(bd.ANGLES)].cpu(), qd[:, list(bd.ANGLES)].cpu(), contact.cpu(),
                            reference[j - 1].clone())
            output = controller(senses)
            if not (torch.is_tensor(output) and output.shape == (batch, 4)):
                shape = tuple(output.shape) if torch.is_tensor(output) else type(output).__name__
                raise ValueError(f"the controller must return a ({batch}, 4) tensor of θ1..θ4, got {shape}")
            reference[j] = output

    def observe(n: int, state: bd.BodyState) -> None:
        q, qd, anchors = state
        contact = bd.contact_flags(body, bd.ground_forces(body, q, qd, anchors)).to(torch.float64)
        k = n // steps_per_sample
        for j in ((1, 2) if k == 0 else (k + 2,)):
            sample(j, q, qd, contact, n * dt)

    return track_reference(reference, reference_hz, seconds, u0=u0, dt=dt, body=body, observe=observe, **options)
