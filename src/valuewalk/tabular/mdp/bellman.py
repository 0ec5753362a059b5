"""Inverse Bellman maps in JAX: values -> rewards, the maps a ValueWalk chain differentiates.

All functions are pure and jit-able. The MDP enters as a :class:`SparseMDP` (successor lists of
width K, see :class:`valuewalk.tabular.mdp.TabularMDP`) so that an expectation over next
states costs ``S * A * K`` instead of ``S * A * S``.

``temperature=None`` selects the hard greedy policy (argmax, ties broken towards the lowest
action index); a float ``temperature`` selects ``softmax(temperature * Q(s, .))``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.banded import BlockLayout, block_log_abs_det

__all__ = [
    "SparseMDP", "SLOTWISE_MIN_STATES", "expected_next", "policy_weights",
    "reward_from_state_values", "reward_from_q_values", "support_entries",
    "reward_from_transition_values", "policy_transition_matrix", "log_abs_det_jacobian",
    "policy_evaluation_matrix",
]


class SparseMDP(NamedTuple):
    """A :class:`~valuewalk.tabular.mdp.TabularMDP` as JAX arrays.

    Attributes
    ----------
    successor_indices : int [S, A, K]
    successor_probabilities : float [S, A, K]
    continuation : float [S], ``discount * (1 - terminal)``.
    """

    successor_indices: jax.Array
    successor_probabilities: jax.Array
    continuation: jax.Array

    @classmethod
    def from_mdp(cls, mdp: TabularMDP) -> SparseMDP:
        indices, probabilities = mdp.successors
        return cls(
            jnp.asarray(indices),
            jnp.asarray(probabilities, dtype=jnp.float64),
            jnp.asarray(mdp.continuation, dtype=jnp.float64),
        )

    @property
    def num_states(self) -> int:
        return self.successor_indices.shape[0]

    @property
    def num_actions(self) -> int:
        return self.successor_indices.shape[1]


SLOTWISE_MIN_STATES = 1024


def expected_next(model: SparseMDP, values: jax.Array) -> jax.Array:
    """``[S, A]``: ``sum_s' P(s'|s,a) values[s']`` for ``values [S]``.

    From ``SLOTWISE_MIN_STATES`` states on it is summed as ``K`` gathers of ``[S, A]`` slots,
    one per successor slot, rather than one ``[S, A, K]`` gather reduced over its short last
    axis, which XLA on the CPU reduces slowly. Below, the single gather stays: the ``K``
    gathers make a Hessian's compilation about twice as long, and compilation is most of the
    cost at small sizes (figures: RESULTS.md, "Development measurements")."""
    if model.successor_indices.shape[0] < SLOTWISE_MIN_STATES:
        return jnp.sum(model.successor_probabilities * values[model.successor_indices], axis=-1)
    indices = jnp.moveaxis(model.successor_indices, -1, 0)
    probabilities = jnp.moveaxis(model.successor_probabilities, -1, 0)
    total = probabilities[0] * values[indices[0]]
    for slot in range(1, indices.shape[0]):
        total = total + probabilities[slot] * values[indices[slot]]
    return total


def policy_weights(q_values: jax.Array, temperature: float | None) -> jax.Array:
    """``[S, A]`` action probabilities of the greedy (``None``) or softmax policy of
    ``q_values``."""
    if temperature is None:
        greedy = jnp.argmax(q_values, axis=-1)
        return jax.nn.one_hot(greedy, q_values.shape[-1], dtype=q_values.dtype)
    return jax.nn.softmax(temperature * q_values, axis=-1)


def reward_from_state_values(
    model: SparseMDP, values: jax.Array, temperature: float | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Inverse Bellman map for state-only rewards.

    ``R(s) = V(s) - c(s) sum_a pi(a|s) EV(s, a)`` and ``Q(s, a) = R(s) + c(s) EV(s, a)`` with
    ``EV = expected_next(values)``; ``pi`` is greedy (hard) or softmax in ``Q(s, .)``, which
    equals softmax in ``c(s) EV(s, .)`` because ``R(s)`` does not depend on the action.

    Returns ``reward [S]``, ``q_values [S, A]``, ``weights [S, A]`` (the policy used).
    """
    continuation = model.continuation[:, None] * expected_next(model, values)  # [S, A]
    weights = policy_weights(continuation, temperature)
    reward = values - jnp.sum(weights * continuation, axis=-1)
    return reward, reward[:, None] + continuation, weights


def reward_from_q_values(
    model: SparseMDP, q_values: jax.Array, temperature: float | None = None
) -> tuple[jax.Array, jax.Array]:
    """Inverse Bellman map for state-action rewards.

    ``R(s, a) = Q(s, a) - c(s) sum_s' P(s'|s,a) sum_a' pi(a'|s') Q(s', a')``.

    Returns ``reward [S, A]`` and ``weights [S, A]`` (the policy used).
    """
    weights = policy_weights(q_values, temperature)
    next_values = jnp.sum(weights * q_values, axis=-1)
    reward = q_values - model.continuation[:, None] * expected_next(model, next_values)
    return reward, weights


def support_entries(model: SparseMDP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(s, a, k)`` int arrays [E] of the successor slots with positive probability: the
    entries of a state-action-state reward, in this (row-major) order."""
    return tuple(np.asarray(index, dtype=np.int32)
                 for index in np.nonzero(np.asarray(model.successor_probabilities) > 0))


def reward_from_transition_values(
    model: SparseMDP, transition_values: jax.Array, entries, temperature: float | None = None
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Inverse Bellman map for state-action-state rewards.

    The chain variable is ``U(s, a, s') = R(s, a, s') + c(s) V(s')`` on the support entries
    ``entries`` (see :func:`support_entries`), ``transition_values [E]``, so that values and
    rewards have the same dimension. Then ``Q(s, a) = sum_s' P(s'|s,a) U(s, a, s')``,
    ``V(s) = sum_a pi(a|s) Q(s, a)`` and ``R(s, a, s') = U(s, a, s') - c(s) V(s')``.

    Returns ``reward [E]``, ``q_values [S, A]``, ``weights [S, A]``. The Jacobian of ``U -> R``
    is ``I - D G W`` with ``W`` (``U -> V``), ``G`` (``V -> entries``) and ``D = diag(c)``; by
    Sylvester's identity its determinant is that of ``I - diag(c) P_pi``, as for the other
    reward types.
    """
    s, a, k = entries
    dense = jnp.zeros(model.successor_indices.shape, transition_values.dtype)
    dense = dense.at[s, a, k].set(transition_values)
    q_values = jnp.sum(model.successor_probabilities * dense, axis=-1)
    weights = policy_weights(q_values, temperature)
    values = jnp.sum(weights * q_values, axis=-1)
    reward = transition_values - model.continuation[s] * values[model.successor_indices[s, a, k]]
    return reward, q_values, weights


def policy_transition_matrix(model: SparseMDP, weights: jax.Array) -> jax.Array:
    """``[S, S]`` matrix ``diag(c) P_pi`` with ``P_pi[s, s'] = sum_a pi(a|s) P(s'|s,a)``."""
    num_states = model.num_states
    rows = jnp.broadcast_to(
        jnp.arange(num_states)[:, None, None], model.successor_indices.shape
    )
    mass = model.continuation[:, None, None] * weights[:, :, None] * model.successor_probabilities
    return jnp.zeros((num_states, num_states), mass.dtype).at[
        rows.ravel(), model.successor_indices.ravel()
    ].add(mass.ravel())


def log_abs_det_jacobian(model: SparseMDP, weights: jax.Array,
                         layout: BlockLayout | None = None) -> jax.Array:
    """``log |det(I - diag(c) P_pi)|``, the log Jacobian of the inverse map for policy ``weights``.

    For the state-action chain the ``SA x SA`` Jacobian ``I - diag(c) P E_pi`` has the same
    determinant by Sylvester's identity ``det(I - U W) = det(I - W U)``, so one ``S x S``
    determinant serves both reward types. With a ``layout`` (:mod:`valuewalk.tabular.mdp.banded`)
    it is computed by block-tridiagonal elimination, else by a dense LU; the value is the same.
    """
    if layout is not None:
        return block_log_abs_det(layout, model.successor_probabilities, model.continuation,
                                 weights)
    matrix = jnp.eye(model.num_states) - policy_transition_matrix(model, weights)
    return jnp.linalg.slogdet(matrix)[1]


def policy_evaluation_matrix(mdp: TabularMDP, policy: np.ndarray) -> np.ndarray:
    """NumPy ``[S, S]``: ``(I - diag(c) P_policy)^-1`` for a deterministic ``policy [S]``."""
    states = np.arange(mdp.num_states)
    matrix = np.eye(mdp.num_states) - mdp.continuation[:, None] * mdp.transitions[states, policy]
    return np.linalg.inv(matrix)
