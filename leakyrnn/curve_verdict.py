"""What a whole training curve says about a run: blew up, rose after learning, oscillates, or stable.

A run that goes its whole length (``TrainConfig.early_stop = False``) is judged afterwards from
its curve of training errors (2.16), one value per evaluation, epoch 0 (the untrained network)
first.  With E₀ the untrained error, E_b the best error of the curve and the *tail* the
evaluations of the run's last tenth of epochs (docs/judging.md#curves):

- **blew up**: the run ended on a non-finite cost, error or weight, or its last error is above E₀
  (it ends worse than it began; with bounded outputs a run that blew up cannot grow without
  limit, it stalls above its start);
- **rose after learning**: not blown up, and every tail error is above ``ROSE`` × E_b: it lost
  at least half of its accuracy and did not get it back within the last tenth of its epochs;
- **oscillates**: the tail's largest error is above ``SWING`` × its smallest, and the swing
  between them is above ``GAIN_SWING`` × (E₀ − E_b): within the last tenth the error at least
  doubles and falls back, by a quarter of what the run had learned (a jitter of a run near
  its best is not an oscillation; a run can blow up and oscillate both);
- otherwise **stable**.

A run is *unstable* when it blew up, rose after learning or oscillates.  It *reaches* an error
level at the first evaluation at or below it; ``LEVEL`` × E₀ is the level that speed claims
and "converges" use.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

ROSE = 2.0  # every tail error above this times the best: the run lost what it had learned
SWING = 2.0  # the tail's largest error above this times its smallest: the run oscillates …
GAIN_SWING = 0.25  # … when the swing is also above this fraction of what the run learned (E₀ - E_b)
TAIL = 0.1  # the tail: the evaluations of the last tenth of the run's epochs
LEVEL = 0.2  # the error level of speed and convergence: this times the untrained error
VERDICTS = ("blew up", "rose after learning", "oscillates", "stable")


@dataclass(frozen=True)
class Curve:
    """A run's evaluated epochs and training errors (epoch 0 first), and whether it ended on a
    non-finite value (``non_finite``)."""

    epochs: tuple[float, ...]
    errors: tuple[float, ...]
    non_finite: bool = False
    untrained_error: float | None = None  # E₀ where the curve lacks its epoch-0 row (older runs)

    def __post_init__(self):
        if len(self.epochs) != len(self.errors):
            raise ValueError(f"a curve needs one error per epoch, got {len(self.epochs)} epochs and "
                             f"{len(self.errors)} errors")

    @property
    def untrained(self) -> float:
        if self.untrained_error is not None:
            return self.untrained_error
        return self.errors[0] if self.errors else math.nan

    @property
    def best(self) -> float:
        return min(self.errors, default=math.nan)

    @property
    def last_epoch(self) -> float:
        return self.epochs[-1] if self.epochs else 0

    def tail(self) -> tuple[float, ...]:
        """The errors of the evaluations in the last ``TAIL`` of the run's epochs (at least the last one)."""
        start = (1 - TAIL) * self.last_epoch
        return tuple(e for t, e in zip(self.epochs, self.errors) if t >= start) or self.errors[-1:]

    def at(self, epoch: float) -> float:
        """The error of the last evaluation at or before ``epoch`` (NaN: none)."""
        values = [e for t, e in zip(self.epochs, self.errors) if t <= epoch]
        return values[-1] if values else math.nan

    def until(self, epoch: float) -> "Curve":
        """The curve cut after ``epoch`` (a run compared with a shorter one is judged over the same epochs)."""
        kept = [(t, e) for t, e in zip(self.epochs, self.errors) if t <= epoch]
        return Curve(tuple(t for t, _ in kept), tuple(e for _, e in kept),
                     self.non_finite and epoch >= self.last_epoch, self.untrained_error)

    def reaches(self, level: float) -> float:
        """The first evaluated epoch whose error is at most ``level`` (inf: never)."""
        return next((t for t, e in zip(self.epochs, self.errors) if e <= level), math.inf)


def blew_up(curve: Curve) -> bool:
    return curve.non_finite or not curve.errors or curve.errors[-1] > curve.untrained


def rose(curve: Curve) -> bool:
    return not blew_up(curve) and min(curve.tail()) > ROSE * curve.best


def oscillates(curve: Curve) -> bool:
    tail = curve.tail()
    swing = max(tail, default=math.nan) - min(tail, default=math.nan)
    return swing > (SWING - 1) * min(tail) and swing > GAIN_SWING * (curve.untrained - curve.best)


def unstable(curve: Curve) -> bool:
    return blew_up(curve) or rose(curve) or oscillates(curve)


def verdict(curve: Curve) -> str:
    """One of :data:`VERDICTS`, the first that applies."""
    if blew_up(curve):
        return "blew up"
    if rose(curve):
        return "rose after learning"
    if oscillates(curve):
        return "oscillates"
    return "stable"
