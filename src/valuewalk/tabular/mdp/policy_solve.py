"""Differentiable solves with ``I - diag(c) P_pi`` for one fixed policy, by a sparse LU.

The whitening of large tabular chains (:mod:`valuewalk.tabular.inference.valuewalk`) maps the
chain's
position through ``V = (I - diag(c) P_pi0)^-1 z``. Above a thousand states a dense inverse costs
``S^2`` per gradient and ``S^2`` memory; the matrix has as many non-zeros per row as a
state-action pair has successors, so SuperLU factorises it once and each solve costs the
factor's non-zeros. The solves run on the host through ``jax.pure_callback`` (one call for all
vmapped chains) and carry their own reverse-mode rule: the cotangent of ``x = M^-1 b`` is
``M^-T x_bar``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from valuewalk.tabular.mdp import TabularMDP
from valuewalk.tabular.mdp.determinant import PolicyRows, sparse_factor

__all__ = ["policy_solve_fn"]


def policy_solve_fn(mdp: TabularMDP, policy: np.ndarray) -> tuple[
        Callable[[jax.Array], jax.Array], Callable[[np.ndarray], np.ndarray]]:
    """``(solve, host_solve)`` for ``M = I - diag(c) P_policy``.

    ``solve``: JAX, ``b [..., S] -> M^-1 b`` along the last axis (reverse-mode differentiable,
    vmappable). ``host_solve``: NumPy, ``B [S, K] -> M^-1 B`` (for set-up work on many
    right-hand sides).
    """
    factor, _ = sparse_factor(PolicyRows(mdp), np.asarray(policy, dtype=np.int32))
    num_states = mdp.num_states

    def host(right_hand_sides, transpose):
        # the factor is of M^T: M x = b is its transposed solve
        flat = np.asarray(right_hand_sides, dtype=np.float64).reshape(-1, num_states).T
        solved = factor.solve(np.ascontiguousarray(flat), trans="N" if transpose else "T")
        return solved.T.reshape(np.shape(right_hand_sides))

    def callback(right_hand_sides, transpose):
        return jax.pure_callback(
            lambda b: host(b, transpose),
            jax.ShapeDtypeStruct(right_hand_sides.shape, jnp.float64),
            right_hand_sides, vmap_method="expand_dims")

    @jax.custom_vjp
    def solve(right_hand_sides):
        return callback(right_hand_sides, transpose=False)

    def forward(right_hand_sides):
        return solve(right_hand_sides), None

    def backward(_, cotangent):
        return (callback(cotangent, transpose=True),)

    solve.defvjp(forward, backward)

    def host_solve(block):
        return factor.solve(np.ascontiguousarray(block, dtype=np.float64), trans="T")

    return solve, host_solve
