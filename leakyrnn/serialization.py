"""What a pickled LeakyRNN refers to: the globals to allow when a whole module is loaded with ``weights_only=True``.

``torch.save(module)`` pickles the module's classes and its activation's functions by
name; ``torch.load(..., weights_only=True)`` refuses every name it was not told to trust.
A network of leakyrnn's own activations needs :data:`SAFE_GLOBALS`::

    with torch.serialization.safe_globals(leakyrnn.SAFE_GLOBALS):
        network = torch.load(path, weights_only=True)

A model of your own around LeakyRNN adds its classes (and torch's, such as
``torch.nn.Linear``); a network with your own (σ, σ') pair adds those two functions,
defined at module level.  Never allow a builtin such as ``getattr`` (which ``torch.tanh``
pickles through): with it a file can run code.  A state dict needs none of this.
"""

from __future__ import annotations

from functools import partial

from . import activations
from .cell import LeakyRNNCell
from .network import LeakyRNN
from .tau_floor import _rebuild_time_constants

SAFE_GLOBALS = [LeakyRNN, LeakyRNNCell, activations.Activation, partial, _rebuild_time_constants,
                activations._sigmoid, activations._sigmoid_derivative, activations._linear,
                activations._linear_derivative, activations._relu, activations._relu_derivative]
