"""The ``observed_data`` and ``log_likelihood`` groups of a tabular posterior file: the model's
likelihood of each demonstration at each draw, so that ``az.loo`` and ``az.compare`` work."""

import arviz as az
import pytest
from problems import assert_log_likelihood_is_the_model_at_q_star

import valuewalk as vw

pytestmark = pytest.mark.xdist_group("tabular_likelihood")

CHAINS = vw.ChainConfig(num_chains=2, num_warmup=150, num_samples=100, progress=False)


@pytest.fixture(scope="module")
def problem():
    mdp, reward = vw.tabular.gridworld(3)
    demos = vw.tabular.boltzmann_demonstrations(mdp, reward, num_pairs=60, rationality=1.0,
                                                seed=3)
    return mdp, demos


@pytest.fixture(scope="module")
def posteriors(problem):
    """ValueWalk's exact posterior at the demonstrations' rationality and at a far too low one."""
    mdp, demos = problem
    return {alpha: vw.tabular.sample(mdp, demos, vw.tabular.MethodConfigs(
        model=vw.tabular.ModelConfig(rationality=alpha), chains=CHAINS))
        for alpha in (1.0, 0.05)}


def test_each_value_is_the_model_at_q_star_of_its_reward_draw(problem, posteriors):
    """The exact target's chain Q must be Q*_R of its reward."""
    mdp, demos = problem
    assert_log_likelihood_is_the_model_at_q_star(posteriors[1.0], mdp, demos, 1.0)


def test_az_compare_prefers_the_rationality_the_data_came_from(posteriors):
    table = az.compare({f"alpha={alpha}": data for alpha, data in posteriors.items()})
    assert table.index[0] == "alpha=1.0"
    assert table.loc["alpha=0.05", "elpd_diff"] > 2 * table.loc["alpha=0.05", "dse"]
