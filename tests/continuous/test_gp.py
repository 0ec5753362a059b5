"""The GP reward prior: exact (dense or in independent blocks) and FITC low-rank against
SciPy."""


import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from valuewalk.continuous.gp import (
    exact_prior,
    gp_log_density,
    gp_prior,
    independent_blocks,
    rbf_kernel,
)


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


def clustered_points(rng, sizes, lengthscale):
    """Clusters of ``sizes`` points, 60 length-scales apart (the kernel between them is below
    1e-300), shuffled together: ``(points [N, 2], cluster of each point [N])``."""
    centres = 60 * lengthscale * np.arange(len(sizes))
    points = np.concatenate([np.column_stack([np.full(size, centre), np.zeros(size)])
                             + 0.8 * lengthscale * rng.normal(size=(size, 2))
                             for centre, size in zip(centres, sizes, strict=True)])
    cluster = np.repeat(np.arange(len(sizes)), sizes)
    order = rng.permutation(len(points))
    return points[order], cluster[order]


def test_independent_blocks_give_the_exact_gaussian(rng):
    import jax

    lengthscale, sizes = 0.05, (45, 1, 38, 3, 1, 12)  # two large blocks, four stacked small
    points, cluster = clustered_points(rng, sizes, lengthscale)
    blocks = independent_blocks(points, lengthscale, max_pairs=10**6)
    assert sorted(tuple(sorted(set(cluster[b]))) for b in blocks) == [(c,) for c in
                                                                       range(len(sizes))]
    prior = gp_prior(points, lengthscale, variance=1.3, jitter=0.1)
    assert [f.shape for f in prior.factors] == [(45, 45), (38, 38), (4, 32, 32)]
    squared = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = 1.3 * np.exp(-squared / (2 * lengthscale**2)) + 0.1 * np.eye(len(points))
    rewards = rng.normal(size=len(points))
    expected = multivariate_normal(np.zeros(len(points)), covariance).logpdf(rewards)
    value, gradient = jax.value_and_grad(lambda r: gp_log_density(prior, r))(
        jnp.asarray(rewards))
    assert float(value) == pytest.approx(expected, rel=1e-10)
    np.testing.assert_allclose(gradient, -np.linalg.solve(covariance, rewards), rtol=1e-8,
                               atol=1e-10)
    dense = exact_prior(jnp.asarray(points), [np.arange(len(points))], lengthscale, 1.3, 0.1)
    assert prior.log_det == pytest.approx(dense.log_det, rel=1e-12)


def test_blocks_join_at_the_cutoff_and_give_way_to_fitc():
    # two points: one block while the kernel between them is at least 1e-300 of the variance
    lengthscale = 0.1
    cutoff = np.sqrt(2 * lengthscale**2 * 300 * np.log(10))
    for distance, count in ((0.999 * cutoff, 1), (1.001 * cutoff, 2)):
        points = np.array([[0.0, 0.0], [distance, 0.0]])
        assert len(independent_blocks(points, lengthscale, max_pairs=4)) == count
    # more close pairs than the exact prior may hold: no blocks, and gp_prior turns to FITC
    points = np.random.default_rng(1).normal(size=(30, 2)) * 0.01
    assert independent_blocks(points, lengthscale, max_pairs=30**2 - 1) is None
    assert gp_prior(points, lengthscale, exact_max_points=29).low_rank is not None
    assert gp_prior(points, lengthscale, exact_max_points=30).low_rank is None
