"""64-bit floats, switched on where valuewalk needs them and never by importing it.

Value-space densities are ill-conditioned by a factor up to ``1 / (1 - gamma)``, and single
precision visibly biases the Jacobian and the leapfrog energy, so every sampler of valuewalk
runs in float64. JAX's setting is process-wide: :func:`enable_x64` switches it on (the CLI does
at its entry), and the library's sampling functions call :func:`require_x64`, which refuses to
run in float32 with one line instead of silently giving other numbers.
"""

from __future__ import annotations

from valuewalk.core.errors import InputError

__all__ = ["enable_x64", "require_x64"]


def enable_x64() -> None:
    """Switch JAX to 64-bit floats for this process (``jax_enable_x64``)."""
    import jax

    jax.config.update("jax_enable_x64", True)


def require_x64() -> None:
    """Raise :class:`InputError` unless JAX runs with 64-bit floats."""
    import jax

    if not jax.config.jax_enable_x64:
        raise InputError("valuewalk samples in 64-bit floats: call valuewalk.enable_x64() (or set "
                         "JAX_ENABLE_X64=1) before using it")
