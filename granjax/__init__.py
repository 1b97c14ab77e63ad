"""granjax: exact, batched JAX simulations of the 1D freely cooling granular gas
and the sticky gas on a ring (Shinde, Das & Rajesh, Phys. Rev. E 2009)."""

__version__ = "0.1.0"

from .errors import GranjaxError, InelasticCollapseError, InputError
from .models import GranularGas, StickyGas, evolve
from .restitution import constant, elastic, velocity_dependent
from .state import State, initial_state, state_from_arrays
from .x64 import enable_x64, require_x64
