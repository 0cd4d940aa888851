"""PD-compensated targets (docs/pd_laws.md#compensated-targets): the reference that makes the segment PD law
give each segment the CPG's own moment along the CPG's walk.

Under the segment law (the default, docs/pd_laws.md) segment i gets the moment I_i PD_i with
PD_i = Kp (θ_ref,i − θ_i) + Kd (θ̇_ref,i − θ̇_i) (thesis §4.5). The CPG's torques give the thigh the net
moment Tr_hip + Tr_knee and the shank −Tr_knee − Tr_ankle (docs/biped.md#equations-of-motion); divided by
the segment's inertia, that is the PD term a = M_i / I_i the law must produce for the body to move as
under the CPG. Along the CPG's walk θ(t) the reference θ_ref = θ + e then needs

    Kd ė + Kp e = a(t),   e(0) = 0   (the reference starts at the standing posture),

a first-order low pass of a / Kp with time constant Kd / Kp = 0.1 s, integrated exactly for a held
constant over each body step. The CPG's recorded angles alone (e = 0) leave the PD law lagging behind
the gait: replayed through it they walk 4–8 % slower than the CPG.
"""
import math

import torch

from . import body as bd
from . import cpg as cp


def segment_moments(torques: torch.Tensor) -> torch.Tensor:
    """Net moments (…, 4) on the right/left thigh and right/left shank from Tr1..Tr6 (…, 6):
    Tr_hip + Tr_knee on a thigh, −Tr_knee − Tr_ankle on a shank (body.py's convention)."""
    hip, knee, ankle = torques[..., 0:2], torques[..., 2:4], torques[..., 4:6]
    return torch.cat([hip + knee, -knee - ankle], dim=-1)


class MomentRecorder:
    """An ``observe`` callback for ``simulate_walkers``: the CPG's PD terms a = M_i / I_i (T, B, 4) at every
    observed state, from its joint torques (``cpg.joint_torques``, contact from the ground forces)."""

    def __init__(self, body: bd.BodyParams, cpg: cp.CPGParams):
        self.body, self.cpg, self.rows = body, cpg, []
        self.inertia = torch.tensor([body.I1, body.I1, body.I2, body.I2], dtype=torch.float64)

    def __call__(self, state: cp.WalkerState) -> None:
        q, qd, anchors = state.body
        contact = bd.contact_flags(self.body, bd.ground_forces(self.body, q, qd, anchors))
        torques = cp.joint_torques(self.cpg, state.u, contact)
        self.rows.append(segment_moments(torques).double().cpu() / self.inertia)

    def pd_terms(self) -> torch.Tensor:
        return torch.stack(self.rows)


def compensation(pd_terms: torch.Tensor, dt: float, kp: float, kd: float) -> torch.Tensor:
    """e (T, B, 4) with Kd ė + Kp e = a, e[0] = 0, from a = ``pd_terms`` (T, B, 4) sampled every ``dt`` s and
    held over each interval: e[k+1] = d e[k] + (1 − d) a[k] / Kp, d = exp(−Kp dt / Kd)."""
    import scipy.signal  # here, not at import: it costs seconds of every command's start-up

    decay = math.exp(-kp * dt / kd)
    e = scipy.signal.lfilter([0.0, (1 - decay) / kp], [1.0, -decay], pd_terms.numpy(), axis=0)
    return torch.from_numpy(e)
