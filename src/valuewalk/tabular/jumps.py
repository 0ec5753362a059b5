"""The exact target's log Jacobian as a :class:`~valuewalk.core.kernels.refraction.CellJump`.

For the hard greedy policy ``log|det(I - diag(c) P_pi)|`` depends on the position only through
``pi``, the argmax of the surrogate's logits
(:func:`valuewalk.tabular.valuewalk.surrogate_logits_fn`, affine in the position). When one
state's greedy action changes, one row of ``M = I - diag(c) P_pi`` changes,
``M' = M - e_s d^T`` with ``d = c(s) (P(.|s,a') - P(.|s,a))``, and by the matrix determinant
lemma ``det M' = det M (1 - d^T M^-1 e_s)``. The cache is the dense inverse ``M^-1``, kept by
the Sherman-Morrison update: ``O(S^2)`` a boundary against ``O(S^3)`` for a fresh LU, so this
is for MDPs with a dense determinant (a few hundred states).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from valuewalk.core.kernels.refraction import CellJump
from valuewalk.tabular.bellman import SparseMDP, policy_transition_matrix


def greedy_log_det_jump(sparse: SparseMDP, logits_fn, dimension: int | None = None) -> CellJump:
    """The :class:`CellJump` of ``log|det(I - diag(c) P_pi)|`` with ``pi`` the argmax of
    ``logits_fn(position)`` ``[S, A]`` (affine in a flat position ``[dimension]``; with
    ``dimension`` given, the logits' gradients are tabulated once, ``S A dimension`` numbers,
    for the boundaries' normals and the logits' rates)."""
    num_states, num_actions = sparse.num_states, sparse.num_actions
    identity = jnp.eye(num_states)
    indices = sparse.successor_indices
    mass = sparse.continuation[:, None, None] * sparse.successor_probabilities  # [S, A, K]
    gradients, rates_fn = None, None
    if dimension is not None:
        # reverse mode: a whitening by sparse solves (a custom VJP) has no forward mode
        gradients = jax.jit(jax.jacrev(logits_fn))(jnp.zeros(dimension))
        rates_fn = _forward_rates_fn(logits_fn, dimension)

    def init_fn(policy):
        weights = jax.nn.one_hot(policy, num_actions, dtype=sparse.continuation.dtype)
        matrix = identity - policy_transition_matrix(sparse, weights)
        return jnp.linalg.slogdet(matrix)[1], jnp.linalg.inv(matrix)

    def times_inverse(inverse, state, action):  # c(s) P(. | s, a)^T M^-1, from K rows
        return mass[state, action] @ inverse[indices[state, action]]

    def row_and_ratio(inverse, policy, state, action):
        # d^T M^-1 with d = c(s) (P(.|s,a) - P(.|s,pi(s))), from the successors' rows only,
        # and the determinant ratio 1 - d^T M^-1 e_s
        row = times_inverse(inverse, state, action) - times_inverse(inverse, state,
                                                                     policy[state])
        return row, 1.0 - row[state]

    def delta_fn(inverse, policy, state, action):
        return jnp.log(jnp.abs(row_and_ratio(inverse, policy, state, action)[1]))

    def update_fn(inverse, policy, state, action):
        # Sherman-Morrison: (M - e_s d^T)^-1 = M^-1 + M^-1 e_s d^T M^-1 / (1 - d^T M^-1 e_s)
        row, ratio = row_and_ratio(inverse, policy, state, action)
        return inverse + jnp.outer(inverse[:, state], row / ratio)

    return CellJump(logits_fn=logits_fn, init_fn=init_fn, delta_fn=delta_fn,
                    update_fn=update_fn, logit_gradients=gradients, logit_rates_fn=rates_fn)


def _forward_rates_fn(logits_fn, dimension: int):
    """The logits' rates along a velocity by a JVP of the affine ``logits_fn`` (a dense whitening
    and the sparse logits: ``D^2 + S A K`` multiply-adds, against ``S A D`` for a product with
    the tabulated gradients), or None where ``logits_fn`` has no forward mode (a whitening by
    sparse solves, whose custom VJP has none)."""
    origin = jnp.zeros(dimension)

    def rates_fn(velocity):
        return jax.jvp(logits_fn, (origin,), (velocity,))[1]

    try:
        jax.jit(rates_fn).lower(origin)  # where a JVP of a custom VJP fails (tracing does not)
    except TypeError:
        return None
    return rates_fn
