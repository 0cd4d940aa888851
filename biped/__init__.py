"""The five-link planar biped of thesis Appendix A (Taga 1991) and its neural rhythm generator.

- ``biped.body``: body parameters and dynamics, ``body_derivative`` and ``step`` for any controller.
- ``biped.cpg``: the 12 Matsuoka neurons, their feedback and torques, ``walker_step``.
- ``biped.integrators``: RK4 (default) and Euler over tuples of tensors.
- ``biped.simulate``: ``simulate_walkers`` runs and records B walkers (numba fast path on CPU).
- ``biped.data``: ``walking_data``, the filtered, decimated training and test angles (docs/biped.md#training-data).
- ``biped.closed_loop``: PD-driven walkers following reference angles, e.g. a trained network's (docs/biped.md#closed-loop).
- ``biped.feedback``: the same walkers driven by a controller that senses the body at 100 Hz (docs/biped.md#feedback).
"""
from .body import BodyParams, BodyState, body_derivative, initial_state, step
from .cpg import CPGParams, WalkerState, walker_step
from .data import TEST_U0, TRAIN_U0, WalkingData, walking_data
from .simulate import WalkResult, simulate_walkers

__all__ = ["BodyParams", "BodyState", "body_derivative", "initial_state", "step", "CPGParams", "WalkerState",
           "walker_step", "TEST_U0", "TRAIN_U0", "WalkingData", "walking_data", "WalkResult", "simulate_walkers"]
