"""What passes between the chapter-4 network and the robot: the network's inputs (4.3) and the PD
gains that make the body follow its angles (thesis §4.5, docs/biped.md#closed-loop)."""

from __future__ import annotations

import torch

KP, KD = 7000.0, 700.0  # thesis §4.5, "chosen by trial-and-error"
N_INPUT = 2  # (4.3): u0 and the constant 0.5


def network_inputs(u0: torch.Tensor, steps: int) -> torch.Tensor:
    """(4.3): the constant inputs (u0, 0.5) for ``steps`` steps, (T, B, 2)."""
    u0 = torch.as_tensor(u0, dtype=torch.float64).reshape(-1)
    return torch.stack([u0, torch.full_like(u0, 0.5)], dim=-1).expand(steps, -1, -1).contiguous()
