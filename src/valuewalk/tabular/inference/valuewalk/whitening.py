"""The whitenings of the tabular chain: a fixed linear map from the position NUTS moves over to
the chain variable (dense Laplace, the Hessian's band, the MAP policy's Bellman operator, the
diagonal; the module docstring of :mod:`valuewalk.tabular.inference.valuewalk` says why).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.tabular.inference.valuewalk.band_whitening import (
    band_laplace_whitening,
    band_whitening_affordable,
    hessian_band_order,
)
from valuewalk.tabular.inference.valuewalk.config import ValueWalkConfig
from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.bellman import (
    expected_next,
    policy_evaluation_matrix,
)

__all__ = [
    "Whitening", "whitening_maps", "whitening_functions", "WHITENING_BLOCK",
    "BELLMAN_FACTOR_MAX_BAND", "bellman_factor_affordable",
]


class Whitening(NamedTuple):
    """A whitening as built on the host: its ``name`` (``ValueWalkTarget.whitening``), the
    arrays of a map written in JAX (``arrays``, a dict, the data of a
    :class:`~valuewalk.tabular.inference.valuewalk.target.ValueWalkModel`; None for the maps
    below), or
    ``maps``, ``(chain_variable_fn, position_fn)`` closing over host objects (a sparse LU, a
    band factor; None otherwise). :func:`whitening_functions` gives the maps of either."""

    name: str
    arrays: dict | None = None
    maps: tuple | None = None


def whitening_maps(mdp, sparse, model, config: ValueWalkConfig, reference_policy,
                   smooth_logdensity, map_variable, custom_prior: bool,
                   hessian_fn=None) -> Whitening:
    """The whitening ``config.preconditioner`` asks for, at this size. Laplace above
    ``config.dense_whitening_max_dimension`` dimensions, for state values: the Hessian's band
    where it is affordable (and ``config.band_whitening``) and positive definite and the prior
    is a built-in (separable) one, else the MAP policy's Bellman operator where its sparse LU
    is affordable, else the diagonal. ``hessian_fn(flat_map) -> [D, D]``: the smooth
    density's Hessian (default: ``jax.hessian`` of ``smooth_logdensity``, compiled here)."""
    if config.preconditioner == "policy":
        evaluation = policy_evaluation_matrix(mdp, reference_policy)
        return Whitening("policy", {"evaluation": jnp.asarray(evaluation),
                                    "reference_policy": jnp.asarray(reference_policy)})
    shape, max_dense = map_variable.shape, config.dense_whitening_max_dimension
    if map_variable.size <= max_dense or model.reward_type != "state":
        if map_variable.size <= max_dense:
            return Whitening("dense-laplace", _laplace_arrays(smooth_logdensity, map_variable,
                                                              shape, hessian_fn))
        return Whitening("diagonal", _diagonal_arrays(smooth_logdensity, map_variable, shape))
    if not custom_prior and config.band_whitening:
        indices, probabilities = mdp.successors
        order, half_bandwidth = hessian_band_order(indices, probabilities > 0)
        if band_whitening_affordable(mdp.num_states, half_bandwidth):
            maps = band_laplace_whitening(smooth_logdensity, map_variable, order,
                                          half_bandwidth)
            if maps is not None:
                return Whitening("band-laplace", maps=maps)
    if bellman_factor_affordable(mdp, reference_policy):
        return Whitening("bellman-diagonal", maps=_sparse_bellman_whitening(
            mdp, sparse, reference_policy, smooth_logdensity, map_variable))
    return Whitening("diagonal", _diagonal_arrays(smooth_logdensity, map_variable, shape))


def whitening_functions(whitening: str, arrays: dict | None, maps: tuple | None,
                        sparse, shape: tuple, reward_type: str):
    """``(chain_variable_fn, position_fn)`` of a :class:`Whitening` (its ``name``, ``arrays``
    and ``maps``); pure JAX on ``arrays`` and ``sparse``, so traceable with them as
    arguments."""
    if maps is not None:
        return maps
    if whitening == "policy":
        return _policy_maps(arrays, sparse, reward_type)
    flat_map = arrays["flat_map"]
    if whitening == "diagonal":
        scale = arrays["scale"]

        def chain_variable_fn(u):
            return (flat_map + scale * u.ravel()).reshape(shape)

        def position_fn(variable):
            return ((variable.ravel() - flat_map) / scale).reshape(shape)

        return chain_variable_fn, position_fn
    root, inverse_root = arrays["root"], arrays["inverse_root"]

    def chain_variable_fn(u):
        return (flat_map + inverse_root.T @ u.ravel()).reshape(shape)

    def position_fn(variable):
        return (root.T @ (variable.ravel() - flat_map)).reshape(shape)

    return chain_variable_fn, position_fn


def _diagonal_arrays(smooth_logdensity, map_variable, shape) -> dict:
    """``variable = map + u / sqrt(-diag H)``, ``H`` the Hessian at the MAP, computed by
    Hessian-vector products, never the dense Hessian: the dense map costs ``D^2`` per
    gradient (5.3M multiply-adds at 2,304 states). (State values there get
    :func:`_sparse_bellman_whitening` where its sparse LU is affordable.)"""
    flat_map = map_variable.ravel()

    def flat_density(flat):
        return smooth_logdensity(flat.reshape(shape))

    curvature = jnp.asarray(_curvature_diagonal(flat_density, flat_map))
    curvature = jnp.maximum(curvature, 1e-9 * jnp.max(curvature))
    return {"flat_map": flat_map, "scale": 1.0 / jnp.sqrt(curvature)}


def _laplace_arrays(smooth_logdensity, map_variable, shape, hessian_fn=None) -> dict:
    """``variable = map + L^-T u`` with ``L L^T`` the negative Hessian at the MAP: the MAP,
    ``L`` (``root``) and ``L^-1`` (``inverse_root``)."""
    flat_map = map_variable.ravel()
    if hessian_fn is None:
        hessian_fn = jax.jit(jax.hessian(lambda flat: smooth_logdensity(flat.reshape(shape))))
    hessian = hessian_fn(flat_map)  # jitted: eagerly it runs op by op
    # (timed in benchmarks/RESULTS.md, "Development measurements")
    precision = -0.5 * (hessian + hessian.T)
    eigenvalues, eigenvectors = jnp.linalg.eigh(precision)
    # A kink of the hard max can leave a direction flat at the MAP: floor its curvature.
    eigenvalues = jnp.maximum(eigenvalues, 1e-9 * jnp.max(eigenvalues))
    return {"flat_map": flat_map,
            "root": eigenvectors * jnp.sqrt(eigenvalues),  # precision = root root^T
            "inverse_root": (eigenvectors / jnp.sqrt(eigenvalues)).T}  # root^-1


WHITENING_BLOCK = 256
BELLMAN_FACTOR_MAX_BAND = 2**22  # states x bandwidth: the largest LU the whitening attempts


def _curvature_diagonal(density, at, directions_of=None) -> np.ndarray:
    """``-diag(J^T H J)`` for ``H`` the Hessian of ``density`` at ``at [D]``, by
    ``WHITENING_BLOCK`` Hessian-vector products at a time (D in all, no ``D x D`` array).

    ``directions_of(begin, end)`` gives the columns ``begin:end`` of ``J`` as an array
    ``[D, end - begin]``; by default ``J = I`` (the Hessian's own diagonal).
    """
    dimension = at.shape[0]
    gradient = jax.grad(density)
    hessian_products = jax.jit(jax.vmap(
        lambda direction: jax.jvp(gradient, (at,), (direction,))[1]))
    curvature = np.zeros(dimension)
    for begin in range(0, dimension, WHITENING_BLOCK):
        end = min(begin + WHITENING_BLOCK, dimension)
        if directions_of is None:
            columns = np.zeros((dimension, end - begin))
            columns[np.arange(begin, end), np.arange(end - begin)] = 1.0
        else:
            columns = directions_of(begin, end)
        products = np.asarray(hessian_products(jnp.asarray(columns.T)))
        curvature[begin:end] = -np.sum(products * columns.T, axis=1)
    return curvature


def bellman_factor_affordable(mdp: TabularMDP, policy: np.ndarray) -> bool:
    """Whether a sparse LU of ``I - diag(c) P_policy`` is cheap enough for the whitening: its
    bandwidth after a reverse Cuthill-McKee ordering, times the number of states, is at most
    ``BELLMAN_FACTOR_MAX_BAND``, a bound on the factor's fill.

    A ``w x w`` gridworld passes (its band is about ``w``); a random MDP with uniform
    successors does not (its LU fills in almost completely).
    """
    import scipy.sparse.csgraph

    matrix = mdp.policy_matrix(np.asarray(policy)) + scipy.sparse.identity(
        mdp.num_states, format="csr")
    order = scipy.sparse.csgraph.reverse_cuthill_mckee(matrix.tocsr(), symmetric_mode=False)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    coordinates = matrix.tocoo()
    bandwidth = int(np.max(np.abs(rank[coordinates.row] - rank[coordinates.col])))
    return mdp.num_states * (bandwidth + 1) <= BELLMAN_FACTOR_MAX_BAND


def _sparse_bellman_whitening(mdp, sparse, reference_policy, smooth_logdensity, map_variable):
    """State values above ``dense_whitening_max_dimension`` states:
    ``V = M0^-1 (z_map + d * u)`` with ``M0 = I - diag(c) P_pi0`` (pi0 the MAP's greedy policy)
    applied by a sparse LU (:mod:`valuewalk.tabular.mdp.policy_solve`), ``z_map = M0 V_map``, and
    ``d = 1 / sqrt(diag(-J^T H J))`` the Laplace scales in ``z`` (``J = M0^-1``, ``H`` the
    Hessian of the smooth density at the MAP in ``V``).

    ``z`` is the reward wherever the greedy policy is pi0, so this removes the prior's value
    correlations (the dense Laplace map's main work) at the cost of two sparse solves per
    gradient, and the diagonal scales the likelihood's curvature. ``diag(J^T H J)`` is computed
    from ``WHITENING_BLOCK`` columns of ``J`` at a time, by Hessian-vector products in ``V``.
    """
    from valuewalk.tabular.mdp.policy_solve import policy_solve_fn

    solve, host_solve = policy_solve_fn(mdp, reference_policy)
    num_states = mdp.num_states
    states = jnp.arange(num_states)
    pi0 = jnp.asarray(reference_policy)

    def bellman(values):  # M0 V, a sparse product
        return values - sparse.continuation * expected_next(sparse, values)[states, pi0]

    def columns_of_inverse(begin, end):  # [S, end - begin] columns of J = M0^-1
        unit = np.zeros((num_states, end - begin))
        unit[np.arange(begin, end), np.arange(end - begin)] = 1.0
        return host_solve(unit)

    curvature = _curvature_diagonal(smooth_logdensity, map_variable, columns_of_inverse)
    curvature = np.maximum(curvature, 1e-9 * curvature.max())
    scale = jnp.asarray(1.0 / np.sqrt(curvature))
    center = bellman(map_variable)

    def chain_variable_fn(u):
        return solve(center + scale * u)

    def position_fn(values):
        return (bellman(values) - center) / scale

    return chain_variable_fn, position_fn


def _policy_maps(arrays: dict, sparse, reward_type: str):
    """``V = (I - diag(c) P_pi0)^-1 z``, or its Woodbury form for Q (see the module docstring);
    ``arrays``: the ``evaluation`` matrix ``(I - diag(c) P_pi0)^-1`` and ``reference_policy``
    pi0."""
    evaluation, pi0 = arrays["evaluation"], arrays["reference_policy"]
    states = jnp.arange(evaluation.shape[0])
    if reward_type == "state":

        def chain_variable_fn(z):
            return evaluation @ z

        def position_fn(values):
            return values - sparse.continuation * expected_next(sparse, values)[states, pi0]

    else:

        def chain_variable_fn(z):
            values = evaluation @ z[states, pi0]
            return z + sparse.continuation[:, None] * expected_next(sparse, values)

        def position_fn(q_values):
            return q_values - sparse.continuation[:, None] * expected_next(
                sparse, q_values[states, pi0]
            )

    return chain_variable_fn, position_fn
