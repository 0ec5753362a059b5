"""valuewalk: Bayesian inverse reinforcement learning by MCMC in value space.

Importing valuewalk switches JAX to float64: value-space densities are ill-conditioned by a factor
up to 1 / (1 - gamma) and single precision visibly biases the Jacobian and the leapfrog energy.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
