"""Gaussian-process prior on the rewards at the evaluation points, factorised once.

Kernel: RBF over ``x = state ⊕ one_hot(action)``, ``k(x, x') = variance * exp(-|x - x'|^2 /
(2 lengthscale^2)) + jitter * [x = x']`` (the paper: variance 1, jitter 0.1), zero mean.

Up to ``EXACT_MAX_POINTS`` points the covariance is Cholesky-factorised exactly. Above that a
dense ``N x N`` solve per gradient is memory-bound (7,500 CartPole points: 450 MB read per
evaluation), so the prior becomes the Nystrom approximation on ``num_inducing`` points spread
evenly through the data, ``K ~ K_nm K_mm^-1 K_mn + jitter I``, evaluated by Woodbury in
``O(N M)``; it is itself a proper Gaussian prior on the rewards (a low-rank-plus-diagonal
covariance), not only an approximation of one.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

EXACT_MAX_POINTS = 2000


def rbf_kernel(first: jax.Array, second: jax.Array, lengthscale: float,
               variance: float = 1.0) -> jax.Array:
    """``[N, M]`` RBF kernel matrix between ``first [N, d]`` and ``second [M, d]``."""
    squared = (jnp.sum(first**2, 1)[:, None] + jnp.sum(second**2, 1)[None, :]
               - 2.0 * first @ second.T)
    return variance * jnp.exp(-jnp.maximum(squared, 0.0) / (2.0 * lengthscale**2))


class GaussianProcessPrior(NamedTuple):
    """A factorised zero-mean Gaussian prior on ``N`` rewards; see :func:`gp_log_density`.

    Exact: ``factor`` is the Cholesky factor ``[N, N]`` and ``low_rank`` is None.
    Nystrom: ``low_rank`` is ``U [N, M]`` with ``K ~ U U^T + jitter I`` and ``factor`` the
    Cholesky factor of ``jitter I + U^T U`` ``[M, M]``.
    """

    factor: jax.Array
    low_rank: jax.Array | None
    jitter: float
    log_det: float


def gp_prior(points: np.ndarray, lengthscale: float, variance: float = 1.0,
             jitter: float = 0.1, num_inducing: int = 1000,
             exact_max_points: int = EXACT_MAX_POINTS) -> GaussianProcessPrior:
    """Factorise the prior covariance at ``points [N, d]`` once."""
    points = jnp.asarray(points, dtype=jnp.float64)
    size = points.shape[0]
    if size <= exact_max_points:
        covariance = rbf_kernel(points, points, lengthscale, variance) + jitter * jnp.eye(size)
        factor = jnp.linalg.cholesky(covariance)
        return GaussianProcessPrior(factor, None, jitter,
                                    float(2 * jnp.sum(jnp.log(jnp.diag(factor)))))
    inducing = points[np.linspace(0, size - 1, num_inducing).astype(int)]
    k_mm = rbf_kernel(inducing, inducing, lengthscale, variance) + 1e-8 * jnp.eye(num_inducing)
    k_nm = rbf_kernel(points, inducing, lengthscale, variance)
    low_rank = jsl.solve_triangular(jnp.linalg.cholesky(k_mm), k_nm.T, lower=True).T  # [N, M]
    inner = jitter * jnp.eye(num_inducing) + low_rank.T @ low_rank
    factor = jnp.linalg.cholesky(inner)
    # det(jitter I_N + U U^T) = jitter^(N - M) det(jitter I_M + U^T U)
    log_det = float((size - num_inducing) * math.log(jitter)
                    + 2 * jnp.sum(jnp.log(jnp.diag(factor))))
    return GaussianProcessPrior(factor, low_rank, jitter, log_det)


def gp_log_density(prior: GaussianProcessPrior, rewards: jax.Array) -> jax.Array:
    """``log N(rewards; 0, K)`` for ``rewards [N]``."""
    size = rewards.shape[0]
    constant = -0.5 * (prior.log_det + size * math.log(2 * math.pi))
    if prior.low_rank is None:
        whitened = jsl.solve_triangular(prior.factor, rewards, lower=True)
        return constant - 0.5 * jnp.sum(whitened**2)
    projected = jsl.solve_triangular(prior.factor, prior.low_rank.T @ rewards, lower=True)
    quadratic = (jnp.sum(rewards**2) - jnp.sum(projected**2)) / prior.jitter
    return constant - 0.5 * quadratic
