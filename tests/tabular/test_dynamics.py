"""Unknown dynamics (empirical, bayesian) and state-action-state rewards, against references
that share no code with the sampler (tests/reference.py), within K Monte Carlo standard errors.
"""

import arviz as az
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats
from problems import PRIOR_STD, moments_gap
from reference import (
    joint_dynamics_metropolis,
    quadrature_moments,
    transition_reward_metropolis,
)

from valuewalk.core.diagnostics import sampler_warnings
from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular import ModelConfig
from valuewalk.tabular.inference.bayesian_dynamics import dense_transitions
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp import MDPStructure, TabularMDP
from valuewalk.tabular.mdp.dynamics import (
    DynamicsConfig,
    dirichlet_mean_mdp,
    empirical_mdp,
    filled_greedy_share,
    observed_transitions,
    simplex_layout,
    transition_log_density,
    transition_log_probabilities,
)
from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_dynamics")

K = 4.0
TRUE_TWO_STATE = np.array([[[0.8, 0.2], [0.3, 0.7]], [[0.6, 0.4], [0.1, 0.9]]])
# (state, action, next state) triples; pair (1, 0) is never taken
TWO_STATE_DEMOS = Demonstrations(np.array([0, 0, 0, 0, 1, 1, 1, 0, 1]),
                                 np.array([0, 0, 0, 1, 1, 1, 1, 1, 1]),
                                 next_states=np.array([0, 0, 1, 1, 1, 1, 0, 1, 1]))
TWO_STATE_STRUCTURE = MDPStructure(2, 2, 0.9)


def chains(samples=2000, warmup=500, seed=0):
    return ChainConfig(num_chains=4, num_warmup=warmup, num_samples=samples, seed=seed,
                       progress=False)


MODEL = ModelConfig(rationality=1.0, prior_std=PRIOR_STD)


# ---------------------------------------------------------------- estimates and the bijection

def test_empirical_and_dirichlet_mean_estimates():
    counts, support = observed_transitions(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS,
                                           DynamicsConfig(transitions="empirical"))
    assert counts.sum() == 9
    np.testing.assert_allclose(counts[0, 0], [2, 1])
    empirical = empirical_mdp(TWO_STATE_STRUCTURE, counts, support).transitions
    np.testing.assert_allclose(empirical[0, 0], [2 / 3, 1 / 3])
    np.testing.assert_allclose(empirical[1, 0], [0.5, 0.5])  # never observed: uniform
    mean = dirichlet_mean_mdp(TWO_STATE_STRUCTURE, counts, support, 2.0).transitions
    np.testing.assert_allclose(mean[0, 0], [4 / 7, 3 / 7])
    np.testing.assert_allclose(mean[1, 1], [3 / 8, 5 / 8])


def test_simplex_density_is_the_dirichlet_posterior_in_logit_coordinates():
    """exp(log density) over theta is Dir(C + xi) pushed through the bijection: differences
    between two points match scipy's Dirichlet density plus the log Jacobian."""
    structure = MDPStructure(4, 1, 0.9)
    counts = np.zeros((4, 1, 4))
    counts[0, 0] = [3, 0, 1, 5]
    layout = simplex_layout(structure, counts, np.ones((4, 1, 4), bool), 1.5)
    rng = np.random.default_rng(0)
    values = []
    for theta in rng.normal(size=(2, layout.num_free)):
        log_p = np.asarray(transition_log_probabilities(layout, jnp.asarray(theta)))
        p = np.exp(log_p[0, 0])
        density = float(transition_log_density(layout, jnp.asarray(log_p)))
        row_part = density - sum(  # the other three rows, Dir(1.5) each
            float(np.sum(1.5 * log_p[s, 0])) for s in (1, 2, 3))
        reference = scipy.stats.dirichlet.logpdf(p, 1.5 + counts[0, 0]) + np.sum(np.log(p))
        values.append((row_part, reference))
    (a0, b0), (a1, b1) = values
    assert abs((a1 - a0) - (b1 - b0)) < 1e-9


# ---------------------------------------------------------------- posteriors against references

@pytest.fixture(scope="module")
def joint_reference():
    counts = TWO_STATE_DEMOS.counts(2, 2, np.zeros(2, bool))
    triples = TWO_STATE_DEMOS.transition_counts(2, 2, np.zeros(2, bool))
    rewards, transitions = joint_dynamics_metropolis(2, 2, 0.9, np.zeros(2, bool), triples,
                                                     counts, 1.0, PRIOR_STD, 1.0, seed=3)
    return rewards, transitions


def _moments(draws):
    data = az.convert_to_dataset({"x": draws})
    return (draws.mean(axis=(0, 1)), draws.std(axis=(0, 1)),
            az.mcse(data, method="mean")["x"].values, az.mcse(data, method="sd")["x"].values)


def _transition_gap(posterior, reference_transitions):
    """Largest |mean difference| / combined MCSE over the 4 free probabilities P(0 | s, a)."""
    ours = dense_transitions(posterior)[..., 0].astype(np.float64)  # [C, N, S, A]
    theirs = reference_transitions[..., 0]
    mean, _, mcse, _ = _moments(ours)
    ref_mean, _, ref_mcse, _ = _moments(theirs)
    return float(np.max(np.abs(mean - ref_mean) / np.hypot(mcse, ref_mcse)))


@pytest.fixture(scope="module")
def joint_posterior():
    return sample_posterior(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS, MODEL, chains=chains(),
                            dynamics=DynamicsConfig(transitions="bayesian"))


def test_bayesian_dynamics_matches_joint_reference(joint_posterior, joint_reference):
    rewards, transitions = joint_reference
    mean, sd, mcse_mean, mcse_sd = _moments(rewards)
    assert az.ess(joint_posterior, var_names=["reward"])["reward"].min() > 400
    assert moments_gap(joint_posterior, mean, sd, mcse_mean, mcse_sd) < K
    assert _transition_gap(joint_posterior, transitions) < K


@pytest.mark.slow  # the test's power (make test-slow); test_posterior keeps a control
def test_negative_control_wrong_concentration_fails(joint_reference):
    wrong = sample_posterior(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS, MODEL, chains=chains(),
                             dynamics=DynamicsConfig(transitions="bayesian",
                                                     dirichlet_concentration=8.0))
    assert _transition_gap(wrong, joint_reference[1]) > K


# make test-slow; fast: the known-MDP sampler against quadrature (test_posterior.py)
@pytest.mark.slow
def test_empirical_dynamics_matches_quadrature_on_the_estimated_mdp():
    """The reference builds P_hat itself (counts / total, uniform where unobserved)."""
    estimated = np.array([[[2 / 3, 1 / 3], [0.0, 1.0]], [[0.5, 0.5], [1 / 4, 3 / 4]]])
    counts = TWO_STATE_DEMOS.counts(2, 2, np.zeros(2, bool))
    mean, sd = quadrature_moments(estimated, 0.9, np.zeros(2, bool), counts, 1.0, PRIOR_STD)
    data = sample_posterior(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS, MODEL, chains=chains(),
                            dynamics=DynamicsConfig(transitions="empirical"))
    assert moments_gap(data, mean, sd) < K
    np.testing.assert_array_equal(data.constant_data["observed_pairs"].values, [[3, 2], [0, 4]])
    truth = quadrature_moments(TRUE_TWO_STATE, 0.9, np.zeros(2, bool), counts, 1.0, PRIOR_STD)
    assert moments_gap(data, *truth) > K  # the estimate is not the truth, and it shows
    # the share of draws whose greedy action at state 1 is the filled pair (1, 0), rebuilt
    # from the file's values and P_hat: Q(s, a) = R(s) + 0.9 P_hat(.|s, a) . V
    values = data.posterior["value"].values.reshape(-1, 2)
    continuation = np.einsum("sat,nt->nsa", estimated, values)
    share = float(np.mean(np.argmax(continuation[:, 1], axis=-1) == 0))
    assert 0 < share < 1
    assert data.posterior.attrs["filled_greedy_share"] == pytest.approx(share)
    assert any("never observed there" in note for note in sampler_warnings(data))


def test_filled_greedy_share_counts_draws_on_unobserved_pairs():
    counts = np.zeros((3, 2, 3))
    counts[0, 0, 1] = counts[1, 1, 2] = 1  # observed pairs (0, 0), (1, 1); state 2 not shown
    demos = Demonstrations(np.array([0, 1]), np.array([0, 1]))
    q_values = np.zeros((4, 3, 2))
    q_values[0] = [[1, 0], [0, 1], [0, 1]]  # greedy on observed pairs (state 2 is not shown)
    q_values[1] = [[0, 1], [0, 1], [1, 0]]  # (0, 1) unobserved
    q_values[2] = [[1, 0], [1, 0], [1, 0]]  # (1, 0) unobserved
    q_values[3] = [[1, 0], [0, 1], [1, 0]]
    assert filled_greedy_share(q_values, counts, demos) == 0.5


@pytest.mark.slow  # make test-slow; fast: the joint sampler against its reference above
def test_state_action_state_rewards_match_reference():
    mdp = TabularMDP(np.array([[[0.7, 0.3], [0.2, 0.8]], [[1.0, 0.0], [0.4, 0.6]]]), 0.9)
    demos = Demonstrations(np.array([0, 0, 0, 1, 1, 1, 0]), np.array([0, 0, 1, 1, 1, 0, 0]))
    counts = demos.counts(2, 2, mdp.terminal)
    draws = transition_reward_metropolis(mdp.transitions, 0.9, mdp.terminal, counts, 1.0,
                                         PRIOR_STD, seed=5)
    model = ModelConfig(reward_type="state-action-state", rationality=1.0, prior_std=PRIOR_STD)
    data = sample_posterior(mdp, demos, model, chains=chains())
    reward = data.posterior["reward"]
    assert reward.dims[2:] == ("state", "action", "next_state")
    assert np.isnan(reward.values[:, :, 1, 0, 1]).all()  # P(1 | 1, 0) = 0: not in the model
    entries = np.nonzero(mdp.transitions > 0)
    ours = reward.values[(slice(None), slice(None)) + entries]  # [C, N, E]
    mean, sd, mcse_mean, mcse_sd = _moments(ours)
    ref_mean, ref_sd, ref_mcse_mean, ref_mcse_sd = _moments(draws)
    gap = max(np.max(np.abs(mean - ref_mean) / np.hypot(mcse_mean, ref_mcse_mean)),
              np.max(np.abs(sd - ref_sd) / np.hypot(mcse_sd, ref_mcse_sd)))
    assert gap < K


@pytest.mark.slow  # a consistency check; the reference tests above cover the posterior
def test_many_transitions_concentrate_on_the_truth():
    """With 2,000 observed transitions the Dirichlet posterior sits on the true P where a pair
    was seen often, and the reward posterior comes close to the known-dynamics one."""
    mdp, reward = gridworld(3)
    demos = boltzmann_demonstrations(mdp, reward, 2000, 1.0, seed=1)
    structure = MDPStructure.from_mdp(mdp)
    config = chains(samples=300, warmup=300)
    bayesian = sample_posterior(structure, demos, MODEL, chains=config,
                                dynamics=DynamicsConfig(transitions="bayesian", support="mdp"))
    known = sample_posterior(mdp, demos, MODEL, chains=config)
    transitions = dense_transitions(bayesian)
    observed = bayesian.constant_data["observed_pairs"].values
    often = observed >= 100  # 4 pairs, 282-328 triples each (seed 1)
    assert often.sum() >= 4
    mean, sd = transitions.mean(axis=(0, 1)), transitions.std(axis=(0, 1))
    assert sd[often].max() < 0.05  # concentrated ...
    assert np.all(np.abs(mean - mdp.transitions)[often] < 4 * sd[often] + 1e-3)  # ... on the truth
    known_reward = known.posterior["reward"]
    shift = np.abs(bayesian.posterior["reward"].mean(("chain", "draw"))
                   - known_reward.mean(("chain", "draw"))) / known_reward.std(("chain", "draw"))
    assert float(shift.max()) < 0.5  # measured 0.35 here, and 1.8 from 50 pairs


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("make, message", [
    (lambda: DynamicsConfig(transitions="bayesian", dirichlet_concentration=0.0),
     "concentration must be positive"),
    (lambda: DynamicsConfig(dirichlet_concentration=float("nan")),
     "concentration must be positive"),
    (lambda: Demonstrations([0, 1], [0, 0], next_states=[0, 2]).check_against(2, 2),
     "next state index 2 out of range"),
    (lambda: observed_transitions(TWO_STATE_STRUCTURE, Demonstrations([0], [0]),
                                  DynamicsConfig(transitions="empirical")),
     "carry no next_states"),
    (lambda: observed_transitions(MDPStructure(2, 2, 0.9, support=np.eye(2, dtype=bool)[
        :, None, :].repeat(2, axis=1)), TWO_STATE_DEMOS, DynamicsConfig(support="mdp")),
     "lies outside the support"),
    (lambda: observed_transitions(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS,
                                  DynamicsConfig(support="mdp")),
     "^support mdp needs transition probabilities"),
    (lambda: sample_posterior(TWO_STATE_STRUCTURE, TWO_STATE_DEMOS, MODEL),
     "^transitions known needs transition probabilities"),
    (lambda: MDPStructure(0, 2, 0.9), "num_states must be a positive integer"),
])
def test_bad_dynamics_input_is_one_clear_error(make, message):
    with pytest.raises(InputError, match=message):
        make()
