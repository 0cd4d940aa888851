"""Taga's rhythm generator walking the biped (docs/rhythm_generator.md), both backends, and the simulation recorder."""
import math

import pytest
import torch

from biped import body as bd
from biped import cpg as cp
from biped.simulate import simulate_walkers

BODY, CPG = bd.BodyParams(), cp.CPGParams()
pytestmark = [pytest.mark.filterwarnings("ignore::DeprecationWarning"), pytest.mark.usefixtures("one_torch_thread")]


@pytest.fixture(scope="module")
def ten_second_walk():
    return simulate_walkers([4.0, 5.0, 6.45], seconds=10.0)


def test_weights_are_the_spec_connections():
    w = CPG.weights()
    assert (w != 0).sum() == 12 + 4 + 8
    for flexor in range(0, 12, 2):
        assert w[flexor, flexor + 1] == w[flexor + 1, flexor] == -2
    for i, j in [(1, 3), (3, 1), (2, 4), (4, 2), (6, 1), (6, 2), (10, 1), (10, 2), (8, 3), (8, 4), (12, 3), (12, 4)]:
        assert w[i - 1, j - 1] == -1


def test_feedback_reads_minus_a4_for_extensors_and_mirrors_the_legs():
    q = bd.initial_state(BODY, 1).q
    qd = torch.zeros_like(q)
    feed = cp.sensory_feedback(CPG, q, qd, torch.tensor([[0.0, 1.0]], dtype=torch.float64))
    a = CPG.feedback_gains
    assert torch.equal(feed[:, 1::2], -feed[:, 0::2])
    expected_feed1 = a[0] * (0.45 * math.pi - math.pi / 2) - a[1] * (0.57 * math.pi - math.pi / 2) + a[3]
    assert feed[0, 0].item() == pytest.approx(expected_feed1)
    assert feed[0, 1].item() == pytest.approx(-expected_feed1)       # Feed2 = -Feed1: -a4 hL
    assert feed[0, 6].item() == 0.0 and feed[0, 4].item() == pytest.approx(a[4] * (math.pi / 2 - 0.57 * math.pi))


def test_ankle_torques_need_contact():
    u = torch.arange(1.0, 13.0, dtype=torch.float64)[None]
    tr = cp.joint_torques(CPG, u, torch.tensor([[0.0, 0.0]], dtype=torch.float64))
    assert tr[0, 4] == tr[0, 5] == 0 and tr[0, 0].item() == 85 * 2 - 15 * 1


def test_fast_path_follows_the_torch_reference():
    """Touchdown (right foot) comes at 0.022 s (rk4) and 0.017 s (euler): the runs go on about 175 and 125 steps in contact."""
    u0 = torch.tensor([4.0, 5.0, 6.45], dtype=torch.float64)
    for integrator, seconds in (("rk4", 0.04), ("euler", 0.03)):
        fast = simulate_walkers(u0, seconds, integrator=integrator, record_hz=1000, backend="numba")
        reference = simulate_walkers(u0, seconds, integrator=integrator, record_hz=1000, backend="torch")
        for fast_part, reference_part in zip(fast.final_state.body + fast.final_state[1:],
                                             reference.final_state.body + reference.final_state[1:]):
            assert torch.allclose(fast_part, reference_part, rtol=0, atol=1e-9)
        assert torch.allclose(fast.angles, reference.angles, rtol=0, atol=1e-9)
        assert torch.equal(fast.contact, reference.contact)
        assert fast.contact.any()  # the run covered touchdown
        for name in ("speed", "distance", "min_hip_height", "max_constraint_drift"):
            assert torch.allclose(getattr(fast, name), getattr(reference, name), rtol=1e-6, atol=1e-12), name


def test_gradients_flow_through_the_torch_reference():
    def hip_x_after(u0, steps=20):
        state = cp.initial_state(BODY, 1)
        for _ in range(steps):
            state = cp.walker_step(BODY, CPG, state, u0)
        return state.body.q[0, bd.HIP_X]

    u0 = torch.tensor([5.0], dtype=torch.float64, requires_grad=True)
    (gradient,) = torch.autograd.grad(hip_x_after(u0), u0)
    with torch.no_grad():
        h = 1e-4
        difference = (hip_x_after(u0 + h) - hip_x_after(u0 - h)) / (2 * h)
    assert gradient.item() != 0 and gradient.item() == pytest.approx(difference.item(), rel=1e-5)


def test_walks_ten_seconds_at_the_spec_speeds(ten_second_walk):
    walk = ten_second_walk
    assert not walk.fell.any()
    assert (walk.min_hip_height > 0.8).all()
    expected = torch.tensor([1.00, 1.24, 1.43], dtype=torch.float64)
    assert torch.allclose(walk.speed, expected, rtol=0.03), walk.speed
    assert (walk.max_constraint_drift < 1e-3).all()
    assert (walk.distance > 9).all()


def test_recording_layout(ten_second_walk):
    walk = ten_second_walk
    assert walk.hip.shape == (1000, 3, 2) and walk.angles.shape == (1000, 3, 4) and walk.contact.shape == (1000, 3, 2)
    assert walk.angles.dtype == torch.float64 and walk.contact.dtype == torch.bool
    assert walk.time[1].item() == pytest.approx(0.01) and walk.time[0] == 0
    assert walk.angles[0, 0].tolist() == pytest.approx([0.45 * math.pi, 0.57 * math.pi, 0.45 * math.pi, 0.57 * math.pi])
    assert walk.hip[0, 0, 1] == 1.09
    both_feet_off = ~walk.contact[100:].any(dim=-1)
    assert walk.contact[100:].float().mean() > 0.4 and not both_feet_off.all()


def test_batch_members_do_not_interact_and_a_fall_is_flagged_without_nan():
    together = simulate_walkers([5.0, 2.0], seconds=3.0)
    alone = simulate_walkers([5.0], seconds=3.0)
    assert torch.equal(together.angles[:, :1], alone.angles)
    assert together.fell.tolist() == [False, True]
    assert together.min_hip_height[1] < 0.6
    assert torch.isfinite(together.angles).all() and torch.isfinite(together.speed).all()


def test_progress_reports_every_chunk_up_to_the_end():
    for backend, seconds, expected in (("numba", 0.25, [(1000, 2500), (2000, 2500), (2500, 2500)]),
                                       ("torch", 0.02, [(200, 200)])):
        calls = []
        simulate_walkers([5.0], seconds, backend=backend, progress=lambda done, total: calls.append((done, total)))
        assert calls == expected, backend


def test_bad_input_is_refused():
    for u0 in ([float("nan")], [4.0, float("inf")], [], [[4.0]]):
        with pytest.raises(ValueError, match="u0"):
            simulate_walkers(u0, 0.01)
    for seconds in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="seconds"):
            simulate_walkers([5.0], seconds)
    with pytest.raises(ValueError, match="integrator"):
        simulate_walkers([5.0], 0.01, integrator="midpoint")
    with pytest.raises(ValueError, match="backend"):
        simulate_walkers([5.0], 0.01, backend="jax")
    with pytest.raises(ValueError, match="record_hz"):
        simulate_walkers([5.0], 0.01, record_hz=300)
    with pytest.raises(ValueError, match="dt"):
        simulate_walkers([5.0], 0.01, dt=0)
    with pytest.raises(ValueError, match="dt"):
        cp.walker_step(BODY, CPG, cp.initial_state(BODY, 1), torch.ones(1, dtype=torch.float64), dt=-1.0)
