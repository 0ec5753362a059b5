"""Elliptical slice sampling in reward space (valuewalk.tabular.inference.elliptical): the move
leaves a density with a kink invariant (against quadrature, another density as the negative
control), and its posterior matches the independent random-walk Metropolis reference on five states,
where a wrong alpha fails."""

from dataclasses import dataclass

import arviz as az
import jax.numpy as jnp
import numpy as np
import pytest
from problems import PRIOR_STD, five_state_problem, moments_gap, rwm_reference

from valuewalk.core.driver import ChainConfig
from valuewalk.core.errors import InputError
from valuewalk.core.sampling import infer
from valuewalk.tabular.inference.elliptical import EllipticalSliceConfig, sample_elliptical_slice
from valuewalk.tabular.model import ModelConfig

# Its module fixtures are computed once: all its tests run in one xdist worker (--dist
# loadgroup in the Makefile).
pytestmark = pytest.mark.xdist_group("test_elliptical")

K = 4.0
MODEL = ModelConfig(rationality=1.0, prior_std=PRIOR_STD)
CHAINS = ChainConfig(num_chains=4, num_warmup=300, num_samples=6000, seed=1, progress=False)


@dataclass(frozen=True)
class Kinked:
    """``log p(x) = -x^2 / 2 - 3 |x - kink|`` on one coordinate: continuous, not smooth."""

    kink: float
    monitored: str = "x"

    def logdensity(self, position, data):
        x = position[0]
        return -0.5 * x ** 2 - 3.0 * jnp.abs(x - self.kink)

    def values(self, position, data):
        return {"x": position}

    def kernel_options(self, data):
        return {}


def _quadrature_moments(kink):
    grid = np.linspace(-12.0, 12.0, 200_001)
    weights = np.exp(-0.5 * grid ** 2 - 3.0 * np.abs(grid - kink))
    weights /= weights.sum()
    mean = float(np.sum(weights * grid))
    return mean, float(np.sqrt(np.sum(weights * (grid - mean) ** 2)))


def test_the_move_leaves_a_kinked_density_invariant():
    data = {"reference_mean": jnp.zeros(1), "reference_factor": 1.5 * jnp.eye(1)}
    chains = ChainConfig(num_chains=4, num_warmup=100, num_samples=4000, seed=2, progress=False)
    run = infer(Kinked(1.0), data, np.zeros((4, 1)), EllipticalSliceConfig(), chains, "kinked").run
    draws = run.draws["position"][..., 0]
    dataset = az.convert_to_dataset({"x": draws})
    mcse_mean = float(az.mcse(dataset, method="mean")["x"])
    mcse_sd = float(az.mcse(dataset, method="sd")["x"])

    def gap(kink):
        mean, sd = _quadrature_moments(kink)
        return max(abs(draws.mean() - mean) / mcse_mean, abs(draws.std() - sd) / mcse_sd)

    assert gap(1.0) < K
    assert gap(0.5) > K  # negative control: the moments of another kink


@pytest.fixture(scope="module")
def five_state():
    mdp, demos, counts = five_state_problem()
    return mdp, demos, rwm_reference(mdp, counts, (mdp.num_states,), seed=3)


def _gap(problem, data):
    _, _, (mean, sd, mcse_mean, mcse_sd) = problem
    return moments_gap(data, mean, sd, mcse_mean.ravel(), mcse_sd.ravel())


# make test-slow, both references and the negative control below: make test keeps the move's
# invariance (test_the_move_leaves_a_kinked_density_invariant) and its CLI run
@pytest.mark.slow
@pytest.mark.parametrize("reference", ["laplace", "prior"])
def test_elliptical_slice_matches_independent_metropolis_state(five_state, reference):
    mdp, demos, _ = five_state
    data = sample_elliptical_slice(mdp, demos, MODEL, CHAINS, EllipticalSliceConfig(reference))
    assert az.ess(data, var_names=["reward"])["reward"].min() > 300
    assert _gap(five_state, data) < K
    assert data.sample_stats["evaluations"].min() >= 1


@pytest.mark.slow  # the negative control of the test above
def test_elliptical_slice_with_wrong_alpha_fails(five_state):
    mdp, demos, _ = five_state
    wrong = ModelConfig(rationality=3.0, prior_std=PRIOR_STD)
    assert _gap(five_state, sample_elliptical_slice(mdp, demos, wrong, CHAINS)) > K


@pytest.mark.parametrize("model, config, message", [
    (ModelConfig(prior="laplace"), EllipticalSliceConfig(), "normal prior"),
    (MODEL, EllipticalSliceConfig(reference="other"), "reference must be one of"),
    (MODEL, EllipticalSliceConfig(inflation=0.0), "inflation must be positive"),
])
def test_bad_settings_are_one_clear_error(five_state, model, config, message):
    mdp, demos, _ = five_state
    with pytest.raises(InputError, match=message):
        sample_elliptical_slice(mdp, demos, model, CHAINS, config)


@pytest.mark.parametrize("mean, factor, message", [
    (np.zeros(4), np.eye(5), "must be a mean \\[5\\] and a factor"),
    (np.full(5, np.nan), np.eye(5), "NaN or infinite"),
])
def test_a_bad_reference_gaussian_is_one_clear_error(five_state, mean, factor, message):
    mdp, demos, _ = five_state
    with pytest.raises(InputError, match=message):
        sample_elliptical_slice(mdp, demos, MODEL, CHAINS, reference_gaussian=(mean, factor))
