"""Continuous-state pieces: experts and datasets, rewards from a Q-network, the GP prior."""

import dataclasses

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import moments_gap
from scipy.stats import multivariate_normal

from valuewalk.cli import main
from valuewalk.continuous.data import (
    KEYS,
    Transitions,
    load_transitions,
    paper_splits,
    save_transitions,
    training_and_test,
)
from valuewalk.continuous.gp import gp_log_density, gp_prior, rbf_kernel
from valuewalk.continuous.valuewalk import (
    ContinuousConfig,
    default_lengthscale,
    q_network,
    rewards_at_pairs,
    sample_continuous,
)
from valuewalk.envs.experts import generate_demonstrations
from valuewalk.errors import InputError
from valuewalk.inference import SamplerConfig


@pytest.fixture(scope="module")
def cartpole():
    return Transitions(**generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0,
                                                 progress=False))


def tiny_transitions(rng, length=12, dimension=2, num_actions=3):
    terminated = np.zeros(length, bool)
    terminated[5] = True
    truncated = np.zeros(length, bool)
    truncated[-1] = True
    return Transitions(rng.normal(size=(length, dimension)), rng.integers(num_actions, size=length),
                       rng.normal(size=(length, dimension)), terminated, truncated,
                       np.r_[np.zeros(6, int), np.ones(length - 6, int)], np.array([1.0, 2.0]))


def test_experts_are_deterministic_and_cartpole_expert_is_perfect(cartpole):
    again = generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0, progress=False)
    np.testing.assert_array_equal(again["observations"], cartpole.observations)
    np.testing.assert_array_equal(cartpole.returns, [500.0, 500.0, 500.0])
    assert cartpole.truncated.sum() == 3 and not cartpole.terminated.any()
    other = generate_demonstrations("CartPole-v1", 3, seed=1, epsilon=0.2, progress=False)
    assert not np.array_equal(other["actions"][:100], cartpole.actions[:100])


def test_rewards_at_pairs_match_a_plain_loop(rng):
    data = tiny_transitions(rng)
    config = ContinuousConfig(hidden_sizes=(5,), discount=0.9)
    init, q_values = q_network(config, 2, 3)
    params = init(jax.random.key(3))
    rewards = np.asarray(rewards_at_pairs(q_values, params, data, 0.9))
    for n in range(len(data)):
        q_now = np.asarray(q_values(params, jnp.asarray(data.observations[n])))
        q_next = np.asarray(q_values(params, jnp.asarray(data.next_observations[n])))
        continuation = 0.0 if data.terminated[n] else 0.9  # truncated still bootstraps
        assert rewards[n] == pytest.approx(q_now[data.actions[n]] - continuation * q_next.max())


def test_q_network_input_is_state_and_one_hot_action(rng):
    config = ContinuousConfig(hidden_sizes=(4,))
    init, q_values = q_network(config, 2, 3)
    params = init(jax.random.key(0))
    observation = jnp.asarray(rng.normal(size=2))
    for action in range(3):
        inputs = jnp.concatenate([observation, jnp.eye(3)[action]])
        hidden = jnp.tanh(inputs @ params[0][0] + params[0][1])
        expected = hidden @ params[1][0] + params[1][1]
        assert float(q_values(params, observation)[action]) == pytest.approx(float(expected[0]))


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


def test_splits_hold_out_the_last_100_and_deal_five(rng):
    episodes = 110
    data = Transitions(rng.normal(size=(episodes * 2, 2)), np.zeros(episodes * 2, int),
                       rng.normal(size=(episodes * 2, 2)), np.tile([False, True], episodes),
                       np.zeros(episodes * 2, bool), np.repeat(np.arange(episodes), 2),
                       np.arange(episodes, dtype=float))
    test, splits = paper_splits(data)
    np.testing.assert_array_equal(test, np.arange(10, 110))
    assert [len(s) for s in splits] == [2, 2, 2, 2, 2]
    train, held_out = training_and_test(data, 1, 3)
    assert train.num_episodes == 1 and held_out.num_episodes == 100
    np.testing.assert_array_equal(train.returns, [6.0])
    with pytest.raises(InputError, match="--trajectories must lie in"):
        training_and_test(data, 3, 0)


BAD = {
    "nan": (lambda a: a["observations"].__setitem__((0, 0), np.nan), "NaN"),
    "shape": (lambda a: a.update(next_observations=a["next_observations"][:, :1]),
              "next_observations has shape"),
    "actions float": (lambda a: a.update(actions=a["actions"] + 0.5), "integers"),
    "negative action": (lambda a: a["actions"].__setitem__(0, -1), "non-negative"),
    "both flags": (lambda a: a["truncated"].__setitem__(5, True), "both terminated"),
    "episode order": (lambda a: a.update(episode=a["episode"][::-1].copy()), "contiguous"),
    "returns": (lambda a: a.update(returns=np.zeros(5)), "returns has 5 entries"),
    "missing key": (lambda a: a.pop("terminated"), r"lacks key\(s\) terminated"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_demonstration_files_give_one_line_errors(tmp_path, rng, case):
    data = tiny_transitions(rng)
    arrays = {key: np.array(getattr(data, key)) for key in KEYS}
    change, message = BAD[case]
    change(arrays)
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(InputError, match=message):
        load_transitions(path)


def test_demos_generate_command(tmp_path, capsys):
    out = tmp_path / "cartpole.npz"
    code = main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "2", "--seed",
                 "0", "--out", str(out), "--no-progress"])
    assert code == 0
    assert "expert return" in capsys.readouterr().out
    data = load_transitions(out)
    assert data.num_episodes == 2 and data.observation_dim == 4
    code = main(["demos", "generate", "--env", "Pendulum-v1", "--trajectories", "2", "--out",
                 str(tmp_path / "x.npz"), "--no-progress"])
    captured = capsys.readouterr()
    assert code == 2 and "no scripted expert" in captured.err
    assert len(captured.err.strip().splitlines()) == 1


def test_save_and_load_round_trip(tmp_path, cartpole):
    save_transitions(tmp_path / "d.npz", cartpole)
    loaded = load_transitions(tmp_path / "d.npz")
    for key in KEYS:
        np.testing.assert_array_equal(getattr(loaded, key), getattr(cartpole, key))


def test_default_lengthscale_is_the_paper_order_on_cartpole(cartpole):
    assert 0.1 < default_lengthscale(cartpole) < 1.0


def test_continuous_sampler_resume_gives_the_same_draws(tmp_path, cartpole):
    short = cartpole.select_episodes(np.array([0]))  # one episode, 500 pairs
    config = ContinuousConfig(hidden_sizes=(3,), map_steps=50)
    sampler = SamplerConfig(num_chains=2, num_warmup=10, num_samples=20, chunk_size=10,
                            max_num_doublings=4, progress=False)
    straight, _ = sample_continuous(short, 2, config, sampler)
    checkpoint = tmp_path / "c.npz"
    sample_continuous(short, 2, config, dataclasses.replace(sampler, num_samples=10),
                      checkpoint_path=checkpoint)
    resumed, _ = sample_continuous(short, 2, config, sampler, checkpoint_path=checkpoint)
    np.testing.assert_array_equal(resumed.posterior["theta"].values,
                                  straight.posterior["theta"].values)
    assert resumed.posterior["reward"].shape == (2, 20, 200)


@pytest.fixture(scope="module")
def cartpole_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "cartpole.npz"
    assert main(["demos", "generate", "--env", "CartPole-v1", "--trajectories", "110",
                 "--out", str(path), "--no-progress"]) == 0
    return path


CONTROL_TINY = ["--env", "CartPole-v1", "--episodes", "2", "--chains", "2", "--warmup", "5",
                "--samples", "5", "--max-tree-depth", "3", "--training-steps", "50",
                "--no-progress"]


@pytest.mark.parametrize("method", ["valuewalk", "avril", "bc"])
def test_control_run_writes_metrics(tmp_path, capsys, cartpole_file, method):
    import json

    out = tmp_path / method
    code = main(["control", "run", "--method", method, "--demos", str(cartpole_file),
                 "--trajectories", "1", "--split", "2", "--out", str(out), *CONTROL_TINY])
    assert code == 0, capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("mean_return", "std_return", "test_log_likelihood", "test_log_likelihood_ci",
                "predictive_entropy", "predictive_entropy_ci", "wall_time_s"):
        assert key in metrics
    low, high = metrics["test_log_likelihood_ci"]
    assert low <= metrics["test_log_likelihood"] <= high <= 0
    assert 0 <= metrics["predictive_entropy"] <= np.log(2) + 1e-9
    assert (out / "posterior.nc").exists() == (method == "valuewalk")


def test_control_sweep_skips_finished_jobs_and_collects(tmp_path, capsys, cartpole_file):
    arguments = ["control", "sweep", "--methods", "bc,avril", "--trajectories", "1,2",
                 "--splits", "2", "--demos", str(cartpole_file), "--out", str(tmp_path),
                 *CONTROL_TINY]
    assert main(arguments) == 0
    assert "8 job(s) to run" in capsys.readouterr().out
    import pandas as pd

    table = pd.read_csv(tmp_path / "results.csv")
    assert len(table) == 8 and set(table["method"]) == {"bc", "avril"}
    assert (tmp_path / "CartPole-v1_returns.png").exists()
    assert (tmp_path / "CartPole-v1_held_out.png").exists()
    assert main(arguments) == 0
    assert "0 job(s) to run, 8 already finished" in capsys.readouterr().out


def test_control_run_rejects_bad_input(tmp_path, capsys, cartpole_file):
    code = main(["control", "run", "--method", "bc", "--demos", str(cartpole_file),
                 "--trajectories", "50", "--out", str(tmp_path), *CONTROL_TINY])
    assert code == 2 and "--trajectories must lie in" in capsys.readouterr().err
    code = main(["control", "run", "--method", "bc", "--demos", str(cartpole_file),
                 "--trajectories", "1", "--out", str(tmp_path), "--env", "Acrobot-v1",
                 "--episodes", "1", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "4-dimensional observations" in err


def test_simulator_successors_reproduce_the_recorded_ones_and_cover_every_action(cartpole):
    from valuewalk.continuous.valuewalk import ContinuousTarget, simulator_successor_set

    data = Transitions(*(getattr(cartpole, key)[:60] for key in KEYS[:-1]),
                       cartpole.returns[:1])
    successors = simulator_successor_set("CartPole-v1", data, 2)
    assert successors.next_observations.shape == (120, 1, 4)
    taken = successors.next_observations[2 * np.arange(60) + data.actions, 0]
    np.testing.assert_allclose(taken, data.next_observations, atol=1e-6)  # float32 records
    # Rewards at every (state, action) against a plain loop over the simulator's successors.
    config = ContinuousConfig(hidden_sizes=(4,))
    target = ContinuousTarget(data, 2, config, successors)
    flat = jnp.asarray(target.map_fits(1, 0)[0])
    rewards = np.asarray(target.reward_fn(flat))
    params = target.unravel(flat)
    for m in (0, 1, 57, 119):
        state = data.observations[successors.state_index[m]]
        q_now = np.asarray(target.q_values_fn(params, jnp.asarray(state)))
        q_next = np.asarray(target.q_values_fn(
            params, jnp.asarray(successors.next_observations[m, 0])))
        expected = q_now[successors.actions[m]] - 0.95 * successors.continues[m, 0] * q_next.max()
        assert rewards[m] == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_simulator_successors_refuse_environments_that_cannot_be_set(tmp_path, capsys,
                                                                      cartpole_file):
    from valuewalk.envs.simulators import simulator_successors

    with pytest.raises(InputError, match="state can be set"):
        simulator_successors("LunarLander-v3", np.zeros((1, 8)), 4)
    out = tmp_path / "simulator"
    code = main(["control", "run", "--method", "valuewalk", "--successors", "simulator",
                 "--demos", str(cartpole_file), "--trajectories", "1", "--split", "2",
                 "--out", str(out), *CONTROL_TINY])
    assert code == 0, capsys.readouterr().err
    import json

    assert json.loads((out / "metrics.json").read_text())["successors"] == "simulator"


# --- the sampler against an independent reference on a tiny problem ---------------------------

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


def numpy_log_density(theta, data, config, rationality):
    """``theta [K, 11] -> [K]``, written from the model's definition with NumPy and SciPy only:
    a [3 -> 2 -> 1] tanh MLP on ((s - mean) / sd) ⊕ one_hot(a), weights then bias per layer."""
    mean, sd = data.observations.mean(0), data.observations.std(0)
    w1, b1 = theta[:, 0:6].reshape(-1, 3, 2), theta[:, 6:8]
    w2, b2 = theta[:, 8:10].reshape(-1, 2, 1), theta[:, 10:11]

    def q(observations):  # [N, 1] -> [K, N, A]
        values = []
        for action in (0, 1):
            inputs = np.concatenate([(observations - mean) / sd,
                                     np.tile(np.eye(2)[action], (len(observations), 1))], 1)
            hidden = np.tanh(np.einsum("nd,kdh->knh", inputs, w1) + b1[:, None])
            values.append(np.einsum("knh,kho->kno", hidden, w2)[..., 0] + b2)
        return np.stack(values, -1)

    q_now, q_next = q(data.observations), q(data.next_observations)
    logits = rationality * q_now
    log_policy = logits - np.logaddexp(logits[..., 0], logits[..., 1])[..., None]
    n = np.arange(len(data))
    log_likelihood = log_policy[:, n, data.actions].sum(1)
    rewards = q_now[:, n, data.actions] - config.discount * np.where(
        data.terminated, 0.0, q_next.max(-1))
    points = np.c_[data.observations, np.eye(2)[data.actions]]
    distances = ((points[:, None] - points[None]) ** 2).sum(-1)
    covariance = np.exp(-distances / (2 * config.lengthscale**2)) + 0.1 * np.eye(len(data))
    gp = multivariate_normal(np.zeros(len(data)), covariance).logpdf(rewards)
    return log_likelihood + gp - 0.5 * (theta**2).sum(1) / config.weight_prior_std**2, rewards


def reference_rewards(data, config, rationality, seed=0, chains=16, steps=30_000, scale=0.25):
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
    sampler = SamplerConfig(num_chains=4, num_warmup=500, num_samples=2500, progress=False)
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
