"""The demonstrations' log-likelihood per pair and per draw: ArviZ's ``observed_data`` and
``log_likelihood`` groups of a tabular posterior file, so that ``az.loo`` and ``az.compare``
work on it.

The model's likelihood of pair ``n`` is ``log softmax(alpha Q(s_n, .))[a_n]`` with the draw's
Q-values: the chain's own Q for ValueWalk (for the exact target ``Q*_R``; for the softmax-policy
approximation the soft Q the sampled density used), ``Q*_R`` of the reward draw for the
reward-space samplers and AVRIL. Pairs in terminal states do not enter the model and are left
out. Observations that repeat a (state, action) pair share its value, so samplers compute it
per distinct pair (``[M]`` a draw, :func:`pair_log_likelihood_fn`) and the file expands it to
one value per demonstration (:func:`likelihood_groups`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.data.demonstrations import Demonstrations
from valuewalk.tabular.mdp import TabularMDP

__all__ = ["DemonstratedPairs", "demonstrated_pairs", "pair_log_likelihood_fn",
           "per_pair_of_q_draws", "q_star_draws", "likelihood_groups"]


class DemonstratedPairs(NamedTuple):
    """``states, actions [M]``: the distinct (state, action) pairs outside terminal states;
    ``kept [N]``: which demonstrations they cover (those outside terminal states);
    ``pair_of [K]``: the distinct pair of each kept demonstration (``K = kept.sum()``)."""

    states: np.ndarray
    actions: np.ndarray
    kept: np.ndarray
    pair_of: np.ndarray


def demonstrated_pairs(terminal: np.ndarray, demos: Demonstrations) -> DemonstratedPairs:
    kept = ~np.asarray(terminal)[demos.states]
    pairs, pair_of = np.unique(np.stack([demos.states[kept], demos.actions[kept]]), axis=1,
                               return_inverse=True)
    return DemonstratedPairs(pairs[0], pairs[1], kept, pair_of.ravel())


def pair_log_likelihood_fn(pairs: DemonstratedPairs, rationality: float):
    """``q_values [S, A] -> [M]``: ``log softmax(alpha Q(s, .))[a]`` of each distinct pair."""
    states, actions = jnp.asarray(pairs.states), jnp.asarray(pairs.actions)

    def pair_log_likelihood(q_values: jax.Array) -> jax.Array:
        return jax.nn.log_softmax(rationality * q_values[states], axis=-1)[
            jnp.arange(states.shape[0]), actions]

    return pair_log_likelihood


def per_pair_of_q_draws(pairs: DemonstratedPairs, rationality: float,
                        q_draws: np.ndarray) -> np.ndarray:
    """``[C, N, M]``: :func:`pair_log_likelihood_fn` of Q-value draws ``[C, N, S, A]``."""
    from scipy.special import log_softmax

    rows = log_softmax(rationality * np.asarray(q_draws)[:, :, pairs.states], axis=-1)
    return rows[:, :, np.arange(len(pairs.states)), pairs.actions]


def _q_star_batch(draws, model, *, num_actions):
    from valuewalk.tabular.mdp.planning import policy_iteration, reward_per_action

    rewards, starts, values = draws

    def q_star(reward, start, value=None):
        return policy_iteration(model, reward_per_action(reward, num_actions), start,
                                initial_values=value)[0]

    if values is None:
        return jax.vmap(jax.vmap(q_star))(rewards, starts)
    return jax.vmap(jax.vmap(q_star))(rewards, starts, values)


def q_star_draws(mdp: TabularMDP, rewards: np.ndarray,
                 initial_policies: np.ndarray | None = None,
                 initial_values: np.ndarray | None = None) -> np.ndarray:
    """``[C, N, S, A]`` optimal Q-values of reward draws ``[C, N, S(, A)]``: JAX policy
    iteration on the successor lists (:func:`valuewalk.tabular.mdp.planning.policy_iteration`),
    compiled once per shape, the MDP an argument (an active loop's rounds share the
    program). ``initial_policies [C, N, S]`` (None: action 0 everywhere) is where each draw's
    iteration starts, and ``initial_values [C, N, S]`` (None: the policy's rewards) where its
    first evaluation starts: the result is the same from any start, and one near the optimum
    (a sampled value and its greedy policy) saves most of the iterations."""
    from valuewalk.core.model import jit_with
    from valuewalk.core.sampling import over_draws
    from valuewalk.tabular.mdp.bellman import SparseMDP

    rewards = np.asarray(rewards)
    if initial_policies is None:
        initial_policies = np.zeros(rewards.shape[:3], np.int32)
    if initial_values is not None:
        initial_values = np.asarray(initial_values, np.float64)
    model = SparseMDP.from_mdp(mdp)
    batch = jit_with(_q_star_batch, num_actions=mdp.num_actions)
    # None (no initial values) is an empty leaf of the batched pytree
    return over_draws(lambda draws: batch(draws, model),
                      (rewards, np.asarray(initial_policies, np.int32), initial_values))


def likelihood_groups(pairs: DemonstratedPairs, demos: Demonstrations,
                      per_pair: np.ndarray) -> dict:
    """The keyword arguments of :func:`valuewalk.core.results.inference_data` for the two
    groups, from ``per_pair [C, N, M]`` (:func:`pair_log_likelihood_fn` of every draw):
    ``observed_data`` ``state``, ``action`` (and ``next_state`` where recorded) ``[pair]`` of
    the kept demonstrations, ``log_likelihood`` ``action`` ``[chain, draw, pair]``."""
    observed = {"state": demos.states[pairs.kept], "action": demos.actions[pairs.kept]}
    if demos.next_states is not None:
        observed["next_state"] = demos.next_states[pairs.kept]
    return {"observed_data": observed,
            "log_likelihood": {"action": np.asarray(per_pair)[:, :, pairs.pair_of]},
            "observed_dims": {name: ["pair"] for name in observed}}
