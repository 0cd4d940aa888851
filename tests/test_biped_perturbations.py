"""Perturbations of the biped (pushes, slopes, payloads, ground stiffness) and the contact PD law,
each checked against what physics says it must do, and the numba path against the torch one."""
import math

import pytest
import torch

from biped import body as bd
from biped import simulate as sim
from biped.closed_loop import pd_torques, torque_matrices, track_reference
from biped.simulate import simulate_walkers

P = bd.BodyParams()
TOTAL_MASS = P.M + 2 * P.m1 + 2 * P.m2
X_MASSES = torch.tensor([P.M, P.m1, P.m2, P.m1, P.m2], dtype=torch.float64)  # of x1, x3, x9, x6, x12
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def horizontal_momentum(params, qd):
    masses = X_MASSES.clone()
    masses[0] = params.M
    return (qd[:, list(bd.X_COORDS)] * masses).sum(dim=1)


def test_push_changes_the_momentum_by_total_mass_times_dv_and_keeps_the_joints():
    g = torch.Generator().manual_seed(1)
    state = bd.initial_state(P, 3)
    q = state.q + 0.01 * torch.randn(3, 14, generator=g, dtype=torch.float64)
    state = bd.BodyState(q, torch.randn(3, 14, generator=g, dtype=torch.float64), state.anchors)
    dv = torch.tensor([-2.5, 0.0, 1.0], dtype=torch.float64)
    pushed = bd.push(state, dv)
    jump = horizontal_momentum(P, pushed.qd) - horizontal_momentum(P, state.qd)
    assert torch.allclose(jump, TOTAL_MASS * dv, rtol=0, atol=1e-12)
    C = bd.constraint_jacobian(P, q)
    assert torch.allclose(C @ pushed.qd[..., None], C @ state.qd[..., None], rtol=0, atol=1e-12)
    assert torch.equal(pushed.qd[:, list(bd.ANGLES)], state.qd[:, list(bd.ANGLES)])


def test_a_push_in_the_loop_is_the_only_horizontal_impulse_in_free_flight():
    """In the air no horizontal force acts from outside (torques and joint forces are internal to the
    momentum balance), so P_x after the run is exactly M_total · DV."""
    start = bd.initial_state(P, 2, hip_height=3.0)
    torques = torch.tensor([[20.0, -10.0, 5.0, 3.0, -7.0, 2.0]] * 2, dtype=torch.float64)

    def advance(n, state):
        return bd.step(P, state, torques, 1e-4)

    final = sim.run_torch(start, advance, P, 20, 10, 0.6, None, pushes=[(10, 1.3)])[0]
    expected = torch.full((2,), TOTAL_MASS * 1.3, dtype=torch.float64)
    assert torch.allclose(horizontal_momentum(P, final.qd), expected, rtol=0, atol=1e-9)


def test_on_a_slope_gravity_pulls_the_body_down_it():
    """At rest with both feet pressed into a 10° slope along its normal (anchors on the line straight
    above them), the ground pushes only along the normal: the centre of mass accelerates down the
    slope at exactly g sin(slope), and into it by g cos(slope) less what the springs carry."""
    slope = bd.BodyParams(slope=math.radians(10))
    (tx, ty), (nx, ny) = bd.ground_frame(slope)
    state = bd.initial_state(slope, 1)
    normal = torch.tensor([nx, ny], dtype=torch.float64)
    feet, _ = bd.feet(slope, state.q, state.qd)
    heights = feet.reshape(2, 2) @ normal                      # each foot's distance from the line
    q = state.q.clone()
    q[:, [0, 1, 2, 3, 5, 6, 8, 9, 11, 12]] -= (heights.max() + 1e-3) * normal.repeat(5)
    feet, _ = bd.feet(slope, q, state.qd)
    depths = -(feet.reshape(2, 2) @ normal)
    assert (depths >= 1e-3 - 1e-12).all()
    anchors = feet + (depths[:, None] * normal).reshape(1, 4)
    ground = bd.ground_forces(slope, q, state.qd, anchors)
    assert (bd.contact_flags(slope, ground) == 1).all()
    assert torch.allclose(tx * ground[:, 0::2] + ty * ground[:, 1::2], torch.zeros(1, 2, dtype=torch.float64),
                          atol=1e-9)
    qdd = bd.accelerations(slope, q, state.qd, ground, torch.zeros(1, 6, dtype=torch.float64))
    masses = torch.tensor([P.M, P.m1, P.m1, P.m2, P.m2], dtype=torch.float64)
    points = qdd[:, [0, 1, 2, 3, 5, 6, 8, 9, 11, 12]].reshape(1, 5, 2)
    com_acceleration = (masses[:, None] * points).sum(1)[0] / masses.sum()
    assert (tx * com_acceleration[0] + ty * com_acceleration[1]).item() == pytest.approx(
        -P.g * math.sin(slope.slope), rel=1e-6)
    into = nx * com_acceleration[0] + ny * com_acceleration[1]
    carried = (P.kg * depths.sum()).item() / masses.sum().item()
    assert into.item() == pytest.approx(carried - P.g * math.cos(slope.slope), rel=1e-6)


def test_the_slope_line_decides_contact():
    """A foot 1 cm under the line y = x tan 20° touches; 1 cm over it does not, though below y = 0."""
    slope = bd.BodyParams(slope=math.radians(20))
    state = bd.initial_state(slope, 1)
    for depth, expected in ((0.01, 1.0), (-0.01, 0.0)):
        feet, _ = bd.feet(slope, state.q, state.qd)
        left_x, left_y = feet[0, 2], feet[0, 3]                # the left foot starts behind, x < 0
        shift = bd.ground_height(slope, left_x) - depth / math.cos(slope.slope) - left_y
        moved = state.q.clone()
        moved[:, [1, 3, 6, 9, 12]] += shift
        feet, _ = bd.feet(slope, moved, state.qd)
        assert feet[0, 3] < 0
        _, (nx, ny) = bd.ground_frame(slope)
        anchors = feet + depth * torch.tensor([0.0, 0.0, nx, ny], dtype=torch.float64)   # on the line
        ground = bd.ground_forces(slope, moved, state.qd, anchors)
        assert bd.contact_flags(slope, ground)[0, 1].item() == expected


def test_a_payload_raises_the_weight_on_the_ground():
    """Standing still, the posture held by the PD law for 0.6 s, the feet carry the whole weight."""
    loads = {}
    for payload in (0.0, 20.0):
        heavier = bd.BodyParams(M=P.M + payload)
        start = bd.initial_state(heavier, 1)
        reference = start.q[:, list(bd.ANGLES)].expand(10, 1, 4).contiguous()
        walk = track_reference(reference, 10, 0.6, body=heavier)
        assert not walk.fell.any()
        final = walk.final_state
        loads[payload] = bd.ground_forces(heavier, final.q, final.qd, final.anchors)[:, 1::2].sum().item()
        assert loads[payload] == pytest.approx((TOTAL_MASS + payload) * P.g, rel=0.03)
    assert loads[20.0] - loads[0.0] == pytest.approx(20 * P.g, rel=0.1)


def test_contact_law_gives_no_ankle_torque_in_the_air():
    g = torch.Generator().manual_seed(0)
    q, qd, theta, rate = (torch.randn(4, n, generator=g, dtype=torch.float64) for n in (14, 14, 4, 4))
    contact = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]], dtype=torch.float64)
    contact_law = pd_torques(q, qd, theta, rate, torque_matrices("contact"), contact)
    segment_law = pd_torques(q, qd, theta, rate, torque_matrices("segment"), contact)
    air = contact[:, [0, 1]] == 0
    assert (contact_law[:, 4:6][air] == 0).all() and (segment_law[:, 4:6][air] != 0).all()
    assert torch.equal(contact_law[:, 4:6][~air], segment_law[:, 4:6][~air])        # stance: the segment law
    assert torch.allclose(contact_law[:, 2:4][air], segment_law[:, 4:6][air])      # swing: the knee takes it
    assert (contact_law[:, 2:4][~air] == 0).all()


PERTURBED = bd.BodyParams(M=P.M + 5.0, kg=20000.0, slope=math.radians(3))


def test_fast_path_honours_the_perturbations_cpg():
    kwargs = dict(body=PERTURBED, pushes=[(0.03, -1.5)], record_hz=1000)
    fast = simulate_walkers([4.0, 6.0], 0.06, backend="numba", **kwargs)
    slow = simulate_walkers([4.0, 6.0], 0.06, backend="torch", **kwargs)
    for fast_part, slow_part in zip(fast.final_state.body + fast.final_state[1:],
                                    slow.final_state.body + slow.final_state[1:]):
        assert torch.allclose(fast_part, slow_part, rtol=0, atol=1e-9)
    assert torch.equal(fast.contact, slow.contact) and fast.contact.any()
    plain = simulate_walkers([4.0, 6.0], 0.06, backend="numba", record_hz=1000)
    assert not torch.allclose(plain.final_state.body.qd, fast.final_state.body.qd, atol=0.1)


def test_fast_path_honours_the_perturbations_and_the_contact_law():
    start = bd.initial_state(PERTURBED, 2)
    reference = start.q[:, list(bd.ANGLES)].expand(10, 2, 4) + torch.linspace(0, 0.3, 10)[:, None, None]
    kwargs = dict(body=PERTURBED, pushes=[(0.02, 2.0)], record_hz=1000, pd_law="contact")
    fast = track_reference(reference.contiguous(), 100, 0.06, backend="numba", **kwargs)
    slow = track_reference(reference.contiguous(), 100, 0.06, backend="torch", **kwargs)
    for fast_part, slow_part in zip(fast.final_state, slow.final_state):
        assert torch.allclose(fast_part, slow_part, rtol=0, atol=1e-9)
    assert torch.equal(fast.contact, slow.contact)
    assert fast.contact.any() and not fast.contact.all()  # both phases of the law were used


def test_bad_perturbations_are_refused():
    with pytest.raises(ValueError, match="outside the walk"):
        simulate_walkers([5.0], 0.01, pushes=[(0.01, 1.0)])
    with pytest.raises(ValueError, match="outside the walk"):
        track_reference(torch.zeros(3, 1, 4), 100, 0.01, pushes=[(-0.001, 1.0)])
    with pytest.raises(ValueError, match="finite"):
        simulate_walkers([5.0], 0.01, pushes=[(0.0, math.inf)])


def test_robustness_bench_tabulates_and_plots(tmp_path):
    from thesis import robustness
    from leakyrnn.network import LeakyRNN
    network = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64)
    scenarios = [("kick", [(0.01, 1.0)], {}), ("slope", [], {"slope": math.radians(3)})]
    rows = robustness.run_scenarios({"network": network}, [5.0], ["segment"], 0.05, scenarios)
    assert [(row["scenario"], row["controller"]) for row in rows] == [
        ("kick", "CPG"), ("kick", "network, segment"), ("slope", "CPG"), ("slope", "network, segment")]
    table = robustness.markdown_table(rows).splitlines()
    assert len(table) == 4 and table[2].startswith("| kick |") and table[0].count("|") == 4
    assert robustness.fall_counts(rows) == "falls: CPG 0 of 2; network, segment 0 of 2"
    robustness.plot(rows, tmp_path / "robustness.png")
    assert (tmp_path / "robustness.png").stat().st_size > 0


def test_robustness_bench_sets_networks_side_by_side(tmp_path, capsys):
    from thesis import robustness
    from leakyrnn.network import LeakyRNN
    old = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64)
    new = LeakyRNN(2, 10, 4, dt=0.01, activation="relu", dtype=torch.float64,
                   generator=torch.Generator().manual_seed(1))
    scenarios = [("nominal", [], {}), ("no ground", [], {"kg": 1.0, "bg": 1.0})]  # everyone sinks and falls
    rows = robustness.run_scenarios({"old": old, "new": new}, [4.5, 5.5], ["segment", "contact"], 0.5, scenarios)
    controllers = ["CPG", "old, segment", "old, contact", "new, segment", "new, contact"]
    assert list(dict.fromkeys(row["controller"] for row in rows)) == controllers
    alone = robustness.run_scenarios({"network": new}, [4.5, 5.5], ["contact"], 0.5, scenarios)
    assert ([row["distance"] for row in rows if row["controller"] == "new, contact"]
            == [row["distance"] for row in alone if row["controller"] == "network, contact"])
    assert robustness.fall_counts(rows) == "falls: " + "; ".join(f"{c} 2 of 4" for c in controllers)
    assert robustness.markdown_table(rows).splitlines()[0].count("|") == 1 + 2 * len(controllers) + 1
    with pytest.raises(SystemExit) as exit:
        robustness.main(["--checkpoint", "a.pt", "a.pt", "--out", str(tmp_path)])
    assert exit.value.code == 2 and "a.pt is given twice" in capsys.readouterr().err
