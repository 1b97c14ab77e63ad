"""float64 policy. granjax never flips ``jax_enable_x64`` on import; entry points
(the CLI, experiments, tests) call :func:`enable_x64`, library functions call
:func:`require_x64` and fail with a clear message otherwise (times and gaps need
float64: positions near L = 2e4 resolve only ~4e-12 even in double precision)."""

import jax

from .errors import GranjaxError


def enable_x64() -> None:
    """Switch JAX to 64-bit floats and integers (call before creating arrays)."""
    jax.config.update("jax_enable_x64", True)


def require_x64() -> None:
    """Raise unless 64-bit mode is on."""
    if not jax.config.read("jax_enable_x64"):
        raise GranjaxError(
            "granjax needs float64: call granjax.enable_x64() (or set JAX_ENABLE_X64=1) "
            "before creating any JAX array"
        )
