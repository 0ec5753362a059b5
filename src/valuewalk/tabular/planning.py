"""Forward Bellman maps in JAX (reward -> optimal Q-values), for the reward-space samplers.

PolicyWalk and PolicyWalk-HMC solve the MDP for every proposed reward; this is the jit-able
policy iteration they use (the NumPy one in :mod:`valuewalk.tabular.mdp` makes data and references).
Dense transitions ``[S, A, S]``: these samplers are run up to a few hundred states.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from valuewalk.tabular.mdp import TabularMDP

IMPROVEMENT_TOLERANCE = 1e-10


class DenseMDP(NamedTuple):
    """``transitions [S, A, S]`` and ``continuation [S]`` (``discount * (1 - terminal)``)."""

    transitions: jax.Array
    continuation: jax.Array

    @classmethod
    def from_mdp(cls, mdp: TabularMDP) -> DenseMDP:
        return cls(jnp.asarray(mdp.transitions), jnp.asarray(mdp.continuation))


def policy_matrix(model: DenseMDP, policy: jax.Array) -> jax.Array:
    """``[S, S]``: ``I - diag(c) P_policy`` for a deterministic ``policy [S]``."""
    states = jnp.arange(model.transitions.shape[0])
    continuation = model.continuation[:, None]
    return jnp.eye(states.shape[0]) - continuation * model.transitions[states, policy]


def policy_values(model: DenseMDP, reward_sa: jax.Array, policy: jax.Array) -> jax.Array:
    """``V^policy [S]`` for ``reward_sa [S, A]`` (one dense solve; differentiable in the reward)."""
    states = jnp.arange(reward_sa.shape[0])
    return jnp.linalg.solve(policy_matrix(model, policy), reward_sa[states, policy])


def q_from_values(model: DenseMDP, reward_sa: jax.Array, values: jax.Array) -> jax.Array:
    """``[S, A]``: ``R(s, a) + c(s) sum_s' P(s'|s,a) V(s')``."""
    return reward_sa + model.continuation[:, None] * (model.transitions @ values)


def improvable(q_values: jax.Array, policy: jax.Array) -> jax.Array:
    """``[S]`` bool: states where another action beats ``policy`` by more than round-off."""
    current = q_values[jnp.arange(q_values.shape[0]), policy]
    best = q_values.max(axis=-1)
    return best > current + IMPROVEMENT_TOLERANCE * (1.0 + jnp.abs(best))


def policy_iteration(
    model: DenseMDP, reward_sa: jax.Array, initial_policy: jax.Array, max_iterations: int = 1000
) -> tuple[jax.Array, jax.Array]:
    """``(Q* [S, A], optimal policy [S])`` by policy iteration from ``initial_policy``.

    Only states that improve beyond round-off switch, so ties cannot cycle. Not differentiable
    (a ``while_loop``); differentiate :func:`policy_values` at the returned policy instead.
    """

    def evaluate(policy):
        return q_from_values(model, reward_sa, policy_values(model, reward_sa, policy))

    def cond(carry):
        _, q_values, iteration = carry
        return jnp.any(improvable(q_values, carry[0])) & (iteration < max_iterations)

    def body(carry):
        policy, q_values, iteration = carry
        greedy = q_values.argmax(axis=-1).astype(policy.dtype)
        policy = jnp.where(improvable(q_values, policy), greedy, policy)
        return policy, evaluate(policy), iteration + 1

    policy = jnp.asarray(initial_policy, dtype=jnp.int32)
    policy, q_values, _ = jax.lax.while_loop(cond, body, (policy, evaluate(policy), 0))
    return q_values, policy


def reward_per_action(reward: jax.Array, num_actions: int) -> jax.Array:
    """``[S, A]`` from a state reward ``[S]`` (broadcast) or a state-action reward (as is)."""
    if reward.ndim == 1:
        return jnp.broadcast_to(reward[:, None], (reward.shape[0], num_actions))
    return reward
