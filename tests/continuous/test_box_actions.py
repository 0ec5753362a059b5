"""Continuous ValueWalk with Box actions: the normaliser, the density, the apprentice."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from scipy.special import erf, logsumexp

from valuewalk.continuous import navigation
from valuewalk.continuous.box_actions import (
    ActionBox,
    log_normaliser,
    normaliser_error,
)
from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.target import ContinuousTarget
from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_box_actions")


@pytest.fixture(scope="module")
def navigation_demos():
    from valuewalk.continuous.experts import generate_demonstrations

    return generate_demonstrations(navigation.ENV_ID, 2, seed=0, progress=False)


@pytest.mark.parametrize("kwargs, message", [
    ({"normaliser_size": 0}, "positive integer"), ({"normaliser_size": 2.5}, "positive integer"),
    ({"normaliser_size": True}, "positive integer"), ({"value_size": -1}, "positive integer"),
    ({"value_size": 300}, "at most the normaliser size"),
    ({"normaliser_set": "grid"}, "normaliser set"),
    ({"low": (0.0, 1.0)}, "low < high"), ({"high": (1.0, np.nan)}, "finite"),
    ({"high": (1.0,)}, "one shape")])
def test_action_box_refuses_bad_settings(kwargs, message):
    settings = {"low": (-1.0, -1.0), "high": (1.0, 1.0), **kwargs}
    with pytest.raises(InputError, match=message):
        ActionBox(**settings)


def test_normaliser_against_closed_forms():
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 4096)
    actions = box.action_set()
    assert actions.shape == (4096, 2) and np.all(np.abs(actions) <= 1)
    alpha = 3.0
    constant = log_normaliser(alpha, jnp.full((1, 4096), 0.7), box.log_volume)
    assert float(constant[0]) == pytest.approx(np.log(4.0) + alpha * 0.7, rel=1e-12)
    quadratic = -np.sum(actions**2, axis=1)  # Q(a) = -|a|^2
    exact = 2 * np.log(np.sqrt(np.pi / alpha) * erf(np.sqrt(alpha)))
    estimate = float(log_normaliser(alpha, jnp.asarray(quadratic)[None], box.log_volume)[0])
    assert estimate == pytest.approx(exact, abs=2e-3)
    few = ActionBox((-1.0, -1.0), (1.0, 1.0), 4, 4)
    worse = float(log_normaliser(alpha, jnp.asarray(-np.sum(few.action_set()**2, 1))[None],
                                 few.log_volume)[0])
    assert abs(worse - exact) > 10 * abs(estimate - exact)


def _independent_log_density(target, flat, data, config, box):
    """The density of the module docstring in NumPy, from the network's weights directly."""
    params = target.unravel(jnp.asarray(flat))
    layers = [(np.asarray(w), np.asarray(b)) for w, b in params]
    shift, scale = data.observations.mean(0), data.observations.std(0)

    def q(states, actions):
        hidden = np.concatenate([(states - shift) / scale, actions], axis=-1)  # box is [-1, 1]
        for index, (w, b) in enumerate(layers):
            hidden = hidden @ w + b
            if index < len(layers) - 1:
                hidden = np.tanh(hidden)
        return hidden[..., 0]

    action_set = target.action_set
    alpha = config.rationality

    def on_set(states):
        return q(np.repeat(states[:, None], len(action_set), 1),
                 np.broadcast_to(action_set, (len(states), *action_set.shape)))

    taken = q(data.observations, data.actions)
    log_z = np.log(4.0) + logsumexp(alpha * on_set(data.observations), 1) - np.log(
        len(action_set))
    log_likelihood = np.sum(alpha * taken - log_z)
    values = on_set(data.next_observations)[:, :box.value_size].max(1)
    rewards = taken - config.discount * (1 - data.terminated) * values
    points = np.concatenate([data.observations, data.actions], 1)
    squared = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = config.gp_variance * np.exp(-squared / (2 * config.lengthscale**2)) \
        + config.gp_jitter * np.eye(len(points))
    sign, log_det = np.linalg.slogdet(covariance)
    gp = -0.5 * (rewards @ np.linalg.solve(covariance, rewards) + log_det
                 + len(points) * np.log(2 * np.pi))
    return log_likelihood + gp - 0.5 * np.sum(flat**2 / config.weight_prior_std**2)


def test_log_density_matches_an_independent_computation(navigation_demos):
    config = ContinuousConfig(hidden_sizes=(5,), lengthscale=1.0, rationality=4.0)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 32, 16)
    target = ContinuousTarget(navigation_demos, box, config)
    size = ravel_pytree(target.init_params(jax.random.key(0)))[0].size
    for seed in range(3):
        flat = np.random.default_rng(seed).normal(size=size)
        ours = float(target.logdensity_fn(jnp.asarray(flat)))
        assert ours == pytest.approx(_independent_log_density(
            target, flat, navigation_demos, config, box), rel=1e-9)


def test_normaliser_error_shrinks_with_the_set(navigation_demos):
    config = ContinuousConfig(hidden_sizes=(8,), lengthscale=1.0, map_steps=300)
    errors = []
    for size in (8, 512):
        box = ActionBox((-1.0, -1.0), (1.0, 1.0), size, 8)
        target = ContinuousTarget(navigation_demos, box, config)
        errors.append(normaliser_error(target, target.map_fits(2, 0), reference_size=8192))
    assert errors[1]["mean_abs"] < errors[0]["mean_abs"] / 5
    assert errors[1]["reference_mean_abs"] < errors[1]["mean_abs"]


def test_box_apprentice_maximises_the_posterior_median(navigation_demos):
    from valuewalk.continuous.apprentice import box_greedy_action_fn

    config = ContinuousConfig(hidden_sizes=(6,), lengthscale=1.0)
    box = ActionBox((-1.0, -1.0), (1.0, 1.0), 16, 16)
    target = ContinuousTarget(navigation_demos, box, config)
    size = ravel_pytree(target.init_params(jax.random.key(0)))[0].size
    theta = np.random.default_rng(1).normal(size=(1, 9, size))
    dense = box.grid(7)
    act = box_greedy_action_fn(target, theta, dense, max_draws=9)
    observations = navigation_demos.observations[:5]
    q_values = np.stack([np.asarray(target.q_on_set(target.unravel(jnp.asarray(flat)),
                                                    jnp.asarray(observations), jnp.asarray(dense)))
                         for flat in theta[0]])  # [D, B, J]
    expected = dense[np.argmax(np.median(q_values, axis=0), axis=1)]
    np.testing.assert_allclose(act(observations), expected)


def test_box_actions_are_validated(navigation_demos):
    fields = {key: getattr(navigation_demos, key) for key in (
        "observations", "actions", "next_observations", "terminated", "truncated", "episode",
        "returns")}
    assert navigation_demos.action_dim == 2
    with pytest.raises(InputError, match="NaN"):
        Transitions(**{**fields, "actions": np.where(np.arange(len(navigation_demos))[:, None]
                                                       == 3, np.nan, fields["actions"])})
    with pytest.raises(InputError, match="shape"):
        Transitions(**{**fields, "actions": fields["actions"][:-1]})
    with pytest.raises(InputError, match="continuous actions"):
        navigation_demos.check_actions(2)
    with pytest.raises(InputError, match="outside the action box"):
        navigation_demos.check_action_box(np.array([-0.5, -0.5]), np.array([0.5, 0.5]))
    with pytest.raises(InputError, match="2-dimensional"):
        navigation_demos.check_action_box(np.array([-1.0]), np.array([1.0]))


def test_the_apprentice_set_stays_bounded_in_many_dimensions():
    assert ActionBox((-1.0, -1.0), (1.0, 1.0)).dense_set(21).shape == (441, 2)
    many = ActionBox((-1.0,) * 6, (2.0,) * 6).dense_set(21, max_size=1024)
    assert many.shape == (1024, 6) and np.all((many >= -1) & (many <= 2))
