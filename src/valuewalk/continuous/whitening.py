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
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.core.model import jit_with

__all__ = ["Whitening", "OneArgument", "density_and_data", "hessian_of", "laplace_whitening",
           "laplace_evidence"]


class Whitening(NamedTuple):
    """``theta = mode + z @ factor.T``: ``mode [P]``, ``factor [P, P]``; ``eigenvalues [P]``
    of the precision at the mode (after clipping)."""

    mode: np.ndarray
    factor: np.ndarray
    eigenvalues: np.ndarray

    def position(self, z):
        """``z [..., P] -> theta [..., P]``."""
        return self.mode + z @ self.factor.T


@dataclass(frozen=True, eq=False)
class OneArgument:
    """A log density of the position alone, ``fn(flat)``, as a density of ``(flat, data)``
    (its data ``()``); equal only to itself."""

    fn: Callable

    def logdensity(self, flat, data):
        return self.fn(flat)


def density_and_data(logdensity, data):
    """``(density, data)``: ``logdensity`` an object with ``logdensity(flat, data)`` (a
    :class:`~valuewalk.continuous.target.ContinuousModel`) and its data, or a function of
    ``flat`` alone (``data`` None)."""
    if data is None:
        return OneArgument(logdensity), ()
    return logdensity, data


def _hessian_block(vectors, point, data, *, density):
    gradient = jax.grad(lambda flat: density.logdensity(flat, data))
    return jax.vmap(lambda v: jax.jvp(gradient, (point,), (v,))[1])(vectors)


def hessian_of(logdensity_fn, point: np.ndarray, block: int = 64, data=None) -> np.ndarray:
    """``[P, P]``: the Hessian at ``point [P]``, ``block`` Hessian-vector products at a time
    (``jax.hessian`` at once would hold ``P`` copies of every intermediate).
    ``logdensity_fn``: a function of the flat parameters, or (with ``data``) an object whose
    ``logdensity(flat, data)`` is the density, the data an argument of the program."""
    density, data = density_and_data(logdensity_fn, data)
    point = jnp.asarray(point)
    size = point.size
    products = jit_with(_hessian_block, density=density)
    basis = np.eye(size)
    blocks = []
    for first in range(0, size, block):
        vectors = basis[first:first + block]
        count = len(vectors)
        if count < block and size > block:  # the last block padded to the others' shape
            vectors = np.concatenate([vectors, np.zeros((block - count, size))])
        blocks.append(np.asarray(products(jnp.asarray(vectors), point, data))[:count])
    return np.concatenate(blocks)


def laplace_whitening(logdensity_fn, mode: np.ndarray, min_precision: float,
                      data=None) -> Whitening:
    """The Laplace whitening of ``logdensity_fn`` (and ``data``, as in :func:`hessian_of`)
    at ``mode [P]``; precision eigenvalues below ``min_precision`` are raised to it (see the
    module docstring)."""
    hessian = hessian_of(logdensity_fn, mode, data=data)
    precision = -(hessian + hessian.T) / 2
    eigenvalues, vectors = np.linalg.eigh(precision)
    eigenvalues = np.maximum(eigenvalues, min_precision)
    return Whitening(np.asarray(mode), vectors / np.sqrt(eigenvalues), eigenvalues)


def laplace_evidence(logdensity_fn, mode: np.ndarray, weight_prior_std: float,
                     data=None) -> float:
    """The Laplace approximation of the log marginal likelihood at ``mode [P]``,
    ``log p(D, theta*) + (P / 2) log 2 pi - (1 / 2) log det H``, for ``logdensity_fn`` the
    unnormalised ValueWalk density whose weight prior ``N(0, weight_prior_std^2 I)`` lacks its
    normaliser ``-P log(weight_prior_std) - (P / 2) log 2 pi`` (added here, so that evidences
    of different prior scales compare). The other unnormalised terms (the GP factor's
    determinant) depend on the evaluation points only, so evidences of models on the same data
    compare as they are. Precision eigenvalues are clipped at ``1 / weight_prior_std^2``, as in
    :func:`laplace_whitening`. ``data``: as in :func:`hessian_of`."""
    mode = np.asarray(mode)
    whitening = laplace_whitening(logdensity_fn, mode, weight_prior_std ** -2, data)
    size = mode.size
    value = (logdensity_fn(jnp.asarray(mode)) if data is None
             else logdensity_fn.logdensity(jnp.asarray(mode), data))
    return float(value - size * np.log(weight_prior_std)
                 - 0.5 * np.sum(np.log(whitening.eigenvalues)))
