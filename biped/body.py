"""The five-link planar biped body of thesis Appendix A (Taga 1991), as corrected by docs/biped.md.

Coordinates ``q`` (B, 14), column k holding x_{k+1} of the appendix (angles clockwise from +x, π/2 is
straight down): hip point (x1, x2); right thigh centre (x3, x4), angle x5; left thigh (x6, x7), x8;
right shank (x9, x10), x11; left shank (x12, x13), x14. Joint torques ``torques`` (B, 6) are
Tr1..Tr6: right hip, left hip, right knee, left knee, right ankle, left ankle.

Every function is pure and batched over B walkers; float64 is the intended dtype. The dynamics are
``M q̈ = f + Cᵀ F`` with ``C q̈ = γ`` (docs/biped.md#constraint-forces): the eight joint forces F are solved each call from
the 8×8 system ``(C M⁻¹ Cᵀ) F = γ − C M⁻¹ f``.
"""
import math
from dataclasses import dataclass
from typing import Callable, NamedTuple, Union

import torch

from .integrators import check_dt, integrator_step


@dataclass(frozen=True)
class BodyParams:
    """Body constants, SI units.

    Thesis Appendix A, "System Parameters" (taken there from Taga 1991, ref. [16]):
    M = 48 kg hip mass, m1 = 7 kg thigh, m2 = 4 kg shank, l1 = 0.5 m thigh, l2 = 0.6 m shank,
    b1 = b2 = 10 N·m·s joint damping, bk = 1000 knee-stop damping, kk = 10000 knee-stop torque,
    kg = 10000 N/m ground spring, bg = 1000 N·s/m ground damper, g = 9.8 m/s².
    I1 = m1 l1²/12, I2 = m2 l2²/12: thesis (4.1) and Appendix A (uniform rods about their centres).
    alpha = 50 1/s: Baumgarte constraint stabilisation, docs/biped.md#baumgarte (not in the thesis).
    slope = 0 rad: inclination of the ground line y_g(x) = x tan(slope), uphill along +x for a positive
    slope (a perturbation, not in the thesis); gravity stays vertical in the world frame.
    An added payload is a larger hip mass M; ``kg`` is the ground stiffness.
    """

    M: float = 48.0
    m1: float = 7.0
    m2: float = 4.0
    l1: float = 0.5
    l2: float = 0.6
    b1: float = 10.0
    b2: float = 10.0
    bk: float = 1000.0
    kk: float = 10000.0
    kg: float = 10000.0
    bg: float = 1000.0
    g: float = 9.8
    alpha: float = 50.0
    slope: float = 0.0

    @property
    def I1(self) -> float:
        """Thigh moment of inertia about its centre, (4.1)."""
        return self.m1 * self.l1 ** 2 / 12

    @property
    def I2(self) -> float:
        """Shank moment of inertia about its centre, (4.1)."""
        return self.m2 * self.l2 ** 2 / 12


class Leg(NamedTuple):
    """Column indices of one leg in q (0-based), its first constraint row and its torque columns."""

    thigh_x: int
    thigh_y: int
    thigh_angle: int
    shank_x: int
    shank_y: int
    shank_angle: int
    first_row: int
    hip_torque: int
    knee_torque: int
    ankle_torque: int


HIP_X, HIP_Y = 0, 1
# Right leg: x3, x4, x5, x9, x10, x11; rows carry F1, F2, F5, F6; torques Tr1, Tr3, Tr5.
RIGHT = Leg(2, 3, 4, 8, 9, 10, 0, 0, 2, 4)
# Left leg: x6, x7, x8, x12, x13, x14; rows carry F3, F4, F7, F8; torques Tr2, Tr4, Tr6.
LEFT = Leg(5, 6, 7, 11, 12, 13, 4, 1, 3, 5)
LEGS = (RIGHT, LEFT)
ANGLES = (RIGHT.thigh_angle, LEFT.thigh_angle, RIGHT.shank_angle, LEFT.shank_angle)  # θ1..θ4
# The translational x coordinates x1, x3, x9, x6, x12 (0-based 0, 2, 8, 5, 11).
X_COORDS = (HIP_X,) + tuple(column for leg in LEGS for column in (leg.thigh_x, leg.shank_x))
N_COORDS, N_CONSTRAINTS, N_TORQUES = 14, 8, 6


class BodyState(NamedTuple):
    """Body state of B walkers: q, q̇ (B, 14) and ground anchors (B, 4) = (xr0, yr0, xl0, yl0)."""

    q: torch.Tensor
    qd: torch.Tensor
    anchors: torch.Tensor


def step_function(x: torch.Tensor) -> torch.Tensor:
    """h(x) of Appendix A, strict: 1 for x > 0, else 0 (docs/biped.md#equations-of-motion)."""
    return (x > 0).to(x.dtype)


def ramp(x: torch.Tensor) -> torch.Tensor:
    """f(x) = max(0, x) of Appendix A."""
    return torch.clamp(x, min=0)


def mass_diagonal(params: BodyParams, like: torch.Tensor) -> torch.Tensor:
    """Diagonal of M in M q̈ = f + Cᵀ F (Appendix A equations of motion), shape (14,)."""
    p = params
    values = [p.M, p.M, p.m1, p.m1, p.I1, p.m1, p.m1, p.I1, p.m2, p.m2, p.I2, p.m2, p.m2, p.I2]
    return torch.tensor(values, dtype=like.dtype, device=like.device)


def joint_constraints(params: BodyParams, q: torch.Tensor) -> torch.Tensor:
    """c(q) (B, 8), zero when the joints hold; docs/biped.md#constraints position forms (hip, hip, knee, knee per leg)."""
    h1, h2 = params.l1 / 2, params.l2 / 2
    rows = []
    for leg in LEGS:
        tx, ty, ta = q[:, leg.thigh_x], q[:, leg.thigh_y], q[:, leg.thigh_angle]
        sx, sy, sa = q[:, leg.shank_x], q[:, leg.shank_y], q[:, leg.shank_angle]
        rows.append(q[:, HIP_X] - tx + h1 * torch.cos(ta))
        rows.append(q[:, HIP_Y] - ty - h1 * torch.sin(ta))
        rows.append(tx + h1 * torch.cos(ta) - sx + h2 * torch.cos(sa))
        rows.append(ty - h1 * torch.sin(ta) - sy - h2 * torch.sin(sa))
    return torch.stack(rows, dim=-1)


def constraint_jacobian(params: BodyParams, q: torch.Tensor) -> torch.Tensor:
    """C = ∂c/∂q (B, 8, 14); its rows are the left sides of Appendix A's acceleration forms."""
    h1, h2 = params.l1 / 2, params.l2 / 2
    C = q.new_zeros(q.shape[0], N_CONSTRAINTS, N_COORDS)
    for leg in LEGS:
        r = leg.first_row
        sin_t, cos_t = torch.sin(q[:, leg.thigh_angle]), torch.cos(q[:, leg.thigh_angle])
        sin_s, cos_s = torch.sin(q[:, leg.shank_angle]), torch.cos(q[:, leg.shank_angle])
        C[:, r, HIP_X], C[:, r, leg.thigh_x], C[:, r, leg.thigh_angle] = 1.0, -1.0, -h1 * sin_t
        C[:, r + 1, HIP_Y], C[:, r + 1, leg.thigh_y], C[:, r + 1, leg.thigh_angle] = 1.0, -1.0, -h1 * cos_t
        C[:, r + 2, leg.thigh_x], C[:, r + 2, leg.thigh_angle] = 1.0, -h1 * sin_t
        C[:, r + 2, leg.shank_x], C[:, r + 2, leg.shank_angle] = -1.0, -h2 * sin_s
        C[:, r + 3, leg.thigh_y], C[:, r + 3, leg.thigh_angle] = 1.0, -h1 * cos_t
        C[:, r + 3, leg.shank_y], C[:, r + 3, leg.shank_angle] = -1.0, -h2 * cos_s
    return C


def constraint_velocity_product(params: BodyParams, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
    """Ċ q̇ (B, 8): minus the right sides of Appendix A's acceleration forms."""
    h1, h2 = params.l1 / 2, params.l2 / 2
    rows = []
    for leg in LEGS:
        ta, sa = q[:, leg.thigh_angle], q[:, leg.shank_angle]
        wt2, ws2 = qd[:, leg.thigh_angle] ** 2, qd[:, leg.shank_angle] ** 2
        rows.append(-h1 * torch.cos(ta) * wt2)
        rows.append(h1 * torch.sin(ta) * wt2)
        rows.append(-h1 * torch.cos(ta) * wt2 - h2 * torch.cos(sa) * ws2)
        rows.append(h1 * torch.sin(ta) * wt2 + h2 * torch.sin(sa) * ws2)
    return torch.stack(rows, dim=-1)


def feet(params: BodyParams, q: torch.Tensor, qd: torch.Tensor):
    """Foot positions and velocities (B, 4) = (xr, yr, xl, yl) and their rates (Appendix A)."""
    h2 = params.l2 / 2
    position, velocity = [], []
    for leg in LEGS:
        sa, wa = q[:, leg.shank_angle], qd[:, leg.shank_angle]
        position += [q[:, leg.shank_x] + h2 * torch.cos(sa), q[:, leg.shank_y] - h2 * torch.sin(sa)]
        velocity += [qd[:, leg.shank_x] - h2 * torch.sin(sa) * wa, qd[:, leg.shank_y] - h2 * torch.cos(sa) * wa]
    return torch.stack(position, dim=-1), torch.stack(velocity, dim=-1)


def ground_frame(params: BodyParams):
    """(tangent, normal) of the ground line as (cos, sin) pairs: t = (cos s, sin s), n = (-sin s, cos s)."""
    cos_s, sin_s = math.cos(params.slope), math.sin(params.slope)
    return (cos_s, sin_s), (-sin_s, cos_s)


def ground_height(params: BodyParams, x: torch.Tensor) -> torch.Tensor:
    """y_g(x) = x tan(slope), the ground under the point x."""
    return x * math.tan(params.slope)


def hip_height(params: BodyParams, q: torch.Tensor) -> torch.Tensor:
    """Height of the hip above the ground under it, x2 - y_g(x1) (B,); x2 itself on flat ground."""
    return q[:, HIP_Y] - ground_height(params, q[:, HIP_X])


def ground_forces(params: BodyParams, q: torch.Tensor, qd: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """(Fg1, Fg2, Fg3, Fg4) (B, 4) on the right and left feet, world frame, docs/biped.md#ground.

    The spring-damper acts along the ground's tangent t and normal n: with the foot p, its anchor p0,
    ξ = t·(p - p0), η = n·(p - p0): F_t = -kg ξ - bg t·ṗ, F_n = -kg η + bg f(-n·ṗ) while the foot is
    below the ground line (n·p < 0), else 0; Fg = F_t t + F_n n. On flat ground (t = x̂, n = ŷ)
    these are docs/biped.md#ground's Fg_x = -kg (x - x0) - bg ẋ, Fg_y = -kg (y - y0) + bg f(-ẏ), bit for bit.
    """
    (tx, ty), (nx, ny) = ground_frame(params)
    position, velocity = feet(params, q, qd)
    forces = []
    for side in (0, 2):
        dx, dy = position[:, side] - anchors[:, side], position[:, side + 1] - anchors[:, side + 1]
        xd, yd = velocity[:, side], velocity[:, side + 1]
        below = nx * position[:, side] + ny * position[:, side + 1] < 0
        tangential = -params.kg * (tx * dx + ty * dy) - params.bg * (tx * xd + ty * yd)
        normal = -params.kg * (nx * dx + ny * dy) + params.bg * ramp(-(nx * xd + ny * yd))
        fx, fy = tangential * tx + normal * nx, tangential * ty + normal * ny
        forces += [torch.where(below, fx, torch.zeros_like(fx)), torch.where(below, fy, torch.zeros_like(fy))]
    return torch.stack(forces, dim=-1)


def normal_forces(params: BodyParams, ground: torch.Tensor) -> torch.Tensor:
    """n·Fg (B, 2) of the right and left feet from ground forces (B, 4): Fg2, Fg4 on flat ground."""
    _, (nx, ny) = ground_frame(params)
    return nx * ground[:, 0::2] + ny * ground[:, 1::2]


def contact_flags(params: BodyParams, ground: torch.Tensor) -> torch.Tensor:
    """(hR, hL) (B, 2): h of each foot's normal ground force, h(Fg2), h(Fg4) on flat ground (docs/biped.md#ground)."""
    return step_function(normal_forces(params, ground))


def update_anchors(params: BodyParams, q: torch.Tensor, anchors: torch.Tensor) -> torch.Tensor:
    """Touchdown anchors after a step: each follows its foot while the foot is on or above the ground
    line (n·p >= 0) and stays frozen while below (docs/biped.md#ground, no-slip touchdown point)."""
    _, (nx, ny) = ground_frame(params)
    position, _ = feet(params, q, torch.zeros_like(q))
    above = (nx * position[:, 0::2] + ny * position[:, 1::2] >= 0).repeat_interleave(2, dim=1)
    return torch.where(above, position, anchors)


def push(state: BodyState, dv) -> BodyState:
    """A whole-body horizontal velocity change: every translational x velocity (x1, x3, x6, x9, x12)
    plus ``dv`` (a number or (B,) m/s). The joint constraints' x rows (so C q̇) and the angles' rates
    are unchanged, and the momentum changes by (M + 2 m1 + 2 m2) dv. It is the same perturbation at
    any phase of the gait; an impulse on the hip alone would be shared out by the constraints into
    segment spins that depend on the posture at that instant.
    """
    dv = torch.as_tensor(dv, dtype=state.qd.dtype, device=state.qd.device).reshape(-1, 1)
    qd = state.qd.clone()
    qd[:, X_COORDS] += dv
    return BodyState(state.q, qd, state.anchors)


def applied_forces(params: BodyParams, q: torch.Tensor, qd: torch.Tensor, ground: torch.Tensor,
                   torques: torch.Tensor) -> torch.Tensor:
    """f (B, 14): every generalised force of Appendix A's equations of motion except the joint forces.

    Gravity on each mass; ground force at each foot (translation of the shank and its moment
    -(l2/2)(Fg_x sin θs + Fg_y cos θs)); thigh: -b1|θt - π/2| θ̇t - (b2 + bk f(θt-θs))(θ̇t-θ̇s)
    - kk h(θt-θs) + Tr_hip + Tr_knee; shank: -(b2 + bk f(θt-θs))(θ̇s-θ̇t) + kk h(θt-θs) - Tr_knee
    - Tr_ankle (docs/biped.md#knee-stop; the knee stop is exactly as written: bk with f, kk with h).
    """
    p = params
    zero = torch.zeros_like(q[:, 0])
    columns = [zero, zero - p.M * p.g] + [zero] * 12
    for leg, side in zip(LEGS, (0, 2)):
        ta, sa = q[:, leg.thigh_angle], q[:, leg.shank_angle]
        wt, ws = qd[:, leg.thigh_angle], qd[:, leg.shank_angle]
        fgx, fgy = ground[:, side], ground[:, side + 1]
        knee = ta - sa
        knee_damping = (p.b2 + p.bk * ramp(knee)) * (wt - ws)
        knee_stop = p.kk * step_function(knee)
        tr_hip, tr_knee = torques[:, leg.hip_torque], torques[:, leg.knee_torque]
        tr_ankle = torques[:, leg.ankle_torque]
        columns[leg.thigh_y] = zero - p.m1 * p.g
        columns[leg.thigh_angle] = (-p.b1 * torch.abs(ta - math.pi / 2) * wt - knee_damping - knee_stop
                                    + tr_hip + tr_knee)
        columns[leg.shank_x] = fgx
        columns[leg.shank_y] = fgy - p.m2 * p.g
        columns[leg.shank_angle] = (-(p.l2 / 2) * (fgx * torch.sin(sa) + fgy * torch.cos(sa))
                                    + knee_damping + knee_stop - tr_knee - tr_ankle)
    return torch.stack(columns, dim=-1)


def accelerations(params: BodyParams, q: torch.Tensor, qd: torch.Tensor, ground: torch.Tensor,
                  torques: torch.Tensor) -> torch.Tensor:
    """q̈ (B, 14) for given ground forces: M q̈ = f + Cᵀ F with C q̈ = γ,
    γ = -Ċ q̇ - 2α C q̇ - α² c (Baumgarte, docs/biped.md#baumgarte); F from (C M⁻¹ Cᵀ) F = γ - C M⁻¹ f."""
    alpha = params.alpha
    inverse_mass = 1.0 / mass_diagonal(params, q)
    C = constraint_jacobian(params, q)
    f = applied_forces(params, q, qd, ground, torques)
    gamma = (-constraint_velocity_product(params, q, qd) - 2 * alpha * (C @ qd.unsqueeze(-1)).squeeze(-1)
             - alpha ** 2 * joint_constraints(params, q))
    C_over_mass = C * inverse_mass
    schur = C_over_mass @ C.transpose(1, 2)
    rhs = gamma - (C_over_mass @ f.unsqueeze(-1)).squeeze(-1)
    joint_forces = torch.cholesky_solve(rhs.unsqueeze(-1), torch.linalg.cholesky(schur))
    return inverse_mass * (f + (C.transpose(1, 2) @ joint_forces).squeeze(-1))


def body_derivative(params: BodyParams, q: torch.Tensor, qd: torch.Tensor, anchors: torch.Tensor,
                    torques: torch.Tensor) -> torch.Tensor:
    """q̈ (B, 14) of B walkers with joint torques Tr1..Tr6 (B, 6) and ground anchors (B, 4)."""
    return accelerations(params, q, qd, ground_forces(params, q, qd, anchors), torques)


def initial_state(params: BodyParams, batch: int, hip_height: float = 1.09,
                  thigh_angles=(0.45 * math.pi, 0.57 * math.pi), shank_angles=(0.45 * math.pi, 0.57 * math.pi),
                  hip_x: float = 0.0, dtype=torch.float64, device=None) -> BodyState:
    """The standing start of Appendix A / docs/biped.md#initial-posture: x1 = 0, x2 = 1.09, x5 = x11 = 0.45π,
    x8 = x14 = 0.57π, centres from the constraints, velocities 0, anchors at the feet.

    On a slope the whole posture is lifted by the most either foot's x would sink it, max(0, x_foot
    tan(slope)), so that neither foot starts closer to the ground line than on flat ground."""
    if batch < 1:
        raise ValueError(f"batch must be a positive number of walkers, got {batch}")
    h1, h2 = params.l1 / 2, params.l2 / 2
    foot_x = [hip_x + params.l1 * math.cos(thigh) + params.l2 * math.cos(shank)
              for thigh, shank in zip(thigh_angles, shank_angles)]
    hip_height = hip_height + max(0.0, *(x * math.tan(params.slope) for x in foot_x))
    q = torch.zeros(batch, N_COORDS, dtype=dtype, device=device)
    q[:, HIP_X], q[:, HIP_Y] = hip_x, hip_height
    for leg, thigh, shank in zip(LEGS, thigh_angles, shank_angles):
        q[:, leg.thigh_angle], q[:, leg.shank_angle] = thigh, shank
        q[:, leg.thigh_x] = hip_x + h1 * math.cos(thigh)
        q[:, leg.thigh_y] = hip_height - h1 * math.sin(thigh)
        q[:, leg.shank_x] = hip_x + 2 * h1 * math.cos(thigh) + h2 * math.cos(shank)
        q[:, leg.shank_y] = hip_height - 2 * h1 * math.sin(thigh) - h2 * math.sin(shank)
    qd = torch.zeros_like(q)
    anchors, _ = feet(params, q, qd)
    return BodyState(q, qd, anchors)


Torques = Union[torch.Tensor, Callable[[float, torch.Tensor, torch.Tensor], torch.Tensor]]


def step(params: BodyParams, state: BodyState, torques: Torques, dt: float = 1e-4, t: float = 0.0,
         integrator: str = "rk4") -> BodyState:
    """Advance the body one step of ``dt`` from time ``t``, anchors frozen during it, updated after.

    ``torques`` is either a (B, 6) tensor of Tr1..Tr6 held constant over the step or a controller
    ``torques(t, q, qd) -> (B, 6)`` called at every integrator stage (e.g. a PD law).
    """
    dt = check_dt(dt)
    controller = torques if callable(torques) else (lambda t, q, qd: torques)

    def derivative(t, y):
        q, qd = y
        return qd, body_derivative(params, q, qd, state.anchors, controller(t, q, qd))

    q, qd = integrator_step(integrator, derivative, t, (state.q, state.qd), dt)
    return BodyState(q, qd, update_anchors(params, q, state.anchors))
