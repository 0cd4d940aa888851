"""The biped body of docs/biped.md: parameters, kinematics, constraint forces, ground, integrators."""
import math

import pytest
import torch

from biped import body as bd
from biped.integrators import check_integrator, rk4_step, euler_step

P = bd.BodyParams()
pytestmark = [pytest.mark.filterwarnings("ignore::DeprecationWarning"),  # torch.func internals
              pytest.mark.usefixtures("one_torch_thread")]


def segment_masses():
    return torch.tensor([P.M, P.m1, P.m1, P.m2, P.m2], dtype=torch.float64)


def centre_of_mass(x: torch.Tensor) -> torch.Tensor:
    """Centre of mass (B, 2) from q (or q̇, q̈): hip, thighs, shanks weighted by mass."""
    points = x[:, [0, 1, 2, 3, 5, 6, 8, 9, 11, 12]].reshape(-1, 5, 2)
    m = segment_masses()
    return (m[:, None] * points).sum(1) / m.sum()


def high_state(batch=3, seed=0):
    """A posture 5 m up (no ground contact), angles and velocities perturbed at random (joints need not hold)."""
    g = torch.Generator().manual_seed(seed)
    state = bd.initial_state(P, batch, hip_height=5.0)
    q = state.q.clone()
    q[:, list(bd.ANGLES)] += 0.3 * torch.randn(batch, 4, generator=g, dtype=torch.float64)
    return q, torch.randn(batch, 14, generator=g, dtype=torch.float64), state.anchors


def test_parameters_are_appendix_a():
    assert (P.M, P.m1, P.m2, P.l1, P.l2) == (48, 7, 4, 0.5, 0.6)
    assert (P.b1, P.b2, P.bk, P.kk, P.kg, P.bg, P.g, P.alpha) == (10, 10, 1000, 10000, 10000, 1000, 9.8, 50)
    assert P.I1 == pytest.approx(7 * 0.25 / 12) and P.I2 == pytest.approx(4 * 0.36 / 12)
    with pytest.raises(Exception):
        P.M = 1.0  # frozen


def test_initial_posture_satisfies_constraints_and_feet_are_just_above_ground():
    state = bd.initial_state(P, 2)
    q = state.q
    assert q[0, 1] == 1.09 and q[0, 4] == q[0, 10] == 0.45 * math.pi and q[0, 7] == q[0, 13] == 0.57 * math.pi
    assert bd.joint_constraints(P, q).abs().max() < 1e-15
    feet, _ = bd.feet(P, q, state.qd)
    assert ((feet[:, 1::2] > 0) & (feet[:, 1::2] < 0.02)).all()
    assert torch.equal(state.anchors, feet)


def test_jacobian_and_velocity_product_match_autograd():
    q, qd, _ = high_state()
    jac = torch.func.vmap(torch.func.jacrev(lambda x: bd.joint_constraints(P, x[None])[0]))(q)
    assert torch.allclose(bd.constraint_jacobian(P, q), jac, atol=1e-14)
    # Ċ q̇ = d/dε [C(q + ε q̇)] q̇ at ε = 0.
    _, c_dot = torch.func.jvp(lambda x: bd.constraint_jacobian(P, x), (q,), (qd,))
    assert torch.allclose(bd.constraint_velocity_product(P, q, qd), (c_dot @ qd[..., None])[..., 0], atol=1e-12)


def test_free_flight_centre_of_mass_falls_at_exactly_g():
    q, qd, anchors = high_state()
    torques = 50 * torch.randn(3, 6, dtype=torch.float64)
    for tr in (torch.zeros(3, 6, dtype=torch.float64), torques):
        com_acceleration = centre_of_mass(bd.body_derivative(P, q, qd, anchors, tr))
        assert torch.allclose(com_acceleration, torch.tensor([0.0, -P.g], dtype=torch.float64), atol=1e-10)


def test_free_flight_integrated_velocity_of_centre_of_mass():
    state = bd.initial_state(P, 2, hip_height=5.0)
    steps, dt = 200, 1e-4
    for integrator in ("rk4", "euler"):
        s = state
        for n in range(steps):
            s = bd.step(P, s, torch.zeros(2, 6, dtype=torch.float64), dt, n * dt, integrator)
        com_velocity = centre_of_mass(s.qd)
        assert torch.allclose(com_velocity, torch.tensor([0.0, -P.g * steps * dt], dtype=torch.float64), atol=1e-10)


def test_constraint_forces_hold_the_joints():
    q, qd, anchors = high_state()
    qdd = bd.body_derivative(P, q, qd, anchors, torch.zeros(3, 6, dtype=torch.float64))
    C = bd.constraint_jacobian(P, q)
    gamma = (-bd.constraint_velocity_product(P, q, qd) - 2 * P.alpha * (C @ qd[..., None])[..., 0]
             - P.alpha ** 2 * bd.joint_constraints(P, q))
    assert torch.allclose((C @ qdd[..., None])[..., 0], gamma, atol=1e-9)


def test_ground_force_only_below_ground_and_anchor_frozen_there():
    state = bd.initial_state(P, 1)
    q = state.q.clone()
    q[:, [1, 3, 6, 9, 12]] -= 0.02  # sink the whole body 2 cm: both feet below ground
    qd = torch.zeros_like(q)
    qd[:, [9, 12]] = -0.1           # shanks moving down
    ground = bd.ground_forces(P, q, qd, state.anchors)
    feet, _ = bd.feet(P, q, qd)
    expected_fy = -P.kg * (feet[:, 1::2] - state.anchors[:, 1::2]) + P.bg * 0.1
    assert torch.allclose(ground[:, 1::2], expected_fy) and (ground[:, 1::2] > 0).all()
    assert torch.equal(bd.contact_flags(P, ground), torch.ones(1, 2, dtype=torch.float64))
    assert torch.equal(bd.update_anchors(P, q, state.anchors), state.anchors)          # frozen below
    assert torch.equal(bd.ground_forces(P, state.q, qd, state.anchors), torch.zeros(1, 4, dtype=torch.float64))
    moved = state.q.clone()
    moved[:, [0, 2, 5, 8, 11]] += 0.1
    assert torch.allclose(bd.update_anchors(P, moved, state.anchors)[:, ::2], state.anchors[:, ::2] + 0.1)


def test_step_function_is_strict():
    x = torch.tensor([-1.0, 0.0, 1e-300, 2.0], dtype=torch.float64)
    assert bd.step_function(x).tolist() == [0.0, 0.0, 1.0, 1.0]
    assert bd.ramp(x).tolist() == [0.0, 0.0, 1e-300, 2.0]


def test_controller_callable_matches_constant_torques():
    state = bd.initial_state(P, 2)
    torques = torch.tensor([[1.0, -2.0, 3.0, 0.5, -1.0, 2.0]] * 2, dtype=torch.float64)
    seen = []

    def controller(t, q, qd):
        seen.append(t)
        return torques

    by_tensor = bd.step(P, state, torques, 1e-4, 0.5)
    by_callable = bd.step(P, state, controller, 1e-4, 0.5)
    assert all(torch.equal(a, b) for a, b in zip(by_tensor, by_callable))
    assert seen == [0.5, 0.5 + 0.5e-4, 0.5 + 0.5e-4, 0.5 + 1e-4]


def test_integrators_on_a_known_ode():
    # y' = -y: RK4 error O(dt^5) per step, Euler is exactly (1 - dt).
    y = (torch.ones(1, dtype=torch.float64),)
    assert rk4_step(lambda t, y: (-y[0],), 0.0, y, 0.1)[0].item() == pytest.approx(math.exp(-0.1), abs=1e-7)
    assert euler_step(lambda t, y: (-y[0],), 0.0, y, 0.1)[0].item() == pytest.approx(0.9)


def test_bad_input_is_refused():
    state = bd.initial_state(P, 1)
    zeros = torch.zeros(1, 6, dtype=torch.float64)
    with pytest.raises(ValueError, match="integrator"):
        check_integrator("leapfrog")
    with pytest.raises(ValueError, match="integrator"):
        bd.step(P, state, zeros, 1e-4, integrator="rk45")
    for dt in (0.0, -1e-4, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="dt"):
            bd.step(P, state, zeros, dt)
    with pytest.raises(ValueError, match="batch"):
        bd.initial_state(P, 0)
