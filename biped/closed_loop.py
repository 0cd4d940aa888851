"""The closed loop of thesis §4.5 / docs/biped.md#closed-loop: PD controllers make the biped follow reference angles.

A reference θ_ref (T_ref, B, 4) of θ1..θ4, sampled at ``reference_hz``, is linearly interpolated to
the body's 10 kHz; θ̇_ref is the slope of that interpolation on each interval. With
PD_i = Kp (θ_ref,i − θ_i) + Kd (θ̇_ref,i − θ̇_i), Kp = 7000, Kd = 700 (thesis §4.5), the joint torques
Tr1..Tr6 (body.py's convention: thigh moment Tr_hip + Tr_knee, shank moment −Tr_knee − Tr_ankle) are:

- ``pd_law="segment"`` (the default, docs/pd_laws.md): each segment gets its own PD torque.
  Tr1 = I1 PD1, Tr2 = I1 PD2 (thigh net I1 PD1, I1 PD2); Tr3 = Tr4 = 0;
  Tr5 = −I2 PD3, Tr6 = −I2 PD4 (shank net I2 PD3, I2 PD4, applied through the ankle).
- ``pd_law="contact"``: the segment law where the actuators have something to push against. In stance
  (h(n·Fg) = 1, the foot on the ground) it is the segment law; in swing the ankle torque is zero and
  the shank's PD torque comes through the knee, Tr3 = −I2 PD3 (Tr4 = −I2 PD4), whose reaction +Tr3
  acts on the thigh (thigh net I1 PD1 − I2 PD3). docs/pd_laws.md derives it and compares the laws.
- ``pd_law="literal"``: (4.10) as printed, Tr1 = I1 PD1, Tr3 = I1 PD1 − I2 PD3, Tr5 = I2 PD3 (left leg
  alike). With these signs the shank's net torque is −Tr3 − Tr5 = −I1 PD1: no restoring torque on the
  shank at all, and the robot diverges within a second even replaying the CPG's own angles. Unstable;
  kept to show it.

The trained network (docs/biped.md#network) has no feedback from the body (its inputs (u0, 0.5) are constant), so
``network_reference`` computes its whole trajectory up front in one batched forward at its own 100 Hz
(``biped.feedback`` drives the walkers from a controller that senses the body instead).
For the network θ̇_ref needs no separate formula: an Euler step is y(k+1) = y(k) + dt (−y + σ(x) + I)/τ,
so the slope between samples k and k+1 *is* the network's own derivative (−y + σ(x) + I)/τ at sample k.

``track_reference`` drives B walkers from any reference (e.g. recorded CPG angles); ``drive_with_network``
does it for a ``LeakyRNN`` and a list of u0. Both return a :class:`ClosedLoopResult`. Backends as in
``simulate_walkers``: "numba" (``_fast.run_tracking``, default on CPU) and "torch" (``body.step`` with
the PD law as controller, the reference).
"""
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence, Union

import torch

from leakyrnn.checkpoint import CheckpointError, load_checkpoint
from leakyrnn.network import LeakyRNN

from . import body as bd
from . import simulate as sim

from .integrators import check_dt, check_integrator
from .control import KD, KP, network_inputs
from .task import biped_shape

PD_LAWS = ("segment", "contact", "literal")
SHIPPED_NETWORKS = Path(__file__).resolve().parent / "networks"  # the networks the package ships
BUNDLED_NETWORK = SHIPPED_NETWORKS / "walker.pt"  # the walker walk.py drives by default


@dataclass
class ClosedLoopResult(sim.WalkResult):
    """A :class:`~biped.simulate.WalkResult` of PD-driven walkers, plus

    reference (T, B, 4): θ_ref at the recorded times; tracking_error (B,): RMS over the recorded samples
    and the four angles of θ − θ_ref (rad); pd_law. ``final_state`` is a ``body.BodyState`` (no neurons);
    ``contact`` is foot contact h(Fg2), h(Fg4) as in WalkResult; u0 is NaN where no u0 was given.
    """

    reference: torch.Tensor
    tracking_error: torch.Tensor
    pd_law: str


def torque_matrices(pd_law: str, body: bd.BodyParams = bd.BodyParams()) -> torch.Tensor:
    """G (2, 6, 4), G[h] for a leg in swing (h = 0) or stance (h = 1): (Tr1..Tr6) = G[h] (PD1..PD4), each
    torque's row taking its own leg's contact (rows 0, 2, 4 right; 1, 3, 5 left). The segment law of
    docs/pd_laws.md and (4.10) as printed ignore contact (G[0] = G[1]); the contact law moves the shank's
    torque from the ankle (stance) to the knee (swing)."""
    if pd_law not in PD_LAWS:
        raise ValueError(f"unknown pd_law {pd_law!r}; choose one of {PD_LAWS}")
    I1, I2 = body.I1, body.I2
    G = torch.zeros(2, 6, 4, dtype=torch.float64)
    G[:, 0, 0] = G[:, 1, 1] = I1               # Tr1 = I1 PD1, Tr2 = I1 PD2 (every law)
    if pd_law == "segment":
        G[:, 4, 2] = G[:, 5, 3] = -I2          # Tr5 = -I2 PD3, Tr6 = -I2 PD4; Tr3 = Tr4 = 0
    elif pd_law == "contact":
        G[1, 4, 2] = G[1, 5, 3] = -I2          # stance: Tr5 = -I2 PD3, Tr6 = -I2 PD4, as the segment law
        G[0, 2, 2] = G[0, 3, 3] = -I2          # swing: Tr3 = -I2 PD3, Tr4 = -I2 PD4, ankles 0
    else:
        G[:, 2, 0], G[:, 2, 2] = I1, -I2       # Tr3 = I1 PD1 - I2 PD3
        G[:, 3, 1], G[:, 3, 3] = I1, -I2       # Tr4 = I1 PD2 - I2 PD4
        G[:, 4, 2] = G[:, 5, 3] = I2           # Tr5 = I2 PD3, Tr6 = I2 PD4
    return G


def interpolate_reference(reference: torch.Tensor, steps_per_sample: int, dt: float, half_steps: int):
    """(θ_ref, θ̇_ref) (B, 4) at time half_steps · dt/2 from samples (T_ref, B, 4) taken every
    ``steps_per_sample`` body steps: linear interpolation and its slope (right-continuous at a sample,
    clamped to the last interval at the end). Integer index arithmetic, as ``_fast._tracking_derivative``."""
    per_sample = 2 * steps_per_sample
    k = min(half_steps // per_sample, reference.shape[0] - 2)
    w = (half_steps - k * per_sample) / per_sample
    difference = reference[k + 1] - reference[k]
    return reference[k] + w * difference, difference / (steps_per_sample * dt)


def pd_torques(q: torch.Tensor, qd: torch.Tensor, theta_ref: torch.Tensor, theta_rate_ref: torch.Tensor,
               G: torch.Tensor, contact: torch.Tensor, kp: float = KP, kd: float = KD) -> torch.Tensor:
    """Tr1..Tr6 (B, 6) = G[h] PD with PD_i = Kp (θ_ref,i − θ_i) + Kd (θ̇_ref,i − θ̇_i), (4.10) / docs/pd_laws.md;
    G (2, 6, 4) from ``torque_matrices``, h of each torque's leg from ``contact`` (B, 2) = (hR, hL)."""
    angles = list(bd.ANGLES)
    pd = kp * (theta_ref - q[:, angles]) + kd * (theta_rate_ref - qd[:, angles])
    G = G.to(pd)
    swing, stance = pd @ G[0].T, pd @ G[1].T
    return torch.where(contact[:, [0, 1, 0, 1, 0, 1]] > 0, stance, swing)


def load_network(path) -> LeakyRNN:
    """The 2-input, 4-output walking network of a biped training checkpoint (docs/biped.md#network), with the
    weights of its best training error (``best_model``; ``model``, the last weights, if absent).
    Raises ``CheckpointError`` for a missing, corrupt or non-biped checkpoint; a shipped network (one of
    :data:`SHIPPED_NETWORKS`) must carry the digest it was saved with."""
    shipped, shape = Path(path).resolve().parent == SHIPPED_NETWORKS, biped_shape()
    payload = load_checkpoint(path, kind="biped", require_digest=shipped, n_input=shape.n_input)
    config, weights = payload["config"], payload.get("best_model", payload["model"])
    hidden = config.get("hidden")
    try:
        if not isinstance(hidden, int) or weights["W"].shape[-1] != shape.neurons(hidden):  # W: trained rows × N
            raise ValueError("its W does not fit its config's hidden size")
        if config.get("dtype", "float64") not in ("float64", "float32"):
            raise ValueError(f"dtype {config.get('dtype')!r}")
        network = LeakyRNN(shape.n_input, hidden, shape.n_output, dt=config["dt"], activation=config["activation"],
                           tau_min=config.get("tau_min", 0.05), dtype=getattr(torch, config.get("dtype", "float64")))
        network.load_state_dict(weights)
        if not all(torch.isfinite(value).all() for value in network.state_dict().values()):
            raise ValueError("its W or tau holds NaN or infinite numbers")
    except (RuntimeError, ValueError, TypeError, AttributeError, KeyError) as error:
        detail = (str(error).strip().splitlines() or [""])[0][:160]
        raise CheckpointError(f"checkpoint {path} does not hold a {shape.n_input}-{hidden}-{shape.n_output} walking network "
                              f"({type(error).__name__}: {detail})") from None
    return network


def network_reference(network, u0: Union[Sequence[float], torch.Tensor], seconds: float) -> torch.Tensor:
    """The network's θ1..θ4 (T, B, 4), float64, at its own rate 1/network.dt, covering ``seconds``.

    One batched forward over constant inputs (u0, 0.5) (4.3), the output neurons starting at the
    standing posture's angles (docs/biped.md#training-data); T = ceil(seconds / dt) + 1 samples, sample k at k·dt.
    """
    u0 = sim.check_u0(u0)
    if not (float(seconds) > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds must be positive and finite, got {seconds}")
    steps = math.ceil(float(seconds) / network.dt - 1e-9)
    start = bd.initial_state(bd.BodyParams(), u0.numel()).q[:, list(bd.ANGLES)]
    dtype, device = network.W.dtype, network.W.device
    inputs = network_inputs(u0, steps).to(dtype=dtype, device=device)
    with torch.no_grad():
        trajectory = network.states(inputs, network.initial_state(u0.numel(), start.to(dtype=dtype, device=device)))
    return trajectory[..., network.output_slice].to(torch.float64).cpu()


def track_reference(reference: torch.Tensor, reference_hz: float, seconds: float, *,
                    u0: Optional[Union[Sequence[float], torch.Tensor]] = None, pd_law: str = "segment",
                    kp: float = KP, kd: float = KD, dt: float = 1e-4, integrator: str = "rk4",
                    record_hz: float = 100.0, body: bd.BodyParams = bd.BodyParams(), backend: str = "auto",
                    fall_height: float = sim.FALL_HEIGHT, pushes: Sequence = (),
                    progress: Optional[Callable[[int, int], None]] = None,
                    observe: Optional[Callable[[int, bd.BodyState], None]] = None) -> ClosedLoopResult:
    """Walk B bipeds from the standing start for ``seconds``, each following its column of
    ``reference`` (T_ref, B, 4), sample k at k / reference_hz, through the PD law ``pd_law``.

    reference_hz must divide the body's step rate 1/dt and the reference must reach ``seconds``.
    ``u0`` only labels the walkers. Fallen walkers (hip below ``fall_height``, or a non-finite state)
    are frozen and flagged as in ``simulate_walkers``; ``pushes`` and ``progress(done, total)`` as there.

    ``observe(n, state)``, if given, sees the walkers' ``body.BodyState`` at every sample's step
    n = k · 1/(dt · reference_hz) < n_steps, before that step (and its push); it may write the samples
    from k + 2 on into ``reference`` (float64, its (B, T_ref, 4) transpose contiguous, on the CPU for
    the numba backend: the walk reads these very samples). The walk between samples k and k + 1
    reads samples k and k + 1, and its last RK4 stage the slope towards k + 2 (biped.feedback).
    """
    dt = check_dt(dt)
    check_integrator(integrator)
    G = torque_matrices(pd_law, body)
    for name, gain in (("kp", kp), ("kd", kd)):
        if not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {gain}")
    if not torch.is_tensor(reference) or reference.dim() != 3 or reference.shape[2] != 4 or reference.shape[0] < 2:
        shape = tuple(reference.shape) if torch.is_tensor(reference) else type(reference).__name__
        raise ValueError(f"reference must be a (T_ref >= 2, B, 4) tensor of θ1..θ4, got {shape}")
    if not torch.isfinite(reference).all():
        raise ValueError("reference must be finite")
    n_steps, record_every = sim.count_steps(seconds, dt, record_hz)
    pushes = sim.check_pushes(pushes, seconds, dt)
    _, steps_per_sample = sim.count_steps(seconds, dt, reference_hz)  # reference_hz must divide 1/dt
    if (reference.shape[0] - 1) * steps_per_sample < n_steps:
        raise ValueError(f"the reference covers {(reference.shape[0] - 1) / reference_hz:g} s, "
                         f"shorter than seconds = {seconds:g}")
    batch = reference.shape[1]
    u0 = torch.full((batch,), math.nan, dtype=torch.float64) if u0 is None else sim.check_u0(u0)
    if u0.numel() != batch:
        raise ValueError(f"u0 has {u0.numel()} values for {batch} walkers")
    backend = sim.resolve_backend(backend, reference.device)
    reference = reference.to(torch.float64)
    start = bd.initial_state(body, batch, device=reference.device)
    if backend == "numba":
        from . import _fast  # only reached when resolve_backend found numba
        constants, inverse_mass = _fast.pack_body(body)
        controller_args = (reference.permute(1, 0, 2).contiguous().numpy(), steps_per_sample,
                           (float(kp), float(kd)), G.numpy().copy(), constants, inverse_mass)
        outputs = sim.run_numba(_fast.run_tracking, start, controller_args, dt, integrator, n_steps, record_every,
                                fall_height, pushes, progress, _at_samples(observe, steps_per_sample, n_steps),
                                steps_per_sample)
    else:
        G = G.to(reference.device)

        def advance(n, state):
            def controller(t, q, qd):  # the anchors are frozen over the step (body.step)
                theta_ref, theta_rate_ref = interpolate_reference(reference, steps_per_sample, dt, round(2 * t / dt))
                contact = bd.contact_flags(body, bd.ground_forces(body, q, qd, state.anchors))
                return pd_torques(q, qd, theta_ref, theta_rate_ref, G, contact, kp, kd)
            return bd.step(body, state, controller, dt, n * dt, integrator)

        outputs = sim.run_torch(start, advance, body, n_steps, record_every, fall_height, progress, pushes,
                                _at_samples(observe, 1, n_steps, steps_per_sample))
    angles = outputs[1][1]
    recorded_reference = torch.stack([interpolate_reference(reference, steps_per_sample, dt,
                                                            2 * row * record_every)[0].cpu()
                                      for row in range(angles.shape[0])])
    tracking_error = (angles - recorded_reference).pow(2).mean(dim=(0, 2)).sqrt()
    return sim.walk_result(ClosedLoopResult, u0, start, outputs, n_steps, record_every, dt, record_hz, integrator,
                           reference=recorded_reference, tracking_error=tracking_error, pd_law=pd_law)


def _at_samples(observe, steps_per_call: int, n_steps: int, steps_per_sample: int = 1):
    """``observe(n, body_state)`` as a ``run_numba`` / ``run_torch`` observer, which sees the state before
    the first step and after every ``steps_per_call`` steps: called at the steps n < n_steps that are
    multiples of ``steps_per_sample`` (None stays None)."""
    if observe is None:
        return None
    calls = itertools.count()

    def observer(state):
        n = next(calls) * steps_per_call
        if n < n_steps and n % steps_per_sample == 0:
            observe(n, sim.body_of(state))
    return observer


def drive_with_network(network, u0: Union[Sequence[float], torch.Tensor], seconds: float = 10.0,
                       **options) -> ClosedLoopResult:
    """Walk one biped per u0 driven by a trained ``LeakyRNN`` (docs/biped.md#closed-loop); ``options`` go to
    ``track_reference`` (pd_law, kp, kd, dt, integrator, record_hz, body, backend, fall_height, pushes,
    progress)."""
    u0 = sim.check_u0(u0)
    reference = network_reference(network, u0, seconds)
    bad = ~torch.isfinite(reference).all(dim=2)  # (T, B)
    if bad.any():
        step, walker = (int(index) for index in bad.nonzero()[0])
        raise ValueError(f"the network's angles at u0 = {u0[walker].item():g} are not finite from t = "
                         f"{step * network.dt:g} s: its weights are too large to drive a walker")
    return track_reference(reference, 1.0 / network.dt, seconds, u0=u0, **options)
