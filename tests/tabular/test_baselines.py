"""The baselines: PolicyWalk and PolicyWalk-HMC target the exact posterior (checked against the
independent random-walk Metropolis of tests/reference.py); AVRIL and MB-AVRIL behave as their
objectives say. Tolerances: K combined MCSEs, as in test_posterior.py."""

import math

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from problems import (
    PRIOR_STD,
    assert_log_likelihood_is_the_model_at_q_star,
    five_state_problem,
    moments_gap,
    rwm_reference,
    three_state_action_problem,
)
from scipy import integrate, stats

from valuewalk.core.diagnostics import ks_table
from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.tabular.inference.avril import (
    AvrilConfig,
    fit_tabular_avril,
    gaussian_kl_to_prior,
    sample_avril,
)
from valuewalk.tabular.inference.policywalk import (
    PolicyWalkConfig,
    build_chain,
    prepare_policywalk,
    sample_policywalk,
)
from valuewalk.tabular.inference.policywalk_hmc import sample_policywalk_hmc
from valuewalk.tabular.mdp import optimal_q_values
from valuewalk.tabular.mdp.bellman import SparseMDP
from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld
from valuewalk.tabular.mdp.planning import DenseMDP, policy_iteration, policy_values, q_from_values
from valuewalk.tabular.model import ModelConfig

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_baselines")

K = 4.0
MODEL = ModelConfig(rationality=1.0, prior_std=PRIOR_STD)
STATE_ACTION_MODEL = ModelConfig(reward_type="state-action", rationality=1.0,
                                 prior_std=PRIOR_STD)
POLICYWALK = PolicyWalkConfig(num_steps=200_000, thin=50, burn_in=5_000)
PW_CHAINS = ChainConfig(num_chains=4, seed=1, progress=False)
HMC = ChainConfig(num_chains=4, num_warmup=500, num_samples=2000, seed=1, progress=False)


@pytest.fixture(scope="module")
def five_state():
    mdp, demos, counts = five_state_problem()
    return mdp, demos, rwm_reference(mdp, counts, (mdp.num_states,), seed=3)


@pytest.fixture(scope="module")
def three_state_action():
    mdp, demos, counts = three_state_action_problem()
    return mdp, demos, rwm_reference(mdp, counts, (3, 2), seed=3)


def _gap(problem, data):
    _, _, (mean, sd, mcse_mean, mcse_sd) = problem
    return moments_gap(data, mean, sd, mcse_mean.ravel(), mcse_sd.ravel())


# --- the JAX planner and the incremental PolicyWalk state ---------------------------------


@pytest.mark.parametrize("kind", [DenseMDP, SparseMDP])
def test_jax_policy_iteration_matches_numpy(rng, kind):
    from conftest import random_mdp

    for reward_shape in ((6,), (6, 3)):
        mdp = random_mdp(rng, 6, 3, num_terminal=1)
        reward = rng.normal(size=reward_shape) * 3
        expected, _ = optimal_q_values(mdp, reward)
        reward_sa = np.broadcast_to(reward[:, None], (6, 3)) if reward.ndim == 1 else reward
        q_values, policy = policy_iteration(kind.from_mdp(mdp), jnp.asarray(reward_sa),
                                            jnp.zeros(6, jnp.int32))
        np.testing.assert_allclose(q_values, expected, atol=1e-9)
        np.testing.assert_array_equal(policy, np.argmax(expected, axis=1))


def test_sparse_policy_values_and_their_gradient_match_a_dense_solve(rng):
    """The successor-list fixed point and its adjoint against ``jnp.linalg.solve``, on an
    MDP with discount 0.99 (the slowest contraction the fixed point meets in practice)."""
    from conftest import random_mdp

    mdp = random_mdp(rng, 9, 3, num_terminal=1)
    mdp = type(mdp)(mdp.transitions, 0.99, mdp.terminal)
    policy = jnp.asarray(rng.integers(0, 3, size=9), jnp.int32)
    reward = jnp.asarray(rng.normal(size=(9, 3)))
    weights = jnp.asarray(rng.normal(size=(9, 3)))

    def objective(kind):
        model = kind.from_mdp(mdp)
        return lambda r: jnp.sum(weights * jnp.tanh(q_from_values(
            model, r, policy_values(model, r, policy))))

    for dense, sparse in ((objective(DenseMDP)(reward), objective(SparseMDP)(reward)),
                          (jax.grad(objective(DenseMDP))(reward),
                           jax.grad(objective(SparseMDP))(reward))):
        np.testing.assert_allclose(sparse, dense, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("reward_type", ["state", "state-action"])
def test_incremental_state_equals_a_fresh_solve(rng, reward_type):
    """After many Sherman-Morrison policy switches, the carried M, V* and Q* equal a re-solve."""
    from conftest import random_mdp

    mdp = random_mdp(rng, 8, 3, num_terminal=1)
    demos = boltzmann_demonstrations(mdp, rng.normal(size=8), 30, 1.0, seed=2)
    model = ModelConfig(reward_type=reward_type, rationality=1.0, prior_std=PRIOR_STD)
    shape = (8,) if reward_type == "state" else (8, 3)
    config = PolicyWalkConfig(num_steps=2000, thin=2000, step=2.0)
    refresh, run_block = build_chain(*prepare_policywalk(mdp, demos, model, np.zeros(8, int)),
                                     config)
    state = jax.jit(refresh)(jnp.zeros(shape), jnp.zeros(8, jnp.int32))
    state, (acceptance, switches) = jax.jit(run_block)(
        state, jax.random.split(jax.random.key(0), 2000))
    assert int(switches) > 20 and 0.05 < float(acceptance) < 1.0  # the test exercises updates
    fresh = refresh(state.reward, state.policy)
    for carried, solved in zip(state[1:], fresh[1:], strict=True):
        np.testing.assert_allclose(carried, solved, atol=1e-8)
    expected, _ = optimal_q_values(mdp, np.asarray(state.reward))
    np.testing.assert_allclose(state.q_values, expected, atol=1e-8)


# --- the reward-space samplers target the exact posterior ---------------------------------


def test_policywalk_matches_independent_metropolis_state(five_state):
    mdp, demos, _ = five_state
    data = sample_policywalk(mdp, demos, MODEL, POLICYWALK, PW_CHAINS)
    assert az.ess(data, var_names=["reward"])["reward"].min() > 300
    assert _gap(five_state, data) < K


def test_policywalk_with_wrong_alpha_fails(five_state):
    mdp, demos, _ = five_state
    wrong = ModelConfig(rationality=3.0, prior_std=PRIOR_STD)
    assert _gap(five_state, sample_policywalk(mdp, demos, wrong, POLICYWALK, PW_CHAINS)) > K


@pytest.mark.slow  # the state-reward test above runs by default
def test_policywalk_matches_independent_metropolis_state_action(three_state_action):
    mdp, demos, _ = three_state_action
    config = PolicyWalkConfig(num_steps=200_000, thin=50, burn_in=5_000, proposal="uniform",
                              step=2.0)
    data = sample_policywalk(mdp, demos, STATE_ACTION_MODEL, config,
                             ChainConfig(num_chains=4, seed=2, progress=False))
    assert _gap(three_state_action, data) < K


def test_policywalk_hmc_matches_independent_metropolis_state(five_state):
    mdp, demos, _ = five_state
    data = sample_policywalk_hmc(mdp, demos, MODEL, HMC)
    assert az.ess(data, var_names=["reward"])["reward"].min() > 300
    assert _gap(five_state, data) < K
    assert_log_likelihood_is_the_model_at_q_star(data, mdp, demos, MODEL.rationality)


@pytest.mark.slow  # the state-reward test above runs by default
def test_policywalk_hmc_matches_independent_metropolis_state_action(three_state_action):
    mdp, demos, _ = three_state_action
    assert _gap(three_state_action,
                sample_policywalk_hmc(mdp, demos, STATE_ACTION_MODEL, HMC)) < K


def test_policywalk_resume_gives_the_same_draws(tmp_path):
    mdp, demos, _ = five_state_problem()
    config = PolicyWalkConfig(num_steps=3000, thin=10, burn_in=100)
    chains = ChainConfig(num_chains=2, chunk_size=100, progress=False)
    straight = sample_policywalk(mdp, demos, MODEL, config, chains)
    checkpoint = tmp_path / "pw.npz"
    import dataclasses

    sample_policywalk(mdp, demos, MODEL, dataclasses.replace(config, num_steps=1000), chains,
                      checkpoint_path=checkpoint)
    resumed = sample_policywalk(mdp, demos, MODEL, config, chains, checkpoint_path=checkpoint)
    np.testing.assert_array_equal(resumed.posterior["reward"].values,
                                  straight.posterior["reward"].values)
    np.testing.assert_array_equal(resumed.posterior["q"].values, straight.posterior["q"].values)
    with pytest.raises(InputError, match="other settings"):
        sample_policywalk(mdp, demos, ModelConfig(rationality=2.0, prior_std=PRIOR_STD),
                          config, chains, checkpoint_path=checkpoint)


def test_ks_table_accepts_the_same_posterior_and_rejects_a_shift():
    rng = np.random.default_rng(0)
    draws = rng.normal(size=(4, 500, 3))
    same = az.from_dict(posterior={"reward": draws})
    other = az.from_dict(posterior={"reward": rng.normal(size=(4, 500, 3))})
    shifted = az.from_dict(posterior={"reward": draws + np.array([0.0, 0.0, 0.5])})
    assert ks_table(same, other)["p_value"].min() > 1e-3
    table = ks_table(same, shifted)
    assert table["p_value"].iloc[2] < 1e-6 and table["p_value"].iloc[0] == 1.0


# --- AVRIL and MB-AVRIL --------------------------------------------------------------------


@pytest.fixture(scope="module")
def gridworld_problem():
    mdp, reward = gridworld(3)
    demos = boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    return mdp, demos


@pytest.mark.parametrize("model_based", [False, True])
def test_avril_objective_decreases(gridworld_problem, model_based):
    mdp, demos = gridworld_problem
    _, losses = fit_tabular_avril(mdp, demos, ModelConfig(rationality=1.0),
                          AvrilConfig(model_based=model_based, num_steps=5000))
    assert np.all(np.isfinite(losses))
    assert losses[-1] < losses[0] - 10
    tenth = len(losses) // 10
    assert losses[-tenth:].mean() < losses[tenth:2 * tenth].mean()  # still falling, not rising


def test_avril_posterior_is_the_fitted_gaussian(gridworld_problem):
    mdp, demos = gridworld_problem
    data = sample_avril(mdp, demos, ModelConfig(rationality=1.0), AvrilConfig(num_steps=3000),
                        ChainConfig(num_samples=2000))
    import json

    mean = np.array(json.loads(data.posterior.attrs["variational_mean"]))
    std = np.array(json.loads(data.posterior.attrs["variational_std"]))
    draws = data.posterior["reward"].values.reshape(-1, mdp.num_states)
    n = draws.shape[0]
    assert np.all(np.abs(draws.mean(0) - mean) < 4 * std / math.sqrt(n))
    assert np.all(np.abs(draws.std(0) / std - 1) < 4 / math.sqrt(2 * n))
    for state in range(mdp.num_states):
        assert stats.kstest((draws[:, state] - mean[state]) / std[state], "norm").pvalue > 1e-3
    # the log_likelihood group scores each draw by its Q*_R (a policy iteration per draw)
    assert_log_likelihood_is_the_model_at_q_star(data, mdp, demos, 1.0, atol=1e-6)


def test_mb_avril_updates_an_unvisited_state_and_avril_does_not(gridworld_problem):
    mdp, demos = gridworld_problem
    unvisited = np.setdiff1d(np.arange(mdp.num_states), demos.states)
    unvisited = unvisited[~mdp.terminal[unvisited]]
    assert unvisited.size  # the 3x3 demonstrations leave the bottom-middle states unvisited
    target = ModelConfig(rationality=1.0)
    plain, _ = fit_tabular_avril(mdp, demos, target, AvrilConfig(num_steps=3000))
    model_based, _ = fit_tabular_avril(mdp, demos, target, AvrilConfig(model_based=True,
                                                                       num_steps=3000))
    prior_log_std = math.log(target.prior_std)
    np.testing.assert_array_equal(plain["mean"][unvisited], target.prior_mean)
    np.testing.assert_array_equal(plain["log_std"][unvisited], prior_log_std)
    assert np.all(np.abs(model_based["mean"][unvisited] - target.prior_mean) > 0.1)
    assert np.all(model_based["log_std"][unvisited] < prior_log_std - 0.5)


@pytest.mark.parametrize("prior", ["normal", "laplace"])
def test_gaussian_kl_matches_numerical_integration(prior):
    mean, std, prior_mean, prior_std = 1.3, 0.7, -0.4, 2.0
    q = stats.norm(mean, std)
    p = (stats.norm(prior_mean, prior_std) if prior == "normal"
         else stats.laplace(prior_mean, prior_std / math.sqrt(2)))
    numeric, _ = integrate.quad(lambda x: q.pdf(x) * (q.logpdf(x) - p.logpdf(x)), -30, 30)
    closed = float(gaussian_kl_to_prior(jnp.asarray(mean), jnp.asarray(std), prior, prior_mean,
                                        prior_std))
    assert closed == pytest.approx(numeric, rel=1e-6)


def test_method_auto_chooses_an_exact_sampler_by_the_determinant():
    """``--method auto``: ValueWalk where its log determinant is dense or banded (gridworlds),
    PolicyWalk-HMC on a large MDP without a band, ValueWalk whenever a ValueWalk-only option
    asks for it; never an approximate variant that was not asked for."""
    import dataclasses

    import valuewalk as vw
    from valuewalk.tabular.mdp.random_mdp import random_mdp
    from valuewalk.tabular.methods import MethodConfigs, choose_method

    configs = MethodConfigs()
    method, reason = choose_method(vw.tabular.gridworld(3)[0], configs)
    assert method == "valuewalk" and "converged" not in reason
    assert "converged" not in choose_method(vw.tabular.gridworld(12)[0], configs)[1]
    method, reason = choose_method(vw.tabular.gridworld(24)[0], configs)
    assert method == "valuewalk" and "banded" in reason
    # above the largest size where an exact sampler converged in the scaling table, it says so
    assert "no exact sampler has converged above 144 states" in reason
    assert len(reason.splitlines()) == 1
    expander = random_mdp(400, seed=0)[0]  # uniform random successors: no narrow band
    method, reason = choose_method(expander, configs)
    assert method == "policywalk-hmc" and "400 states" in reason
    soft = dataclasses.replace(configs, valuewalk=vw.tabular.ValueWalkConfig(policy="soft"))
    assert choose_method(expander, soft)[0] == "valuewalk"
    assert choose_method(random_mdp(200, seed=0)[0], configs)[0] == "valuewalk"  # dense
