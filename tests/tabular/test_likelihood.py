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
    assert_log_likelihood_is_the_model_at_q_star(posteriors[1.0].inference_data, mdp, demos,
                                                 1.0)


def test_az_compare_prefers_the_rationality_the_data_came_from(posteriors):
    table = az.compare({f"alpha={alpha}": posterior.inference_data
                        for alpha, posterior in posteriors.items()})
    assert table.index[0] == "alpha=1.0"
    assert table.loc["alpha=0.05", "elpd_diff"] > 2 * table.loc["alpha=0.05", "dse"]


def test_sample_returns_a_posterior_whose_verdict_is_the_diagnosis_and_whose_file_round_trips(
        posteriors, tmp_path):
    posterior = posteriors[1.0]
    assert isinstance(posterior, vw.Posterior) and posterior.run is None
    diagnosis = vw.diagnose(posterior)  # a Posterior and its InferenceData alike
    assert posterior.converged == vw.diagnose(posterior.inference_data).converged
    assert posterior.max_rhat == pytest.approx(diagnosis.max_rhat)
    assert posterior.min_ess == pytest.approx(diagnosis.min_ess)
    assert posterior.draws("reward").shape == (2, 100, 9)
    verdict = "converged" if posterior.converged else "NOT CONVERGED"
    assert repr(posterior).startswith("Posterior(valuewalk, 2 chains x 100 draws, " + verdict)
    posterior.save(tmp_path / "posterior.nc")
    loaded = vw.load_posterior(tmp_path / "posterior.nc")
    assert (loaded.posterior["reward"].values == posterior.draws("reward")).all()
    with pytest.raises(vw.InputError, match="holds no continuous ValueWalk run"):
        vw.continuous.apprentice_policy(posterior)
