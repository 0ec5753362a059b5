"""The dense Laplace whitening of the linear Q-models' posterior.

At the MAP ``theta*`` the precision ``H = -hess log p(theta* | D)`` is factorised as
``H = V diag(lambda) V^T``; the chain moves over ``z`` with ``theta = theta* + F z``,
``F = V diag(lambda^-1/2)``, so that ``theta`` has the Laplace covariance ``H^-1 = F F^T`` when
``z`` is standard normal. The change of variables is linear: the density of ``z`` is that of
``theta`` at ``theta* + F z`` up to a constant, and the sampler stays exact for the true
posterior whatever ``F`` is; ``F`` only sets how round the posterior looks to the sampler.

For a linear Q-model the precision is the weight prior's ``1 / sd^2`` plus positive
semi-definite terms (the GP term is Gaussian in theta inside a greedy cell, the Boltzmann term
concave), so its eigenvalues are at least ``1 / sd^2``: the factor clips them there, which only
matters where the MAP fit stopped short of the mode.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Whitening", "hessian_of", "laplace_whitening", "laplace_evidence",
           "whitened_logdensity"]


class Whitening(NamedTuple):
    """``theta = mode + z @ factor.T``: ``mode [P]``, ``factor [P, P]``; ``eigenvalues [P]``
    of the precision at the mode (after clipping)."""

    mode: np.ndarray
    factor: np.ndarray
    eigenvalues: np.ndarray

    def position(self, z):
        """``z [..., P] -> theta [..., P]``."""
        return self.mode + z @ self.factor.T


def hessian_of(logdensity_fn: Callable, point: np.ndarray, block: int = 64) -> np.ndarray:
    """``[P, P]``: the Hessian at ``point [P]``, ``block`` Hessian-vector products at a time
    (``jax.hessian`` at once would hold ``P`` copies of every intermediate)."""
    point = jnp.asarray(point)
    size = point.size
    gradient = jax.grad(logdensity_fn)
    products = jax.jit(jax.vmap(lambda v: jax.jvp(gradient, (point,), (v,))[1]))
    basis = np.eye(size)
    return np.concatenate([np.asarray(products(jnp.asarray(basis[i:i + block])))
                           for i in range(0, size, block)])


def laplace_whitening(logdensity_fn: Callable, mode: np.ndarray,
                      min_precision: float) -> Whitening:
    """The Laplace whitening of ``logdensity_fn`` at ``mode [P]``; precision eigenvalues below
    ``min_precision`` are raised to it (see the module docstring)."""
    hessian = hessian_of(logdensity_fn, mode)
    precision = -(hessian + hessian.T) / 2
    eigenvalues, vectors = np.linalg.eigh(precision)
    eigenvalues = np.maximum(eigenvalues, min_precision)
    return Whitening(np.asarray(mode), vectors / np.sqrt(eigenvalues), eigenvalues)


def laplace_evidence(logdensity_fn: Callable, mode: np.ndarray, weight_prior_std: float) -> float:
    """The Laplace approximation of the log marginal likelihood at ``mode [P]``,
    ``log p(D, theta*) + (P / 2) log 2 pi - (1 / 2) log det H``, for ``logdensity_fn`` the
    unnormalised ValueWalk density whose weight prior ``N(0, weight_prior_std^2 I)`` lacks its
    normaliser ``-P log(weight_prior_std) - (P / 2) log 2 pi`` (added here, so that evidences
    of different prior scales compare). The other unnormalised terms (the GP factor's
    determinant) depend on the evaluation points only, so evidences of models on the same data
    compare as they are. Precision eigenvalues are clipped at ``1 / weight_prior_std^2``, as in
    :func:`laplace_whitening`."""
    mode = np.asarray(mode)
    whitening = laplace_whitening(logdensity_fn, mode, weight_prior_std ** -2)
    size = mode.size
    return float(logdensity_fn(jnp.asarray(mode)) - size * np.log(weight_prior_std)
                 - 0.5 * np.sum(np.log(whitening.eigenvalues)))


def whitened_logdensity(logdensity_fn: Callable, whitening: Whitening) -> Callable:
    """``z [P] -> logdensity_fn(mode + factor z)``."""
    mode, factor = jnp.asarray(whitening.mode), jnp.asarray(whitening.factor)
    return lambda z: logdensity_fn(mode + factor @ z)
