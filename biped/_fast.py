"""Fast CPU path: the CPG-driven biped of docs/biped.md compiled with numba, one walker at a time.

It computes exactly what ``cpg.walker_derivative`` / ``cpg.walker_step`` compute (the torch reference,
which is the readable version and carries the equation-by-equation docstrings); a test holds the two
to the same trajectory. The state of one walker is a flat vector of 52 numbers, [q (14), q̇ (14),
u (12), v (12)]. Parameters come in as built by ``pack`` from the same dataclasses the torch path uses.

``run_tracking`` is the same loop for the PD-driven walker of ``closed_loop`` (docs/biped.md#closed-loop): state
[q (14), q̇ (14)], torques from the PD law on an interpolated reference instead of the neurons.
Both honour the body's slope (ground frame in ``BodyConstants``) and pushes (``body.push``).
"""
import math
from collections import namedtuple

import numpy as np
import torch
from numba import njit

from . import body as bd
from .cpg import N_NEURONS, CPGParams

N_STATE = 2 * bd.N_COORDS + 2 * N_NEURONS
U_START = 2 * bd.N_COORDS
V_START = U_START + N_NEURONS
# One row per leg (right, left): the columns of q, the first constraint row, the torque columns.
LEG_COLUMNS = np.array([leg[:6] for leg in bd.LEGS], dtype=np.int64)
LEG_FIRST_ROW = np.array([leg.first_row for leg in bd.LEGS], dtype=np.int64)
LEG_TORQUES = np.array([[leg.hip_torque, leg.knee_torque, leg.ankle_torque] for leg in bd.LEGS], dtype=np.int64)
ANGLE_COLUMNS = np.array(bd.ANGLES, dtype=np.int64)
X_COLUMNS = np.array(bd.X_COORDS, dtype=np.int64)
# Where C = ∂c/∂q can be non-zero (3 or 4 columns a row), read off the torch reference at a generic q.
_GENERIC_Q = torch.full((1, bd.N_COORDS), 0.3, dtype=torch.float64)
_PATTERN = bd.constraint_jacobian(bd.BodyParams(), _GENERIC_Q)[0].numpy() != 0
ROW_NONZERO_COUNT = _PATTERN.sum(axis=1)
ROW_NONZERO_COLUMNS = np.array([np.flatnonzero(row).tolist() + [0] * (4 - row.sum()) for row in _PATTERN])
HIP_X, HIP_Y = bd.HIP_X, bd.HIP_Y


# BodyParams as numba can read it (a named tuple of floats), I1 and I2 included, the slope as the
# ground's tangent (tx, ty), normal (nx, ny) and tan(slope) (body.ground_frame, body.ground_height).
BODY_FIELDS = "M m1 m2 l1 l2 b1 b2 bk kk kg bg g alpha I1 I2"
BodyConstants = namedtuple("BodyConstants", BODY_FIELDS + " tx ty nx ny tan_slope")
FastParams = namedtuple("FastParams", "body inverse_mass weights tau tau_prime beta feedback_gains torque_gains")


def pack_body(body: bd.BodyParams):
    """(BodyConstants, M⁻¹ diagonal (14,)): the body's parameters as numba arguments."""
    (tx, ty), (nx, ny) = bd.ground_frame(body)
    constants = BodyConstants(*(float(getattr(body, name)) for name in BODY_FIELDS.split()),
                              tx, ty, nx, ny, math.tan(body.slope))
    inverse_mass = 1.0 / bd.mass_diagonal(body, torch.zeros((), dtype=torch.float64)).numpy()
    return constants, inverse_mass


def pack(body: bd.BodyParams, cpg: CPGParams) -> FastParams:
    """The parameters as numba arguments, from the same dataclasses the torch path reads."""
    constants, inverse_mass = pack_body(body)
    return FastParams(constants, inverse_mass, cpg.weights(), np.array(cpg.tau), np.array(cpg.tau_prime),
                      float(cpg.beta), tuple(map(float, cpg.feedback_gains)), tuple(map(float, cpg.torque_gains)))


@njit(cache=True)
def _segment_trig(q, trig):
    """trig[leg] = (sin θ_thigh, cos θ_thigh, sin θ_shank, cos θ_shank), computed once per state."""
    for leg in range(2):
        ta, sa = LEG_COLUMNS[leg, 2], LEG_COLUMNS[leg, 5]
        trig[leg, 0], trig[leg, 1] = math.sin(q[ta]), math.cos(q[ta])
        trig[leg, 2], trig[leg, 3] = math.sin(q[sa]), math.cos(q[sa])


@njit(cache=True)
def _foot(body, q, qd, trig, leg):
    """(x, y, ẋ, ẏ) of a foot: (x_s + (l2/2) cos θs, y_s - (l2/2) sin θs) (body.feet)."""
    h2 = body.l2 / 2
    sx, sy, sa = LEG_COLUMNS[leg, 3], LEG_COLUMNS[leg, 4], LEG_COLUMNS[leg, 5]
    sin_s, cos_s = trig[leg, 2], trig[leg, 3]
    return (q[sx] + h2 * cos_s, q[sy] - h2 * sin_s,
            qd[sx] - h2 * sin_s * qd[sa], qd[sy] - h2 * cos_s * qd[sa])


@njit(cache=True)
def _ground_force(body, q, qd, trig, anchors, leg):
    """(Fg_x, Fg_y, n·Fg) of a foot: world force and its normal part (body.ground_forces, body.normal_forces)."""
    kg, bg, tx, ty, nx, ny = body.kg, body.bg, body.tx, body.ty, body.nx, body.ny
    x, y, xd, yd = _foot(body, q, qd, trig, leg)
    if nx * x + ny * y >= 0:
        return 0.0, 0.0, 0.0
    dx, dy = x - anchors[2 * leg], y - anchors[2 * leg + 1]
    tangential = -kg * (tx * dx + ty * dy) - bg * (tx * xd + ty * yd)
    normal = -kg * (nx * dx + ny * dy) + bg * max(0.0, -(nx * xd + ny * yd))
    return tangential * tx + normal * nx, tangential * ty + normal * ny, normal


@njit(cache=True)
def _feedback(a, q, qd, h_right, h_left, feed):
    """Feed_1..Feed_12 into ``feed`` (cpg.sensory_feedback)."""
    half_pi = math.pi / 2
    th1, th2 = q[LEG_COLUMNS[0, 2]], q[LEG_COLUMNS[1, 2]]
    th3, th4 = q[LEG_COLUMNS[0, 5]], q[LEG_COLUMNS[1, 5]]
    th3_rate, th4_rate = qd[LEG_COLUMNS[0, 5]], qd[LEG_COLUMNS[1, 5]]
    feed[0] = a[0] * (th1 - half_pi) - a[1] * (th2 - half_pi) + a[2] * (th3 - half_pi) * h_right + a[3] * h_left
    feed[2] = a[0] * (th2 - half_pi) - a[1] * (th1 - half_pi) + a[2] * (th4 - half_pi) * h_left + a[3] * h_right
    feed[4] = a[4] * (half_pi - th4) * h_left
    feed[6] = a[4] * (half_pi - th3) * h_right
    feed[8] = a[5] * (half_pi - th3) * h_right + a[6] * (half_pi - th4) * h_left - a[7] * th3_rate * h_right
    feed[10] = a[5] * (half_pi - th4) * h_left + a[6] * (half_pi - th3) * h_right - a[7] * th4_rate * h_left
    for k in range(0, N_NEURONS, 2):
        feed[k + 1] = -feed[k]


@njit(cache=True)
def _joint_constraints(body, q, trig, c):
    """c(q) into ``c`` (8,) (body.joint_constraints)."""
    h1, h2 = body.l1 / 2, body.l2 / 2
    for leg in range(2):
        tx, ty, sx, sy = LEG_COLUMNS[leg, 0], LEG_COLUMNS[leg, 1], LEG_COLUMNS[leg, 3], LEG_COLUMNS[leg, 4]
        sin_t, cos_t, sin_s, cos_s = trig[leg, 0], trig[leg, 1], trig[leg, 2], trig[leg, 3]
        r = LEG_FIRST_ROW[leg]
        c[r] = q[HIP_X] - q[tx] + h1 * cos_t
        c[r + 1] = q[HIP_Y] - q[ty] - h1 * sin_t
        c[r + 2] = q[tx] + h1 * cos_t - q[sx] + h2 * cos_s
        c[r + 3] = q[ty] - h1 * sin_t - q[sy] - h2 * sin_s


# Scratch of body_accelerations: C (8×14), C M⁻¹ Cᵀ (8×8), joint forces F (8), c (8), f (14).
_C, _SCHUR, _F_JOINT, _C_POS, _F_APPLIED, BODY_WORK_SIZE = 0, 112, 176, 184, 192, 206
# Scratch of _walker_derivative: sin/cos (2×4), torques (6), neuron outputs y (12), Feed (12), body's.
_TRIG, _TORQUES, _Y, _FEED, _BODY, WORK_SIZE = 0, 8, 14, 26, 38, 38 + BODY_WORK_SIZE


@njit(cache=True)
def body_accelerations(body, inverse_mass, q, qd, trig, ground, torques, qdd, work):
    """q̈ of one walker into ``qdd`` (body.accelerations) for ground forces (Fg1, Fg2, Fg3, Fg4) and
    torques Tr1..Tr6; ``trig`` from _segment_trig(q), ``work`` scratch of BODY_WORK_SIZE whose C part
    is zero on first use. Usable by any numba controller: it knows nothing of the CPG."""
    M, m1, m2, l1, l2, b1, b2, bk, kk, g, alpha = (body.M, body.m1, body.m2, body.l1, body.l2, body.b1, body.b2,
                                                   body.bk, body.kk, body.g, body.alpha)
    h1, h2 = l1 / 2, l2 / 2
    C = work[_C:_SCHUR].reshape((8, 14))
    schur = work[_SCHUR:_F_JOINT].reshape((8, 8))
    joint_force, c, f = work[_F_JOINT:_C_POS], work[_C_POS:_F_APPLIED], work[_F_APPLIED:BODY_WORK_SIZE]

    _joint_constraints(body, q, trig, c)
    f[:] = 0.0
    f[HIP_Y] = -M * g
    for leg in range(2):
        tx, ty, ta = LEG_COLUMNS[leg, 0], LEG_COLUMNS[leg, 1], LEG_COLUMNS[leg, 2]
        sx, sy, sa = LEG_COLUMNS[leg, 3], LEG_COLUMNS[leg, 4], LEG_COLUMNS[leg, 5]
        hip, knee, ankle = LEG_TORQUES[leg, 0], LEG_TORQUES[leg, 1], LEG_TORQUES[leg, 2]
        fgx, fgy = ground[2 * leg], ground[2 * leg + 1]
        sin_t, cos_t, sin_s, cos_s = trig[leg, 0], trig[leg, 1], trig[leg, 2], trig[leg, 3]
        # Applied forces f (body.applied_forces).
        knee_angle = q[ta] - q[sa]
        knee_damping = (b2 + bk * max(0.0, knee_angle)) * (qd[ta] - qd[sa])
        knee_stop = kk if knee_angle > 0 else 0.0
        f[ty] = -m1 * g
        f[ta] = -b1 * abs(q[ta] - math.pi / 2) * qd[ta] - knee_damping - knee_stop + torques[hip] + torques[knee]
        f[sx] = fgx
        f[sy] = fgy - m2 * g
        f[sa] = -h2 * (fgx * sin_s + fgy * cos_s) + knee_damping + knee_stop - torques[knee] - torques[ankle]
        # Constraint Jacobian C (body.constraint_jacobian); entries never written stay zero.
        r = LEG_FIRST_ROW[leg]
        C[r, HIP_X], C[r, tx], C[r, ta] = 1.0, -1.0, -h1 * sin_t
        C[r + 1, HIP_Y], C[r + 1, ty], C[r + 1, ta] = 1.0, -1.0, -h1 * cos_t
        C[r + 2, tx], C[r + 2, ta], C[r + 2, sx], C[r + 2, sa] = 1.0, -h1 * sin_t, -1.0, -h2 * sin_s
        C[r + 3, ty], C[r + 3, ta], C[r + 3, sy], C[r + 3, sa] = 1.0, -h1 * cos_t, -1.0, -h2 * cos_s
        # Start γ with -Ċ q̇ (body.constraint_velocity_product).
        wt2, ws2 = qd[ta] ** 2, qd[sa] ** 2
        joint_force[r] = h1 * cos_t * wt2
        joint_force[r + 1] = -h1 * sin_t * wt2
        joint_force[r + 2] = h1 * cos_t * wt2 + h2 * cos_s * ws2
        joint_force[r + 3] = -h1 * sin_t * wt2 - h2 * sin_s * ws2

    # rhs = γ - C M⁻¹ f with γ = -Ċ q̇ - 2α C q̇ - α² c; schur = C M⁻¹ Cᵀ,
    # the sums running over the non-zero columns of row i only.
    for i in range(8):
        c_qd, c_minv_f = 0.0, 0.0
        for n in range(ROW_NONZERO_COUNT[i]):
            k = ROW_NONZERO_COLUMNS[i, n]
            c_qd += C[i, k] * qd[k]
            c_minv_f += C[i, k] * inverse_mass[k] * f[k]
        joint_force[i] += -2 * alpha * c_qd - alpha ** 2 * c[i] - c_minv_f
        for j in range(i + 1):
            total = 0.0
            for n in range(ROW_NONZERO_COUNT[i]):
                k = ROW_NONZERO_COLUMNS[i, n]
                total += C[i, k] * inverse_mass[k] * C[j, k]
            schur[i, j] = total
    # Cholesky schur = L Lᵀ (lower triangle, in place), then solve L Lᵀ F = rhs in place.
    for j in range(8):
        d = schur[j, j]
        for k in range(j):
            d -= schur[j, k] ** 2
        schur[j, j] = math.sqrt(d)
        for i in range(j + 1, 8):
            total = schur[i, j]
            for k in range(j):
                total -= schur[i, k] * schur[j, k]
            schur[i, j] = total / schur[j, j]
    for i in range(8):
        for k in range(i):
            joint_force[i] -= schur[i, k] * joint_force[k]
        joint_force[i] /= schur[i, i]
    for i in range(7, -1, -1):
        for k in range(i + 1, 8):
            joint_force[i] -= schur[k, i] * joint_force[k]
        joint_force[i] /= schur[i, i]
    # q̈ = M⁻¹ (f + Cᵀ F), Cᵀ F gathered over the non-zero entries of C.
    for i in range(8):
        for n in range(ROW_NONZERO_COUNT[i]):
            k = ROW_NONZERO_COLUMNS[i, n]
            f[k] += C[i, k] * joint_force[i]
    for k in range(14):
        qdd[k] = inverse_mass[k] * f[k]


@njit(cache=True)
def _neurons(params, q, qd, u, v, u0, h_right, h_left, u_rate, v_rate, torques, y, feed):
    """u̇, v̇ (cpg.neuron_derivative) and Tr1..Tr6 (cpg.joint_torques) of one walker.

    τ u̇ = -u + W y - β v + u0 + Feed, τ' v̇ = -v + y, y = max(0, u).
    """
    weights, tau, tau_prime, beta = params.weights, params.tau, params.tau_prime, params.beta
    _feedback(params.feedback_gains, q, qd, h_right, h_left, feed)
    for i in range(N_NEURONS):
        y[i] = max(0.0, u[i])
    for i in range(N_NEURONS):
        synaptic = 0.0
        for j in range(N_NEURONS):
            synaptic += weights[i, j] * y[j]
        u_rate[i] = (-u[i] + synaptic - beta * v[i] + u0 + feed[i]) / tau[i]
        v_rate[i] = (-v[i] + y[i]) / tau_prime[i]
    p_hf, p_he, p_kf, p_ke, p_af, p_ae = params.torque_gains
    torques[0] = p_he * y[1] - p_hf * y[0]
    torques[1] = p_he * y[3] - p_hf * y[2]
    torques[2] = p_ke * y[5] - p_kf * y[4]
    torques[3] = p_ke * y[7] - p_kf * y[6]
    torques[4] = (p_ae * y[9] - p_af * y[8]) * h_right
    torques[5] = (p_ae * y[11] - p_af * y[10]) * h_left


@njit(cache=True)
def _walker_derivative(s, anchors, u0, params, ds, work):
    """ds/dt of one walker into ``ds`` (cpg.walker_derivative); ``work`` is scratch of WORK_SIZE."""
    body = params.body
    q, qd, u, v = s[:14], s[14:U_START], s[U_START:V_START], s[V_START:]
    trig = work[_TRIG:_TORQUES].reshape((2, 4))
    torques, y, feed = work[_TORQUES:_Y], work[_Y:_FEED], work[_FEED:_BODY]
    _segment_trig(q, trig)
    # Ground forces and contact hR, hL = h(n·Fg) (body.ground_forces, body.contact_flags).
    fg_right, fg_left = _ground_force(body, q, qd, trig, anchors, 0), _ground_force(body, q, qd, trig, anchors, 1)
    h_right = 1.0 if fg_right[2] > 0 else 0.0
    h_left = 1.0 if fg_left[2] > 0 else 0.0
    _neurons(params, q, qd, u, v, u0, h_right, h_left, ds[U_START:V_START], ds[V_START:], torques, y, feed)
    ground = (fg_right[0], fg_right[1], fg_left[0], fg_left[1])
    body_accelerations(body, params.inverse_mass, q, qd, trig, ground, torques, ds[14:U_START], work[_BODY:])
    ds[:14] = qd


@njit(cache=True)
def _axpy(out, s, h, k):
    """out = s + h k, element by element (integrators._axpy)."""
    for i in range(s.shape[0]):
        out[i] = s[i] + h * k[i]


@njit(cache=True)
def _rk4_sum(out, s, dt, k1, k2, k3, k4):
    """out = s + dt/6 (k1 + 2 k2 + 2 k3 + k4) (integrators.rk4_step)."""
    for i in range(s.shape[0]):
        out[i] = s[i] + dt / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i])


@njit(cache=True)
def _walker_step(s, anchors, u0, params, dt, use_rk4, out, stages, work):
    """One integrator step of one walker into ``out`` (integrators.rk4_step / euler_step);
    ``stages`` is scratch (5, N_STATE)."""
    k1, k2, k3, k4, trial = stages[0], stages[1], stages[2], stages[3], stages[4]
    _walker_derivative(s, anchors, u0, params, k1, work)
    if not use_rk4:
        _axpy(out, s, dt, k1)
        return
    _axpy(trial, s, dt / 2, k1)
    _walker_derivative(trial, anchors, u0, params, k2, work)
    _axpy(trial, s, dt / 2, k2)
    _walker_derivative(trial, anchors, u0, params, k3, work)
    _axpy(trial, s, dt, k3)
    _walker_derivative(trial, anchors, u0, params, k4, work)
    _rk4_sum(out, s, dt, k1, k2, k3, k4)


@njit(cache=True)
def _record(body, s, anchor, trig, row, b, rec_hip, rec_angles, rec_contact):
    """Walker b's hip, θ1..θ4 and contact into row ``row`` of the recordings (flat state s starts [q, q̇])."""
    q, qd = s[:14], s[14:28]
    _segment_trig(q, trig)
    rec_hip[row, b, 0], rec_hip[row, b, 1] = s[HIP_X], s[HIP_Y]
    for k in range(4):
        rec_angles[row, b, k] = s[ANGLE_COLUMNS[k]]
    for leg in range(2):
        rec_contact[row, b, leg] = _ground_force(body, q, qd, trig, anchor, leg)[2] > 0


@njit(cache=True)
def _accept(body, s, new, anchor, trig, c, b, fall_height, active, min_hip, max_drift):
    """Take the step s → new of walker b, or freeze it (``active`` False) if new is not finite;
    then update its anchors, max |c| and min hip height above the ground (body.hip_height), and freeze it if
    that height is below fall_height."""
    for i in range(new.shape[0]):
        if not math.isfinite(new[i]):
            active[b] = False
            return
    s[:] = new
    q, qd = s[:14], s[14:28]
    _segment_trig(q, trig)
    # Anchors follow a foot on or above the ground line and stay frozen below (body.update_anchors).
    for leg in range(2):
        x, y, _, _ = _foot(body, q, qd, trig, leg)
        if body.nx * x + body.ny * y >= 0:
            anchor[2 * leg], anchor[2 * leg + 1] = x, y
    _joint_constraints(body, q, trig, c)
    for i in range(8):
        max_drift[b] = max(max_drift[b], abs(c[i]))
    height = s[HIP_Y] - s[HIP_X] * body.tan_slope
    min_hip[b] = min(min_hip[b], height)
    if height < fall_height:
        active[b] = False


@njit(cache=True)
def _push(s, n, push_steps, push_dv):
    """Every push due before step n: the x velocities (x1, x3, x6, x9, x12) of flat state s plus dv (body.push)."""
    for p in range(push_steps.shape[0]):
        if push_steps[p] == n:
            for k in range(X_COLUMNS.shape[0]):
                s[bd.N_COORDS + X_COLUMNS[k]] += push_dv[p]


@njit(cache=True)
def _before_step(body, s, anchor, trig, n, b, record_every, half_step, push_steps, push_dv, active, half_x,
                 rec_hip, rec_angles, rec_contact):
    """What both loops do before walker b's step n: record it (every ``record_every`` steps), keep its
    hip x at ``half_step``, apply the pushes due; True if it is still active and is to be stepped."""
    if n % record_every == 0:
        _record(body, s, anchor, trig, n // record_every, b, rec_hip, rec_angles, rec_contact)
    if n == half_step:
        half_x[b] = s[HIP_X]
    if not active[b]:
        return False
    _push(s, n, push_steps, push_dv)
    return True


@njit(cache=True)
def _scratch(state_size, work_size):
    """Both loops' scratch: the derivative's work, the RK4 stages (5, state), the next state, the
    constraint c (8) and the segments' sin/cos (2, 4)."""
    return np.zeros(work_size), np.empty((5, state_size)), np.empty(state_size), np.empty(8), np.empty((2, 4))


@njit(cache=True)
def run_walkers(states, anchors, u0, params, dt, use_rk4, first_step, n_steps, record_every, half_step,
                fall_height, push_steps, push_dv, active, min_hip, max_drift, half_x, rec_hip, rec_angles,
                rec_contact):
    """Advance B walkers from global step ``first_step`` by ``n_steps`` (simulate.simulate_walkers).

    ``states`` (B, N_STATE), ``anchors`` (B, 4) are updated in place. Before each global step n with
    n % record_every == 0 the walker is recorded into row n // record_every of rec_hip (·, B, 2),
    rec_angles (·, B, 4) and rec_contact (·, B, 2); before step ``half_step`` its hip x goes to
    ``half_x``. Pushes (push_steps (P,), push_dv (P,)) act just before their step. A walker whose hip
    drops below ``fall_height`` above the ground or whose state turns non-finite is frozen (``active``
    set False); ``min_hip`` and ``max_drift`` (max |c|) accumulate per step.
    """
    body = params.body
    work, stages, new, c, trig = _scratch(N_STATE, WORK_SIZE)
    for b in range(states.shape[0]):
        s, anchor = states[b], anchors[b]
        for n in range(first_step, first_step + n_steps):
            if not _before_step(body, s, anchor, trig, n, b, record_every, half_step, push_steps, push_dv, active,
                                half_x, rec_hip, rec_angles, rec_contact):
                continue
            _walker_step(s, anchor, u0[b], params, dt, use_rk4, new, stages, work)
            _accept(body, s, new, anchor, trig, c, b, fall_height, active, min_hip, max_drift)


# The PD-tracking walker of closed_loop (docs/biped.md#closed-loop): its flat state is [q (14), q̇ (14)], no neurons.
N_BODY_STATE = 2 * bd.N_COORDS
# Scratch of _tracking_derivative: sin/cos (2×4), torques (6), PD terms (4), body's.
_T_TRIG, _T_TORQUES, _T_PD, _T_BODY, TRACKING_WORK_SIZE = 0, 8, 14, 18, 18 + BODY_WORK_SIZE


@njit(cache=True)
def _tracking_derivative(s, anchors, reference, half_steps, steps_per_sample, gains, torque_matrices, body,
                         inverse_mass, dt, ds, work):
    """ds/dt of one PD-tracking walker at time half_steps · dt/2 into ``ds`` (closed_loop.pd_torques).

    The reference (T_ref, 4) is sampled every ``steps_per_sample`` body steps and linearly interpolated,
    θ̇_ref its slope on the interval (right-continuous at the samples); PD_i = Kp(θ_ref,i - θ_i) +
    Kd(θ̇_ref,i - θ̇_i), Tr_j = (torque_matrices[h] @ PD)_j with h the contact of torque j's leg
    (0 swing, 1 stance; rows 0, 2, 4 right, 1, 3, 5 left). Index arithmetic in integers, as in the torch path.
    """
    kp, kd = gains
    q, qd = s[:14], s[14:N_BODY_STATE]
    trig = work[_T_TRIG:_T_TORQUES].reshape((2, 4))
    torques, pd = work[_T_TORQUES:_T_PD], work[_T_PD:_T_BODY]
    per_sample = 2 * steps_per_sample
    k = min(half_steps // per_sample, reference.shape[0] - 2)
    w = (half_steps - k * per_sample) / per_sample
    for i in range(4):
        column = ANGLE_COLUMNS[i]
        difference = reference[k + 1, i] - reference[k, i]
        pd[i] = (kp * (reference[k, i] + w * difference - q[column])
                 + kd * (difference / (steps_per_sample * dt) - qd[column]))
    _segment_trig(q, trig)
    fg_right, fg_left = _ground_force(body, q, qd, trig, anchors, 0), _ground_force(body, q, qd, trig, anchors, 1)
    ground = (fg_right[0], fg_right[1], fg_left[0], fg_left[1])
    contact = (1 if fg_right[2] > 0 else 0, 1 if fg_left[2] > 0 else 0)
    for j in range(6):
        matrix = torque_matrices[contact[j % 2]]
        torques[j] = 0.0
        for i in range(4):
            torques[j] += matrix[j, i] * pd[i]
    body_accelerations(body, inverse_mass, q, qd, trig, ground, torques, ds[14:N_BODY_STATE], work[_T_BODY:])
    ds[:14] = qd


@njit(cache=True)
def _tracking_step(s, anchors, reference, n, steps_per_sample, gains, torque_matrices, body, inverse_mass, dt,
                   use_rk4, out, stages, work):
    """Step n of one PD-tracking walker into ``out`` (integrators.rk4_step / euler_step, through
    body.step with a controller); stages at half steps 2n, 2n+1, 2n+1, 2n+2. ``stages``: (5, N_BODY_STATE)."""
    k1, k2, k3, k4, trial = stages[0], stages[1], stages[2], stages[3], stages[4]
    args = (steps_per_sample, gains, torque_matrices, body, inverse_mass, dt)
    _tracking_derivative(s, anchors, reference, 2 * n, *args, k1, work)
    if not use_rk4:
        _axpy(out, s, dt, k1)
        return
    _axpy(trial, s, dt / 2, k1)
    _tracking_derivative(trial, anchors, reference, 2 * n + 1, *args, k2, work)
    _axpy(trial, s, dt / 2, k2)
    _tracking_derivative(trial, anchors, reference, 2 * n + 1, *args, k3, work)
    _axpy(trial, s, dt, k3)
    _tracking_derivative(trial, anchors, reference, 2 * n + 2, *args, k4, work)
    _rk4_sum(out, s, dt, k1, k2, k3, k4)


@njit(cache=True)
def run_tracking(states, anchors, references, steps_per_sample, gains, torque_matrices, body, inverse_mass, dt,
                 use_rk4, first_step, n_steps, record_every, half_step, fall_height, push_steps, push_dv, active,
                 min_hip, max_drift, half_x, rec_hip, rec_angles, rec_contact):
    """Advance B PD-tracking walkers (closed_loop.track_reference) from global step ``first_step`` by
    ``n_steps``; ``states`` (B, N_BODY_STATE), ``anchors`` (B, 4) in place, ``references`` (B, T_ref, 4).
    Recording, pushing and freezing exactly as ``run_walkers``."""
    work, stages, new, c, trig = _scratch(N_BODY_STATE, TRACKING_WORK_SIZE)
    for b in range(states.shape[0]):
        s, anchor, reference = states[b], anchors[b], references[b]
        for n in range(first_step, first_step + n_steps):
            if not _before_step(body, s, anchor, trig, n, b, record_every, half_step, push_steps, push_dv, active,
                                half_x, rec_hip, rec_angles, rec_contact):
                continue
            _tracking_step(s, anchor, reference, n, steps_per_sample, gains, torque_matrices, body, inverse_mass,
                           dt, use_rk4, new, stages, work)
            _accept(body, s, new, anchor, trig, c, b, fall_height, active, min_hip, max_drift)
