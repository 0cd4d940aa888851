"""The chapter-3 training rules as :class:`torch.optim.Optimizer` classes.

Plain gradient descent (2.22)-(2.23) is :class:`torch.optim.SGD` without momentum.
"""

from .delta_bar_delta import DeltaBarDelta
from .momentum import Momentum

__all__ = ["DeltaBarDelta", "Momentum"]
