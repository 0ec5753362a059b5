"""Scripted experts: deterministic with a seed, CartPole's perfect."""


import numpy as np

from valuewalk.continuous.experts import generate_demonstrations


def test_experts_are_deterministic_and_cartpole_expert_is_perfect(cartpole):
    again = generate_demonstrations("CartPole-v1", 3, seed=0, epsilon=0.0, progress=False)
    np.testing.assert_array_equal(again["observations"], cartpole.observations)
    np.testing.assert_array_equal(cartpole.returns, [500.0, 500.0, 500.0])
    assert cartpole.truncated.sum() == 3 and not cartpole.terminated.any()
    other = generate_demonstrations("CartPole-v1", 3, seed=1, epsilon=0.2, progress=False)
    assert not np.array_equal(other["actions"][:100], cartpole.actions[:100])
