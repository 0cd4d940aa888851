"""The closed loop of docs/biped.md#closed-loop: PD-driven walkers following reference angles (biped.closed_loop)."""

import math

import pytest
import torch

from biped import body as bd
from biped.closed_loop import (drive_with_network, interpolate_reference, network_reference, torque_matrices,
                               track_reference)
from biped.simulate import simulate_walkers
from biped.control import network_inputs
from leakyrnn.network import LeakyRNN

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def cpg_angles():
    """θ1..θ4 of CPG walkers at u0 = 4.0, 5.0, 6.45, recorded at 100 Hz for 10.01 s (T = 1001)."""
    return simulate_walkers([4.0, 5.0, 6.45], 10.01, record_hz=100).angles


def test_fast_path_follows_the_torch_reference(cpg_angles):
    reference = cpg_angles[:, :2]
    for integrator, seconds in (("rk4", 0.02), ("euler", 0.01)):
        fast = track_reference(reference, 100, seconds, integrator=integrator, record_hz=1000, backend="numba")
        slow = track_reference(reference, 100, seconds, integrator=integrator, record_hz=1000, backend="torch")
        for fast_part, slow_part in zip(fast.final_state, slow.final_state):
            assert torch.allclose(fast_part, slow_part, rtol=0, atol=1e-9)
        assert torch.allclose(fast.angles, slow.angles, rtol=0, atol=1e-9)
        for name in ("tracking_error", "speed", "distance", "min_hip_height", "max_constraint_drift"):
            assert torch.allclose(getattr(fast, name), getattr(slow, name), rtol=1e-6, atol=1e-12), name


def test_segment_law_walks_the_recorded_cpg_angles(cpg_angles):
    """docs/pd_laws.md: the replay walks 10 s at about 0.94, 1.17, 1.32 m/s, tracking error 0.04-0.11 rad."""
    walk = track_reference(cpg_angles, 100, 10.0, u0=[4.0, 5.0, 6.45])
    assert not walk.fell.any() and walk.min_hip_height.min() > 0.75
    assert torch.allclose(walk.speed, torch.tensor([0.94, 1.17, 1.32], dtype=torch.float64), rtol=0.05)
    assert (walk.tracking_error > 0.03).all() and (walk.tracking_error < 0.12).all()
    assert walk.max_constraint_drift.max() < 1e-3
    assert walk.angles.shape == walk.reference.shape == (1000, 3, 4)
    assert torch.equal(walk.reference, cpg_angles[:1000])  # the samples themselves at the record times


def test_literal_law_is_flagged_without_nan(cpg_angles):
    """(4.10) as printed leaves the shank without a restoring torque: the walker falls or spins."""
    walk = track_reference(cpg_angles[:, :2], 100, 2.0, pd_law="literal")
    assert (walk.fell | (walk.tracking_error > 1.0)).all()
    for part in (walk.hip, walk.angles, walk.tracking_error, *walk.final_state):
        assert torch.isfinite(part).all()


def test_a_fallen_walker_does_not_disturb_the_batch(cpg_angles):
    good = cpg_angles[:, 1:2]
    bad = torch.full_like(good, 0.1)  # every segment pulled towards horizontal: the hip drops
    batch = track_reference(torch.cat([good, bad], dim=1), 100, 1.0)
    alone = track_reference(good, 100, 1.0)
    assert batch.fell.tolist() == [False, True] and torch.isfinite(batch.hip).all()
    assert torch.equal(batch.hip[:, 0], alone.hip[:, 0])


def test_pd_laws_give_the_spec_net_segment_torques():
    """Net moments (body.py: thigh Tr_hip + Tr_knee, shank -Tr_knee - Tr_ankle) per unit PD, right leg,
    for a leg in swing (h = 0) and in stance (h = 1)."""
    p = bd.BodyParams()
    segment = ([p.I1, 0, 0, 0], [0, 0, p.I2, 0])
    for law, swing, stance in (("segment", segment, segment),
                               ("contact", ([p.I1, 0, -p.I2, 0], [0, 0, p.I2, 0]), segment),
                               ("literal", *[([2 * p.I1, 0, -p.I2, 0], [-p.I1, 0, 0, 0])] * 2)):
        for G, (thigh, shank) in zip(torque_matrices(law, p), (swing, stance)):
            assert torch.allclose(G[0] + G[2], torch.tensor(thigh, dtype=torch.float64))
            assert torch.allclose(-G[2] - G[4], torch.tensor(shank, dtype=torch.float64))
    assert torque_matrices("contact", p)[0, 4:].abs().sum() == 0   # no ankle torque in the air


def test_reference_is_interpolated_linearly_with_its_slope():
    reference = torch.tensor([[[0.0] * 4], [[1.0] * 4], [[3.0] * 4]], dtype=torch.float64)  # (3, 1, 4)
    theta, rate = interpolate_reference(reference, 100, 1e-4, 2 * 150)  # 1.5 samples in
    assert torch.allclose(theta, torch.full((1, 4), 2.0, dtype=torch.float64))
    assert torch.allclose(rate, torch.full((1, 4), 200.0, dtype=torch.float64))
    theta, rate = interpolate_reference(reference, 100, 1e-4, 2 * 200)  # the end: last interval
    assert theta[0, 0] == 3.0 and rate[0, 0] == 200.0


def test_network_reference_slope_is_the_networks_own_derivative():
    network = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", generator=torch.Generator().manual_seed(1),
                       dtype=torch.float64)
    reference = network_reference(network, [4.0, 5.0], 0.5)
    assert reference.shape == (51, 2, 4)
    start = bd.initial_state(bd.BodyParams(), 1).q[0, list(bd.ANGLES)]
    assert torch.allclose(reference[0], start.expand(2, 4))
    y = network.states(network_inputs(torch.tensor([4.0, 5.0]), 50).double(),
                       network.initial_state(2, start)).detach()
    x = y @ network.effective_weight().T
    derivative = (-y + network.activation.function(x)) / network.effective_tau()  # I = 0 for output neurons
    slope = (reference[1:] - reference[:-1]) / network.dt
    assert torch.allclose(slope, derivative[:-1, :, network.output_slice].detach(), atol=1e-10)


def test_drive_with_network_labels_its_walkers():
    network = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64)
    walk = drive_with_network(network, [4.0, 5.0], 0.2)
    assert walk.u0.tolist() == [4.0, 5.0] and walk.pd_law == "segment"
    assert walk.hip.shape == (20, 2, 2) and torch.isfinite(walk.tracking_error).all()


def test_bad_input_is_refused(cpg_angles):
    reference = cpg_angles[:101, :1]  # covers 1 s
    bad = [dict(reference=reference[:, :, :3]), dict(reference=reference[:1]), dict(seconds=1.5),
           dict(pd_law="printed"), dict(reference_hz=30), dict(kp=-1.0), dict(kd=math.nan), dict(seconds=0),
           dict(u0=[4.0, 5.0]), dict(backend="gpu"), dict(reference=reference * math.nan)]
    for change in bad:
        arguments = {"reference": reference, "reference_hz": 100, "seconds": 1.0, **change}
        with pytest.raises(ValueError):
            track_reference(arguments.pop("reference"), arguments.pop("reference_hz"), arguments.pop("seconds"),
                            **arguments)
