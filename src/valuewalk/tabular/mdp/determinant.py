"""``log|det(I - diag(c) P_pi)|`` for a deterministic policy, by a sparse LU on the host.

The exact ValueWalk target needs this log determinant at every leapfrog point (see
:mod:`valuewalk.tabular.inference.valuewalk`). For the hard greedy policy it is piecewise constant
in the
chain variable, so only its *value* is needed, never its gradient, and the value depends on the
greedy policy ``pi [S]`` alone. ``I - diag(c) P_pi`` has as many non-zeros per row as
``(s, pi(s))`` has successors (5 on the gridworlds), so SuperLU (SciPy) factorises it at a
fraction of the dense cost once the state space is a few hundred states (figures in
``benchmarks/RESULTS.md``, section "determinant"). It runs on the host through
``jax.pure_callback``, one call for all vmapped chains, one fresh factorisation a point. Below
a few hundred states a dense LU in JAX is cheaper than SuperLU's fixed overhead.

The sampler uses it above 300 states where the MDP's band is too wide for the block-tridiagonal
elimination of :mod:`valuewalk.tabular.mdp.banded` (``determinant="auto"``, the default). Factors
are not kept between calls: kept inside a sampling run they grew the process's memory by about
1 MB a factorisation (576 and 2,304 states; issue 11), a cause not found. Where a low-rank
update pays, on banded MDPs, refraction keeps its factor in JAX instead
(:mod:`valuewalk.tabular.inference.valuewalk.jumps`, the banded cache), and the host-side updates
that were here,
measured but never used by the sampler, were removed (issue 41).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from valuewalk.tabular.mdp import TabularMDP

__all__ = [
    "DETERMINANTS", "PolicyRows", "sparse_factor", "DeterminantStatistics",
    "policy_log_abs_det_fn",
]

DETERMINANTS = ("auto", "dense", "banded", "sparse")


class PolicyRows:
    """The rows of ``I - diag(c) P_a`` for every state-action pair, merged and sorted.

    Row ``(s, a)`` holds ``count[s, a]`` entries from ``start[s, a]`` on in ``columns`` and
    ``values`` (the diagonal ``1`` and ``-c(s) P(s'|s, a)`` summed where ``s' = s``).
    """

    def __init__(self, mdp: TabularMDP):
        indices, probabilities = mdp.successors
        num_states, num_actions, _ = indices.shape
        states = np.broadcast_to(np.arange(num_states)[:, None, None], (num_states, num_actions, 1))
        columns = np.concatenate([states, indices], axis=-1)
        values = np.concatenate([
            np.ones(states.shape),
            -mdp.continuation[:, None, None] * probabilities], axis=-1)
        columns = np.where(values != 0, columns, states)  # padding merges into the diagonal
        rows = np.broadcast_to(np.arange(num_states * num_actions).reshape(
            num_states, num_actions, 1), columns.shape)
        keys, inverse = np.unique(rows.ravel().astype(np.int64) * num_states + columns.ravel(),
                                  return_inverse=True)
        self.columns = (keys % num_states).astype(np.int32)
        self.values = np.bincount(inverse, weights=values.ravel(), minlength=len(keys))
        count = np.bincount(keys // num_states, minlength=num_states * num_actions)
        self.count = count.reshape(num_states, num_actions)
        self.start = (np.cumsum(count) - count).reshape(num_states, num_actions)
        self.num_states, self.num_actions = num_states, num_actions

    def transposed_matrix(self, policy: np.ndarray) -> scipy.sparse.csc_matrix:
        """``(I - diag(c) P_policy)^T`` as CSC (row ``s`` of the matrix is column ``s``)."""
        states = np.arange(self.num_states)
        count = self.count[states, policy]
        pointers = np.concatenate([[0], np.cumsum(count)])
        positions = np.repeat(self.start[states, policy] - pointers[:-1], count) + np.arange(
            pointers[-1])
        return scipy.sparse.csc_matrix(
            (self.values[positions], self.columns[positions], pointers),
            shape=(self.num_states, self.num_states))


def sparse_factor(rows: PolicyRows, policy: np.ndarray) -> tuple[object, float]:
    """SuperLU factor of ``(I - diag(c) P_policy)^T`` and ``log|det|`` (``det M^T = det M``;
    L has a unit diagonal and the permutations have determinant +-1)."""
    factor = scipy.sparse.linalg.splu(rows.transposed_matrix(policy),
                                      permc_spec="MMD_AT_PLUS_A")
    return factor, float(np.sum(np.log(np.abs(factor.U.diagonal()))))


class DeterminantStatistics:
    """What a determinant function did (for benchmarks): ``factorizations`` (sparse LUs, one
    a policy); with ``record = n``, ``policies`` keeps the last ``n`` batches it was called
    with (int [B, S] each)."""

    def __init__(self, record: int = 0) -> None:
        self.factorizations = 0
        self.policies: deque[np.ndarray] | None = deque(maxlen=record) if record else None


def policy_log_abs_det_fn(
    mdp: TabularMDP, statistics: DeterminantStatistics | None = None,
) -> Callable[[jax.Array], jax.Array]:
    """``policy int [S] -> log|det(I - diag(c) P_policy)|`` as a JAX function (any batch shape
    under ``vmap``; float64 scalar), evaluated on the host by a fresh sparse LU a policy.

    It has no gradient (the policy is an integer array); callers wrap the value in
    ``stop_gradient`` where it sits in a differentiated density.
    """
    rows = PolicyRows(mdp)
    statistics = statistics if statistics is not None else DeterminantStatistics()

    def host(policies):
        policies = np.asarray(policies, dtype=np.int32)
        flat = policies.reshape(-1, rows.num_states)
        if statistics.policies is not None:
            statistics.policies.append(flat.copy())
        statistics.factorizations += flat.shape[0]
        values = [sparse_factor(rows, policy)[1] for policy in flat]
        return np.array(values).reshape(policies.shape[:-1])

    def log_abs_det(policy: jax.Array) -> jax.Array:
        policy = jax.lax.stop_gradient(policy).astype(jnp.int32)
        result = jax.ShapeDtypeStruct(policy.shape[:-1], jnp.float64)
        return jax.pure_callback(host, result, policy, vmap_method="expand_dims")

    return log_abs_det
