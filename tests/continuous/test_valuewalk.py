"""Continuous ValueWalk: rewards from a Q-network, resume, and the sampler against an
independent NumPy Metropolis with a wrong-alpha negative control."""

import dataclasses

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from problems import moments_gap, tiny_transitions
from scipy.stats import multivariate_normal

from valuewalk.continuous.config import ContinuousConfig
from valuewalk.continuous.presets import default_lengthscale
from valuewalk.continuous.q_models import mlp_q_model
from valuewalk.continuous.target import ContinuousTarget
from valuewalk.continuous.valuewalk import sample_continuous
from valuewalk.core.driver import ChainConfig
from valuewalk.core.kernels.nuts import NUTSConfig
from valuewalk.data.transitions import (
    Transitions,
)

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_valuewalk")


def test_rewards_at_pairs_match_a_plain_loop(rng):
    data = tiny_transitions(rng)
    config = ContinuousConfig(hidden_sizes=(5,), discount=0.9)
    target = ContinuousTarget(data, 3, config)
    params = target.init_params(jax.random.key(3))
    q_values = target.q_values_fn
    rewards = np.asarray(target.reward_fn(ravel_pytree(params)[0]))
    for n in range(len(data)):
        q_now = np.asarray(q_values(params, jnp.asarray(data.observations[n])))
        q_next = np.asarray(q_values(params, jnp.asarray(data.next_observations[n])))
        continuation = 0.0 if data.terminated[n] else 0.9  # truncated still bootstraps
        assert rewards[n] == pytest.approx(q_now[data.actions[n]] - continuation * q_next.max())


def test_q_network_input_is_state_and_one_hot_action(rng):
    config = ContinuousConfig(hidden_sizes=(4,))
    model = mlp_q_model(config, 2, 3, np.zeros(2), np.ones(2))
    params = model.init(jax.random.key(0))
    observation = jnp.asarray(rng.normal(size=2))

    def q_values(params, observation):
        return model.on_set(params, observation, jnp.eye(3))

    for action in range(3):
        inputs = jnp.concatenate([observation, jnp.eye(3)[action]])
        hidden = jnp.tanh(inputs @ params[0][0] + params[0][1])
        expected = hidden @ params[1][0] + params[1][1]
        assert float(q_values(params, observation)[action]) == pytest.approx(float(expected[0]))


def test_default_lengthscale_is_the_paper_order_on_cartpole(cartpole):
    assert 0.1 < default_lengthscale(cartpole) < 1.0


def test_continuous_sampler_resume_gives_the_same_draws(tmp_path, cartpole):
    short = cartpole.select_episodes(np.array([0]))  # one episode, 500 pairs
    config = ContinuousConfig(hidden_sizes=(3,), map_steps=50)
    sampler = ChainConfig(num_chains=2, num_warmup=10, num_samples=20, chunk_size=10,
                          progress=False)
    nuts = NUTSConfig(max_tree_depth=4)
    straight, _ = sample_continuous(short, 2, config, sampler, nuts)
    checkpoint = tmp_path / "c.npz"
    first, _ = sample_continuous(short, 2, config, dataclasses.replace(sampler, num_samples=10),
                                 nuts, checkpoint_path=checkpoint)
    resumed, _ = sample_continuous(short, 2, config, sampler, nuts, checkpoint_path=checkpoint)
    np.testing.assert_array_equal(resumed.posterior["theta"].values,
                                  straight.posterior["theta"].values)
    assert resumed.posterior["reward"].shape == (2, 20, 500)  # all 500 evaluation points
    # the attrs say which of the sampler's seconds the first invocation spent
    attrs = {name: data.posterior.attrs for name, data in
             (("straight", straight), ("first", first), ("resumed", resumed))}
    assert attrs["straight"]["resumed_time"] == 0 == attrs["first"]["resumed_time"]
    # its warmup and draws, not its set-up (the MAP), which the resumed invocation repeats
    assert (attrs["first"]["draw_time"] < attrs["resumed"]["resumed_time"]
            < attrs["first"]["sampling_time"])
    assert attrs["resumed"]["sampling_time"] > attrs["resumed"]["resumed_time"]
    assert {a["warmup_done"] for a in attrs.values()} == {10}


def tiny_problem():
    """8 pairs of a 1-d state in two episodes (the first terminated), 2 actions."""
    rng = np.random.default_rng(11)
    observations = rng.normal(size=(8, 1))
    next_observations = np.r_[observations[1:], rng.normal(size=(1, 1))]
    terminated = np.zeros(8, bool)
    terminated[3] = True
    truncated = np.zeros(8, bool)
    truncated[-1] = True
    actions = (observations[:, 0] > 0).astype(int)
    actions[[1, 6]] = 1 - actions[[1, 6]]  # the expert is not deterministic
    data = Transitions(observations, actions, next_observations, terminated, truncated,
                       np.repeat([0, 1], 4), np.array([1.0, 2.0]))
    config = ContinuousConfig(hidden_sizes=(2,), rationality=2.0, discount=0.9,
                              lengthscale=1.0, weight_prior_std=1.0)
    return data, config


def numpy_q(theta, data, observations):
    """``Q [K, N, A]`` of ``theta [K, 11]`` at ``observations [N, 1]``, written from the model's
    definition with NumPy only: a [3 -> 2 -> 1] tanh MLP on ((s - mean) / sd) ⊕ one_hot(a),
    weights then bias per layer."""
    mean, sd = data.observations.mean(0), data.observations.std(0)
    w1, b1 = theta[:, 0:6].reshape(-1, 3, 2), theta[:, 6:8]
    w2, b2 = theta[:, 8:10].reshape(-1, 2, 1), theta[:, 10:11]
    values = []
    for action in (0, 1):
        inputs = np.concatenate([(observations - mean) / sd,
                                 np.tile(np.eye(2)[action], (len(observations), 1))], 1)
        hidden = np.tanh(np.einsum("nd,kdh->knh", inputs, w1) + b1[:, None])
        values.append(np.einsum("knh,kho->kno", hidden, w2)[..., 0] + b2)
    return np.stack(values, -1)


def numpy_pair_log_likelihood(theta, data, rationality):
    """``[K, N]``: log softmax(rationality Q(s_n, .))[a_n] of each pair."""
    logits = rationality * numpy_q(theta, data, data.observations)
    log_policy = logits - np.logaddexp(logits[..., 0], logits[..., 1])[..., None]
    return log_policy[:, np.arange(len(data)), data.actions]


def numpy_log_density(theta, data, config, rationality):
    """``theta [K, 11] -> [K]``, written from the model's definition with NumPy and SciPy only
    (:func:`numpy_q`)."""
    q_now, q_next = numpy_q(theta, data, data.observations), numpy_q(theta, data,
                                                                      data.next_observations)
    n = np.arange(len(data))
    log_likelihood = numpy_pair_log_likelihood(theta, data, rationality).sum(1)
    rewards = q_now[:, n, data.actions] - config.discount * np.where(
        data.terminated, 0.0, q_next.max(-1))
    points = np.c_[data.observations, np.eye(2)[data.actions]]
    distances = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = np.exp(-distances / (2 * config.lengthscale**2)) + 0.1 * np.eye(len(data))
    gp = multivariate_normal(np.zeros(len(data)), covariance).logpdf(rewards)
    return log_likelihood + gp - 0.5 * (theta**2).sum(1) / config.weight_prior_std**2, rewards


def reference_rewards(data, config, rationality, seed=0, chains=64, steps=7_500, scale=0.25):
    """Random-walk Metropolis in NumPy, ``chains`` vectorised chains from prior draws; returns
    rewards ``[chains, kept draws, 8]`` (first 20% dropped, every 10th kept)."""
    rng = np.random.default_rng(seed)
    theta = rng.normal(size=(chains, 11)) * config.weight_prior_std
    log_density, rewards = numpy_log_density(theta, data, config, rationality)
    kept = []
    for step in range(steps):
        proposal = theta + scale * rng.normal(size=theta.shape)
        proposal_density, proposal_rewards = numpy_log_density(proposal, data, config,
                                                               rationality)
        accept = np.log(rng.uniform(size=chains)) < proposal_density - log_density
        theta[accept], log_density[accept] = proposal[accept], proposal_density[accept]
        rewards[accept] = proposal_rewards[accept]
        if step >= steps // 5 and step % 10 == 0:
            kept.append(rewards.copy())
    return np.stack(kept, 1)


@pytest.fixture(scope="module")
def tiny_posterior():
    data, config = tiny_problem()
    sampler = ChainConfig(num_chains=4, num_warmup=500, num_samples=2500, progress=False)
    posterior, _ = sample_continuous(data, 2, config, sampler)
    return posterior


@pytest.mark.parametrize("rationality, should_agree", [(2.0, True), (0.5, False)])
def test_sampler_agrees_with_independent_metropolis(tiny_posterior, rationality, should_agree):
    """NUTS through the library against NumPy Metropolis on a density written separately; the
    negative control (the reference at the wrong alpha) must disagree."""
    data, config = tiny_problem()
    draws = reference_rewards(data, config, rationality)
    reference = az.convert_to_dataset({"reward": draws})
    gap = moments_gap(tiny_posterior, draws.mean((0, 1)), draws.std((0, 1)),
                      az.mcse(reference, method="mean")["reward"].values,
                      az.mcse(reference, method="sd")["reward"].values)
    print(f"alpha {rationality}: largest moment gap {gap:.2f} MCSE")  # shown by pytest -s
    assert (gap < 4.5) == should_agree, gap


def test_the_log_likelihood_group_holds_each_pair_of_each_draw(tiny_posterior):
    """``log_likelihood`` (what ``az.loo`` reads) against the model written with NumPy, at the
    file's own theta draws; ``observed_data`` holds the demonstrations."""
    data, config = tiny_problem()
    theta = tiny_posterior.posterior["theta"].values[:, ::250]  # [4, 10, 11]
    expected = numpy_pair_log_likelihood(theta.reshape(-1, 11), data, config.rationality)
    stored = tiny_posterior.log_likelihood["action"].values[:, ::250]
    assert stored.shape == (4, 10, len(data))
    np.testing.assert_allclose(stored.reshape(-1, len(data)), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(tiny_posterior.observed_data["action"].values, data.actions)
    np.testing.assert_array_equal(tiny_posterior.observed_data["observation"].values,
                                  data.observations)
    assert np.isfinite(az.loo(tiny_posterior).elpd_loo)


def test_fused_target_equals_the_density_written_separately():
    """The library's fused density (Q once per distinct state, split first layer) equals the
    NumPy/SciPy density of the independent reference at random weights, to round-off."""
    from valuewalk.continuous.target import distinct_states

    data, config = tiny_problem()
    states, next_index = distinct_states(data)
    assert len(states) == len(data) + 1  # only the last successor is not an observation
    np.testing.assert_array_equal(states[next_index], data.next_observations)
    target = ContinuousTarget(data, 2, config)
    theta = np.random.default_rng(5).normal(size=(6, 11))
    expected, expected_rewards = numpy_log_density(theta, data, config, config.rationality)
    for row in range(6):
        flat = jnp.asarray(theta[row])
        assert float(target.logdensity_fn(flat)) == pytest.approx(expected[row], rel=1e-10)
        np.testing.assert_allclose(target.reward_fn(flat), expected_rewards[row], rtol=1e-10,
                                   atol=1e-12)
