"""Laplace whitening of large tabular chains by a banded Cholesky factor of the Hessian.

Below ``DENSE_WHITENING_MAX_DIMENSION`` dimensions the chain is whitened by the dense Cholesky
factor of the negative Hessian of the smooth density at its MAP
(:mod:`valuewalk.tabular.inference.valuewalk`); above, a dense factor costs ``D^2`` per gradient.
For
state values the Hessian is sparse: the reward of ``s`` and the Q-values of ``s`` depend on
``V`` only at ``N(s) = {s} + successors(s)``, so with a separable prior the Hessian is zero
outside ``union_s N(s) x N(s)``, the pattern of ``A^T A`` for ``A`` the successor pattern with
its diagonal. Ordered for a small bandwidth ``b`` (reverse Cuthill-McKee, or the given order
where narrower: ``2w`` on a ``w x w`` gridworld), that pattern is a band, and

* the band is recovered exactly from ``2b + 1`` Hessian-vector products (Curtis, Powell and
  Reid: the columns ``j = c mod (2b + 1)`` have disjoint row supports);
* its Cholesky factor ``L`` (LAPACK's banded ``pbtrf``) has the same band, so cut into
  ``b x b`` blocks it is block lower bidiagonal;
* ``V = V_map + P^T L^-T u`` is one backward block substitution (``S b`` multiply-adds per
  chain, in JAX, no host call), and ``u = L^T P (V - V_map)`` one block product.

This is the dense Laplace map's geometry at ``O(S b)`` per gradient. Any fixed invertible linear
map leaves the target unchanged, so the band assumption affects only how well the chain is
whitened, never what it samples.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg
import scipy.sparse.csgraph

from valuewalk.tabular.mdp.banded import union_pattern

__all__ = [
    "HESSIAN_PRODUCT_BATCH", "MAX_BAND_ENTRIES", "hessian_band_order", "band_whitening_affordable",
    "hessian_band", "band_laplace_whitening",
]

HESSIAN_PRODUCT_BATCH = 256
MAX_BAND_ENTRIES = 2**22  # states x half bandwidth: the largest band the whitening builds


def hessian_band_order(successor_indices: np.ndarray, present: np.ndarray
                       ) -> tuple[np.ndarray, int]:
    """``(order [S], half_bandwidth)``: an ordering of the states and the half bandwidth of the
    state-value Hessian's pattern ``A^T A`` in it (see the module docstring), for successor
    lists ``int [S, A, K]`` whose slots ``present`` (bool [S, A, K]) may carry probability."""
    successors = union_pattern(successor_indices, present)
    num_states = successors.shape[0]
    pattern = (successors.T @ successors).tocsr()

    def bandwidth(order):
        rank = np.empty(num_states, dtype=np.int64)
        rank[order] = np.arange(num_states)
        coordinates = pattern.tocoo()
        return int(np.max(np.abs(rank[coordinates.row] - rank[coordinates.col]), initial=0))

    natural = np.arange(num_states)
    reordered = scipy.sparse.csgraph.reverse_cuthill_mckee(pattern, symmetric_mode=True)
    best = min((natural, reordered), key=bandwidth)
    return best.astype(np.int64), max(bandwidth(best), 1)


def band_whitening_affordable(num_states: int, half_bandwidth: int) -> bool:
    """Whether the band (``num_states x half_bandwidth`` entries, three block arrays of that
    size, and ``2 half_bandwidth + 1`` Hessian-vector products to build it) is small enough."""
    return num_states * half_bandwidth <= MAX_BAND_ENTRIES and half_bandwidth < num_states


def hessian_band(density: Callable[[jax.Array], jax.Array], at: jax.Array, order: np.ndarray,
                 half_bandwidth: int) -> np.ndarray:
    """The Hessian of ``density`` (``[S] -> scalar``) at ``at [S]``, permuted by ``order``, in
    LAPACK's lower band storage ``[b + 1, S]`` (``band[k, j] = H[j + k, j]``), from ``2b + 1``
    Hessian-vector products. Exact when the Hessian's bandwidth in that order is at most ``b``
    (each entry is read from the two products that see it, and the two are averaged)."""
    num_states = at.shape[0]
    width = 2 * half_bandwidth + 1
    colour = np.arange(num_states) % width  # of each permuted position
    gradient = jax.grad(density)
    hessian_products = jax.jit(jax.vmap(
        lambda direction: jax.jvp(gradient, (at,), (direction,))[1]))
    products = np.zeros((width, num_states))  # products[c] in the permuted order
    for begin in range(0, width, HESSIAN_PRODUCT_BATCH):
        classes = np.arange(begin, min(begin + HESSIAN_PRODUCT_BATCH, width))
        directions = np.zeros((classes.shape[0], num_states))
        directions[:, order] = (colour[None, :] == classes[:, None]).astype(float)
        products[classes] = np.asarray(hessian_products(jnp.asarray(directions)))[:, order]
    band = np.zeros((half_bandwidth + 1, num_states))
    columns = np.arange(num_states)
    for offset in range(half_bandwidth + 1):
        valid = columns[: num_states - offset]
        below = products[colour[valid], valid + offset]  # H[j + k, j], from column j's product
        above = products[colour[valid + offset], valid]  # H[j, j + k], from column j + k's
        band[offset, valid] = 0.5 * (below + above)
    return band


def band_laplace_whitening(density: Callable[[jax.Array], jax.Array], map_variable: jax.Array,
                           order: np.ndarray, half_bandwidth: int):
    """``(chain_variable_fn, position_fn)`` with ``V = V_map + P^T L^-T u`` and ``L L^T`` the
    negative Hessian of ``density`` at ``map_variable [S]`` (``P`` the permutation ``order``),
    or None where no factor is found. Where that Hessian is not positive definite its diagonal is
    shifted first (see below), as the dense map floors its eigenvalues."""
    num_states = map_variable.shape[0]
    size = half_bandwidth
    count = -(-num_states // size)
    padded = count * size
    precision = np.zeros((size + 1, padded))
    precision[:, :num_states] = -hessian_band(density, map_variable, order, half_bandwidth)
    precision[0, num_states:] = 1.0  # padding: the identity
    try:
        lower = scipy.linalg.cholesky_banded(precision, lower=True)
    except np.linalg.LinAlgError:
        # Not positive definite: the soft policy's density need not be concave, and L-BFGS
        # stops near, not at, the MAP (small negative eigenvalues against positive ones many
        # orders larger, seen at 2,304 states). Shift the diagonal by twice the most negative
        # eigenvalue, so that direction keeps that curvature's size and the others change by
        # as much.
        smallest = float(scipy.linalg.eig_banded(precision, lower=True, eigvals_only=True,
                                                 select="i", select_range=(0, 0))[0])
        if not np.isfinite(smallest):
            return None
        shift = 2.0 * abs(smallest) + 1e-12 * float(np.max(np.abs(precision[0])))
        precision[0] += shift
        try:
            lower = scipy.linalg.cholesky_banded(precision, lower=True)
        except np.linalg.LinAlgError:
            return None
    # blocks of L: diagonal [count, b, b] and the one below it, L_i+1,i [count, b, b]
    diagonal_blocks = np.zeros((count, size, size))
    below_blocks = np.zeros((count, size, size))
    offsets, columns = np.meshgrid(np.arange(size + 1), np.arange(padded), indexing="ij")
    rows = columns + offsets
    inside = rows < padded
    offsets, columns, rows = offsets[inside], columns[inside], rows[inside]
    values = lower[offsets, columns]
    same = rows // size == columns // size
    diagonal_blocks[columns[same] // size, rows[same] % size, columns[same] % size] = values[same]
    below_blocks[columns[~same] // size, rows[~same] % size, columns[~same] % size] = \
        values[~same]
    upper_diagonal = jnp.asarray(np.swapaxes(diagonal_blocks, -1, -2))  # (L^T)_ii
    upper_right = jnp.asarray(np.swapaxes(below_blocks, -1, -2))  # (L^T)_i,i+1 = L_i+1,i^T
    inverse_upper = jnp.asarray(np.linalg.inv(np.swapaxes(diagonal_blocks, -1, -2)))
    order_j = jnp.asarray(order)
    center = jnp.asarray(map_variable)

    def chain_variable_fn(u):
        blocks = jnp.zeros(padded, u.dtype).at[:num_states].set(u).reshape(count, size)

        def substitute(next_solution, inputs):  # x_i = (L^T)_ii^-1 (u_i - (L^T)_i,i+1 x_i+1)
            inverse, right, block = inputs
            solution = inverse @ (block - right @ next_solution)
            return solution, solution

        _, solution = jax.lax.scan(substitute, jnp.zeros(size, u.dtype),
                                   (inverse_upper, upper_right, blocks), reverse=True)
        return center.at[order_j].add(solution.reshape(padded)[:num_states])

    def position_fn(values):
        offset = jnp.zeros(padded + size, values.dtype).at[:num_states].set(
            (values - center)[order_j]).reshape(count + 1, size)
        u = (jnp.einsum("nij,nj->ni", upper_diagonal, offset[:-1])
             + jnp.einsum("nij,nj->ni", upper_right, offset[1:]))
        return u.reshape(padded)[:num_states]

    return chain_variable_fn, position_fn
