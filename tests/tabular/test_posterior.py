"""The sampler against references that share no code with it (tests/reference.py).

Tolerances are Monte Carlo errors: a moment passes when it lies within ``K`` combined MCSEs of
the reference (ArviZ's mcse of the mean and of the sd). With K = 4 and ~10 moments per test the
false-failure rate is below 1e-3 per test. Every test runs with a fixed seed.
"""

import arviz as az
import numpy as np
import pytest
from problems import (
    PRIOR_STD,
    five_state_problem,
    moments_gap,
    rwm_reference,
    three_state_action_problem,
)
from reference import quadrature_moments, random_walk_metropolis

from valuewalk.core.driver import ChainConfig
from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular import ModelConfig, ValueWalkConfig
from valuewalk.tabular.inference.valuewalk.sampling import sample_posterior
from valuewalk.tabular.mdp import TabularMDP

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_posterior")

K = 4.0

TWO_STATE = TabularMDP(
    np.array([[[0.9, 0.1], [0.1, 0.9]], [[0.1, 0.9], [0.9, 0.1]]]), 0.9
)
TWO_STATE_DEMOS = Demonstrations(np.array([0, 0, 0, 0, 1, 1, 1]), np.array([0, 0, 0, 1, 0, 1, 1]))
TWO_STATE_COUNTS = np.array([[3.0, 1.0], [1.0, 2.0]])


def sample_two_state(rationality=1.0, samples=2000, seed=0, **options):
    model = ModelConfig(rationality=rationality, prior_std=PRIOR_STD)
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=samples, seed=seed,
                         progress=False)
    return sample_posterior(TWO_STATE, TWO_STATE_DEMOS, model, ValueWalkConfig(**options), chains)


@pytest.fixture(scope="module")
def quadrature():
    return quadrature_moments(TWO_STATE.transitions, 0.9, TWO_STATE.terminal, TWO_STATE_COUNTS,
                              1.0, PRIOR_STD)


@pytest.fixture(scope="module")
def exact_two_state():
    return sample_two_state()


def test_exact_target_matches_quadrature(quadrature, exact_two_state):
    mean, sd = quadrature
    assert az.ess(exact_two_state, var_names=["reward"])["reward"].min() > 400
    assert moments_gap(exact_two_state, mean, sd) < K


def test_guided_exact_target_matches_quadrature(quadrature):
    """The default above 300 states: NUTS on a guide, weighted by the exact density (below,
    the default crosses the Jacobian's jumps by refraction, as the test above samples)."""
    mean, sd = quadrature
    assert moments_gap(sample_two_state(correction="trajectory"), mean, sd) < K


def test_negative_control_wrong_alpha_fails(quadrature):
    mean, sd = quadrature
    wrong = sample_two_state(rationality=3.0)
    assert moments_gap(wrong, mean, sd) > K


@pytest.mark.slow  # a variant of the exact sampler (make test-slow)
def test_laplace_prior_matches_laplace_quadrature(quadrature):
    laplace = quadrature_moments(TWO_STATE.transitions, 0.9, TWO_STATE.terminal,
                                 TWO_STATE_COUNTS, 1.0, PRIOR_STD, prior="laplace")
    model = ModelConfig(rationality=1.0, prior_std=PRIOR_STD, prior="laplace")
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=2000, progress=False)
    data = sample_posterior(TWO_STATE, TWO_STATE_DEMOS, model, chains=chains)
    assert moments_gap(data, *laplace) < K
    assert moments_gap(data, *quadrature) > K  # the two priors' posteriors are told apart


@pytest.mark.slow  # a variant of the exact sampler (make test-slow)
def test_soft_policy_with_large_beta_approaches_exact(quadrature):
    mean, sd = quadrature
    soft = sample_two_state(policy="soft", policy_temperature=200.0)
    assert moments_gap(soft, mean, sd) < K


@pytest.fixture(scope="module")
def five_state_reference():
    mdp, demos, counts = five_state_problem()
    return mdp, demos, rwm_reference(mdp, counts, (mdp.num_states,), seed=3)


def _five_state_gap(five_state_reference, prior="normal", **options):
    mdp, demos, (mean, sd, mcse_mean, mcse_sd) = five_state_reference
    model = ModelConfig(rationality=1.0, prior_std=PRIOR_STD, prior=prior)
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=2000, seed=1, progress=False)
    data = sample_posterior(mdp, demos, model, ValueWalkConfig(**options), chains)
    return moments_gap(data, mean, sd, mcse_mean, mcse_sd)


def test_exact_target_matches_independent_metropolis_state(five_state_reference):
    assert _five_state_gap(five_state_reference) < K


def _dhmc_gap(mdp, demos, reference, rationality, chains, **model):
    """``(moments gap, max R-hat)`` of discontinuous HMC on the exact target."""
    from valuewalk.core.kernels.configs import DHMCConfig

    posterior = sample_posterior(mdp, demos, ModelConfig(rationality=rationality, **model),
                                 chains=chains, nuts=DHMCConfig())
    return moments_gap(posterior, *reference), float(az.rhat(posterior)["reward"].max())


def test_dhmc_on_the_exact_target_matches_independent_metropolis(five_state_reference):
    """Discontinuous HMC (coordinate-wise moves, no gradient, no refraction: no move shared
    with the NUTS sampler) on the same exact target; with the wrong rationality (3 for 1) it
    must not match."""
    mdp, demos, reference = five_state_reference
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=2000, seed=1, progress=False)
    gap, rhat = _dhmc_gap(mdp, demos, reference, 1.0, chains, prior_std=PRIOR_STD)
    assert rhat < 1.01 and gap < K
    assert _dhmc_gap(mdp, demos, reference, 3.0, chains, prior_std=PRIOR_STD)[0] > K


@pytest.mark.slow  # a variant of the exact sampler (make test-slow)
def test_per_draw_correction_matches_independent_metropolis(five_state_reference):
    assert _five_state_gap(five_state_reference, correction="draw") < K


@pytest.mark.slow  # the guide's variant of the test above (make test-slow)
def test_guided_exact_target_matches_independent_metropolis_state(five_state_reference):
    assert _five_state_gap(five_state_reference, correction="trajectory") < K


@pytest.fixture(scope="module")
def state_action_reference():
    mdp, demos, counts = three_state_action_problem()
    return mdp, demos, rwm_reference(mdp, counts, (3, 2), seed=3)


def _state_action_gap(state_action_reference, **options):
    mdp, demos, (mean, sd, mcse_mean, mcse_sd) = state_action_reference
    model = ModelConfig(reward_type="state-action", rationality=1.0, prior_std=PRIOR_STD)
    chains = ChainConfig(num_chains=4, num_warmup=500, num_samples=2000, seed=1, progress=False)
    data = sample_posterior(mdp, demos, model, ValueWalkConfig(**options), chains=chains)
    return moments_gap(data, mean, sd, mcse_mean.ravel(), mcse_sd.ravel())


def test_diagonal_whitening_above_the_dense_limit_is_diagonal():
    """The whitening that large state-action chains get (the Hessian's diagonal), forced at
    3 x 2 Q-values: each chain coordinate moves one Q-value, upwards."""
    from valuewalk.tabular.inference.valuewalk import build_target

    mdp, demos, _ = three_state_action_problem()
    model = ModelConfig(reward_type="state-action", rationality=1.0, prior_std=PRIOR_STD)
    target = build_target(mdp, demos, model, ValueWalkConfig(dense_whitening_max_dimension=2))
    zero = np.asarray(target.chain_variable_fn(np.zeros((3, 2)))).ravel()
    for index in range(6):
        moved = np.asarray(target.chain_variable_fn(np.eye(6)[index].reshape(3, 2))).ravel()
        moved = moved - zero
        assert np.count_nonzero(np.abs(moved) > 1e-12) == 1 and moved[index] > 0


@pytest.mark.slow  # the sampler with that whitening (make test-slow); the map: test above
def test_diagonal_whitening_above_the_dense_limit_matches_independent_metropolis(
        state_action_reference):
    assert _state_action_gap(state_action_reference, dense_whitening_max_dimension=2) < K


def _large_state_whitening(whitening) -> dict:
    """At 5 states, the options that force the whitening large state-value chains get:
    ``band-laplace`` (the default there) or ``bellman-diagonal`` (where the band is not
    affordable)."""
    return dict(dense_whitening_max_dimension=2, band_whitening=whitening == "band-laplace")


@pytest.mark.parametrize("whitening", ["band-laplace", "bellman-diagonal"])
def test_large_state_whitening_is_invertible(whitening):
    """Forced at 5 states: the position map inverts the chain-variable map."""
    from valuewalk.tabular.inference.valuewalk import build_target

    mdp, demos, _ = five_state_problem()
    target = build_target(mdp, demos, ModelConfig(rationality=1.0, prior_std=PRIOR_STD),
                          ValueWalkConfig(**_large_state_whitening(whitening)))
    assert target.whitening == whitening
    values = target.chain_variable_fn(np.ones(5))
    np.testing.assert_allclose(target.position_fn(values), np.ones(5), atol=1e-10)


@pytest.mark.slow  # the sampler with those whitenings (make test-slow); the maps: test above
@pytest.mark.parametrize("whitening", ["band-laplace", "bellman-diagonal"])
def test_large_state_whitening_matches_independent_metropolis(five_state_reference,
                                                              whitening):
    assert _five_state_gap(five_state_reference, **_large_state_whitening(whitening)) < K


@pytest.mark.slow  # tests/tabular/test_determinant.py checks its values against dense
def test_sparse_determinant_matches_independent_metropolis(five_state_reference):
    """The host-side sparse LU with low-rank updates, forced at 5 states."""
    assert _five_state_gap(five_state_reference, determinant="sparse") < K


# make test-slow (a variant); fast: the exact target against Metropolis and quadrature
@pytest.mark.slow
def test_soft_determinant_surrogate_matches_independent_metropolis(five_state_reference):
    assert _five_state_gap(five_state_reference, surrogate="soft-determinant") < K


@pytest.mark.slow  # a variant of the exact sampler (make test-slow)
def test_dropping_jacobian_changes_target(five_state_reference):
    assert _five_state_gap(five_state_reference, jacobian=False) > K


@pytest.mark.slow  # a variant of the exact sampler (make test-slow)
def test_soft_policy_with_small_beta_differs(five_state_reference):
    assert _five_state_gap(five_state_reference, policy="soft", policy_temperature=0.5) > K


# make test-slow; fast: the state-reward test above, the state-action target's density
# (test_surrogate.py) and the CLI's state-action runs (test_tabular_cli.py)
@pytest.mark.slow
def test_exact_target_matches_independent_metropolis_state_action(state_action_reference):
    assert _state_action_gap(state_action_reference) < K


@pytest.mark.slow  # the guide's variant of the test above (make test-slow)
def test_guided_exact_target_matches_independent_metropolis_state_action(
        state_action_reference):
    assert _state_action_gap(state_action_reference, correction="trajectory") < K


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(1, 9))
def test_exact_target_matches_quadrature_over_seeds(quadrature, seed):
    """Seed sweep (make test-slow): with K = 4 at most one failure in 8 is expected by chance."""
    mean, sd = quadrature
    assert moments_gap(sample_two_state(seed=seed), mean, sd) < K


def reference_moments(draws: np.ndarray, data) -> tuple:
    """``(mean, sd, mcse of the mean, mcse of the sd)`` of reference draws ``[C, N, S]`` (and
    their ArviZ dataset), as :func:`moments_gap` takes them."""
    return (draws.mean((0, 1)), draws.std((0, 1)),
            az.mcse(data, method="mean")["reward"].values,
            az.mcse(data, method="sd")["reward"].values)


@pytest.fixture(scope="module")
def three_by_three_reference():
    """The demo problem itself: 9 states, 5 actions, by random-walk Metropolis in reward space
    (5^9 policies enumerated per step, tests/reference.py): ``(mdp, demos, (mean, sd, mcse of
    the mean, mcse of the sd))``."""
    from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld

    mdp, reward = gridworld(3)
    demos = boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    counts = demos.counts(9, 5, mdp.terminal)
    rwm = random_walk_metropolis(mdp.transitions, mdp.discount, mdp.terminal, counts, 1.0,
                                 10.0, (9,), num_chains=32, num_steps=8000, burn_in=2000, seed=5,
                                 step=1.5)
    return mdp, demos, reference_moments(rwm, az.convert_to_dataset({"reward": rwm}))


@pytest.mark.slow
def test_exact_target_on_3x3_gridworld_matches_independent_metropolis(three_by_three_reference):
    mdp, demos, reference = three_by_three_reference
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=2, progress=False)
    posterior = sample_posterior(mdp, demos, ModelConfig(rationality=1.0), chains=chains)
    assert moments_gap(posterior, *reference) < K


@pytest.mark.slow
def test_dhmc_on_3x3_gridworld_matches_independent_metropolis(three_by_three_reference):
    """9 states by discontinuous HMC, and its wrong-rationality negative control."""
    mdp, demos, reference = three_by_three_reference
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=2, progress=False)
    gap, rhat = _dhmc_gap(mdp, demos, reference, 1.0, chains)
    assert rhat < 1.01 and gap < K
    assert _dhmc_gap(mdp, demos, reference, 3.0, chains)[0] > K


@pytest.mark.slow
def test_policywalk_hmc_on_3x3_gridworld_matches_independent_metropolis(
        three_by_three_reference):
    """The second exact sampler (reward space, successor lists, no move shared with ValueWalk)
    against the same reference; with the wrong rationality (3 for 1) it must not match."""
    from valuewalk.tabular.inference.policywalk_hmc import sample_policywalk_hmc

    mdp, demos, reference = three_by_three_reference
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=2, progress=False)
    posterior = sample_policywalk_hmc(mdp, demos, ModelConfig(rationality=1.0), chains=chains)
    assert float(az.rhat(posterior)["reward"].max()) < 1.01
    assert moments_gap(posterior, *reference) < K
    wrong = sample_policywalk_hmc(mdp, demos, ModelConfig(rationality=3.0), chains=chains)
    assert moments_gap(wrong, *reference) > K


@pytest.fixture(scope="module")
def six_by_six_reference():
    """The exact posterior of a 6 x 6 gridworld (36 states, 5 actions, 50 Boltzmann pairs,
    alpha 1, prior N(0, 10^2)) by adaptive random-walk Metropolis in reward space with exact
    policy iteration (tests/reference.py): 32 chains x 2,000 kept draws."""
    from reference import adaptive_metropolis_state_rewards

    from valuewalk.tabular.mdp.gridworld import boltzmann_demonstrations, gridworld

    mdp, reward = gridworld(6)
    demos = boltzmann_demonstrations(mdp, reward, 50, 1.0, seed=0)
    counts = demos.counts(36, 5, mdp.terminal)
    draws = adaptive_metropolis_state_rewards(mdp.transitions, mdp.discount, mdp.terminal,
                                              counts, 1.0, 10.0, num_chains=32,
                                              num_adapt=10_000, num_steps=50_000, thin=25,
                                              seed=11)
    data = az.convert_to_dataset({"reward": draws})
    return mdp, demos, draws, data


@pytest.mark.slow
def test_exact_target_on_6x6_gridworld_matches_independent_metropolis(six_by_six_reference):
    """36 states against a sampler that shares no code (make test-slow). The reference must
    itself have mixed; the paper's Jacobian-free variant, a negative control, must not match."""
    mdp, demos, draws, data = six_by_six_reference
    assert float(az.rhat(data)["reward"].max()) < 1.05
    reference = reference_moments(draws, data)
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=3, progress=False)
    exact = sample_posterior(mdp, demos, ModelConfig(rationality=1.0), chains=chains)
    assert float(az.rhat(exact)["reward"].max()) < 1.01
    assert moments_gap(exact, *reference) < K
    paper = sample_posterior(mdp, demos, ModelConfig(rationality=1.0),
                             ValueWalkConfig(policy="soft", jacobian=False), chains=chains)
    assert moments_gap(paper, *reference) > 2 * K


@pytest.mark.slow
def test_dhmc_on_6x6_gridworld_matches_independent_metropolis(six_by_six_reference):
    """36 states by discontinuous HMC, and its wrong-rationality negative control."""
    mdp, demos, draws, data = six_by_six_reference
    reference = reference_moments(draws, data)
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=3, progress=False)
    gap, rhat = _dhmc_gap(mdp, demos, reference, 1.0, chains)
    assert rhat < 1.01 and gap < K
    assert _dhmc_gap(mdp, demos, reference, 3.0, chains)[0] > K


@pytest.mark.slow
def test_policywalk_hmc_on_6x6_gridworld_matches_independent_metropolis(six_by_six_reference):
    """36 states: the reward-space sampler against the same reference, and its wrong-rationality
    negative control."""
    from valuewalk.tabular.inference.policywalk_hmc import sample_policywalk_hmc

    mdp, demos, draws, data = six_by_six_reference
    reference = reference_moments(draws, data)
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=3, progress=False)
    posterior = sample_policywalk_hmc(mdp, demos, ModelConfig(rationality=1.0), chains=chains)
    assert float(az.rhat(posterior)["reward"].max()) < 1.01
    assert moments_gap(posterior, *reference) < K
    wrong = sample_policywalk_hmc(mdp, demos, ModelConfig(rationality=3.0), chains=chains)
    assert moments_gap(wrong, *reference) > K


@pytest.mark.slow
def test_guided_exact_target_on_6x6_gridworld_matches_independent_metropolis(
        six_by_six_reference):
    """36 states, NUTS on the guide weighted by the exact density (make test-slow; the default
    there, refraction, is the test above)."""
    mdp, demos, draws, data = six_by_six_reference
    reference = reference_moments(draws, data)
    chains = ChainConfig(num_chains=4, num_warmup=1000, num_samples=2000, seed=3, progress=False)
    exact = sample_posterior(mdp, demos, ModelConfig(rationality=1.0),
                             ValueWalkConfig(correction="trajectory"), chains=chains)
    assert float(az.rhat(exact)["reward"].max()) < 1.01
    assert moments_gap(exact, *reference) < K


def test_a_user_prior_enters_the_checkpoint_key(tmp_path):
    """A resume with another user log prior is refused; the same prior (a new function object
    with the same values) resumes."""
    import jax.numpy as jnp

    from valuewalk.core.errors import InputError

    chains = ChainConfig(num_chains=2, num_warmup=0, num_samples=5, progress=False)
    checkpoint = tmp_path / "c.npz"

    def prior(scale):
        return lambda reward: -0.5 * jnp.sum((reward / scale) ** 2)

    sample_posterior(TWO_STATE, TWO_STATE_DEMOS, chains=chains, log_prior=prior(2.0),
                     checkpoint_path=checkpoint)
    with pytest.raises(InputError, match="other settings"):
        sample_posterior(TWO_STATE, TWO_STATE_DEMOS, chains=chains, log_prior=prior(5.0),
                         checkpoint_path=checkpoint)
    sample_posterior(TWO_STATE, TWO_STATE_DEMOS, chains=chains, log_prior=prior(2.0),
                     checkpoint_path=checkpoint)
