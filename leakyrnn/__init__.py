"""leakyrnn: continuous-time leaky-integrator recurrent networks trained by exact BPTT."""

from .activations import Activation, get_activation
from .cell import LeakyRNNCell
from .functional import LeakyIntegratorBPTT, leaky_integrator
from .network import LeakyRNN
from .serialization import SAFE_GLOBALS

__all__ = ["Activation", "LeakyIntegratorBPTT", "LeakyRNN", "LeakyRNNCell", "SAFE_GLOBALS", "get_activation",
           "leaky_integrator"]
