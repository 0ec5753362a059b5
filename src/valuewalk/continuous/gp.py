"""Gaussian-process prior on the rewards at the evaluation points, factorised once.

Kernel: RBF over ``x = state ⊕ one_hot(action)``, ``k(x, x') = variance * exp(-|x - x'|^2 /
(2 lengthscale^2)) + jitter * [x = x']`` (the paper: variance 1, jitter 0.1), zero mean.

Up to ``EXACT_MAX_POINTS`` (4,000) points the covariance is Cholesky-factorised exactly. That
covers every training set of the LunarLander and Acrobot grids (at most 3,219 points), where a
short length-scale leaves the kernel with nearly full rank and the low-rank prior below lost
31% of the covariance between consecutive steps on LunarLander (``benchmarks/gp_prior.py``,
section "gp prior" of ``benchmarks/RESULTS.md``, which gives the KL divergence and the cost of
each prior per environment). Above that a dense ``N x N`` solve per gradient is memory-bound
(7,500 CartPole points: 450 MB read per evaluation, 17x the low-rank gradient), so the prior
becomes a Nystrom approximation on ``num_inducing`` points spread
evenly through the data with the diagonal corrected (FITC):
``K ~ U U^T + diag(k(x, x) - (U U^T)_xx) + jitter I`` with ``U = K_nm K_mm^-1/2``. The
correction keeps every reward's prior variance exact, so a point far from all inducing points
keeps variance ``variance + jitter`` instead of collapsing to ``jitter`` (plain Nystrom would
tighten the prior there). It is evaluated by Woodbury in ``O(N M)`` with one precomputed
``[M, N]`` matrix, and it is itself a proper Gaussian prior on the rewards.

On our CartPole demonstrations (15 trajectories, 7,500 points, length-scale 0.2) the kernel has
about 250 eigenvalues above the jitter 0.1 (``benchmarks/continuous_speed.py`` counts them), so
the default 500 inducing points keep what matters.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

EXACT_MAX_POINTS = 4000


def rbf_kernel(first: jax.Array, second: jax.Array, lengthscale: float,
               variance: float = 1.0) -> jax.Array:
    """``[N, M]`` RBF kernel matrix between ``first [N, d]`` and ``second [M, d]``."""
    squared = (jnp.sum(first**2, 1)[:, None] + jnp.sum(second**2, 1)[None, :]
               - 2.0 * first @ second.T)
    return variance * jnp.exp(-jnp.maximum(squared, 0.0) / (2.0 * lengthscale**2))


class GaussianProcessPrior(NamedTuple):
    """A factorised zero-mean Gaussian prior on ``N`` rewards; see :func:`gp_log_density`.

    Exact: ``factor`` is the Cholesky factor ``[N, N]``; the other arrays are None.
    Low rank (FITC): the covariance is ``diag(diagonal) + low_rank low_rank^T`` with ``low_rank``
    ``[N, M]`` and ``diagonal [N]``; ``projection [M, N]`` is ``C^-1 low_rank^T diag^-1`` with
    ``C`` the Cholesky factor of ``I + low_rank^T diag^-1 low_rank``; ``factor`` is None.
    """

    factor: jax.Array | None
    low_rank: jax.Array | None
    diagonal: jax.Array | None
    projection: jax.Array | None
    log_det: float


def gp_prior(points: np.ndarray, lengthscale: float, variance: float = 1.0,
             jitter: float = 0.1, num_inducing: int = 500,
             exact_max_points: int = EXACT_MAX_POINTS) -> GaussianProcessPrior:
    """Factorise the prior covariance at ``points [N, d]`` once."""
    points = jnp.asarray(points, dtype=jnp.float64)
    size = points.shape[0]
    if size <= exact_max_points:
        covariance = rbf_kernel(points, points, lengthscale, variance) + jitter * jnp.eye(size)
        factor = jnp.linalg.cholesky(covariance)
        return GaussianProcessPrior(factor, None, None, None,
                                    float(2 * jnp.sum(jnp.log(jnp.diag(factor)))))
    num_inducing = min(num_inducing, size)
    inducing = points[np.linspace(0, size - 1, num_inducing).astype(int)]
    k_mm = rbf_kernel(inducing, inducing, lengthscale, variance) + 1e-8 * jnp.eye(num_inducing)
    k_nm = rbf_kernel(points, inducing, lengthscale, variance)
    low_rank = jsl.solve_triangular(jnp.linalg.cholesky(k_mm), k_nm.T, lower=True).T  # [N, M]
    diagonal = jitter + jnp.maximum(variance - jnp.sum(low_rank**2, axis=1), 0.0)
    scaled = low_rank / diagonal[:, None]
    factor = jnp.linalg.cholesky(jnp.eye(num_inducing) + low_rank.T @ scaled)
    projection = jsl.solve_triangular(factor, scaled.T, lower=True)  # [M, N]
    # det(D + U U^T) = det(D) det(I + U^T D^-1 U)
    log_det = float(jnp.sum(jnp.log(diagonal)) + 2 * jnp.sum(jnp.log(jnp.diag(factor))))
    return GaussianProcessPrior(None, low_rank, diagonal, projection, log_det)


def gp_log_density(prior: GaussianProcessPrior, rewards: jax.Array) -> jax.Array:
    """``log N(rewards; 0, K)`` for ``rewards [N]``."""
    size = rewards.shape[0]
    constant = -0.5 * (prior.log_det + size * math.log(2 * math.pi))
    if prior.low_rank is None:
        whitened = jsl.solve_triangular(prior.factor, rewards, lower=True)
        return constant - 0.5 * jnp.sum(whitened**2)
    projected = prior.projection @ rewards
    quadratic = jnp.sum(rewards**2 / prior.diagonal) - jnp.sum(projected**2)
    return constant - 0.5 * quadratic
