"""leakyrnn: continuous-time leaky-integrator recurrent networks trained by exact BPTT."""

from .activations import Activation, get_activation
from .functional import LeakyIntegratorBPTT, leaky_integrator
from .network import LeakyRNN

__all__ = ["Activation", "LeakyIntegratorBPTT", "LeakyRNN", "get_activation", "leaky_integrator"]
