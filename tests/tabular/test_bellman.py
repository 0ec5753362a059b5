"""Exact tests of the Bellman maps: plain loops, inverse ∘ forward = identity, Jacobians."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import random_mdp

from valuewalk.tabular.mdp import optimal_q_values, sparse_successors
from valuewalk.tabular.mdp.bellman import (
    SLOTWISE_MIN_STATES,
    SparseMDP,
    expected_next,
    log_abs_det_jacobian,
    reward_from_q_values,
    reward_from_state_values,
)


def loop_reward_from_values(mdp, values):
    """R(s) = V(s) - gamma (1 - terminal(s)) max_a sum_s' P(s'|s,a) V(s'), written as loops."""
    reward = np.zeros(mdp.num_states)
    for s in range(mdp.num_states):
        best = -np.inf
        for a in range(mdp.num_actions):
            total = 0.0
            for t in range(mdp.num_states):
                total += mdp.transitions[s, a, t] * values[t]
            best = max(best, total)
        reward[s] = values[s] - (0.0 if mdp.terminal[s] else mdp.discount * best)
    return reward


def loop_reward_from_q(mdp, q_values):
    reward = np.zeros_like(q_values)
    for s in range(mdp.num_states):
        for a in range(mdp.num_actions):
            total = 0.0
            for t in range(mdp.num_states):
                total += mdp.transitions[s, a, t] * max(q_values[t])
            reward[s, a] = q_values[s, a] - (0.0 if mdp.terminal[s] else mdp.discount * total)
    return reward


@pytest.mark.parametrize("num_terminal", [0, 2])
@pytest.mark.parametrize("sparsity", [0.0, 0.6])
def test_inverse_maps_match_loops(rng, num_terminal, sparsity):
    mdp = random_mdp(rng, 7, 3, num_terminal=num_terminal, sparsity=sparsity)
    model = SparseMDP.from_mdp(mdp)
    values = rng.normal(size=7) * 5
    q_values = rng.normal(size=(7, 3)) * 5
    reward, _, _ = reward_from_state_values(model, jnp.asarray(values))
    np.testing.assert_allclose(reward, loop_reward_from_values(mdp, values), atol=1e-10)
    reward_sa, _ = reward_from_q_values(model, jnp.asarray(q_values))
    np.testing.assert_allclose(reward_sa, loop_reward_from_q(mdp, q_values), atol=1e-10)


def test_sparse_successors_reproduce_dense_expectation(rng):
    mdp = random_mdp(rng, 9, 4, sparsity=0.7)
    indices, probabilities = sparse_successors(mdp.transitions)
    assert indices.shape[2] < 9
    values = rng.normal(size=9)
    np.testing.assert_allclose(
        (probabilities * values[indices]).sum(-1), mdp.transitions @ values, atol=1e-12
    )


@pytest.mark.parametrize("num_states", [9, SLOTWISE_MIN_STATES])
def test_expected_next_matches_dense_transitions_on_both_paths(rng, num_states):
    """Below SLOTWISE_MIN_STATES one [S, A, K] gather, from it K slot-wise gathers; its
    gradient too (the transpose of P)."""
    mdp = random_mdp(rng, num_states, 3, sparsity=1.0 - 4.0 / num_states)
    model = SparseMDP.from_mdp(mdp)
    values = rng.normal(size=num_states)
    np.testing.assert_allclose(expected_next(model, jnp.asarray(values)),
                               mdp.transitions @ values, atol=1e-12)
    weights = rng.normal(size=(num_states, 3))
    gradient = jax.grad(lambda v: jnp.sum(weights * expected_next(model, v)))(jnp.asarray(values))
    np.testing.assert_allclose(gradient, np.einsum("sa,sat->t", weights, mdp.transitions),
                               atol=1e-12)


@pytest.mark.parametrize("num_terminal", [0, 1])
def test_inverse_after_forward_is_identity_state_rewards(rng, num_terminal):
    mdp = random_mdp(rng, 8, 3, num_terminal=num_terminal)
    model = SparseMDP.from_mdp(mdp)
    for _ in range(5):
        reward = rng.normal(size=8) * 3
        q_star, _ = optimal_q_values(mdp, reward)
        recovered, q_values, _ = reward_from_state_values(model, jnp.asarray(q_star.max(1)))
        np.testing.assert_allclose(recovered, reward, atol=1e-8)
        np.testing.assert_allclose(q_values, q_star, atol=1e-8)


@pytest.mark.parametrize("num_terminal", [0, 1])
def test_forward_after_inverse_is_identity_state_values(rng, num_terminal):
    mdp = random_mdp(rng, 8, 3, num_terminal=num_terminal)
    model = SparseMDP.from_mdp(mdp)
    for _ in range(5):
        values = rng.normal(size=8) * 10
        reward, _, _ = reward_from_state_values(model, jnp.asarray(values))
        q_star, _ = optimal_q_values(mdp, np.asarray(reward))
        np.testing.assert_allclose(q_star.max(1), values, atol=1e-8)


@pytest.mark.parametrize("num_terminal", [0, 1])
def test_both_ways_identity_q_values(rng, num_terminal):
    mdp = random_mdp(rng, 6, 3, num_terminal=num_terminal)
    model = SparseMDP.from_mdp(mdp)
    for _ in range(5):
        q_values = rng.normal(size=(6, 3)) * 10
        reward, _ = reward_from_q_values(model, jnp.asarray(q_values))
        q_star, _ = optimal_q_values(mdp, np.asarray(reward))
        np.testing.assert_allclose(q_star, q_values, atol=1e-8)
        reward_sa = rng.normal(size=(6, 3)) * 3
        q_star, _ = optimal_q_values(mdp, reward_sa)
        recovered, _ = reward_from_q_values(model, jnp.asarray(q_star))
        np.testing.assert_allclose(recovered, reward_sa, atol=1e-8)


@pytest.mark.parametrize("num_terminal", [0, 1])
def test_log_jacobian_equals_autodiff_jacobian(rng, num_terminal):
    """log|det dR/dV| (S x S) and log|det dR/dQ| (SA x SA) both equal the S x S formula."""
    mdp = random_mdp(rng, 6, 3, num_terminal=num_terminal)
    model = SparseMDP.from_mdp(mdp)
    values = jnp.asarray(rng.normal(size=6) * 10)
    jacobian = jax.jacfwd(lambda v: reward_from_state_values(model, v)[0])(values)
    _, _, weights = reward_from_state_values(model, values)
    np.testing.assert_allclose(
        log_abs_det_jacobian(model, weights), np.linalg.slogdet(jacobian)[1], atol=1e-10
    )
    q_values = jnp.asarray(rng.normal(size=(6, 3)) * 10)
    jacobian = jax.jacfwd(lambda q: reward_from_q_values(model, q)[0].ravel())(q_values)
    _, weights = reward_from_q_values(model, q_values)
    np.testing.assert_allclose(
        log_abs_det_jacobian(model, weights),
        np.linalg.slogdet(jacobian.reshape(18, 18))[1],
        atol=1e-10,
    )


def test_soft_policy_converges_to_hard(rng):
    mdp = random_mdp(rng, 6, 3)
    model = SparseMDP.from_mdp(mdp)
    values = jnp.asarray(rng.normal(size=6) * 10)
    hard, _, _ = reward_from_state_values(model, values)
    soft, _, _ = reward_from_state_values(model, values, temperature=1e4)
    np.testing.assert_allclose(soft, hard, atol=1e-6)
    softer, _, _ = reward_from_state_values(model, values, temperature=0.1)
    assert np.max(np.abs(softer - hard)) > 1e-3
