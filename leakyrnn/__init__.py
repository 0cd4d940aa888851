"""leakyrnn: continuous-time leaky-integrator recurrent networks trained by exact BPTT."""

from .activations import Activation, get_activation
from .functional import LeakyIntegratorBPTT, leaky_integrator
from .network import LeakyRNN
from .serialization import SAFE_GLOBALS

__all__ = ["Activation", "LeakyIntegratorBPTT", "LeakyRNN", "SAFE_GLOBALS", "get_activation", "leaky_integrator"]
