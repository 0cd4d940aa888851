"""Run B CPG-driven walkers for a while and record them (SPEC §4, judged as in SPEC §6).

``simulate_walkers`` starts every walker from the standing posture, integrates body and neurons
together, records hip position, θ1..θ4 and foot contact at a chosen rate, and reports per-walker
metrics. A walker whose hip drops below ``fall_height`` (0.6 m, SPEC §6) or whose state stops being
finite is frozen where it was and flagged; the rest of the batch carries on.

Two backends compute the same trajectory: "numba" (``_fast``, the default on CPU) and "torch"
(``cpg.walker_step``, the reference; used for CUDA tensors or when numba is missing).
"""
import math
from dataclasses import dataclass
from typing import Callable, Optional, Sequence, Union

import numpy as np
import torch

from . import body as bd
from . import cpg as cp
from .integrators import check_dt, check_integrator

try:
    from . import _fast
except ImportError:  # numba missing: the torch reference does the work
    _fast = None

BACKENDS = ("auto", "numba", "torch")
CHUNK_STEPS = 1000


@dataclass
class WalkResult:
    """What ``simulate_walkers`` recorded. Time-major: T recorded samples, B walkers.

    time (T,) s; hip (T, B, 2) hip point (x1, x2) m; angles (T, B, 4) θ1..θ4 = x5, x8, x11, x14 rad;
    contact (T, B, 2) bool, (right, left) = (h(Fg2), h(Fg4)). Sample k is the state at k / record_hz,
    for every such time before the end (T = ceil(seconds · record_hz)); the final state is ``final_state``.
    Per walker (B,): speed = mean hip speed over the second half (m/s), distance = hip travel (m),
    fell (bool), min_hip_height (m), max_constraint_drift = max |c(q)| over every step (m).
    A fallen walker is frozen from the step it fell, so its speed and distance stop there.
    final_state: the walkers' state at the end (float64, on the CPU for the numba backend).
    """

    u0: torch.Tensor
    time: torch.Tensor
    hip: torch.Tensor
    angles: torch.Tensor
    contact: torch.Tensor
    speed: torch.Tensor
    distance: torch.Tensor
    fell: torch.Tensor
    min_hip_height: torch.Tensor
    max_constraint_drift: torch.Tensor
    final_state: cp.WalkerState
    record_hz: float
    dt: float
    integrator: str


def _check_u0(u0) -> torch.Tensor:
    u0 = torch.as_tensor(u0, dtype=torch.float64) if not torch.is_tensor(u0) else u0
    if u0.dim() != 1 or u0.numel() == 0:
        raise ValueError(f"u0 must be a non-empty 1-D sequence (one value per walker), got shape {tuple(u0.shape)}")
    if not torch.isfinite(u0).all():
        raise ValueError(f"u0 must be finite, got {u0.tolist()}")
    return u0


def _steps(seconds: float, dt: float, record_hz: float):
    """(number of steps, steps between recorded samples), validated; seconds round to whole steps."""
    seconds, record_hz = float(seconds), float(record_hz)
    if not (seconds > 0 and math.isfinite(seconds)):
        raise ValueError(f"seconds must be positive and finite, got {seconds}")
    if not (record_hz > 0 and math.isfinite(record_hz)):
        raise ValueError(f"record_hz must be positive and finite, got {record_hz}")
    n_steps = round(seconds / dt)
    record_every = round(1.0 / (dt * record_hz))
    if record_every < 1 or abs(record_every * dt * record_hz - 1) > 1e-9:
        raise ValueError(f"record_hz = {record_hz} must divide the step rate 1/dt = {1 / dt}")
    if n_steps < 2:
        raise ValueError(f"seconds = {seconds} must cover at least two steps of dt = {dt}")
    return n_steps, record_every


def simulate_walkers(u0: Union[Sequence[float], torch.Tensor], seconds: float = 10.0, dt: float = 1e-4,
                     integrator: str = "rk4", record_hz: float = 100.0, body: bd.BodyParams = bd.BodyParams(),
                     cpg: cp.CPGParams = cp.CPGParams(), backend: str = "auto", fall_height: float = 0.6,
                     progress: Optional[Callable[[int, int], None]] = None) -> WalkResult:
    """Walk one CPG-driven biped per entry of ``u0`` for ``seconds`` from the standing start.

    ``progress(steps_done, steps_total)`` is called after every chunk of steps, e.g.
    ``bar = tqdm(total=round(seconds / dt)); progress=lambda done, total: bar.update(done - bar.n)``.
    """
    u0 = _check_u0(u0)
    dt = check_dt(dt)
    check_integrator(integrator)
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")
    n_steps, record_every = _steps(seconds, dt, record_hz)
    if backend == "auto":
        backend = "numba" if _fast is not None and u0.device.type == "cpu" else "torch"
    if backend == "numba" and (_fast is None or u0.device.type != "cpu"):
        raise ValueError("backend 'numba' needs the numba package and u0 on the CPU")
    run = _run_numba if backend == "numba" else _run_torch
    dtype = u0.dtype if u0.dtype.is_floating_point else torch.float64
    start = cp.initial_state(body, u0.numel(), dtype=dtype, device=u0.device)
    outputs = run(start, u0.to(dtype), body, cpg, dt, integrator, n_steps, record_every, fall_height, progress)
    final_state, recorded, half_x, active, min_hip, drift = outputs
    hip, angles, contact = recorded
    final_x, start_x, half_x = final_state.body.q[:, bd.HIP_X].cpu(), start.body.q[:, bd.HIP_X].cpu(), half_x.cpu()
    return WalkResult(
        u0=u0, time=torch.arange(hip.shape[0], dtype=torch.float64) * (record_every * dt),
        hip=hip, angles=angles, contact=contact,
        speed=(final_x - half_x) / ((n_steps - n_steps // 2) * dt), distance=final_x - start_x,
        fell=~active.cpu(), min_hip_height=min_hip.cpu(), max_constraint_drift=drift.cpu(),
        final_state=final_state, record_hz=float(record_hz), dt=dt, integrator=integrator)


def _run_numba(start, u0, body, cpg, dt, integrator, n_steps, record_every, fall_height, progress):
    """Drive ``_fast.run_walkers`` chunk by chunk; returns what ``_run_torch`` returns."""
    batch, n_records = u0.numel(), -(-n_steps // record_every)
    states = torch.cat([start.body.q, start.body.qd, start.u, start.v], dim=1).double().numpy().copy()
    anchors = start.body.anchors.double().numpy().copy()
    active, min_hip = np.ones(batch, dtype=np.bool_), states[:, bd.HIP_Y].copy()
    drift, half_x = np.zeros(batch), np.zeros(batch)
    hip, angles = np.zeros((n_records, batch, 2)), np.zeros((n_records, batch, 4))
    contact = np.zeros((n_records, batch, 2), dtype=np.bool_)
    params = _fast.pack(body, cpg)
    u0_array = u0.double().numpy().copy()
    for first in range(0, n_steps, CHUNK_STEPS):
        chunk = min(CHUNK_STEPS, n_steps - first)
        _fast.run_walkers(states, anchors, u0_array, params, dt, integrator == "rk4", first, chunk, record_every,
                          n_steps // 2, fall_height, active, min_hip, drift, half_x, hip, angles, contact)
        if progress is not None:
            progress(first + chunk, n_steps)
    s = torch.from_numpy(states)
    n = bd.N_COORDS
    final = cp.WalkerState(bd.BodyState(s[:, :n], s[:, n:2 * n], torch.from_numpy(anchors)),
                           s[:, 2 * n:2 * n + cp.N_NEURONS], s[:, 2 * n + cp.N_NEURONS:])
    recorded = (torch.from_numpy(hip), torch.from_numpy(angles), torch.from_numpy(contact))
    return (final, recorded, torch.from_numpy(half_x), torch.from_numpy(active), torch.from_numpy(min_hip),
            torch.from_numpy(drift))


def _run_torch(start, u0, body, cpg, dt, integrator, n_steps, record_every, fall_height, progress):
    """The reference loop over ``cpg.walker_step``, same recording and freezing rules as ``_fast.run_walkers``."""
    state = start
    q = state.body.q
    active = torch.ones(u0.numel(), dtype=torch.bool, device=q.device)
    min_hip, drift, half_x = q[:, bd.HIP_Y].clone(), torch.zeros_like(u0), torch.zeros_like(u0)
    hip, angles, contact = [], [], []
    for n in range(n_steps):
        q, qd, anchors = state.body
        if n % record_every == 0:
            hip.append(q[:, [bd.HIP_X, bd.HIP_Y]])
            angles.append(q[:, list(bd.ANGLES)])
            contact.append(bd.contact_flags(bd.ground_forces(body, q, qd, anchors)).bool())
        if n == n_steps // 2:
            half_x = q[:, bd.HIP_X].clone()
        new = cp.walker_step(body, cpg, state, u0, dt, integrator)
        flat_new = torch.cat([new.body.q, new.body.qd, new.body.anchors, new.u, new.v], dim=1)
        moving = active & torch.isfinite(flat_new).all(dim=1)
        state = _select(moving, new, state)
        new_q = state.body.q
        drift = torch.where(moving, torch.maximum(drift, bd.joint_constraints(body, new_q).abs().amax(dim=1)), drift)
        min_hip = torch.where(moving, torch.minimum(min_hip, new_q[:, bd.HIP_Y]), min_hip)
        active = moving & (new_q[:, bd.HIP_Y] >= fall_height)
        if progress is not None and ((n + 1) % CHUNK_STEPS == 0 or n + 1 == n_steps):
            progress(n + 1, n_steps)
    recorded = (torch.stack(hip).cpu(), torch.stack(angles).cpu(), torch.stack(contact).cpu())
    return state, recorded, half_x, active, min_hip, drift


def _select(mask: torch.Tensor, new: cp.WalkerState, old: cp.WalkerState) -> cp.WalkerState:
    """Per walker: ``new`` where mask is True, ``old`` elsewhere."""
    def pick(a, b):
        return torch.where(mask.unsqueeze(-1), a, b)
    return cp.WalkerState(bd.BodyState(*(pick(a, b) for a, b in zip(new.body, old.body))),
                          pick(new.u, old.u), pick(new.v, old.v))
