"""valuewalk: Bayesian inverse reinforcement learning by MCMC in value space.

Importing valuewalk switches JAX to float64 (and sets OPENBLAS_NUM_THREADS=1 unless set): value-space densities are ill-conditioned by a factor
up to 1 / (1 - gamma) and single precision visibly biases the Jacobian and the leapfrog energy.
"""

import os as _os

# Measured on 2-core machines: multithreaded OpenBLAS stalled JAX's dense linear algebra 30x
# under load. Set before NumPy/JAX load OpenBLAS; a user's own setting wins.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax as _jax

_jax.config.update("jax_enable_x64", True)

__version__ = "0.1.0"
