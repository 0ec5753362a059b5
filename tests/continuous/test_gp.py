"""The GP reward prior: exact and FITC low-rank against SciPy."""


import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from valuewalk.continuous.gp import gp_log_density, gp_prior, rbf_kernel


def test_gp_log_density_matches_direct_multivariate_normal(rng):
    points = rng.normal(size=(40, 3))
    rewards = rng.normal(size=40)
    prior = gp_prior(points, lengthscale=0.7, variance=1.3, jitter=0.1)
    covariance = 1.3 * np.exp(-((points[:, None] - points[None]) ** 2).sum(-1) / (2 * 0.49))
    covariance += 0.1 * np.eye(40)
    expected = multivariate_normal(np.zeros(40), covariance).logpdf(rewards)
    assert float(gp_log_density(prior, jnp.asarray(rewards))) == pytest.approx(expected, rel=1e-9)


def test_low_rank_prior_is_the_fitc_gaussian_with_exact_variances(rng):
    points = rng.normal(size=(60, 2))
    rewards = rng.normal(size=60)
    prior = gp_prior(points, lengthscale=1.0, variance=1.3, jitter=0.1, num_inducing=15,
                     exact_max_points=10)
    assert prior.low_rank is not None
    low_rank = np.asarray(prior.low_rank)
    covariance = low_rank @ low_rank.T + np.diag(np.asarray(prior.diagonal))
    # FITC: every marginal variance is the exact kernel's, variance + jitter.
    np.testing.assert_allclose(np.diag(covariance), 1.4, rtol=1e-10)
    expected = multivariate_normal(np.zeros(60), covariance).logpdf(rewards)
    assert float(gp_log_density(prior, jnp.asarray(rewards))) == pytest.approx(expected, rel=1e-8)

    # On trajectory-like points (small steps, as demonstrations are) evenly spaced inducing
    # points approximate the exact kernel closely, and more closely with more of them.
    path = np.cumsum(rng.normal(size=(60, 2)) * 0.1, axis=0)
    exact = np.asarray(rbf_kernel(jnp.asarray(path), jnp.asarray(path), 0.5))
    errors = []
    for num_inducing in (8, 30):
        low_rank = gp_prior(path, 0.5, num_inducing=num_inducing, exact_max_points=10).low_rank
        errors.append(np.abs(np.asarray(low_rank @ low_rank.T) - exact).max())
    assert errors[1] < 0.02 and errors[1] < errors[0] / 5
