"""The banded Laplace whitening against the dense Hessian it stands in for."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from valuewalk.tabular.inference.valuewalk import map_estimate
from valuewalk.tabular.inference.valuewalk.band_whitening import (
    band_laplace_whitening,
    hessian_band,
    hessian_band_order,
)
from valuewalk.tabular.mdp.bellman import SparseMDP, reward_from_state_values
from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld
from valuewalk.tabular.mdp.random_mdp import random_mdp
from valuewalk.tabular.model import ModelConfig, boltzmann_log_likelihood_fn, log_prior_of


def _smooth_density(mdp, demos, temperature):
    sparse = SparseMDP.from_mdp(mdp)
    model = ModelConfig(rationality=1.0)
    prior, likelihood = log_prior_of(model), boltzmann_log_likelihood_fn(mdp, demos, model)

    def density(values):
        reward, q_values, _ = reward_from_state_values(sparse, values, temperature)
        return prior(reward) + likelihood(q_values)

    return density


def _dense_band(hessian, order, half_bandwidth):
    permuted = hessian[np.ix_(order, order)]
    size = hessian.shape[0]
    band = np.zeros((half_bandwidth + 1, size))
    for offset in range(half_bandwidth + 1):
        band[offset, : size - offset] = np.diagonal(permuted, -offset)
    return band, permuted


@pytest.mark.parametrize("problem", ["gridworld", "random"])
def test_band_holds_the_whole_hessian_and_the_map_whitens_it(problem):
    if problem == "gridworld":
        mdp, reward = gridworld(7)
    else:
        mdp, reward = random_mdp(40, num_successors=2, seed=3)
    demos = boltzmann_demonstrations(mdp, reward, 30, 1.0, seed=1)
    density = _smooth_density(mdp, demos, 10.0)
    at = map_estimate(density, (mdp.num_states,))  # where the whitening is built
    indices, probabilities = mdp.successors
    order, half_bandwidth = hessian_band_order(indices, probabilities > 0)
    assert half_bandwidth < mdp.num_states - 1  # a band, not the whole matrix
    hessian = np.asarray(jax.jit(jax.hessian(density))(at))
    expected, permuted = _dense_band(hessian, order, half_bandwidth)
    # nothing of the Hessian lies outside the band the pattern predicts
    outside = np.abs(np.subtract.outer(np.arange(mdp.num_states), np.arange(mdp.num_states)))
    assert np.all(permuted[outside > half_bandwidth] == 0.0)
    np.testing.assert_allclose(hessian_band(density, at, order, half_bandwidth), expected,
                               rtol=1e-9, atol=1e-9 * np.abs(hessian).max())
    maps = band_laplace_whitening(density, at, order, half_bandwidth)
    assert maps is not None
    chain_variable_fn, position_fn = maps
    columns = np.asarray(jax.vmap(chain_variable_fn)(jnp.eye(mdp.num_states)) - at).T  # C
    # C^T (-H) C = I: the chain's position is standard normal under the Laplace approximation
    np.testing.assert_allclose(columns.T @ (-hessian) @ columns, np.eye(mdp.num_states),
                               atol=1e-8)
    values = at + jnp.asarray(np.random.default_rng(1).normal(size=mdp.num_states))
    np.testing.assert_allclose(jax.jit(lambda v: chain_variable_fn(position_fn(v)))(values),
                               values, atol=1e-10)


def test_a_too_narrow_band_is_caught_by_the_whitening_check():
    """Negative control: claiming half the band gives a map that does not whiten the Hessian."""
    mdp, reward = gridworld(7)
    demos = boltzmann_demonstrations(mdp, reward, 30, 1.0, seed=1)
    density = _smooth_density(mdp, demos, 10.0)
    at = map_estimate(density, (mdp.num_states,))
    indices, probabilities = mdp.successors
    order, half_bandwidth = hessian_band_order(indices, probabilities > 0)
    maps = band_laplace_whitening(density, at, order, half_bandwidth // 2)
    hessian = np.asarray(jax.jit(jax.hessian(density))(at))
    assert maps is not None  # a factor is found (of the wrong matrix), so the check below runs
    columns = np.asarray(jax.vmap(maps[0])(jnp.eye(mdp.num_states)) - at).T
    assert not np.allclose(columns.T @ (-hessian) @ columns, np.eye(mdp.num_states), atol=1e-3)


def test_an_indefinite_hessian_is_shifted_to_a_factor_that_whitens_and_inverts():
    """The fallback where the negative Hessian at the MAP is not positive definite: its diagonal
    is shifted by twice the most negative eigenvalue, and the map whitens the shifted matrix."""
    size = 12
    precision = (np.diag(np.full(size, 1.0)) + np.diag(np.full(size - 1, 0.8), 1)
                 + np.diag(np.full(size - 1, 0.8), -1))  # tridiagonal, eigenvalues 1 + 1.6 cos
    smallest = np.linalg.eigvalsh(precision)[0]
    assert smallest < 0  # indefinite, so the first banded Cholesky fails
    at = jnp.asarray(np.random.default_rng(0).normal(size=size))
    matrix = jnp.asarray(precision)

    def density(values):
        offset = values - at
        return -0.5 * offset @ matrix @ offset

    maps = band_laplace_whitening(density, at, np.arange(size), 1)
    assert maps is not None
    chain_variable_fn, position_fn = maps
    columns = np.asarray(jax.vmap(chain_variable_fn)(jnp.eye(size)) - at).T
    shifted = precision + 2.0 * abs(smallest) * np.eye(size)
    np.testing.assert_allclose(columns.T @ shifted @ columns, np.eye(size), atol=1e-6)
    values = at + jnp.asarray(np.random.default_rng(1).normal(size=size))
    np.testing.assert_allclose(chain_variable_fn(position_fn(values)), values, atol=1e-10)
