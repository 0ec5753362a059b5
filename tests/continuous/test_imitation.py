"""EDM: one network is the policy and, through logsumexp of its logits, an energy model of the
expert's state occupancy."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import spearmanr

from valuewalk.continuous import imitation
from valuewalk.data.transitions import Transitions

CENTRES = np.array([[-1.5, 0.5], [1.5, -0.5]])
SD = 0.4


def _two_blobs(num_points=600, seed=0):
    """States from two Gaussian blobs; the expert pushes right on the right blob."""
    rng = np.random.default_rng(seed)
    states = CENTRES[rng.integers(2, size=num_points)] + SD * rng.standard_normal((num_points, 2))
    actions = (states[:, 0] > 0).astype(np.int64)
    flags = np.zeros(num_points, bool)
    return Transitions(states, actions, states, flags, flags, np.zeros(num_points, np.int64),
                       np.zeros(1))


def _true_log_density(states):
    squared = ((states[:, None, :] - CENTRES[None]) ** 2).sum(-1)
    return np.log(np.exp(-squared / (2 * SD**2)).sum(1))


def _fit(data, occupancy_weight, seed):
    config = dataclasses.replace(
        imitation.EDM_CONFIG, occupancy_weight=occupancy_weight, buffer_size=2000,
        training=dataclasses.replace(imitation.EDM_CONFIG.training, num_steps=1500, seed=seed))
    return imitation.fit_edm(data, 2, config)


# make test-slow (a quality check); fast: EDM's control run in test_continuous_cli.py
@pytest.mark.slow
def test_edm_learns_the_policy_and_the_state_occupancy():
    data = _two_blobs()
    grid = np.random.default_rng(1).uniform(-3, 3, size=(2000, 2))
    truth = _true_log_density(grid)
    correlations = {}
    for weight, seed in ((1.0, 0), (1.0, 1), (0.0, 0)):
        probabilities, losses, log_occupancy = _fit(data, weight, seed)
        assert np.all(np.isfinite(losses))
        chosen = np.argmax(np.asarray(probabilities(jnp.asarray(data.observations))), axis=1)
        assert np.mean(chosen == data.actions) > 0.98
        correlations[weight, seed] = spearmanr(np.asarray(log_occupancy(jnp.asarray(grid))),
                                               truth).statistic
    # measured: 0.58 and 0.71 with the occupancy term, 0.31 without it (seeds 1-3: 0.54-0.71
    # against 0.26-0.35)
    assert correlations[1.0, 0] > 0.45 and correlations[1.0, 1] > 0.45
    # the negative control: the same network trained on the cross-entropy alone
    assert correlations[0.0, 0] < 0.45
    assert min(correlations[1.0, 0], correlations[1.0, 1]) > correlations[0.0, 0] + 0.15
