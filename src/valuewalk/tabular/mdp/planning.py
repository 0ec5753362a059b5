"""Forward Bellman maps in JAX (reward -> optimal Q-values), for the reward-space samplers.

PolicyWalk and PolicyWalk-HMC solve the MDP for every proposed reward; this is the jit-able
policy iteration they use (the NumPy one in :mod:`valuewalk.tabular.mdp` makes data and references).
Two kinds of model, one set of functions:

* :class:`DenseMDP`, transitions ``[S, A, S]``: one dense solve per policy evaluation
  (PolicyWalk, up to a few hundred states);
* :class:`~valuewalk.tabular.mdp.bellman.SparseMDP`, successor lists ``[S, A, K]``: the policy's
  values by the fixed point ``V = R_pi + c * P_pi V`` (a contraction by the discount), inside
  ``jax.lax.custom_linear_solve``, so the gradient is the adjoint solve
  ``(I - diag(c) P_pi)^T lambda = g`` by the same fixed point on the transposed map; memory and
  each iteration are ``O(S K)`` (PolicyWalk-HMC at any size). :func:`policy_iteration`, which
  is not differentiated, evaluates each policy by BiCGSTAB and certifies the answer by the
  same fixed point.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.bellman import SparseMDP, expected_next

__all__ = [
    "IMPROVEMENT_TOLERANCE", "SOLVE_TOLERANCE", "DenseMDP", "policy_matrix", "policy_values",
    "q_from_values", "improvable", "policy_iteration", "reward_per_action",
]

IMPROVEMENT_TOLERANCE = 1e-10
# the sparse evaluation's fixed point stops when its bound on the error, |dV| c / (1 - c),
# falls below this relative to 1 + max |V|
SOLVE_TOLERANCE = 1e-12
KRYLOV_MAX_ITERATIONS = 200  # policy iteration's BiCGSTAB, before the fixed point takes over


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


def policy_values(model: DenseMDP | SparseMDP, reward_sa: jax.Array,
                  policy: jax.Array) -> jax.Array:
    """``V^policy [S]`` for ``reward_sa [S, A]``, differentiable in the reward: one dense
    solve, or for a :class:`SparseMDP` the fixed point of the module docstring."""
    states = jnp.arange(reward_sa.shape[0])
    if isinstance(model, SparseMDP):
        return _sparse_policy_values(model, reward_sa[states, policy], policy)
    return jnp.linalg.solve(policy_matrix(model, policy), reward_sa[states, policy])


def q_from_values(model: DenseMDP | SparseMDP, reward_sa: jax.Array,
                  values: jax.Array) -> jax.Array:
    """``[S, A]``: ``R(s, a) + c(s) sum_s' P(s'|s,a) V(s')``."""
    if isinstance(model, SparseMDP):
        return reward_sa + model.continuation[:, None] * expected_next(model, values)
    return reward_sa + model.continuation[:, None] * (model.transitions @ values)


def _fixed_point(contraction, right_hand_side: jax.Array, rate,
                 start: jax.Array | None = None) -> jax.Array:
    """``x = b + C x`` by iteration, for a linear ``C`` of norm at most ``rate < 1``: stops
    when the error bound ``|dx| rate / (1 - rate)`` is below ``SOLVE_TOLERANCE (1 + |x|)``
    (max norms), or after the iterations that bound needs from ``x = b``. For the transposed
    map of the adjoint solve the max-norm bound is a heuristic (``(c P_pi)^T`` has norm at most
    ``rate`` in the 1-norm): its spectral radius is the same, so it converges as fast, and
    ``tests/tabular/test_baselines.py`` checks the gradient against a dense solve."""
    limit = SOLVE_TOLERANCE * (1.0 - rate) / rate
    max_iterations = jnp.ceil(jnp.log(SOLVE_TOLERANCE * (1.0 - rate)) / jnp.log(rate)) + 10

    def cond(carry):
        x, change, iteration = carry
        return (change > limit * (1.0 + jnp.max(jnp.abs(x)))) & (iteration < max_iterations)

    def body(carry):
        x, _, iteration = carry
        new = right_hand_side + contraction(x)
        return new, jnp.max(jnp.abs(new - x)), iteration + 1

    first = right_hand_side if start is None else start
    return jax.lax.while_loop(
        cond, body, (first, jnp.asarray(jnp.inf, right_hand_side.dtype), 0))[0]


def _discounted_next_fn(model: SparseMDP, policy: jax.Array):
    """``(V -> c * P_pi V, rate)``: the policy's discounted expectation, linear in ``V``, and
    its bound (the largest continuation; an argument of the program, as the MDP)."""
    states = jnp.arange(policy.shape[0])
    indices = model.successor_indices[states, policy]  # [S, K]
    weights = model.continuation[:, None] * model.successor_probabilities[states, policy]

    def discounted_next(values):
        return jnp.sum(weights * values[indices], axis=-1)

    return discounted_next, jnp.maximum(jnp.max(model.continuation), 1e-12)


def _sparse_policy_values(model: SparseMDP, reward_pi: jax.Array, policy: jax.Array):
    discounted_next, rate = _discounted_next_fn(model, policy)

    def matvec(values):  # (I - diag(c) P_pi) V
        return values - discounted_next(values)

    def solve(matvec, right_hand_side):
        return _fixed_point(lambda x: x - matvec(x), right_hand_side, rate)

    return jax.lax.custom_linear_solve(matvec, reward_pi, solve, transpose_solve=solve)


def _krylov_policy_values(model: SparseMDP, reward_pi: jax.Array, policy: jax.Array,
                          start: jax.Array | None = None) -> jax.Array:
    """``V^policy`` by BiCGSTAB on ``(I - diag(c) P_pi) V = R_pi`` from ``start``, then the
    fixed point of :func:`_fixed_point` from its answer, which certifies the same error bound
    as the fixed point alone (one product where BiCGSTAB converged; the iterations it still
    needs where it did not). Not differentiable. The fixed point alone shrinks the error by
    the discount an iteration in every direction; the Krylov method removes the slow ones in
    a few steps (``benchmarks/decisions_at_scale.py`` measures the two)."""
    discounted_next, rate = _discounted_next_fn(model, policy)
    guess, _ = jax.scipy.sparse.linalg.bicgstab(
        lambda values: values - discounted_next(values), reward_pi, x0=start,
        tol=0.1 * SOLVE_TOLERANCE, atol=0.0, maxiter=KRYLOV_MAX_ITERATIONS)
    guess = jnp.where(jnp.all(jnp.isfinite(guess)), guess, reward_pi)  # a breakdown
    return _fixed_point(discounted_next, reward_pi, rate, guess)


def improvable(q_values: jax.Array, policy: jax.Array) -> jax.Array:
    """``[S]`` bool: states where another action beats ``policy`` by more than round-off."""
    current = q_values[jnp.arange(q_values.shape[0]), policy]
    best = q_values.max(axis=-1)
    return best > current + IMPROVEMENT_TOLERANCE * (1.0 + jnp.abs(best))


def policy_iteration(
    model: DenseMDP, reward_sa: jax.Array, initial_policy: jax.Array, max_iterations: int = 1000,
    initial_values: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """``(Q* [S, A], optimal policy [S])`` by policy iteration from ``initial_policy``.

    Only states that improve beyond round-off switch, so ties cannot cycle. Not differentiable
    (a ``while_loop``); differentiate :func:`policy_values` at the returned policy instead.
    ``initial_values [S]`` (a :class:`SparseMDP` only; None: BiCGSTAB's own start) is the
    first evaluation's first guess, such as a sampled value near ``V*``; each later
    evaluation starts from the previous one's values. Any start gives the same values.
    """

    states = jnp.arange(reward_sa.shape[0])

    def evaluate(policy, previous=None):
        if isinstance(model, SparseMDP):
            values = _krylov_policy_values(model, reward_sa[states, policy], policy, previous)
        else:
            values = policy_values(model, reward_sa, policy)
        return q_from_values(model, reward_sa, values), values

    def cond(carry):
        policy, q_values, _, iteration = carry
        return jnp.any(improvable(q_values, policy)) & (iteration < max_iterations)

    def body(carry):
        policy, q_values, values, iteration = carry
        greedy = q_values.argmax(axis=-1).astype(policy.dtype)
        policy = jnp.where(improvable(q_values, policy), greedy, policy)
        return (policy, *evaluate(policy, values), iteration + 1)

    policy = jnp.asarray(initial_policy, dtype=jnp.int32)
    policy, q_values, _, _ = jax.lax.while_loop(
        cond, body, (policy, *evaluate(policy, initial_values), 0))
    return q_values, policy


def reward_per_action(reward: jax.Array, num_actions: int) -> jax.Array:
    """``[S, A]`` from a state reward ``[S]`` (broadcast) or a state-action reward (as is)."""
    if reward.ndim == 1:
        return jnp.broadcast_to(reward[:, None], (reward.shape[0], num_actions))
    return reward
