"""Taga's neural rhythm generator (12 Matsuoka neurons) driving the biped, docs/rhythm_generator.md.

Neuron i (1..12 in docs/rhythm_generator.md, column i-1 here):
    τ_i u̇_i = -u_i + Σ_j w_ij y_j - β v_i + u0 + Feed_i,   τ'_i v̇_i = -v_i + y_i,   y_i = max(0, u_i).
Pairs (odd flexor, even extensor): 1,2 right hip; 3,4 left hip; 5,6 right knee; 7,8 left knee;
9,10 right ankle; 11,12 left ankle. The neurons and the body are integrated together.
"""
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch

from . import body as bd
from .integrators import check_dt, integrator_step

N_NEURONS = 12


@dataclass(frozen=True)
class CPGParams:
    """Constants of the rhythm generator, all from docs/rhythm_generator.md#parameters (Taga 1991 via two public transcriptions).

    tau, tau_prime: τ = 0.05, τ' = 0.6 for neurons 1-4; τ = 0.025, τ' = 0.3 for neurons 5-12.
    beta: adaptation gain β = 2.5.
    pair_inhibition: w between the two neurons of a pair, both ways (-2).
    hip_coupling: w13 = w31 = w24 = w42 (-1).
    hip_to_lower: w6,1 = w6,2 = w10,1 = w10,2 = w8,3 = w8,4 = w12,3 = w12,4 (-1).
    feedback_gains: a1..a8 = 1.5, 1.0, 1.5, 1.5, 3.0, 1.5, 3.0, 1.5.
    torque_gains: p_hf, p_he, p_kf, p_ke, p_af, p_ae = 15, 85, 15, 15, 100, 75.
    """

    tau: tuple = (0.05,) * 4 + (0.025,) * 8
    tau_prime: tuple = (0.6,) * 4 + (0.3,) * 8
    beta: float = 2.5
    pair_inhibition: float = -2.0
    hip_coupling: float = -1.0
    hip_to_lower: float = -1.0
    feedback_gains: tuple = (1.5, 1.0, 1.5, 1.5, 3.0, 1.5, 3.0, 1.5)
    torque_gains: tuple = (15.0, 85.0, 15.0, 15.0, 100.0, 75.0)

    def weights(self) -> np.ndarray:
        """W (12, 12), W[i-1, j-1] = w_ij, the weight from neuron j to neuron i (all others 0)."""
        w = np.zeros((N_NEURONS, N_NEURONS))
        for flexor in range(0, N_NEURONS, 2):
            w[flexor, flexor + 1] = w[flexor + 1, flexor] = self.pair_inhibition
        w[0, 2] = w[2, 0] = w[1, 3] = w[3, 1] = self.hip_coupling
        for target, source in [(6, 1), (6, 2), (10, 1), (10, 2), (8, 3), (8, 4), (12, 3), (12, 4)]:
            w[target - 1, source - 1] = self.hip_to_lower
        return w


class WalkerState(NamedTuple):
    """Body state plus neuron states u, v (B, 12)."""

    body: bd.BodyState
    u: torch.Tensor
    v: torch.Tensor


def initial_state(body_params: bd.BodyParams, batch: int, dtype=torch.float64, device=None) -> WalkerState:
    """Standing start of docs/biped.md#initial-posture with u = v = 0."""
    body = bd.initial_state(body_params, batch, dtype=dtype, device=device)
    zeros = torch.zeros(batch, N_NEURONS, dtype=dtype, device=device)
    return WalkerState(body, zeros, zeros.clone())


def sensory_feedback(cpg: CPGParams, q: torch.Tensor, qd: torch.Tensor, contact: torch.Tensor) -> torch.Tensor:
    """Feed_1..Feed_12 (B, 12), docs/rhythm_generator.md#feedback, with hR, hL = contact[:, 0], contact[:, 1]."""
    a1, a2, a3, a4, a5, a6, a7, a8 = cpg.feedback_gains
    half_pi = math.pi / 2
    th1, th2 = q[:, bd.RIGHT.thigh_angle], q[:, bd.LEFT.thigh_angle]    # x5, x8
    th3, th4 = q[:, bd.RIGHT.shank_angle], q[:, bd.LEFT.shank_angle]    # x11, x14
    th3_rate, th4_rate = qd[:, bd.RIGHT.shank_angle], qd[:, bd.LEFT.shank_angle]
    h_right, h_left = contact[:, 0], contact[:, 1]
    feed1 = a1 * (th1 - half_pi) - a2 * (th2 - half_pi) + a3 * (th3 - half_pi) * h_right + a4 * h_left
    feed3 = a1 * (th2 - half_pi) - a2 * (th1 - half_pi) + a3 * (th4 - half_pi) * h_left + a4 * h_right
    feed5 = a5 * (half_pi - th4) * h_left
    feed7 = a5 * (half_pi - th3) * h_right
    feed9 = a6 * (half_pi - th3) * h_right + a7 * (half_pi - th4) * h_left - a8 * th3_rate * h_right
    feed11 = a6 * (half_pi - th4) * h_left + a7 * (half_pi - th3) * h_right - a8 * th4_rate * h_left
    flexors = torch.stack([feed1, feed3, feed5, feed7, feed9, feed11], dim=-1)
    return torch.stack([flexors, -flexors], dim=-1).reshape(q.shape[0], N_NEURONS)   # Feed_{2k} = -Feed_{2k-1}


def neuron_derivative(cpg: CPGParams, u: torch.Tensor, v: torch.Tensor, u0: torch.Tensor, feed: torch.Tensor):
    """(u̇, v̇) (B, 12): τ u̇ = -u + W y - β v + u0 + Feed, τ' v̇ = -v + y, y = max(0, u)."""
    y = bd.ramp(u)
    weights = torch.as_tensor(cpg.weights(), dtype=u.dtype, device=u.device)
    tau = torch.as_tensor(cpg.tau, dtype=u.dtype, device=u.device)
    tau_prime = torch.as_tensor(cpg.tau_prime, dtype=u.dtype, device=u.device)
    u_rate = (-u + y @ weights.T - cpg.beta * v + u0.unsqueeze(-1) + feed) / tau
    v_rate = (-v + y) / tau_prime
    return u_rate, v_rate


def joint_torques(cpg: CPGParams, u: torch.Tensor, contact: torch.Tensor) -> torch.Tensor:
    """Tr1..Tr6 (B, 6) from the neuron outputs y = max(0, u), docs/rhythm_generator.md#torques; ankles only on contact."""
    p_hf, p_he, p_kf, p_ke, p_af, p_ae = cpg.torque_gains
    y = bd.ramp(u)
    return torch.stack([p_he * y[:, 1] - p_hf * y[:, 0],
                        p_he * y[:, 3] - p_hf * y[:, 2],
                        p_ke * y[:, 5] - p_kf * y[:, 4],
                        p_ke * y[:, 7] - p_kf * y[:, 6],
                        (p_ae * y[:, 9] - p_af * y[:, 8]) * contact[:, 0],
                        (p_ae * y[:, 11] - p_af * y[:, 10]) * contact[:, 1]], dim=-1)


def walker_derivative(body_params: bd.BodyParams, cpg: CPGParams, q, qd, u, v, anchors, u0):
    """(q̇, q̈, u̇, v̇) of the coupled body + rhythm generator, contact read from the ground forces."""
    ground = bd.ground_forces(body_params, q, qd, anchors)
    contact = bd.contact_flags(body_params, ground)
    u_rate, v_rate = neuron_derivative(cpg, u, v, u0, sensory_feedback(cpg, q, qd, contact))
    qdd = bd.accelerations(body_params, q, qd, ground, joint_torques(cpg, u, contact))
    return qd, qdd, u_rate, v_rate


def walker_step(body_params: bd.BodyParams, cpg: CPGParams, state: WalkerState, u0: torch.Tensor,
                dt: float = 1e-4, integrator: str = "rk4") -> WalkerState:
    """One step of body and neurons together (docs/biped.md#integrators: RK4 at 1e-4 s); anchors updated after it.

    ``u0`` is a (B,) tensor: each walker has its own tonic input.
    """
    dt = check_dt(dt)
    anchors = state.body.anchors

    def derivative(t, y):
        return walker_derivative(body_params, cpg, *y, anchors, u0)

    y = (state.body.q, state.body.qd, state.u, state.v)
    q, qd, u, v = integrator_step(integrator, derivative, 0.0, y, dt)
    return WalkerState(bd.BodyState(q, qd, bd.update_anchors(body_params, q, anchors)), u, v)
