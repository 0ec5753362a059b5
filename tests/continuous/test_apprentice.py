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


@pytest.mark.parametrize("statistic, action", [("mean", 0), ("median", 2), ("quantile", 1)])
def test_each_statistic_picks_its_own_action_on_draws_built_to_disagree(statistic, action):
    """Five draws of Q at one state: action 0 is best on average (one draw of 10), action 2 in
    the median (1.5 four times in five), action 1 at the 10% quantile (always 1; action 2's
    is -5 + 0.4 * 6.5 = -2.4). Worked out by hand, so each statistic must pick its own."""
    draws = np.array([[0.0, 1.0, -5.0], [0.0, 1.0, 1.5], [0.0, 1.0, 1.5], [0.0, 1.0, 1.5],
                      [10.0, 1.0, 1.5]])[:, None, :]  # [D=5, B=1, A=3]
    act = greedy_action_fn(lambda observations: draws, statistic)
    assert act(np.zeros((1, 2))).tolist() == [action]


def test_predictive_is_the_mean_softmax_and_bad_statistics_are_refused(posterior_q):
    q_values, fn = posterior_q
    logits = 2.0 * q_values
    softmax = np.exp(logits - logits.max(-1, keepdims=True))
    softmax /= softmax.sum(-1, keepdims=True)
    np.testing.assert_allclose(predictive_probabilities_fn(fn, 2.0)(np.zeros((5, 2))),
                               softmax.mean(0), rtol=1e-12)
    with pytest.raises(InputError, match="one of median, mean, quantile, got mode"):
        greedy_action_fn(fn, "mode")
