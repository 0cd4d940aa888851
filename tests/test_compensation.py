"""PD-compensated targets (biped.compensation, docs/pd_laws.md#compensated-targets): through the segment law
they give each segment the CPG's own moment, so the PD walker walks the CPG's walk."""
import math

import pytest
import torch

from biped import body as bd
from biped import cpg as cp
from biped.closed_loop import track_reference
from biped.control import KD, KP
from biped.compensation import MomentRecorder, compensation, segment_moments
from biped.data import walking_data
from biped.simulate import simulate_walkers


def test_compensation_solves_its_equation_for_a_held_term():
    """Kd ė + Kp e = a with a constant and e(0) = 0: e(t) = a / Kp (1 − exp(−Kp t / Kd)), exactly."""
    a = torch.tensor([[[700.0, -350.0, 0.0, 1400.0]]], dtype=torch.float64).expand(50, 1, 4).contiguous()
    e = compensation(a, 1e-3, KP, KD)
    t = torch.arange(50, dtype=torch.float64)[:, None, None] * 1e-3
    torch.testing.assert_close(e, a / KP * (1 - torch.exp(-KP * t / KD)), rtol=1e-12, atol=1e-15)


def test_segment_moments_are_the_torques_in_the_equations_of_motion():
    body = bd.BodyParams()
    generator = torch.Generator().manual_seed(0)
    state = bd.initial_state(body, 3)
    torques = torch.randn(3, 6, dtype=torch.float64, generator=generator) * 50
    ground = torch.zeros(3, 4, dtype=torch.float64)
    change = (bd.applied_forces(body, state.q, state.qd, ground, torques)
              - bd.applied_forces(body, state.q, state.qd, ground, torch.zeros_like(torques)))
    torch.testing.assert_close(segment_moments(torques), change[:, list(bd.ANGLES)], rtol=1e-12, atol=1e-12)
    assert change[:, [i for i in range(14) if i not in bd.ANGLES]].abs().max() == 0


@pytest.mark.parametrize("backend", ["numba", "torch"])
def test_observe_sees_the_start_and_every_step(backend):
    seen = []
    walk = simulate_walkers([4.5, 6.0], 0.002, record_hz=10_000, backend=backend,
                            observe=lambda state: seen.append(state.body.q.clone()))
    assert len(seen) == 21                                       # before step 0 and after each of 20
    torch.testing.assert_close(seen[0], cp.initial_state(bd.BodyParams(), 2).body.q)
    torch.testing.assert_close(seen[-1], walk.final_state.body.q, rtol=0, atol=0)
    angles = torch.stack(seen[:-1])[..., list(bd.ANGLES)]
    torch.testing.assert_close(angles, walk.angles, rtol=0, atol=0)


def test_both_backends_record_the_same_moments():
    moments = []
    for backend in ("numba", "torch"):
        recorder = MomentRecorder(bd.BodyParams(), cp.CPGParams())
        simulate_walkers([5.0], 0.003, backend=backend, observe=recorder)
        moments.append(recorder.pd_terms())
    torch.testing.assert_close(moments[0], moments[1], rtol=1e-9, atol=1e-9)


def test_the_compensated_reference_walks_the_cpg_walk():
    """Followed through the segment law at the body's rate, θ + e keeps the walker within 0.01 rad of the
    CPG's angles over 0.3 s of the start; the angles θ alone let it lag by more than 0.05 rad."""
    recorder = MomentRecorder(bd.BodyParams(), cp.CPGParams())
    cpg = simulate_walkers([5.0], 0.3, record_hz=10_000, observe=recorder)
    e = compensation(recorder.pd_terms(), 1e-4, KP, KD)[:-1]
    deviation = {}
    for name, reference in (("angles", cpg.angles), ("compensated", cpg.angles + e)):
        reference = torch.cat([reference, reference[-1:]])       # the reference must reach the end
        walk = track_reference(reference, 10_000, 0.3, record_hz=10_000)
        deviation[name] = (walk.angles - cpg.angles).abs().max().item()
    assert deviation["compensated"] < 0.01 < 0.05 < deviation["angles"], deviation


def test_compensated_data_start_at_the_angles_and_differ_after(tmp_path):
    options = dict(seconds=0.05, train_u0=(4.0,), test_u0=(6.0,), cache_dir=tmp_path)
    angles, compensated = walking_data(**options), walking_data(**options, targets="compensated")
    difference = (compensated.train_angles - angles.train_angles).abs()
    assert difference[0].max() < 0.02 and difference[1:].max() > 0.01
    assert math.isclose(compensated.sample_hz, 100.0) and compensated.train_angles.shape == (5, 1, 4)
