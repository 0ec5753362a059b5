"""Gaussian-process prior on the rewards at the evaluation points, factorised once.

Kernel: RBF over ``x = state ⊕ one_hot(action)``, ``k(x, x') = variance * exp(-|x - x'|^2 /
(2 lengthscale^2)) + jitter * [x = x']`` (the paper: variance 1, jitter 0.1), zero mean.

The exact prior is used while its factors are affordable: points between which the kernel is
zero to float64 (below ``1e-300 * variance``: for LunarLander's length-scale 0.03 every pair
with different actions, whose one-hot parts alone put them ``sqrt(2)`` apart) form independent
blocks, found as the connected components of the pairs closer than that. Each block is
Cholesky-factorised on its own: the same Gaussian, at a cost of ``sum(n_b^2)`` instead of
``N^2`` per gradient. The exact prior is kept while ``sum(n_b^2) <= EXACT_MAX_POINTS^2``
(4,000 points in one block). That covers every training set of the LunarLander and Acrobot
grids (at most 3,219 points), where a short length-scale leaves the kernel with nearly full
rank and the low-rank prior below lost 31% of the covariance between consecutive steps on
LunarLander (``benchmarks/gp_prior.py``, section "gp prior" of ``benchmarks/RESULTS.md``, which
gives the KL divergence, the blocks and the cost of each prior per environment). Above that a
dense solve per gradient is memory-bound (7,500 CartPole points in one block: 450 MB read per
evaluation, 17x the low-rank gradient), so the prior becomes a Nystrom approximation on
``num_inducing`` points spread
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
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

__all__ = [
    "EXACT_MAX_POINTS", "NEGLIGIBLE_COVARIANCE", "SMALL_BLOCK", "rbf_kernel",
    "GaussianProcessPrior", "independent_blocks", "exact_prior", "gp_prior", "gp_log_density",
]

EXACT_MAX_POINTS = 4000
# kernel values below this share of the variance are zero to float64 beside the diagonal
# (variance + jitter), so points with none between them form independent blocks
NEGLIGIBLE_COVARIANCE = 1e-300
# blocks of at most this many points are padded to it and stacked into one batched factor
SMALL_BLOCK = 32


def rbf_kernel(first: jax.Array, second: jax.Array, lengthscale: float,
               variance: float = 1.0) -> jax.Array:
    """``[N, M]`` RBF kernel matrix between ``first [N, d]`` and ``second [M, d]``."""
    squared = (jnp.sum(first**2, 1)[:, None] + jnp.sum(second**2, 1)[None, :]
               - 2.0 * first @ second.T)
    return variance * jnp.exp(-jnp.maximum(squared, 0.0) / (2.0 * lengthscale**2))


class GaussianProcessPrior(NamedTuple):
    """A factorised zero-mean Gaussian prior on ``N`` rewards; see :func:`gp_log_density`.

    Exact: the covariance is block diagonal. ``factors[b]`` is the Cholesky factor of block
    ``b`` and ``indices[b]`` the points it covers: ``[n_b, n_b]`` and ``[n_b]``, or ``None``
    for a single block over all ``N`` points in order. Blocks of at most ``SMALL_BLOCK``
    points are stacked as one ``[k, SMALL_BLOCK, SMALL_BLOCK]`` factor with indices ``[k,
    SMALL_BLOCK]``, each padded with identity rows whose index is ``N`` (a zero reward). The
    low-rank arrays are None.
    Low rank (FITC): the covariance is ``diag(diagonal) + low_rank low_rank^T`` with ``low_rank``
    ``[N, M]`` and ``diagonal [N]``; ``projection [M, N]`` is ``C^-1 low_rank^T diag^-1`` with
    ``C`` the Cholesky factor of ``I + low_rank^T diag^-1 low_rank``; ``factors`` and
    ``indices`` are empty.
    """

    factors: tuple[jax.Array, ...]
    indices: tuple[jax.Array | None, ...]
    low_rank: jax.Array | None
    diagonal: jax.Array | None
    projection: jax.Array | None
    log_det: float


def independent_blocks(points: np.ndarray, lengthscale: float,
                       max_pairs: int) -> list[np.ndarray] | None:
    """The groups of ``points [N, d]`` between which the RBF kernel is below
    ``NEGLIGIBLE_COVARIANCE`` times its variance: index arrays, ascending within a group, the groups
    in order of their first point. ``None`` where more than ``max_pairs`` ordered pairs
    (self-pairs included) are closer than that, as the blocks' ``sum(n_b^2)`` is at least
    that count. ``O(N^2 d)`` time in row chunks, ``O(N)`` memory beyond a chunk."""
    points = np.asarray(points, dtype=np.float64)
    size = len(points)
    cutoff = 2.0 * lengthscale**2 * -math.log(NEGLIGIBLE_COVARIANCE)  # squared distance
    squared = np.sum(points**2, axis=1)
    nodes = np.arange(size)
    representative, pairs = nodes, 0  # each point's group, as the group's first point
    chunk = max(1, min(size, 2**20 // max(size, 1)))
    for start in range(0, size, chunk):
        distances = (squared[start:start + chunk, None] + squared[None, :]
                     - 2.0 * points[start:start + chunk] @ points.T)
        rows, columns = np.nonzero(distances <= cutoff)
        pairs += len(rows)
        if pairs > max_pairs:
            return None
        # this chunk's close pairs joined with a spanning forest of the groups so far
        graph = coo_matrix((np.ones(size + len(rows), dtype=bool),
                            (np.concatenate([nodes, rows + start]),
                             np.concatenate([representative, columns]))), shape=(size, size))
        _, labels = connected_components(graph, directed=False)
        _, first = np.unique(labels, return_index=True)
        representative = first[labels]
    order = np.argsort(representative, kind="stable")
    boundaries = np.flatnonzero(np.diff(representative[order])) + 1
    return np.split(order, boundaries)


def exact_prior(points: jax.Array, blocks: list[np.ndarray], lengthscale: float,
                variance: float, jitter: float) -> GaussianProcessPrior:
    """The exact prior at ``points [N, d]`` with covariance zero between ``blocks`` (index
    arrays that partition ``range(N)``); ``[np.arange(N)]`` is the dense prior."""
    def factor_of(block_points):
        covariance = (rbf_kernel(block_points, block_points, lengthscale, variance)
                      + jitter * jnp.eye(len(block_points)))
        return jnp.linalg.cholesky(covariance)

    size = points.shape[0]
    if len(blocks) == 1:
        factor = factor_of(points)
        return GaussianProcessPrior((factor,), (None,), None, None, None,
                                    float(2 * jnp.sum(jnp.log(jnp.diag(factor)))))
    factors, indices, small_factors, small_indices, log_det = [], [], [], [], 0.0
    for block in blocks:
        factor = factor_of(points[block])
        log_det += float(2 * jnp.sum(jnp.log(jnp.diag(factor))))
        if len(block) > SMALL_BLOCK:
            factors.append(factor)
            indices.append(jnp.asarray(block))
            continue
        padding = SMALL_BLOCK - len(block)
        small_factors.append(jnp.pad(factor, ((0, padding), (0, padding)))
                             + jnp.diag((jnp.arange(SMALL_BLOCK) >= len(block)).astype(
                                 factor.dtype)))
        small_indices.append(np.concatenate([block, np.full(padding, size)]))
    if small_factors:
        factors.append(jnp.stack(small_factors))
        indices.append(jnp.asarray(np.stack(small_indices)))
    return GaussianProcessPrior(tuple(factors), tuple(indices), None, None, None, log_det)


def gp_prior(points: np.ndarray, lengthscale: float, variance: float = 1.0,
             jitter: float = 0.1, num_inducing: int = 500,
             exact_max_points: int = EXACT_MAX_POINTS) -> GaussianProcessPrior:
    """Factorise the prior covariance at ``points [N, d]`` once: exact in independent blocks
    while ``sum(n_b^2) <= exact_max_points^2``, else FITC on ``num_inducing`` points."""
    blocks = independent_blocks(points, lengthscale, exact_max_points**2)
    points = jnp.asarray(points, dtype=jnp.float64)
    size = points.shape[0]
    if blocks is not None and sum(len(block)**2 for block in blocks) <= exact_max_points**2:
        return exact_prior(points, blocks, lengthscale, variance, jitter)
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
    return GaussianProcessPrior((), (), low_rank, diagonal, projection, log_det)


def gp_log_density(prior: GaussianProcessPrior, rewards: jax.Array) -> jax.Array:
    """``log N(rewards; 0, K)`` for ``rewards [N]``."""
    size = rewards.shape[0]
    constant = -0.5 * (prior.log_det + size * math.log(2 * math.pi))
    if prior.low_rank is None:
        quadratic = 0.0
        for factor, index in zip(prior.factors, prior.indices, strict=True):
            if index is None:
                whitened = jsl.solve_triangular(factor, rewards, lower=True)
            elif factor.ndim == 3:  # stacked small blocks; index N is the padding's zero
                padded = jnp.concatenate([rewards, jnp.zeros(1, rewards.dtype)])
                whitened = jax.vmap(lambda f, r: jsl.solve_triangular(f, r, lower=True))(
                    factor, padded[index])
            else:
                whitened = jsl.solve_triangular(factor, rewards[index], lower=True)
            quadratic = quadratic + jnp.sum(whitened**2)
        return constant - 0.5 * quadratic
    projected = prior.projection @ rewards
    quadratic = jnp.sum(rewards**2 / prior.diagonal) - jnp.sum(projected**2)
    return constant - 0.5 * quadratic
