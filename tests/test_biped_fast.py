"""The numba path (biped._fast) against the torch reference (biped.body), function by function,
on random states: c(q), C, the ground forces and contact, the joint forces F and q̈."""
import math

import numpy as np
import pytest
import torch

from biped import body as bd

_fast = pytest.importorskip("biped._fast")

BODIES = [bd.BodyParams(), bd.BodyParams(slope=math.radians(7), M=55.0, kg=20000.0)]


def random_states(params, batch=6, seed=0):
    """Postures near the standing start with random rates, feet pushed below the ground line and
    anchors scattered around them (so some feet press in and some are lifted clear)."""
    g = torch.Generator().manual_seed(seed)
    start = bd.initial_state(params, batch)
    q = start.q + 0.05 * torch.randn(batch, 14, generator=g, dtype=torch.float64)
    q[:, [1, 3, 6, 9, 12]] -= 0.03 * torch.rand(batch, 1, generator=g, dtype=torch.float64)
    qd = torch.randn(batch, 14, generator=g, dtype=torch.float64)
    anchors = bd.feet(params, q, qd)[0] + 0.02 * torch.randn(batch, 4, generator=g, dtype=torch.float64)
    torques = 50 * torch.randn(batch, 6, generator=g, dtype=torch.float64)
    return q, qd, anchors, torques


def joint_forces(params, q, qd, ground, torques):
    """F of M q̈ = f + Cᵀ F, C q̈ = γ, solved densely in torch."""
    inverse_mass = 1 / bd.mass_diagonal(params, q)
    C = bd.constraint_jacobian(params, q)
    f = bd.applied_forces(params, q, qd, ground, torques)
    gamma = (-bd.constraint_velocity_product(params, q, qd) - 2 * params.alpha * (C @ qd[..., None])[..., 0]
             - params.alpha ** 2 * bd.joint_constraints(params, q))
    schur = (C * inverse_mass) @ C.transpose(1, 2)
    return torch.linalg.solve(schur, gamma - ((C * inverse_mass) @ f[..., None])[..., 0])


@pytest.mark.parametrize("params", BODIES, ids=["flat", "slope-payload-stiff"])
def test_each_fast_function_equals_the_torch_one(params):
    q, qd, anchors, torques = random_states(params)
    constants, inverse_mass = _fast.pack_body(params)
    ground = bd.ground_forces(params, q, qd, anchors)
    normal = bd.normal_forces(params, ground)
    qdd = bd.accelerations(params, q, qd, ground, torques)
    F = joint_forces(params, q, qd, ground, torques)
    touching = 0
    for b in range(q.shape[0]):
        qb, qdb, ab = q[b].numpy(), qd[b].numpy(), anchors[b].numpy()
        trig = np.empty((2, 4))
        _fast._segment_trig(qb, trig)
        c = np.empty(8)
        _fast._joint_constraints(constants, qb, trig, c)
        assert np.allclose(c, bd.joint_constraints(params, q[b:b + 1])[0].numpy(), rtol=0, atol=1e-14)
        fast_ground = []
        for leg in range(2):
            fx, fy, fn = _fast._ground_force(constants, qb, qdb, trig, ab, leg)
            fast_ground += [fx, fy]
            assert fn == pytest.approx(normal[b, leg].item(), abs=1e-9)
            touching += fn > 0
        assert np.allclose(fast_ground, ground[b].numpy(), rtol=1e-12, atol=1e-9)
        work, out = np.zeros(_fast.BODY_WORK_SIZE), np.empty(14)
        _fast.body_accelerations(constants, inverse_mass, qb, qdb, trig, tuple(fast_ground), torques[b].numpy(),
                                 out, work)
        C = work[_fast._C:_fast._SCHUR].reshape(8, 14)
        assert np.allclose(C, bd.constraint_jacobian(params, q[b:b + 1])[0].numpy(), rtol=0, atol=1e-14)
        assert np.allclose(work[_fast._F_JOINT:_fast._C_POS], F[b].numpy(), rtol=1e-9, atol=1e-6)
        assert np.allclose(out, qdd[b].numpy(), rtol=1e-9, atol=1e-7)
    assert 0 < touching < 2 * q.shape[0]   # both branches of the ground model were exercised
