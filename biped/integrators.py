"""Fixed-step integrators over a tuple of tensors (docs/biped.md#integrators).

A state is any tuple of tensors ``y``; a derivative is a callable ``derivative(t, y) -> dy/dt`` that
returns a tuple of the same shapes. Both methods take one step of length ``dt`` from time ``t``:

- ``"rk4"``: classical fourth-order Runge-Kutta, the default (docs/biped.md#integrators: RK4 at dt = 1e-4 s).
- ``"euler"``: forward Euler, the thesis's choice (falls for u0 >= 6 at dt = 1e-4; needs dt <= 2.5e-5).
"""
from typing import Callable, Tuple

import torch

State = Tuple[torch.Tensor, ...]
Derivative = Callable[[float, State], State]

INTEGRATORS = ("rk4", "euler")


def _axpy(y: State, h: float, k: State) -> State:
    """y + h k, element by element."""
    return tuple(a + h * b for a, b in zip(y, k))


def euler_step(derivative: Derivative, t: float, y: State, dt: float) -> State:
    """Forward Euler: y(t + dt) = y + dt f(t, y)."""
    return _axpy(y, dt, derivative(t, y))


def rk4_step(derivative: Derivative, t: float, y: State, dt: float) -> State:
    """Classical RK4: y + dt/6 (k1 + 2 k2 + 2 k3 + k4)."""
    k1 = derivative(t, y)
    k2 = derivative(t + dt / 2, _axpy(y, dt / 2, k1))
    k3 = derivative(t + dt / 2, _axpy(y, dt / 2, k2))
    k4 = derivative(t + dt, _axpy(y, dt, k3))
    return tuple(a + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4))


def check_integrator(name: str) -> str:
    """Return ``name`` if it is a known integrator, else raise ValueError."""
    if name not in INTEGRATORS:
        raise ValueError(f"unknown integrator {name!r}; choose one of {INTEGRATORS}")
    return name


def check_dt(dt: float) -> float:
    """Return ``dt`` as a float if it is finite and positive, else raise ValueError."""
    dt = float(dt)
    if not (dt > 0 and dt < float("inf")):
        raise ValueError(f"dt must be a positive finite number of seconds, got {dt}")
    return dt


def integrator_step(name: str, derivative: Derivative, t: float, y: State, dt: float) -> State:
    """One step of the integrator called ``name`` ("rk4" or "euler")."""
    step = rk4_step if check_integrator(name) == "rk4" else euler_step
    return step(derivative, t, y, dt)
