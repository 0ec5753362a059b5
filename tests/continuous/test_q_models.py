"""The linear Q-models (features, last-layer, linearised): their density against one written
separately in NumPy, the whitened sampler against a closed-form Gaussian posterior (with a
wrong-scale negative control), and their one-line errors."""

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.target import ContinuousTarget
from valuewalk.continuous.valuewalk import sample_continuous
from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.data.transitions import Transitions

pytestmark = pytest.mark.xdist_group("test_q_models")


def small_transitions(num_actions: int, seed: int = 3, length: int = 10) -> Transitions:
    """``length`` pairs of a 2-d state in two episodes (the first terminated)."""
    rng = np.random.default_rng(seed)
    observations = rng.normal(size=(length, 2))
    next_observations = np.r_[observations[1:], rng.normal(size=(1, 2))]
    terminated = np.zeros(length, bool)
    terminated[4] = True
    truncated = np.zeros(length, bool)
    truncated[-1] = True
    actions = rng.integers(num_actions, size=length)
    return Transitions(observations, actions, next_observations, terminated, truncated,
                       np.repeat([0, 1], [5, length - 5]), np.array([1.0, 2.0]))


def numpy_features(observations, data, config):
    """``[N, F]`` random Fourier features, from the model's definition: the standardised state,
    frequencies N(0, 1) / l and phases U(0, 2 pi) drawn from the feature seed."""
    rng = np.random.default_rng(config.feature_seed)
    frequencies = rng.normal(size=(observations.shape[1], config.num_features))
    phases = rng.uniform(0.0, 2.0 * np.pi, size=config.num_features)
    standard = (observations - data.observations.mean(0)) / data.observations.std(0)
    return np.sqrt(2.0 / config.num_features) * np.cos(
        standard @ frequencies / config.feature_lengthscale + phases)


def numpy_features_log_density(theta, data, config, num_actions):
    """``theta [F * A + A]`` (``w [F, A]`` row-major, then ``c [A]``) -> the log density."""
    count = config.num_features
    weights, bias = theta[:count * num_actions].reshape(count, num_actions), \
        theta[count * num_actions:]
    q_now = numpy_features(data.observations, data, config) @ weights + bias
    q_next = numpy_features(data.next_observations, data, config) @ weights + bias
    return numpy_log_density(q_now, q_next, theta, data, config)


def test_features_density_equals_one_written_in_numpy():
    data = small_transitions(3)
    config = ContinuousConfig(q_model="features", num_features=7, feature_lengthscale=0.8,
                              rationality=2.0, discount=0.9, lengthscale=1.0)
    target = ContinuousTarget(data, 3, config)
    rng = np.random.default_rng(0)
    for _ in range(4):
        theta = rng.normal(size=7 * 3 + 3)
        assert float(target.logdensity_fn(jnp.asarray(theta))) == pytest.approx(
            numpy_features_log_density(theta, data, config, 3), rel=1e-10)


def test_last_layer_model_reproduces_its_map_network():
    """At the MAP network's own output layer the frozen model's Q is the network's Q."""
    data = small_transitions(2)
    config = ContinuousConfig(q_model="last-layer", hidden_sizes=(4, 3), map_steps=100)
    target = ContinuousTarget(data, 2, config)
    network = ContinuousTarget(data, 2, ContinuousConfig(hidden_sizes=(4, 3), map_steps=100))
    flat_network = network.map_fits(1, config.feature_seed)[0]
    layers = network.unravel(jnp.asarray(flat_network))
    output_weights, output_bias = layers[-1]
    np.testing.assert_allclose(target.q_model.frozen, flat_network[:-4])  # all but 3 + 1
    flat = jnp.concatenate([output_weights[:, 0], output_bias])
    np.testing.assert_allclose(
        target.q_values_fn(target.unravel(flat), jnp.asarray(data.observations)),
        network.q_values_fn(layers, jnp.asarray(data.observations)), rtol=1e-12)


def test_box_features_density_uses_joint_state_action_features():
    """Box actions: Q at pairs equals ``phi(s, a)^T w + c`` written in NumPy."""
    from valuewalk.continuous.box_actions import ActionBox

    data = small_transitions(2)
    rng = np.random.default_rng(1)
    box_data = Transitions(data.observations, rng.uniform(-2, 2, size=(len(data), 1)),
                           data.next_observations, data.terminated, data.truncated,
                           data.episode, data.returns)
    config = ContinuousConfig(q_model="features", num_features=5, feature_lengthscale=1.0)
    target = ContinuousTarget(box_data, ActionBox((-2.0,), (2.0,), 16, 8), config)
    theta = rng.normal(size=6)
    basis = np.random.default_rng(config.feature_seed)
    frequencies = basis.normal(size=(3, 5))
    phases = basis.uniform(0.0, 2.0 * np.pi, size=5)
    inputs = np.c_[(box_data.observations - box_data.observations.mean(0))
                   / box_data.observations.std(0), box_data.actions / 2.0]
    expected = np.sqrt(2 / 5) * np.cos(inputs @ frequencies + phases) @ theta[:5] + theta[5]
    np.testing.assert_allclose(target.q_pairs(target.unravel(jnp.asarray(theta)),
                                              jnp.asarray(box_data.observations),
                                              jnp.asarray(box_data.actions)), expected,
                               rtol=1e-10)
    # on an action set (the normaliser's, V's): Q [B, J] at every state and set action, which
    # the model computes by the angle-sum identity rather than as these cosines
    actions = np.linspace(-2.0, 2.0, 7)[:, None]
    grid = np.c_[np.repeat(inputs[:, :-1], len(actions), axis=0),  # the state part
                 np.tile(actions / 2.0, (len(inputs), 1))]
    on_set = (np.sqrt(2 / 5) * np.cos(grid @ frequencies + phases) @ theta[:5]
              + theta[5]).reshape(len(inputs), len(actions))
    np.testing.assert_allclose(target.q_on_set(target.unravel(jnp.asarray(theta)),
                                               jnp.asarray(box_data.observations),
                                               jnp.asarray(actions)), on_set, rtol=1e-10)


def closed_form_posterior(data, config, weight_prior_std):
    """With one action the likelihood is constant and the rewards are linear in ``theta``,
    ``R = B theta``: the posterior is Gaussian with precision ``B^T K^-1 B + I / sd^2``.
    Returns the mean and covariance of the rewards ``R``."""
    ones = np.ones((len(data), 1))
    now = np.c_[numpy_features(data.observations, data, config), ones]
    following = np.c_[numpy_features(data.next_observations, data, config), ones]
    design = now - config.discount * np.where(data.terminated, 0.0, 1.0)[:, None] * following
    distances = ((data.observations[:, None] - data.observations[None]) ** 2).sum(-1)
    covariance = (np.exp(-distances / (2 * config.lengthscale ** 2))
                  + config.gp_jitter * np.eye(len(data)))
    precision = (design.T @ np.linalg.solve(covariance, design)
                 + np.eye(design.shape[1]) / weight_prior_std ** 2)
    theta_covariance = np.linalg.inv(precision)
    return np.zeros(len(data)), design @ theta_covariance @ design.T


@pytest.fixture(scope="module")
def one_action_posterior():
    data = small_transitions(1, length=12)
    config = ContinuousConfig(q_model="features", num_features=6, feature_lengthscale=1.0,
                              lengthscale=0.7, discount=0.9, map_steps=500)
    chains = ChainConfig(num_chains=4, num_warmup=300, num_samples=1500, progress=False)
    posterior, run = sample_continuous(data, 1, config, chains)
    return data, config, posterior, run


@pytest.mark.parametrize("weight_prior_std, should_agree", [(1.0, True), (2.0, False)])
def test_whitened_sampler_matches_the_closed_form_gaussian(one_action_posterior,
                                                           weight_prior_std, should_agree):
    """Reward means and sds of the whitened NUTS draws against the closed form, within 4.5
    Monte Carlo standard errors; the negative control (the closed form of a prior twice as
    wide) must not agree."""
    data, config, posterior, run = one_action_posterior
    assert run.whitening is not None
    rewards = posterior.posterior["reward"]
    mean, covariance = closed_form_posterior(data, config, weight_prior_std)
    sd = np.sqrt(np.diag(covariance))
    drawn_mean = rewards.mean(("chain", "draw")).values
    drawn_sd = rewards.std(("chain", "draw")).values
    mcse_mean = az.mcse(posterior, var_names=["reward"], method="mean")["reward"].values
    mcse_sd = az.mcse(posterior, var_names=["reward"], method="sd")["reward"].values
    gap = max(np.max(np.abs(drawn_mean - mean) / mcse_mean),
              np.max(np.abs(drawn_sd - sd) / mcse_sd))
    print(f"prior sd {weight_prior_std}: largest moment gap {gap:.2f} MCSE")  # pytest -s
    assert az.rhat(posterior, var_names=["reward"])["reward"].values.max() < 1.01
    assert (gap < 4.5) == should_agree, gap


def test_posterior_file_records_the_q_model(one_action_posterior):
    import json

    _, config, posterior, run = one_action_posterior
    description = json.loads(posterior.posterior.attrs["q_model"])
    assert description == {"name": "features", "num_features": 6, "feature_lengthscale": 1.0,
                           "feature_seed": 0, "joint_state_action": False}
    np.testing.assert_allclose(posterior.constant_data["whitening_mode"].values,
                               run.whitening.mode)
    # the stored draws are the model's parameters: the rewards follow from them
    theta = posterior.posterior["theta"].values[0, :3]
    for row in range(3):
        np.testing.assert_allclose(run.target.reward_fn(jnp.asarray(theta[row]))[:12],
                                   posterior.posterior["reward"].values[0, row], rtol=1e-9)


@pytest.mark.parametrize("options, message", [
    ({"q_model": "spline"}, "unknown Q-model 'spline'"),
    ({"q_model": "features", "num_features": 0}, "number of features must be a positive"),
    ({"q_model": "features", "num_features": 2.5}, "number of features must be a positive"),
    ({"q_model": "last-layer", "hidden_sizes": ()}, "needs a network with a hidden layer"),
    ({"q_model": "linearised", "hidden_sizes": ()}, "linearised Q-model needs a network with"),
    ({"q_model": "mlp", "hidden_sizes": (8, 0)}, "hidden layer of positive sizes"),
    ({"q_model": "features", "weight_prior_std": 0.0}, "weight prior std must be positive"),
    ({"q_model": "features", "feature_lengthscale": -1.0}, "feature lengthscale must be"),
])
def test_bad_q_model_options_give_one_line_errors(options, message):
    with pytest.raises(InputError, match=message):
        ContinuousConfig(**options)


def test_feature_lengthscale_rule_takes_the_best_held_out_score():
    """Without a length-scale the features model takes the candidate whose MAP, fitted on the
    first 80% of every episode, best predicts the last 20%; the description records all."""
    from valuewalk.continuous.target import (
        FEATURE_LENGTHSCALES,
        choose_feature_lengthscale,
        validation_split,
    )

    data = small_transitions(2, length=30)
    fit, held_out = validation_split(data)
    # episodes of 5 and 25 pairs: the last 1 and the last 5 are held out
    assert len(fit) == 24 and held_out.tolist() == [4, 25, 26, 27, 28, 29]
    config = ContinuousConfig(q_model="features", num_features=16, map_steps=300)
    choice = choose_feature_lengthscale(data, 2, config)
    assert set(choice["scores"]) == set(FEATURE_LENGTHSCALES)
    assert choice["scores"][choice["lengthscale"]] == max(choice["scores"].values())
    assert len(set(choice["scores"].values())) == len(FEATURE_LENGTHSCALES)
    target = ContinuousTarget(data, 2, config)
    assert target.q_model.description["feature_lengthscale"] == choice["lengthscale"]
    assert len(target.q_model.description["lengthscale_scores"]) == len(FEATURE_LENGTHSCALES)


def test_features_model_needs_no_hidden_layer():
    data = small_transitions(2)
    target = ContinuousTarget(data, 2, ContinuousConfig(q_model="features", hidden_sizes=(),
                                                        num_features=4,
                                                        feature_lengthscale=1.0))
    from jax.flatten_util import ravel_pytree

    assert ravel_pytree(target.init_params(jax.random.key(0)))[0].size == 10


def test_q_model_rebuilt_from_the_posterior_file_is_the_runs(tmp_path, one_action_posterior):
    """Saved and loaded again, the posterior file rebuilds the run's Q-function exactly (the
    CLI test rebuilds a last-layer model the same way)."""
    from valuewalk.core.results import load_posterior, save_posterior

    data, _, posterior, run = one_action_posterior
    save_posterior(tmp_path / "p.nc", posterior)
    assert_rebuilds_the_runs_q(load_posterior(tmp_path / "p.nc"), run, data, 1)


def assert_rebuilds_the_runs_q(posterior, run, data, num_actions):
    from jax.flatten_util import ravel_pytree

    from valuewalk.continuous.valuewalk import q_model_from_posterior

    model, theta, action_inputs = q_model_from_posterior(posterior)
    unravel = ravel_pytree(model.init(jax.random.key(0)))[1]
    states = jnp.asarray(data.observations)
    for flat in theta[:, -1]:
        np.testing.assert_allclose(
            model.on_set(unravel(jnp.asarray(flat)), states,
                         action_inputs(np.arange(num_actions))),
            run.target.q_values_fn(run.target.unravel(jnp.asarray(flat)), states), rtol=1e-12)


def numpy_network_q(flat, states, data, sizes, num_actions):
    """``[N, A]``: the tanh network of ``sizes`` (input ``d + A``, output 1) at every action,
    from the flat weights (per layer ``W [i, o]`` row-major, then ``b [o]``)."""
    layers, offset = [], 0
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        weights = flat[offset:offset + fan_in * fan_out].reshape(fan_in, fan_out)
        offset += fan_in * fan_out
        layers.append((weights, flat[offset:offset + fan_out]))
        offset += fan_out
    standard = (states - data.observations.mean(0)) / data.observations.std(0)
    out = np.empty((len(states), num_actions))
    for action in range(num_actions):
        hidden = np.c_[standard, np.tile(np.eye(num_actions)[action], (len(states), 1))]
        for weights, bias in layers[:-1]:
            hidden = np.tanh(hidden @ weights + bias)
        out[:, action] = (hidden @ layers[-1][0] + layers[-1][1])[:, 0]
    return out


def numpy_linearised_q(theta, point, states, data, sizes, num_actions, step=1e-5):
    """The network at ``point`` plus its Jacobian times ``theta - point``, the Jacobian by
    central differences of :func:`numpy_network_q` (shares no code with the model)."""
    delta = theta - point
    jvp = (numpy_network_q(point + step * delta, states, data, sizes, num_actions)
           - numpy_network_q(point - step * delta, states, data, sizes, num_actions)) / (2 * step)
    return numpy_network_q(point, states, data, sizes, num_actions) + jvp


def numpy_log_density(q_now, q_next, theta, data, config):
    """The continuous ValueWalk density from Q at the pairs' states and successors ``[N, A]``."""
    logits = config.rationality * q_now
    log_policy = logits - np.log(np.exp(logits).sum(1, keepdims=True))
    n = np.arange(len(data))
    num_actions = q_now.shape[1]
    rewards = q_now[n, data.actions] - config.discount * np.where(
        data.terminated, 0.0, q_next.max(1))
    points = np.c_[data.observations, np.eye(num_actions)[data.actions]]
    distances = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = (config.gp_variance * np.exp(-distances / (2 * config.lengthscale ** 2))
                  + config.gp_jitter * np.eye(len(data)))
    gp = multivariate_normal(np.zeros(len(data)), covariance).logpdf(rewards)
    return (log_policy[n, data.actions].sum() + gp
            - 0.5 * np.sum(theta ** 2) / config.weight_prior_std ** 2)


@pytest.fixture(scope="module")
def linearised_target():
    data = small_transitions(3)
    config = ContinuousConfig(q_model="linearised", hidden_sizes=(4, 3), map_steps=200,
                              rationality=2.0, discount=0.9, lengthscale=1.0)
    return data, config, ContinuousTarget(data, 3, config)


def test_linearised_model_is_the_network_at_its_point_and_linear_off_it(linearised_target):
    data, config, target = linearised_target
    point = target.q_model.frozen
    sizes = (2 + 3, 4, 3, 1)
    states = jnp.asarray(data.observations)
    at_point = target.q_values_fn(target.unravel(jnp.asarray(point)), states)
    np.testing.assert_allclose(at_point, numpy_network_q(point, data.observations, data, sizes,
                                                         3), rtol=1e-12)
    # off the point, Q moves along the network's Jacobian (against central differences)
    rng = np.random.default_rng(4)
    for _ in range(3):
        theta = point + 0.3 * rng.normal(size=point.size)
        np.testing.assert_allclose(
            target.q_values_fn(target.unravel(jnp.asarray(theta)), states),
            numpy_linearised_q(theta, point, data.observations, data, sizes, 3), rtol=1e-7,
            atol=1e-9)
        # and it is linear in theta: the midpoint's Q is the mean of the ends'
        mid = target.q_values_fn(target.unravel(jnp.asarray((theta + point) / 2)), states)
        np.testing.assert_allclose(mid, (np.asarray(target.q_values_fn(
            target.unravel(jnp.asarray(theta)), states)) + np.asarray(at_point)) / 2,
            rtol=1e-10, atol=1e-12)
    # the negative control: the network itself is not linear off its point
    far = point + 0.3 * rng.normal(size=point.size)
    assert not np.allclose(numpy_network_q(far, data.observations, data, sizes, 3),
                           numpy_linearised_q(far, point, data.observations, data, sizes, 3),
                           rtol=1e-4)


def test_linearised_density_equals_one_written_in_numpy(linearised_target):
    data, config, target = linearised_target
    point = target.q_model.frozen
    sizes = (2 + 3, 4, 3, 1)
    rng = np.random.default_rng(5)
    for _ in range(3):
        theta = point + 0.5 * rng.normal(size=point.size)
        q_now = numpy_linearised_q(theta, point, data.observations, data, sizes, 3)
        q_next = numpy_linearised_q(theta, point, data.next_observations, data, sizes, 3)
        assert float(target.logdensity_fn(jnp.asarray(theta))) == pytest.approx(
            numpy_log_density(q_now, q_next, theta, data, config), rel=1e-7)


# make test-slow; fast: the linearised density (tests above), the file's rebuild
# (test_q_model_rebuilt_from_the_posterior_file_is_the_runs)
@pytest.mark.slow
def test_linearised_posterior_file_rebuilds_the_runs_q(tmp_path):
    from valuewalk.core.results import load_posterior, save_posterior

    data = small_transitions(2)
    config = ContinuousConfig(q_model="linearised", hidden_sizes=(3,), map_steps=100)
    chains = ChainConfig(num_chains=2, num_warmup=50, num_samples=20, progress=False)
    posterior, run = sample_continuous(data, 2, config, chains)
    assert run.whitening is not None  # a linear model: whitened at its MAP
    save_posterior(tmp_path / "p.nc", posterior)
    assert_rebuilds_the_runs_q(load_posterior(tmp_path / "p.nc"), run, data, 2)


def test_successors_within_keeps_the_fitted_pairs_points():
    from valuewalk.continuous.successors import SuccessorSet
    from valuewalk.continuous.target import successors_within

    index = np.array([0, 1, 2, 2, 4])
    successors = SuccessorSet(index, np.array([0, 1, 0, 1, 1]), np.arange(10.0).reshape(5, 1, 2),
                              np.ones((5, 1), bool), np.arange(5.0)[:, None])
    keep = np.array([True, False, True, True, False])
    within = successors_within(successors, keep)
    assert within.state_index.tolist() == [0, 1, 1]  # pairs 0, 2, 2 renumbered among 0, 2, 3
    assert within.weights[:, 0].tolist() == [0.0, 2.0, 3.0]
    assert within.next_observations.shape == (3, 1, 2)


def test_feature_lengthscale_rule_standardises_as_the_final_model(monkeypatch):
    """The candidates see the state standardised by all the demonstrations, as the final model
    does, not by the 80% they are fitted on."""
    import valuewalk.continuous.target as target_module

    shifts = []
    original = target_module.features_q_model

    def recording(config, observation_dim, action_dim, shift, scale, discrete):
        shifts.append(np.asarray(shift))
        return original(config, observation_dim, action_dim, shift, scale, discrete)

    monkeypatch.setattr(target_module, "features_q_model", recording)
    data = small_transitions(2, length=30)
    target_module.choose_feature_lengthscale(
        data, 2, ContinuousConfig(q_model="features", num_features=4, map_steps=50),
        candidates=(1.0, 2.0))
    assert len(shifts) == 2
    for shift in shifts:
        np.testing.assert_allclose(shift, data.observations.mean(0))


def test_convergence_is_checked_on_all_points_or_a_fixed_subset_of_1000():
    from valuewalk.continuous.valuewalk import monitored_points

    points, rule = monitored_points(560)
    assert points.tolist() == list(range(560)) and rule == "all 560 evaluation points"
    points, rule = monitored_points(7500)
    assert points.size == 1000 == np.unique(points).size and points.max() < 7500
    assert "random subset of 1000 of the 7500" in rule
    np.testing.assert_array_equal(points, monitored_points(7500)[0])  # a fixed seed


def test_feature_scale_multiplies_the_features_and_its_rule_takes_the_best_score():
    """``feature_scale k``: Q - c is k times the unit-scale model's at ``w``; without a scale
    the model takes the candidate of the best held-out score and records all of them."""
    from valuewalk.continuous.target import FEATURE_SCALES, choose_feature_scale

    data = small_transitions(2, length=30)
    unit = ContinuousConfig(q_model="features", num_features=5, feature_lengthscale=1.0)
    scaled = ContinuousConfig(q_model="features", num_features=5, feature_lengthscale=1.0,
                              feature_scale=3.0)
    theta = jnp.asarray(np.random.default_rng(2).normal(size=5 * 2 + 2))
    states = jnp.asarray(data.observations)
    bias_free = theta.at[-2:].set(0.0)
    one, three = (ContinuousTarget(data, 2, config) for config in (unit, scaled))
    np.testing.assert_allclose(three.q_values_fn(three.unravel(bias_free), states),
                               3 * np.asarray(one.q_values_fn(one.unravel(bias_free), states)),
                               rtol=1e-12)
    config = ContinuousConfig(q_model="features", num_features=8, feature_lengthscale=1.0,
                              feature_scale=None)
    choice = choose_feature_scale(data, 2, config)
    assert set(choice["scores"]) == set(FEATURE_SCALES)
    assert choice["scores"][choice["scale"]] == max(choice["scores"].values())
    chosen = ContinuousTarget(data, 2, config).q_model.description
    assert chosen.get("feature_scale", 1.0) == choice["scale"]
    assert set(chosen["scale_scores"]) == {f"{scale:g}" for scale in FEATURE_SCALES}


def test_linearised_features_is_the_sum_and_rebuilds_from_its_description():
    """``linearised-features``: the linearised network plus the features term (numpy's), the
    features' weights starting at 0, rebuilt from its description and linearisation point."""
    from jax.flatten_util import ravel_pytree

    from valuewalk.continuous.q_models import Q_MODELS
    from valuewalk.continuous.target import model_inputs

    data = small_transitions(3)
    config = ContinuousConfig(q_model="linearised-features", hidden_sizes=(4, 3), map_steps=100,
                              num_features=5, feature_lengthscale=0.8, feature_scale=2.0,
                              rationality=2.0, discount=0.9, lengthscale=1.0)
    target = ContinuousTarget(data, 3, config)
    point = target.q_model.frozen
    start, _ = ravel_pytree(target.init_params(jax.random.key(0)))
    np.testing.assert_array_equal(start[point.size:], 0.0)  # the features' weights start at 0
    rng = np.random.default_rng(6)
    theta = np.asarray(start) + 0.3 * rng.normal(size=start.size)
    features_part = theta[point.size:]
    weights, bias = features_part[:15].reshape(5, 3), features_part[15:]
    feature_config = ContinuousConfig(q_model="features", num_features=5,
                                      feature_lengthscale=0.8)
    expected = (numpy_linearised_q(theta[:point.size], point, data.observations, data,
                                   (2 + 3, 4, 3, 1), 3)
                + 2.0 * numpy_features(data.observations, data, feature_config) @ weights + bias)
    states = jnp.asarray(data.observations)
    params = target.unravel(jnp.asarray(theta))
    np.testing.assert_allclose(target.q_values_fn(params, states), expected, rtol=1e-7,
                               atol=1e-9)
    rebuilt = Q_MODELS["linearised-features"].rebuild(
        config, target.q_model.description, model_inputs(data, 3, config), point)
    np.testing.assert_allclose(rebuilt.on_set(params, states, jnp.eye(3)),
                               target.q_values_fn(params, states), rtol=1e-12)


@pytest.mark.parametrize("weight_prior_std", [1.0, 3.0])
def test_laplace_evidence_is_exact_for_a_linear_gaussian_case(weight_prior_std):
    """One action: the likelihood is constant and the rewards linear in theta, R = B theta, so
    the evidence is a Gaussian convolution, log N(0; 0, K + sd^2 B B^T), and the Laplace
    approximation is exact. The negative control: the evidence of the other prior scale."""
    from valuewalk.continuous.whitening import laplace_evidence

    data = small_transitions(1, length=12)
    config = ContinuousConfig(q_model="features", num_features=6, feature_lengthscale=1.0,
                              lengthscale=0.7, discount=0.9, weight_prior_std=weight_prior_std)
    target = ContinuousTarget(data, 1, config)
    ones = np.ones((len(data), 1))
    now = np.c_[numpy_features(data.observations, data, config), ones]
    following = np.c_[numpy_features(data.next_observations, data, config), ones]
    design = now - config.discount * np.where(data.terminated, 0.0, 1.0)[:, None] * following
    distances = ((data.observations[:, None] - data.observations[None]) ** 2).sum(-1)
    kernel = np.exp(-distances / (2 * config.lengthscale ** 2)) + config.gp_jitter * np.eye(12)

    def exact(sd):
        return multivariate_normal(np.zeros(12), kernel + sd ** 2 * design @ design.T).logpdf(
            np.zeros(12))

    mode = np.zeros(design.shape[1])  # the posterior is centred: its mode is 0
    evidence = laplace_evidence(target.logdensity_fn, mode, weight_prior_std)
    assert evidence == pytest.approx(exact(weight_prior_std), rel=1e-9)
    other = 3.0 if weight_prior_std == 1.0 else 1.0
    assert abs(evidence - exact(other)) > 0.5
