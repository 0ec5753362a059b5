"""The exact target's log Jacobian as a :class:`~valuewalk.core.kernels.refraction.CellJump`.

For the hard greedy policy ``log|det(I - diag(c) P_pi)|`` depends on the position only through
``pi``, the argmax of the surrogate's logits
(:func:`valuewalk.tabular.inference.valuewalk.surrogate_logits_fn`, affine in the position). When
one
state's greedy action changes, one row of ``M = I - diag(c) P_pi`` changes,
``M' = M - e_s d^T`` with ``d = c(s) (P(.|s,a') - P(.|s,a))``, and by the matrix determinant
lemma ``det M' = det M (1 - d^T M^-1 e_s)``: a boundary needs one column of ``M^-1``. Two caches:

* **dense** (:func:`greedy_log_det_jump` without a layout): the inverse ``M^-1``, kept by the
  Sherman-Morrison update, ``O(S^2)`` work and ``S^2`` numbers a boundary (a few hundred
  states).
* **banded** (with a :class:`~valuewalk.tabular.mdp.banded.BlockLayout`, for MDPs whose union
  pattern has a narrow band, e.g. gridworlds): the block LU of a reference ``M_0`` and the
  ``k <= rank`` rows changed since, ``M = M_0 - E D^T`` (``E`` the changed rows' unit columns,
  ``D`` their sparse changes). By the Woodbury identity
  ``M^-1 = M_0^-1 + X C^-1 D^T M_0^-1`` with ``X = M_0^-1 E`` and the capacitance
  ``C = I - D^T X``, so

      d^T M^-1 e_s = d^T x + (d^T X) C^-1 (D^T x),   x = M_0^-1 e_s,

  one banded solve (``3 S b`` multiply-adds) and ``O(K rank + rank^2)`` more a boundary; the
  change appends ``x`` to ``X`` and borders ``C^-1``. When ``rank`` rows have changed the
  drift refactors at the current cell (``room_fn``; :mod:`valuewalk.core.kernels.refraction`).
  The values are those of a fresh factor to rounding, whenever the refactoring happens.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from valuewalk.core.kernels.refraction import CellJump
from valuewalk.tabular.mdp.banded import (
    BlockFactor,
    BlockLayout,
    block_factor,
    block_matrix,
    block_solve,
)
from valuewalk.tabular.mdp.bellman import SparseMDP, policy_transition_matrix

__all__ = ["BANDED_JUMP_RANK", "greedy_log_det_jump", "BandedCache"]

BANDED_JUMP_RANK = 32  # rows changed before the banded cache is refactored


def greedy_log_det_jump(sparse: SparseMDP, logits_fn, dimension: int | None = None,
                        layout: BlockLayout | None = None,
                        rank: int = BANDED_JUMP_RANK, gradients=None,
                        forward: bool | None = None) -> CellJump:
    """The :class:`CellJump` of ``log|det(I - diag(c) P_pi)|`` with ``pi`` the argmax of
    ``logits_fn(position)`` ``[S, A]`` (affine in a flat position ``[dimension]``; with
    ``dimension`` given, the logits' gradients are tabulated once, ``S A dimension`` numbers,
    for the boundaries' normals and the logits' rates). With ``layout`` (the block layout of
    ``sparse``'s union pattern) the cache is banded and refactored every ``rank`` changed rows,
    else the dense inverse (module docstring). ``gradients``: the tabulated gradients where
    the caller has them (``[S, A, dimension]``, e.g. an argument of a compiled program);
    ``forward``: whether ``logits_fn`` has a forward mode (None: found out by lowering a JVP).
    Pure JAX on its arrays, so traceable with them as arguments where both are given."""
    rates_fn = None
    if dimension is not None:
        if gradients is None:
            # reverse mode: a whitening by sparse solves (a custom VJP) has no forward mode
            gradients = jax.jit(jax.jacrev(logits_fn))(jnp.zeros(dimension))
        rates_fn = _forward_rates_fn(logits_fn, dimension, forward)
    if layout is not None:
        init_fn, change_fn, room_fn = _banded_cache(sparse, layout, rank)
        return CellJump(logits_fn=logits_fn, init_fn=init_fn, change_fn=change_fn,
                        logit_gradients=gradients, logit_rates_fn=rates_fn, room_fn=room_fn)
    num_states, num_actions = sparse.num_states, sparse.num_actions
    identity = jnp.eye(num_states)
    indices = sparse.successor_indices
    mass = sparse.continuation[:, None, None] * sparse.successor_probabilities  # [S, A, K]

    def init_fn(policy):
        weights = jax.nn.one_hot(policy, num_actions, dtype=sparse.continuation.dtype)
        matrix = identity - policy_transition_matrix(sparse, weights)
        return jnp.linalg.slogdet(matrix)[1], jnp.linalg.inv(matrix)

    def times_inverse(inverse, state, action):  # c(s) P(. | s, a)^T M^-1, from K rows
        return mass[state, action] @ inverse[indices[state, action]]

    def change_fn(inverse, policy, state, action):
        # d^T M^-1 with d = c(s) (P(.|s,a) - P(.|s,pi(s))), from the successors' rows only,
        # the determinant ratio 1 - d^T M^-1 e_s, and Sherman-Morrison:
        # (M - e_s d^T)^-1 = M^-1 + M^-1 e_s d^T M^-1 / (1 - d^T M^-1 e_s)
        row = times_inverse(inverse, state, action) - times_inverse(inverse, state,
                                                                     policy[state])
        ratio = 1.0 - row[state]
        return jnp.log(jnp.abs(ratio)), inverse + jnp.outer(inverse[:, state], row / ratio)

    return CellJump(logits_fn=logits_fn, init_fn=init_fn, change_fn=change_fn,
                    logit_gradients=gradients, logit_rates_fn=rates_fn)


class BandedCache(NamedTuple):
    """The banded jump's cache (module docstring): ``factor`` of ``M_0`` (elimination order),
    ``changed`` the number ``k`` of rows changed since, ``solved [rank, n b]`` the columns of
    ``X`` as rows (zero from ``k`` on), ``positions int [rank, 2K]`` and ``values [rank, 2K]``
    the changes ``D`` (zero from ``k`` on), ``capacitance_inverse [rank, rank]`` ``C^-1``
    (the identity from ``k`` on)."""

    factor: BlockFactor
    changed: jax.Array
    solved: jax.Array
    positions: jax.Array
    values: jax.Array
    capacitance_inverse: jax.Array


def _banded_cache(sparse: SparseMDP, layout: BlockLayout, rank: int):
    """``(init_fn, change_fn, room_fn)`` of the banded cache."""
    num_actions = sparse.num_actions
    rank_of = jnp.zeros(layout.num_states, jnp.int64).at[jnp.asarray(layout.order)].set(
        jnp.arange(layout.num_states))
    positions_of = rank_of[sparse.successor_indices]  # [S, A, K], in elimination order
    mass = sparse.continuation[:, None, None] * sparse.successor_probabilities  # [S, A, K]
    padded = layout.num_blocks * layout.block_size
    width = 2 * sparse.successor_indices.shape[-1]
    dtype = sparse.continuation.dtype

    def init_fn(policy):
        weights = jax.nn.one_hot(policy, num_actions, dtype=dtype)
        factor = block_factor(block_matrix(layout, sparse.successor_probabilities,
                                           sparse.continuation, weights))
        cache = BandedCache(factor, jnp.zeros((), jnp.int32), jnp.zeros((rank, padded), dtype),
                            jnp.zeros((rank, width), jnp.int32), jnp.zeros((rank, width), dtype),
                            jnp.eye(rank, dtype=dtype))
        return factor.log_abs_det, cache

    def change_fn(cache: BandedCache, policy, state, action):
        # d = c(s) (P(.|s,a) - P(.|s,pi(s))) on its 2K successor slots
        positions = jnp.concatenate([positions_of[state, action],
                                     positions_of[state, policy[state]]])
        values = jnp.concatenate([mass[state, action], -mass[state, policy[state]]])
        solved = block_solve(cache.factor,
                             jnp.zeros(padded, dtype).at[rank_of[state]].set(1.0))  # x
        own = jnp.vdot(values, solved[positions])  # d^T x
        earlier = jnp.sum(cache.values * solved[cache.positions], axis=-1)  # D^T x [rank]
        across = cache.solved[:, positions] @ values  # d^T X [rank]
        inverse_earlier = cache.capacitance_inverse @ earlier
        ratio = 1.0 - own - jnp.vdot(across, inverse_earlier)
        k = cache.changed
        inverse = cache.capacitance_inverse
        # the bordered inverse: C'^-1 = C^-1 - e_k e_k^T + v w^T / ratio (C^-1 is the identity
        # at k), v = C^-1 (D^T x) and w = (d^T X) C^-1 with 1 at k
        column = inverse_earlier.at[k].set(1.0)
        row = (across @ inverse).at[k].set(1.0)
        inverse = inverse.at[k, k].add(-1.0) + jnp.outer(column, row) / ratio
        return jnp.log(jnp.abs(ratio)), BandedCache(
            cache.factor, k + 1, cache.solved.at[k].set(solved),
            cache.positions.at[k].set(positions.astype(jnp.int32)),
            cache.values.at[k].set(values), inverse)

    def room_fn(cache):
        return rank - cache.changed

    return init_fn, change_fn, room_fn


def _forward_rates_fn(logits_fn, dimension: int, forward: bool | None = None):
    """The logits' rates along a velocity by a JVP of the affine ``logits_fn`` (a dense whitening
    and the sparse logits: ``D^2 + S A K`` multiply-adds, against ``S A D`` for a product with
    the tabulated gradients), or None where ``logits_fn`` has no forward mode (a whitening by
    sparse solves, whose custom VJP has none)."""
    origin = jnp.zeros(dimension)

    def rates_fn(velocity):
        return jax.jvp(logits_fn, (origin,), (velocity,))[1]

    if forward is None:
        try:
            jax.jit(rates_fn).lower(origin)  # where a JVP of a custom VJP fails (tracing
        except TypeError:  # does not)
            forward = False
    return rates_fn if forward is not False else None
