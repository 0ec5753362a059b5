"""Small problems shared by the posterior tests, and the moment comparison they use."""

import hashlib
import os

import arviz as az
import numpy as np
from reference import random_walk_metropolis
from scipy.special import log_softmax

from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.mdp import TabularMDP, optimal_q_values

PRIOR_STD = 3.0


def moments_gap(data, mean, sd, reference_mcse_mean=0.0, reference_mcse_sd=0.0):
    """Largest |difference| / (combined MCSE) over the means and sds of every reward entry."""
    rewards = data.posterior["reward"]
    flat_mean = rewards.mean(("chain", "draw")).values.ravel()
    flat_sd = rewards.std(("chain", "draw")).values.ravel()
    mcse_mean = az.mcse(data, var_names=["reward"], method="mean")["reward"].values.ravel()
    mcse_sd = az.mcse(data, var_names=["reward"], method="sd")["reward"].values.ravel()
    gap_mean = np.abs(flat_mean - np.ravel(mean)) / np.hypot(mcse_mean, reference_mcse_mean)
    gap_sd = np.abs(flat_sd - np.ravel(sd)) / np.hypot(mcse_sd, reference_mcse_sd)
    return float(max(gap_mean.max(), gap_sd.max()))


def gaussian_gap(draws, scales):
    """Largest |difference| / MCSE of the means (from 0) and sds (from ``scales``) of draws
    ``[C, N, D]`` of a centred Gaussian."""
    data = az.convert_to_dataset({"x": draws})
    mean_gap = np.abs(draws.mean((0, 1))) / az.mcse(data, method="mean")["x"].values
    sd_gap = np.abs(draws.std((0, 1)) - scales) / az.mcse(data, method="sd")["x"].values
    return float(max(mean_gap.max(), sd_gap.max()))


# a folder the test run's controller makes (tests/conftest.py): a reference computed by one
# worker is read by the others, as three modules check samplers against the same ones
REFERENCE_CACHE = "VALUEWALK_TESTS_REFERENCE_CACHE"


def rwm_reference(mdp, counts, reward_shape, seed):
    """``(mean, sd, mcse_mean, mcse_sd)`` of the independent Metropolis reference, computed
    once a test run (a file in ``$VALUEWALK_TESTS_REFERENCE_CACHE``, under a lock, keyed on
    every input)."""
    folder = os.environ.get(REFERENCE_CACHE)
    if folder is None:
        return _rwm_reference(mdp, counts, reward_shape, seed)
    from filelock import FileLock

    digest = hashlib.sha256()
    for value in (mdp.transitions, mdp.discount, mdp.terminal, counts, reward_shape, seed):
        digest.update(np.ascontiguousarray(value, dtype=np.float64).tobytes())
    path = os.path.join(folder, f"rwm-{digest.hexdigest()[:20]}.npz")
    with FileLock(path + ".lock"):
        if not os.path.exists(path):
            np.savez(path, *_rwm_reference(mdp, counts, reward_shape, seed))
        with np.load(path) as stored:
            return tuple(stored[f"arr_{index}"] for index in range(4))


# 256 chains x 5,000 kept steps. At 64 chains the five-state reference's sd of reward[4] was
# 3.5 of its MCSEs above the same reference at seeds 4 and 5 (and at 256 chains): every sampler
# checked against it read low there, and PolicyWalk-HMC's draws with other last bits went past
# K = 4. 256 chains take about the same time (the chains are vectorised) and halve the MCSEs.
REFERENCE_CHAINS = 256


def _rwm_reference(mdp, counts, reward_shape, seed):
    draws = random_walk_metropolis(mdp.transitions, mdp.discount, mdp.terminal, counts, 1.0,
                                   PRIOR_STD, reward_shape, seed=seed,
                                   num_chains=REFERENCE_CHAINS)
    data = az.convert_to_dataset({"reward": draws})
    mean = draws.mean(axis=(0, 1))
    sd = draws.std(axis=(0, 1))
    mcse_mean = az.mcse(data, method="mean")["reward"].values
    mcse_sd = az.mcse(data, method="sd")["reward"].values
    return mean, sd, mcse_mean, mcse_sd


FIVE_STATE_SEED = 7


def five_state_problem():
    rng = np.random.default_rng(FIVE_STATE_SEED)
    transitions = rng.dirichlet(np.ones(5) * 0.5, size=(5, 2))
    terminal = np.array([False, False, False, False, True])
    mdp = TabularMDP(transitions, 0.9, terminal)
    states = np.array([0, 0, 1, 1, 1, 2, 3, 3, 0, 2])
    actions = np.array([0, 1, 1, 1, 0, 0, 1, 1, 0, 0])
    demos = Demonstrations(states, actions)
    counts = demos.counts(5, 2, terminal)
    return mdp, demos, counts


def three_state_action_problem():
    """3 states x 2 actions, one terminal, for state-action rewards."""
    rng = np.random.default_rng(FIVE_STATE_SEED + 1)
    mdp = TabularMDP(rng.dirichlet(np.ones(3) * 0.5, size=(3, 2)), 0.9,
                     np.array([False, False, True]))
    demos = Demonstrations(np.array([0, 0, 1, 1, 0]), np.array([0, 1, 1, 1, 0]))
    return mdp, demos, demos.counts(3, 2, mdp.terminal)


def tiny_transitions(rng, length=12, dimension=2, num_actions=3):
    """Random continuous-state transitions in two episodes (the first terminated)."""
    from valuewalk.data.transitions import Transitions

    terminated = np.zeros(length, bool)
    terminated[5] = True
    truncated = np.zeros(length, bool)
    truncated[-1] = True
    return Transitions(rng.normal(size=(length, dimension)), rng.integers(num_actions, size=length),
                       rng.normal(size=(length, dimension)), terminated, truncated,
                       np.r_[np.zeros(6, int), np.ones(length - 6, int)], np.array([1.0, 2.0]))


def assert_log_likelihood_is_the_model_at_q_star(posterior, mdp, demos, alpha, atol=1e-8):
    """Each stored value against Q*_R by NumPy policy iteration of its reward draw (a few
    draws) and a plain loop over the demonstrations outside terminal states."""
    kept = ~mdp.terminal[demos.states]
    stored = posterior.log_likelihood["action"].values
    chains, draws = posterior.posterior.sizes["chain"], posterior.posterior.sizes["draw"]
    assert stored.shape == (chains, draws, kept.sum())
    for chain, draw in {(0, 0), (chains - 1, draws // 2), (chains - 1, draws - 1)}:
        q_values, _ = optimal_q_values(mdp, posterior.posterior["reward"].values[chain, draw])
        expected = [log_softmax(alpha * q_values[s])[a]
                    for s, a in zip(demos.states[kept], demos.actions[kept])]
        np.testing.assert_allclose(stored[chain, draw], expected, atol=atol)
    np.testing.assert_array_equal(posterior.observed_data["state"].values, demos.states[kept])
    np.testing.assert_array_equal(posterior.observed_data["action"].values, demos.actions[kept])
