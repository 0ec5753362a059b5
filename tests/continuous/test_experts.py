"""Scripted experts: deterministic with a seed, Boltzmann-rational at every step."""


import numpy as np
import pytest

from valuewalk.cli import main
from valuewalk.continuous.experts import (
    EXPERTS,
    boltzmann_action,
    generate_demonstrations,
)
from valuewalk.core.errors import InputError


def test_experts_are_deterministic_and_cartpole_expert_is_perfect(cartpole):
    again = generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0, progress=False)
    np.testing.assert_array_equal(again.observations, cartpole.observations)
    np.testing.assert_array_equal(cartpole.returns, [500.0, 500.0, 500.0])
    assert cartpole.truncated.sum() == 3 and not cartpole.terminated.any()
    other = generate_demonstrations("CartPole-v1", 3, seed=1, epsilon=0.2, progress=False)
    assert not np.array_equal(other.actions[:100], cartpole.actions[:100])


@pytest.mark.parametrize("env_id", ["CartPole-v1", "Acrobot-v1", "LunarLander-v3"])
def test_discrete_experts_err_at_the_rate_their_softmax_says(env_id):
    """The recorded actions differ from the greedy ones as often as the softmax predicts: an
    expert that errs, not a deterministic controller."""
    from valuewalk.continuous.environments import make_env

    data = generate_demonstrations(env_id, 2, seed=4, progress=False)
    preset = EXPERTS[env_id]
    env = make_env(env_id)
    preferences = np.array([preset.preferences(o, env) for o in data.observations])
    env.close()
    logits = preset.rationality * preferences
    probabilities = np.exp(logits - logits.max(1, keepdims=True))
    probabilities /= probabilities.sum(1, keepdims=True)
    not_greedy = data.actions != preferences.argmax(1)
    expected = 1 - probabilities.max(1)
    # a sum of independent Bernoulli draws: within 4 sd of its mean
    sd = np.sqrt(np.sum(expected * (1 - expected)))
    assert abs(not_greedy.sum() - expected.sum()) < 4 * sd + 1
    assert expected.mean() > 0.01  # they do err
    # negative control: a near-greedy expert (rationality x 1000) errs far less often
    greedy = generate_demonstrations(env_id, 1, seed=4, progress=False,
                                     rationality=preset.rationality * 1000)
    env = make_env(env_id)
    greedy_pref = np.array([preset.preferences(o, env) for o in greedy.observations])
    env.close()
    assert np.mean(greedy.actions != greedy_pref.argmax(1)) < expected.mean() / 3


def test_boltzmann_action_frequencies_and_bad_rationality(capsys, tmp_path):
    rng = np.random.default_rng(0)
    draws = np.array([boltzmann_action(np.array([0.0, 1.0, 2.0]), 1.0, rng)
                      for _ in range(20_000)])
    expected = np.exp([0.0, 1.0, 2.0]) / np.exp([0.0, 1.0, 2.0]).sum()
    np.testing.assert_allclose(np.bincount(draws, minlength=3) / 20_000, expected, atol=0.015)
    for value in ("0", "-1", "nan", "inf"):
        with pytest.raises(InputError, match="rationality must be positive"):
            generate_demonstrations("CartPole-v1", 1, rationality=float(value), progress=False)
    code = main(["demos", "generate", "--env", "valuewalk/SafeNavigation-v0", "--trajectories",
                 "1", "--rationality", "3", "--out", str(tmp_path / "n.npz"), "--no-progress"])
    captured = capsys.readouterr()
    assert code == 2 and "not Boltzmann-rational; --rationality applies" in captured.err
    assert len(captured.err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("env_id, target", [("CartPole-v1", 495.0), ("Acrobot-v1", -90.0),
                                            ("LunarLander-v3", 250.0)])
def test_experts_reach_the_papers_level_over_1000_episodes(env_id, target):
    """Issue 10's targets (the paper's PPO experts: 500, -87, 269), with the experts' own
    randomness, on the 1,000 episodes ``demos generate --seed 0`` writes."""
    returns = generate_demonstrations(env_id, 1000, seed=0, progress=False).returns
    assert returns.mean() >= target


def test_pendulum_expert_swings_up_and_acts_inside_the_box():
    """The Box-action expert without a model preset: its torques lie in [-2, 2] and its mean
    return over 10 episodes is far above random play's (about -1,200 on these seeds; the 50-
    episode figures are in benchmarks/RESULTS.md). Negative control: random torques from the
    same resets fall below -700."""
    from valuewalk.continuous.environments import make_env
    from valuewalk.continuous.experts import rollout

    data = generate_demonstrations("Pendulum-v1", 10, seed=0, progress=False)
    assert data.actions.shape == (2000, 1)
    assert np.all(np.abs(data.actions) <= 2.0)
    assert data.returns.mean() > -400
    env = make_env("Pendulum-v1")
    rng = np.random.default_rng(0)
    random_returns = [rollout(env, lambda _: rng.uniform(-2, 2, size=1), index)["return"]
                      for index in range(10)]
    env.close()
    assert np.mean(random_returns) < -700
