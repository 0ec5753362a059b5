"""Apprentice policies: every statistic of Q over draws against NumPy."""

import numpy as np
import pytest

from valuewalk.continuous.apprentice import greedy_action_fn, predictive_probabilities_fn
from valuewalk.core.errors import InputError


@pytest.fixture
def posterior_q():
    """Q [D=7, B=5, A=3] draws that make the median, mean and 10% quantile disagree."""
    rng = np.random.default_rng(2)
    q_values = rng.normal(size=(7, 5, 3))
    q_values[:, :, 1] += rng.standard_cauchy(size=(7, 5)) * 3  # heavy tails on action 1
    return q_values, (lambda observations: q_values[:, : observations.shape[0]])


@pytest.mark.parametrize("statistic, summary", [
    ("median", lambda q: np.median(q, axis=0)),
    ("mean", lambda q: q.mean(axis=0)),
    ("quantile", lambda q: np.quantile(q, 0.1, axis=0)),
])
def test_greedy_action_is_the_argmax_of_the_statistic(posterior_q, statistic, summary):
    q_values, fn = posterior_q
    act = greedy_action_fn(fn, statistic)
    np.testing.assert_array_equal(act(np.zeros((5, 2))), summary(q_values).argmax(-1))


def test_the_statistics_choose_differently_here(posterior_q):
    """So that the test above tells the three statistics apart."""
    q_values, fn = posterior_q
    choices = {statistic: tuple(greedy_action_fn(fn, statistic)(np.zeros((5, 2))))
               for statistic in ("median", "mean", "quantile")}
    assert len(set(choices.values())) > 1


def test_predictive_is_the_mean_softmax_and_bad_statistics_are_refused(posterior_q):
    q_values, fn = posterior_q
    logits = 2.0 * q_values
    softmax = np.exp(logits - logits.max(-1, keepdims=True))
    softmax /= softmax.sum(-1, keepdims=True)
    np.testing.assert_allclose(predictive_probabilities_fn(fn, 2.0)(np.zeros((5, 2))),
                               softmax.mean(0), rtol=1e-12)
    with pytest.raises(InputError, match="median, mean or quantile"):
        greedy_action_fn(fn, "mode")
