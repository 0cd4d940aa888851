"""Run B CPG-driven walkers for a while and record them (docs/rhythm_generator.md, judged as in docs/biped.md#walking-metrics).

``simulate_walkers`` starts every walker from the standing posture, integrates body and neurons
together, records hip position, θ1..θ4 and foot contact at a chosen rate, and reports per-walker
metrics. A walker whose hip drops below ``fall_height`` (0.6 m, docs/biped.md#walking-metrics) or whose state stops being
finite is frozen where it was and flagged; the rest of the batch carries on.

Two backends compute the same trajectory: "numba" (``_fast``, the default on CPU) and "torch"
(``cpg.walker_step``, the reference; used for CUDA tensors or when numba is missing).
The loop pieces (``run_torch``, ``run_numba``, ``walk_result``) serve any controller; ``closed_loop``
drives PD-controlled walkers through them.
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


DRIFT_LIMIT = 0.01  # m of constraint drift: 10x docs/biped.md's 1 mm requirement
SPEED_LIMIT = 20.0  # m/s: beyond a sprinter's, for a 70 kg body walking from standing
FALL_HEIGHT = 0.6  # m: a walker whose hip drops below this above the ground has fallen


def out_of_bounds(result, fall_height: float = FALL_HEIGHT) -> list:
    """Per walker, why its simulation left physical bounds (non-finite distance or speed, a step whose
    state was not finite, constraint drift above DRIFT_LIMIT, speed above SPEED_LIMIT), or None: such a
    walk is a failed simulation, not a distance walked.  A walker is frozen where it falls (its hip below
    ``fall_height``) or where a step leaves the finite numbers: one frozen with its hip never that low
    met the latter."""
    reasons = []
    for distance, speed, drift, fell, lowest in zip(result.distance.tolist(), result.speed.tolist(),
                                                    result.max_constraint_drift.tolist(), result.fell.tolist(),
                                                    result.min_hip_height.tolist()):
        if not (math.isfinite(distance) and math.isfinite(speed) and math.isfinite(drift)):
            reasons.append("its state is not finite")
        elif drift > DRIFT_LIMIT:
            reasons.append(f"constraint drift {drift:.3g} m, over {DRIFT_LIMIT:g} m")
        elif abs(speed) > SPEED_LIMIT:
            reasons.append(f"speed {speed:.3g} m/s, over {SPEED_LIMIT:g} m/s")
        elif fell and lowest >= fall_height:
            reasons.append("a step's state was not finite")
        else:
            reasons.append(None)
    return reasons


@dataclass
class WalkResult:
    """What ``simulate_walkers`` recorded. Time-major: T recorded samples, B walkers.

    time (T,) s; hip (T, B, 2) hip point (x1, x2) m; angles (T, B, 4) θ1..θ4 = x5, x8, x11, x14 rad;
    contact (T, B, 2) bool, (right, left) = (h(Fg2), h(Fg4)). Sample k is the state at k / record_hz,
    for every such time before the end (T = ceil(seconds · record_hz)); the final state is ``final_state``.
    Per walker (B,): speed = mean hip speed over the second half (m/s), distance = hip travel (m),
    fell (bool), min_hip_height = lowest hip height above the ground under it (m),
    max_constraint_drift = max |c(q)| over every step (m).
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


def check_u0(u0) -> torch.Tensor:
    """``u0`` as a non-empty 1-D tensor of finite values (one per walker), else ValueError."""
    u0 = torch.as_tensor(u0, dtype=torch.float64) if not torch.is_tensor(u0) else u0
    if u0.dim() != 1 or u0.numel() == 0:
        raise ValueError(f"u0 must be a non-empty 1-D sequence (one value per walker), got shape {tuple(u0.shape)}")
    if not torch.isfinite(u0).all():
        raise ValueError(f"u0 must be finite, got {u0.tolist()}")
    return u0


def resolve_backend(backend: str, device: torch.device) -> str:
    """"numba" or "torch" for a requested backend; "auto" is numba on the CPU when numba is installed."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; choose one of {BACKENDS}")
    if backend == "auto":
        return "numba" if _fast is not None and device.type == "cpu" else "torch"
    if backend == "numba" and (_fast is None or device.type != "cpu"):
        raise ValueError("backend 'numba' needs the numba package and the walkers on the CPU")
    return backend


def count_steps(seconds: float, dt: float, record_hz: float):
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


def check_pushes(pushes, seconds: float, dt: float) -> list:
    """[(step, dv)] for pushes [(time s, dv m/s)]: each time within the walk, 0 <= T < seconds, each
    dv finite; the push acts just before the step starting at round(T / dt) (``body.push``)."""
    checked = []
    for time, dv in pushes:
        time, dv = float(time), float(dv)
        if not (0 <= time < seconds):
            raise ValueError(f"push time {time:g} s lies outside the walk; it must satisfy 0 <= T < {seconds:g}")
        if not math.isfinite(dv):
            raise ValueError(f"push velocity change must be finite, got {dv}")
        checked.append((round(time / dt), dv))
    return checked


def push_arrays(pushes: list):
    """(steps (P,) int64, dv (P,) float64) of checked pushes, as the ``_fast`` loops take them."""
    return (np.array([step for step, _ in pushes], dtype=np.int64),
            np.array([dv for _, dv in pushes], dtype=np.float64))


def simulate_walkers(u0: Union[Sequence[float], torch.Tensor], seconds: float = 10.0, dt: float = 1e-4,
                     integrator: str = "rk4", record_hz: float = 100.0, body: bd.BodyParams = bd.BodyParams(),
                     cpg: cp.CPGParams = cp.CPGParams(), backend: str = "auto", fall_height: float = FALL_HEIGHT,
                     pushes: Sequence = (), progress: Optional[Callable[[int, int], None]] = None,
                     observe: Optional[Callable[[cp.WalkerState], None]] = None) -> WalkResult:
    """Walk one CPG-driven biped per entry of ``u0`` for ``seconds`` from the standing start.

    ``pushes``: (time s, dv m/s) pairs, whole-body horizontal velocity changes (``body.push``) of every
    walker. ``progress(steps_done, steps_total)`` is called after every chunk of steps, e.g.
    ``bar = tqdm(total=round(seconds / dt)); progress=lambda done, total: bar.update(done - bar.n)``.
    ``observe(state)``, if given, sees the walkers' ``cpg.WalkerState`` before the first step and after
    every step (n_steps + 1 calls; the tensors may be reused afterwards: copy what is kept).
    """
    u0 = check_u0(u0)
    dt = check_dt(dt)
    check_integrator(integrator)
    backend = resolve_backend(backend, u0.device)
    n_steps, record_every = count_steps(seconds, dt, record_hz)
    pushes = check_pushes(pushes, seconds, dt)
    dtype = u0.dtype if u0.dtype.is_floating_point else torch.float64
    start = cp.initial_state(body, u0.numel(), dtype=dtype, device=u0.device)
    tonic = u0.to(dtype)
    if backend == "numba":
        controller_args = (tonic.double().cpu().numpy().copy(), _fast.pack(body, cpg))
        outputs = run_numba(_fast.run_walkers, start, controller_args, dt, integrator, n_steps, record_every,
                            fall_height, pushes, progress, observe)
    else:
        def advance(n, state):
            return cp.walker_step(body, cpg, state, tonic, dt, integrator)
        outputs = run_torch(start, advance, body, n_steps, record_every, fall_height, progress, pushes, observe)
    return walk_result(WalkResult, u0, start, outputs, n_steps, record_every, dt, record_hz, integrator)


def walk_result(result_type, u0, start, outputs, n_steps, record_every, dt, record_hz, integrator, **extra):
    """A ``result_type`` (WalkResult or a subclass, given its ``extra`` fields) from what a run returned:
    speed over the second half, distance from the start, fell = not active at the end (docs/biped.md#walking-metrics)."""
    final_state, (hip, angles, contact), half_x, active, min_hip, drift = outputs
    final_x = body_of(final_state).q[:, bd.HIP_X].cpu()
    start_x, half_x = body_of(start).q[:, bd.HIP_X].cpu(), half_x.cpu()
    return result_type(
        u0=u0, time=torch.arange(hip.shape[0], dtype=torch.float64) * (record_every * dt),
        hip=hip, angles=angles, contact=contact,
        speed=(final_x - half_x) / ((n_steps - n_steps // 2) * dt), distance=final_x - start_x,
        fell=~active.cpu(), min_hip_height=min_hip.cpu(), max_constraint_drift=drift.cpu(),
        final_state=final_state, record_hz=float(record_hz), dt=dt, integrator=integrator, **extra)


def run_numba(kernel, start, controller_args: tuple, dt, integrator, n_steps, record_every, fall_height, pushes,
              progress, observe=None, observe_every: int = 1):
    """Drive a ``_fast`` loop (``run_walkers`` or ``run_tracking``) chunk by chunk from ``start``, a
    ``cpg.WalkerState`` or a ``body.BodyState``; returns what ``run_torch`` returns. With ``observe``
    the chunks are ``observe_every`` steps and ``observe(state)`` sees the state before the first and
    after each.

    The walkers travel as flat float64 rows of their state's tensors side by side ([q, q̇] or
    [q, q̇, u, v]); ``kernel(states, anchors, *controller_args, dt, use_rk4, first_step, n_steps,
    record_every, half_step, fall_height, push_steps, push_dv, *books)`` updates them in place.
    """
    parts = [start.q, start.qd] if isinstance(start, bd.BodyState) else [start.body.q, start.body.qd, start.u, start.v]
    widths = [part.shape[1] for part in parts]
    states = torch.cat(parts, dim=1).double().cpu().numpy().copy()
    anchors = body_of(start).anchors.double().cpu().numpy().copy()
    books = numba_books(states, n_steps, record_every)
    push_steps, push_dv = push_arrays(pushes)

    def state_of():
        q, qd, *neurons = torch.from_numpy(states).split(widths, dim=1)
        final = bd.BodyState(q, qd, torch.from_numpy(anchors))
        return final if not neurons else cp.WalkerState(final, *neurons)

    def run_chunk(first, chunk):
        kernel(states, anchors, *controller_args, dt, integrator == "rk4", first, chunk, record_every, n_steps // 2,
               fall_height, push_steps, push_dv, *books)
        if observe is not None:
            observe(state_of())

    if observe is not None:
        observe(state_of())
    run_in_chunks(n_steps, progress, run_chunk, observe_every if observe is not None else CHUNK_STEPS)
    return numba_outputs(state_of(), books)


def numba_books(states: np.ndarray, n_steps: int, record_every: int) -> tuple:
    """What a ``_fast`` loop fills in place, for B walkers whose flat states (B, ·) start with q:
    (active, min_hip, max_drift, half_x) (B,) and the recordings hip (T, B, 2), angles (T, B, 4),
    contact (T, B, 2), T = ceil(n_steps / record_every)."""
    batch, n_records = states.shape[0], -(-n_steps // record_every)
    return (np.ones(batch, dtype=np.bool_), states[:, bd.HIP_Y].copy(), np.zeros(batch), np.zeros(batch),
            np.zeros((n_records, batch, 2)), np.zeros((n_records, batch, 4)),
            np.zeros((n_records, batch, 2), dtype=np.bool_))


def numba_outputs(final_state, books: tuple) -> tuple:
    """``numba_books`` after a run, as the tuple ``run_torch`` returns."""
    active, min_hip, drift, half_x, hip, angles, contact = (torch.from_numpy(book) for book in books)
    return final_state, (hip, angles, contact), half_x, active, min_hip, drift


def run_in_chunks(n_steps: int, progress: Optional[Callable[[int, int], None]], run_chunk,
                  chunk_steps: int = CHUNK_STEPS) -> None:
    """``run_chunk(first_step, n)`` over ``chunk_steps`` steps at a time, reporting ``progress`` after
    every CHUNK_STEPS steps and at the end."""
    for first in range(0, n_steps, chunk_steps):
        chunk = min(chunk_steps, n_steps - first)
        run_chunk(first, chunk)
        if progress is not None and ((first + chunk) % CHUNK_STEPS == 0 or first + chunk == n_steps):
            progress(first + chunk, n_steps)


def body_of(state) -> bd.BodyState:
    """The body inside a walker's state: ``state.body`` of a ``cpg.WalkerState``, a BodyState itself."""
    return state if isinstance(state, bd.BodyState) else state.body


def with_body(state, body_state: bd.BodyState):
    """``state`` with its body replaced: a ``cpg.WalkerState``'s body, or the BodyState itself."""
    return body_state if isinstance(state, bd.BodyState) else state._replace(body=body_state)


def run_torch(start, advance, body, n_steps, record_every, fall_height, progress, pushes=(), observe=None):
    """The reference loop, same recording, pushing and freezing rules as ``_fast.run_walkers``;
    ``observe(state)``, if given, sees the state before the first step and after each.

    ``start`` is a ``cpg.WalkerState`` or a ``body.BodyState`` (a walker with no controller state);
    ``advance(n, state)`` returns the state after global step n (e.g. ``cpg.walker_step``); ``pushes``
    [(step, dv)] from ``check_pushes``. The hip's height is measured above the ground under it.
    Returns (final state, (hip, angles, contact), half_x, active, min_hip, drift).
    """
    state = start
    q = body_of(state).q
    active = torch.ones(q.shape[0], dtype=torch.bool, device=q.device)
    min_hip, drift, half_x = bd.hip_height(body, q).clone(), torch.zeros_like(q[:, 0]), torch.zeros_like(q[:, 0])
    hip, angles, contact = [], [], []
    if observe is not None:
        observe(state)
    for n in range(n_steps):
        q, qd, anchors = body_of(state)
        if n % record_every == 0:
            hip.append(q[:, [bd.HIP_X, bd.HIP_Y]])
            angles.append(q[:, list(bd.ANGLES)])
            contact.append(bd.contact_flags(body, bd.ground_forces(body, q, qd, anchors)).bool())
        if n == n_steps // 2:
            half_x = q[:, bd.HIP_X].clone()
        for step, dv in pushes:
            if step == n:
                state = _select(active, with_body(state, bd.push(body_of(state), dv)), state)
        new = advance(n, state)
        moving = active & torch.isfinite(torch.cat(_leaves(new), dim=1)).all(dim=1)
        state = _select(moving, new, state)
        new_q = body_of(state).q
        drift = torch.where(moving, torch.maximum(drift, bd.joint_constraints(body, new_q).abs().amax(dim=1)), drift)
        height = bd.hip_height(body, new_q)
        min_hip = torch.where(moving, torch.minimum(min_hip, height), min_hip)
        active = moving & (height >= fall_height)
        if observe is not None:
            observe(state)
        if progress is not None and ((n + 1) % CHUNK_STEPS == 0 or n + 1 == n_steps):
            progress(n + 1, n_steps)
    recorded = (torch.stack(hip).cpu(), torch.stack(angles).cpu(), torch.stack(contact).cpu())
    return state, recorded, half_x, active, min_hip, drift


def _leaves(state) -> list:
    """Every (B, ·) tensor of a (nested) named tuple of states."""
    return [leaf for part in state for leaf in (_leaves(part) if isinstance(part, tuple) else [part])]


def _select(mask: torch.Tensor, new, old):
    """Per walker: ``new`` where mask is True, ``old`` elsewhere (nested named tuples of (B, ·) tensors)."""
    if torch.is_tensor(new):
        return torch.where(mask.unsqueeze(-1), new, old)
    return type(new)(*(_select(mask, a, b) for a, b in zip(new, old)))
